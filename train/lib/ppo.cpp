#include "otter_rl/ppo.hpp"

#include <array>
#include <cmath>
#include <sstream>

#include "otter_rl/dist.hpp"

namespace otter::rl {
namespace {

constexpr std::int64_t kChunkRows = 8192;  // measured: 15% faster than whole 65536-row minibatches

std::string state_key(const torch::Tensor& p) { return c10::guts::to_string(p.unsafeGetTensorImpl()); }

}  // namespace

double explained_variance(const torch::Tensor& y_pred, const torch::Tensor& y) {
  auto yd = y.to(torch::kFloat64).reshape({-1});
  auto pd = y_pred.to(torch::kFloat64).reshape({-1});
  const double vy = yd.var(/*unbiased=*/false).item<double>();
  if (vy == 0.0) return std::nan("");
  return 1.0 - (yd - pd).var(/*unbiased=*/false).item<double>() / vy;
}

PPOUpdater::PPOUpdater(ActorCritic model, const PPOConfig& cfg, int workers)
    : model_(std::move(model)),
      cfg_(cfg),
      opt_(model_->parameters(), torch::optim::AdamOptions(cfg.lr).eps(cfg.adam_eps)),
      params_(model_->parameters()),
      pool_(std::make_unique<WorkerPool>(std::max(1, workers))) {
  for (int w = 1; w < pool_->size(); ++w) {
    ActorCritic r(model_->spec(), 0);
    auto rp = r->parameters();
    for (std::size_t i = 0; i < rp.size(); ++i) rp[i].set_data(params_[i].detach());  // shared storage
    replicas_.push_back(r);
  }
}

void PPOUpdater::for_each_worker(const std::function<void(int, ActorCritic&)>& f) {
  pool_->run([&](int w) { f(w, w == 0 ? model_ : replicas_[static_cast<std::size_t>(w - 1)]); });
}

std::int64_t PPOUpdater::grad_allreduce_bytes() const {
  std::int64_t n = 4;  // the minibatch's kl, clip-fraction, pg and value-loss sums
  for (const auto& p : params_) n += p.numel();
  return n * static_cast<std::int64_t>(sizeof(float));
}

namespace {

// Global (whole-job) explained variance: moments summed over ranks in float64.
double explained_variance_dp(const torch::Tensor& y_pred, const torch::Tensor& y, Comm& comm) {
  auto yd = y.to(torch::kFloat64).reshape({-1});
  auto ed = yd - y_pred.to(torch::kFloat64).reshape({-1});
  auto s = torch::stack({torch::tensor(static_cast<double>(yd.numel()), torch::kFloat64), yd.sum(), yd.square().sum(),
                         ed.sum(), ed.square().sum()});
  comm.allreduce_sum(s, "explained variance");
  const double* a = s.data_ptr<double>();
  const double n = a[0];
  const double vy = a[2] / n - (a[1] / n) * (a[1] / n);
  if (!(vy > 0.0)) return std::nan("");
  const double ve = a[4] / n - (a[3] / n) * (a[3] / n);
  return 1.0 - ve / vy;
}

}  // namespace

UpdateStats PPOUpdater::update(const RolloutBuffer& buf, double lr, at::Generator& gen, const DataParallel* dp) {
  for (auto& g : opt_.param_groups()) static_cast<torch::optim::AdamOptions&>(g.options()).lr(lr);
  const std::int64_t T = buf.T, N = buf.N, B = T * N;
  const int M = std::max(1, cfg_.minibatches);
  if (B < M) throw std::invalid_argument("PPO: batch smaller than the number of minibatches");
  // Flat (B, ...) views of the time-major storage; sample b = t * N + env.
  auto obs = buf.obs.narrow(0, 0, T).reshape({B, buf.obs_dim});
  // The value network's input: obs, or with ppo.asymmetric_critic the true state's observation.
  const bool asym = buf.critic_obs.defined();
  auto vobs = asym ? buf.critic_obs.narrow(0, 0, T).reshape({B, buf.obs_dim}) : obs;
  auto act = buf.actions.reshape({B, buf.act_dim});
  auto old_logp = buf.logprobs.reshape({B});
  auto adv = buf.advantages.reshape({B});
  auto ret = buf.returns.reshape({B});
  auto old_v = buf.values.narrow(0, 0, T).reshape({B});
  const double clip = cfg_.clip_coef;
  // ppo.smooth_coef (CAPS' temporal smoothness): sample b's next observation is row b + N of the
  // (T+1) N rows, taken where the episode goes on after step t (1 in `cont`).
  const bool smooth = cfg_.smooth_coef > 0;
  torch::Tensor obs_next_rows, cont;
  if (smooth) {
    obs_next_rows = buf.obs.reshape({(T + 1) * N, buf.obs_dim});
    cont = (buf.terminated.logical_or(buf.truncated)).logical_not().to(torch::kFloat32).reshape({B});
  }
  // ppo.smooth_spatial_coef (CAPS' spatial smoothness): the mean at a perturbed observation.
  const bool spatial = cfg_.smooth_spatial_coef > 0;

  // Data-parallel: the permutation runs over the samples of all ranks (sample b = t * Ntot + env).
  const bool exact = dp && !dp->rank_sampling;        // permute the job's samples
  const std::int64_t Ntot = exact ? dp->num_envs_total : N, Bperm = T * Ntot;
  const std::int64_t world = dp ? dp->num_envs_total / N : 1;  // ranks (all hold N envs)
  if (dp && (dp->comm == nullptr || dp->env_offset < 0 || dp->env_offset + N > dp->num_envs_total))
    throw std::invalid_argument("PPO: bad data-parallel layout");

  UpdateStats s;
  s.lr = lr;
  s.explained_variance = dp ? explained_variance_dp(old_v, ret, *dp->comm) : explained_variance(old_v, ret);
  double kl_sum = 0, cf_sum = 0, pg_sum = 0, v_sum = 0, ent_sum = 0, gn_sum = 0, sm_sum = 0, sp_sum = 0;
  for (int epoch = 0; epoch < cfg_.epochs && !s.early_stopped; ++epoch) {
    auto perm = torch::randperm(Bperm, gen, torch::TensorOptions().dtype(torch::kInt64));
    // Data-parallel: this rank's samples of each minibatch (in permutation order, as local
    // sample indices) and the moments of every whole minibatch's advantages (one allreduce).
    std::vector<torch::Tensor> local_idx;
    torch::Tensor adv_mom;  // (M, 2) float64: mean, std (unbiased) of minibatch k
    if (dp) {
      auto sums = torch::zeros({M, 2}, torch::kFloat64);
      for (int k = 0; k < M; ++k) {
        const std::int64_t lo = Bperm * k / M, hi = Bperm * (k + 1) / M;
        auto g = perm.narrow(0, lo, hi - lo);
        torch::Tensor li = g;
        if (exact) {
          auto e = g.remainder(Ntot) - dp->env_offset;
          auto keep = (e >= 0).logical_and(e < N);
          li = (g.div(Ntot, "floor") * N + e).masked_select(keep);
        }
        local_idx.push_back(li);
        auto a = adv.index_select(0, li).to(torch::kFloat64);
        sums[k][0] = a.sum();
        sums[k][1] = a.square().sum();
      }
      dp->comm->allreduce_sum(sums, "advantage moments");
      adv_mom = torch::empty({M, 2}, torch::kFloat64);
      for (int k = 0; k < M; ++k) {
        const double n = static_cast<double>((Bperm * (k + 1) / M - Bperm * k / M) * (exact ? 1 : world));
        const double mean = sums[k][0].item<double>() / n;
        const double var = std::max(0.0, (sums[k][1].item<double>() - n * mean * mean) / std::max(1.0, n - 1));
        adv_mom[k][0] = mean;
        adv_mom[k][1] = std::sqrt(var);
      }
    }
    for (int k = 0; k < M; ++k) {
      const std::int64_t lo = Bperm * k / M, hi = Bperm * (k + 1) / M;
      auto idx = dp ? local_idx[static_cast<std::size_t>(k)] : perm.narrow(0, lo, hi - lo);
      // Advantage normalisation with the statistics of the whole minibatch (detail 1.7).
      auto mb_adv = adv.index_select(0, idx);
      if (dp)
        mb_adv = (mb_adv - static_cast<float>(adv_mom[k][0].item<double>())) /
                 (static_cast<float>(adv_mom[k][1].item<double>()) + 1e-8);
      else
        mb_adv = (mb_adv - mb_adv.mean()) / (mb_adv.std() + 1e-8);

      // The minibatch loss is a mean over its n samples. It is evaluated and back-propagated in
      // chunks of at most kChunkRows (gradients accumulate), which keeps activations in cache;
      // chunk j goes to worker j * W / chunks. Data-parallel: n is the whole minibatch, this
      // rank evaluates its nl samples of it.
      const std::int64_t n = (hi - lo) * (dp && !exact ? world : 1), nl = idx.size(0);
      const double inv_n = 1.0 / static_cast<double>(n);
      const int W = pool_->size();
      const std::int64_t chunks = std::max<std::int64_t>(std::min<std::int64_t>(W, nl), (nl + kChunkRows - 1) / kChunkRows);
      opt_.zero_grad();
      for (auto& r : replicas_) r->zero_grad();
      std::vector<std::array<double, 6>> part(static_cast<std::size_t>(W), {0, 0, 0, 0, 0, 0});  // kl, cf, pg, vl, temporal, spatial
      // The spatial term's perturbations, drawn here (not in the workers) so that they do not
      // depend on the worker count: sigma N(0, 1) per entry of the normalised observation.
      torch::Tensor pert;
      if (spatial) pert = torch::randn({nl, buf.obs_dim}, gen) * cfg_.smooth_spatial_sigma;
      pool_->run([&](int w) {
        ActorCritic& m = w == 0 ? model_ : replicas_[static_cast<std::size_t>(w - 1)];
        auto& acc = part[static_cast<std::size_t>(w)];
        for (std::int64_t j = (chunks * w + W - 1) / W; j < (chunks * (w + 1) + W - 1) / W; ++j) {
          const std::int64_t c = nl * j / chunks, len = nl * (j + 1) / chunks - c;
          auto idx_c = idx.narrow(0, c, len);  // each worker gathers its own rows
          auto o = obs.index_select(0, idx_c);
          auto adv_c = mb_adv.narrow(0, c, len);
          auto ret_c = ret.index_select(0, idx_c);
          auto mean = m->action_mean(o);
          auto logp = gaussian_log_prob(act.index_select(0, idx_c), mean, m->policy_log_std());
          auto log_ratio = logp - old_logp.index_select(0, idx_c);
          auto ratio = log_ratio.exp();
          {
            torch::NoGradGuard ng;
            acc[0] += ((ratio - 1) - log_ratio).sum().item<double>();  // approx KL, k3 estimator
            acc[1] += ((ratio - 1).abs() > clip).sum().item<double>();
          }
          // Clipped surrogate (detail 1.8).
          auto pg_sum = torch::max(-adv_c * ratio, -adv_c * ratio.clamp(1 - clip, 1 + clip)).sum();
          // Value loss, optionally clipped around the old value (detail 1.9).
          auto v = m->value(asym ? vobs.index_select(0, idx_c) : o);
          torch::Tensor v_sum;
          if (cfg_.clip_vloss) {
            auto old_v_c = old_v.index_select(0, idx_c);
            auto v_clipped = old_v_c + (v - old_v_c).clamp(-clip, clip);
            v_sum = 0.5 * torch::max((v - ret_c).square(), (v_clipped - ret_c).square()).sum();
          } else {
            v_sum = 0.5 * (v - ret_c).square().sum();
          }
          auto loss_sum = pg_sum + cfg_.vf_coef * v_sum;
          if (smooth) {
            // || mean(s_t+1) - mean(s_t) ||_2 over the steps whose episode goes on; both means
            // carry the gradient (CAPS, Mysore et al. 2021). The small constant keeps the root's
            // gradient finite where the two means agree.
            auto mean_next = m->action_mean(obs_next_rows.index_select(0, idx_c + N));
            auto dist = ((mean_next - mean).square().sum(1) + 1e-8).sqrt();
            auto sm_sum_c = (dist * cont.index_select(0, idx_c)).sum();
            loss_sum = loss_sum + cfg_.smooth_coef * sm_sum_c;
            acc[4] += sm_sum_c.item<double>();
          }
          if (spatial) {
            // || mean(s + sigma z) - mean(s) ||_2: the policy's sensitivity to a perturbation of its
            // observation (sensor noise), which leaves its deliberate changes from step to step free.
            auto mean_p = m->action_mean(o + pert.narrow(0, c, len));
            auto sp_sum_c = ((mean_p - mean).square().sum(1) + 1e-8).sqrt().sum();
            loss_sum = loss_sum + cfg_.smooth_spatial_coef * sp_sum_c;
            acc[5] += sp_sum_c.item<double>();
          }
          (loss_sum * inv_n).backward();
          acc[2] += pg_sum.item<double>();
          acc[3] += v_sum.item<double>();
        }
      });
      // Sum the replicas' gradients into the model's, in worker order.
      for (auto& r : replicas_) {
        auto rp = r->parameters();
        for (std::size_t i = 0; i < rp.size(); ++i)
          if (rp[i].grad().defined()) params_[i].mutable_grad().add_(rp[i].grad());
      }
      double kl = 0, cf = 0, pg = 0, vl = 0, sm = 0, sp = 0;
      for (const auto& a : part) kl += a[0], cf += a[1], pg += a[2], vl += a[3], sm += a[4], sp += a[5];
      if (dp) {
        // One allreduce: every gradient and the six sums, flattened into one float32 buffer.
        std::vector<torch::Tensor> flat;
        for (auto& p : params_) {
          if (!p.grad().defined()) p.mutable_grad() = torch::zeros_like(p);
          flat.push_back(p.grad().reshape({-1}));
        }
        flat.push_back(torch::tensor({static_cast<float>(kl), static_cast<float>(cf), static_cast<float>(pg),
                                      static_cast<float>(vl), static_cast<float>(sm), static_cast<float>(sp)},
                                     torch::kFloat32));
        auto fb = torch::cat(flat);
        dp->comm->allreduce_sum(fb, "gradient");
        std::int64_t off = 0;
        for (auto& p : params_) {
          p.mutable_grad().copy_(fb.narrow(0, off, p.numel()).view_as(p));
          off += p.numel();
        }
        const float* st = fb.data_ptr<float>() + off;
        kl = st[0], cf = st[1], pg = st[2], vl = st[3], sm = st[4], sp = st[5];
      }
      kl *= inv_n, cf *= inv_n, pg *= inv_n, vl *= inv_n, sm *= inv_n, sp *= inv_n;
      // Entropy bonus (detail 1.10): state-independent, so its minibatch mean is itself.
      auto entropy = gaussian_entropy(model_->policy_log_std());
      if (cfg_.ent_coef != 0) (-cfg_.ent_coef * entropy).backward();
      const double ent = entropy.item<double>();
      const double loss =
          pg - cfg_.ent_coef * ent + cfg_.vf_coef * vl + cfg_.smooth_coef * sm + cfg_.smooth_spatial_coef * sp;
      auto where = [&] {
        std::ostringstream os;
        os << " (epoch " << epoch << ", minibatch " << k << "; pg_loss " << pg << ", v_loss " << vl
           << ", approx_kl " << kl << ")";
        return os.str();
      };
      if (!std::isfinite(loss)) throw NonFiniteError("PPO update: non-finite loss" + where());
      // SB3-style early stop: no step on this minibatch and none after once the KL of the
      // current policy exceeds 1.5 target_kl.
      if (cfg_.target_kl > 0 && kl > 1.5 * cfg_.target_kl) {
        s.early_stopped = true;
        break;
      }
      // Global gradient-norm clipping (detail 1.11); the norm is reported before clipping.
      const double gn = torch::nn::utils::clip_grad_norm_(params_, cfg_.max_grad_norm);
      if (!std::isfinite(gn)) throw NonFiniteError("PPO update: non-finite gradient norm" + where());
      opt_.step();

      kl_sum += kl;
      cf_sum += cf;
      pg_sum += pg;
      v_sum += vl;
      ent_sum += ent;
      gn_sum += gn;
      sm_sum += sm;
      sp_sum += sp;
      ++s.minibatches_done;
    }
  }
  if (s.minibatches_done > 0) {
    const double n = s.minibatches_done;
    s.approx_kl = kl_sum / n;
    s.clip_frac = cf_sum / n;
    s.pg_loss = pg_sum / n;
    s.v_loss = v_sum / n;
    s.entropy = ent_sum / n;
    s.grad_norm = gn_sum / n;
    s.smooth_loss = sm_sum / n;
    s.smooth_spatial_loss = sp_sum / n;
  }
  return s;
}

void PPOUpdater::save(TensorDict& d) const { save_adam(d, opt_, model_->named_parameters(), "optim."); }

void PPOUpdater::load(const TensorDict& d) { load_adam(opt_, model_->named_parameters(), d, "optim."); }

void save_adam(TensorDict& d, const torch::optim::Adam& opt, const torch::OrderedDict<std::string, torch::Tensor>& params,
               const std::string& prefix) {
  auto& state = const_cast<torch::optim::Adam&>(opt).state();
  for (const auto& np : params) {
    const auto& p = np.value();
    const std::string pre = prefix + np.key();
    auto it = state.find(state_key(p));
    if (it == state.end()) {  // no step taken yet: Adam's lazy initial state
      d[pre + ".exp_avg"] = torch::zeros_like(p);
      d[pre + ".exp_avg_sq"] = torch::zeros_like(p);
      d[pre + ".step"] = int_tensor(0);
    } else {
      auto& st = static_cast<torch::optim::AdamParamState&>(*it->second);
      d[pre + ".exp_avg"] = st.exp_avg().clone();
      d[pre + ".exp_avg_sq"] = st.exp_avg_sq().clone();
      d[pre + ".step"] = int_tensor(st.step());
    }
  }
}

void load_adam(torch::optim::Adam& opt, const torch::OrderedDict<std::string, torch::Tensor>& params, const TensorDict& d,
               const std::string& prefix) {
  auto& state = opt.state();
  state.clear();
  for (const auto& np : params) {
    const std::string pre = prefix + np.key();
    auto st = std::make_unique<torch::optim::AdamParamState>();
    st->step(tensor_int(d.at(pre + ".step")));
    st->exp_avg(d.at(pre + ".exp_avg").clone());
    st->exp_avg_sq(d.at(pre + ".exp_avg_sq").clone());
    state[state_key(np.value())] = std::move(st);
  }
}

}  // namespace otter::rl
