#include "otter_rl/trainer.hpp"

#include <ATen/CPUGeneratorImpl.h>

#include <cmath>
#include <cstring>
#include <limits>
#include <stdexcept>

#include "otter/docking_task.hpp"
#include "otter/rng.hpp"
#include "otter_rl/env_snapshot.hpp"
#include "otter_rl/eval_policy.hpp"
#include "otter_rl/threads.hpp"

namespace otter::rl {
namespace {

constexpr double kNaN = std::numeric_limits<double>::quiet_NaN();

// The config's own rules (config.cpp), checked before any member is built from it.
const RunConfig& validated(const RunConfig& cfg) {
  validate(cfg);
  return cfg;
}

// Moments of a batch spread over ranks: each rank sums (x - shift) and (x - shift)^2 over its
// rows (shift: the running mean, the same on every rank, so the sums stay well-conditioned), one
// allreduce adds them, and the batch mean and population variance follow.
void add_local_moments(std::vector<torch::Tensor>& parts, const torch::Tensor& x, const torch::Tensor& shift) {
  auto d = x.to(torch::kFloat64).reshape({x.size(0), -1}) - shift;
  parts.push_back(d.sum(0));
  parts.push_back(d.square().sum(0));
}

struct Moments {
  torch::Tensor mean, var;
};

Moments global_moments(const torch::Tensor& sums, std::int64_t at, std::int64_t dim, double n, const torch::Tensor& shift) {
  auto m1 = sums.narrow(0, at, dim) / n;
  auto m2 = sums.narrow(0, at + dim, dim) / n;
  return Moments{shift + m1, (m2 - m1 * m1).clamp_min(0.0)};
}

}  // namespace

NetSpec net_spec(const PPOConfig& p, int obs_dim, int act_dim, double h, const VecEnv* env) {
  NetSpec s;
  if (p.mirror) {
    if (!env) throw std::invalid_argument("ppo.mirror = true needs the env's mirror symmetry");
    std::string why;
    s.mirror = env->mirror(&why);
    if (!s.mirror) throw std::invalid_argument("ppo.mirror = true, but " + why);
    const std::string problem = mirror_problem(*s.mirror, obs_dim, act_dim);
    if (!problem.empty()) throw std::invalid_argument("ppo.mirror = true, but the env's mirror is invalid: " + problem);
  }
  s.obs_dim = obs_dim;
  s.act_dim = act_dim;
  s.actor_hidden = p.actor_hidden;
  s.critic_hidden = p.critic_hidden;
  s.activation = p.activation;
  s.fused = p.kernel == "fused";
  s.log_std_init = h > 0 ? step_log_std_init(p, h) : p.log_std_init;
  return s;
}

Trainer::Trainer(const RunConfig& cfg, VecEnv& env) : Trainer(cfg, env, nullptr) {}

Trainer::Trainer(const RunConfig& cfg, VecEnv& env, Comm* comm, bool rank_sampling)
    : cfg_(validated(cfg)),
      env_(env),
      comm_(comm && comm->size() > 1 ? comm : nullptr),
      N_(env.num_envs()),
      T_(cfg.ppo.steps_per_env),
      obs_dim_(env.obs_dim()),
      act_dim_(env.act_dim()),
      model_(net_spec(cfg.ppo, obs_dim_, act_dim_, cfg.task.sim.h, &env), rng::mix_seed(cfg.train.seed, kInitStream, 0)),
      updater_(model_, cfg.ppo, resolve_threads(cfg.train.threads)),
      obs_norm_(obs_dim_, cfg.ppo.norm_obs, cfg.ppo.obs_clip),
      rew_scale_(N_, step_gamma(cfg.ppo, cfg.task.sim.h), cfg.ppo.norm_reward, cfg.ppo.reward_clip),
      buf_(T_, N_, obs_dim_, act_dim_),
      gamma_(step_gamma(cfg.ppo, cfg.task.sim.h)),
      lambda_(step_lambda(cfg.ppo, cfg.task.sim.h)),
      start_(std::chrono::steady_clock::now()) {
  if (model_->spec().mirror) obs_norm_.set_mirror(*model_->spec().mirror);
  N_total_ = N_;
  env_offset_ = 0;
  if (comm_) {
    const int W = comm_->size();
    // Same env count and config on every rank, or nothing lines up.
    const auto ns = allgather_int(*comm_, N_, "env counts");
    for (int r = 1; r < W; ++r)
      if (ns[static_cast<std::size_t>(r)] != ns[0])
        throw DistError("rank " + std::to_string(r) + " has " + std::to_string(ns[static_cast<std::size_t>(r)]) +
                        " envs, rank 0 has " + std::to_string(ns[0]) + ": every rank needs the same train.envs");
    const std::string toml = to_toml(cfg_);
    const auto hs = allgather_int(*comm_, static_cast<std::int64_t>(hash_tensors({bytes_to_tensor(toml)})), "config check");
    for (int r = 1; r < W; ++r)
      if (hs[static_cast<std::size_t>(r)] != hs[0])
        throw DistError("rank " + std::to_string(r) + " runs another config than rank 0 (every rank needs the same --config, "
                        "--set and --seed)");
    N_total_ = static_cast<std::int64_t>(N_) * W;
    env_offset_ = static_cast<std::int64_t>(N_) * comm_->rank();
    dp_ = DataParallel{comm_, env_offset_, N_total_, rank_sampling};
    if (!rank_sampling) noise_all_ = torch::empty({T_, N_total_, act_dim_}, torch::kFloat32);
    // The initial parameters are rank 0's (they are already equal, from the same seed).
    torch::NoGradGuard ng;
    auto params = model_->parameters();
    std::vector<torch::Tensor> flat;
    for (auto& p : params) flat.push_back(p.detach().reshape({-1}));
    auto fb = torch::cat(flat);
    comm_->broadcast(fb, 0, "initial parameters");
    std::int64_t off = 0;
    for (auto& p : params) {
      p.detach().copy_(fb.narrow(0, off, p.numel()).view_as(p));
      off += p.numel();
    }
  }
  const std::int64_t batch = static_cast<std::int64_t>(T_) * N_total_;
  if (cfg.train.total_steps > 0) planned_iters_ = std::max<std::int64_t>(1, (cfg.train.total_steps + batch - 1) / batch);
  env_obs_ = torch::from_blob(const_cast<float*>(env.obs()), {N_, obs_dim_}, torch::kFloat32);
  env_final_obs_ = torch::from_blob(const_cast<float*>(env.final_obs()), {N_, obs_dim_}, torch::kFloat32);
  if (cfg.ppo.asymmetric_critic) {
    try {
      env.enable_true_obs(true);
    } catch (const std::invalid_argument& e) {
      throw std::invalid_argument(std::string("ppo.asymmetric_critic = true, but ") + e.what());
    }
    env_true_obs_ = torch::from_blob(const_cast<float*>(env.true_obs()), {N_, obs_dim_}, torch::kFloat32);
    env_final_true_obs_ = torch::from_blob(const_cast<float*>(env.final_true_obs()), {N_, obs_dim_}, torch::kFloat32);
    buf_.critic_obs = torch::zeros({T_ + 1, N_, obs_dim_}, torch::kFloat32);
  }
  env_.reset(cfg.train.seed);
  // every raw observation enters the statistics once, when first seen
  if (comm_)
    merge_obs_dist(env_obs_);
  else
    obs_norm_.update(env_obs_);
}

void Trainer::dist_moments(const torch::Tensor& raw_obs, bool with_returns, torch::Tensor& obs_mean, torch::Tensor& obs_var) {
  const bool no = obs_norm_.enabled(), nr = with_returns && rew_scale_.enabled();
  obs_mean = obs_var = torch::Tensor();
  if (!no && !nr) return;
  std::vector<torch::Tensor> parts;
  torch::Tensor obs_shift, ret_shift;
  if (no) {
    obs_shift = obs_norm_.stats().mean().clone();
    add_local_moments(parts, raw_obs, obs_shift);
  }
  if (nr) {
    ret_shift = rew_scale_.stats().mean().clone();
    add_local_moments(parts, rew_scale_.returns().reshape({-1, 1}), ret_shift);
  }
  auto sums = torch::cat(parts);
  comm_->allreduce_sum(sums, "normaliser statistics");
  const double n = static_cast<double>(N_total_);
  if (no) {
    auto m = global_moments(sums, 0, obs_dim_, n, obs_shift);
    obs_mean = m.mean;
    obs_var = m.var;
  }
  if (nr) {
    const auto m = global_moments(sums, no ? 2 * obs_dim_ : 0, 1, n, ret_shift);
    rew_scale_.merge(n, m.mean, m.var);
  }
}

void Trainer::merge_obs_dist(const torch::Tensor& raw_obs) {
  torch::Tensor m, v;
  dist_moments(raw_obs, false, m, v);
  if (m.defined()) obs_norm_.merge(static_cast<double>(N_total_), m, v);
}

int Trainer::collectives_per_iteration() const {
  const int per_step = obs_norm_.enabled() || rew_scale_.enabled() ? 1 : 0;  // normaliser moments
  const int epochs = cfg_.ppo.epochs, M = std::max(1, cfg_.ppo.minibatches);
  // rollout steps, episode statistics, explained variance, per epoch the advantage moments and one
  // gradient allreduce per minibatch, the wall-time broadcast
  return T_ * per_step + 1 + 1 + epochs * (1 + M) + 1;
}

double Trainer::progress() const {
  double f = 0.0;
  if (planned_iters_ > 0) f = static_cast<double>(iteration_) / static_cast<double>(planned_iters_);
  if (cfg_.train.minutes > 0) f = std::max(f, wall_s_ / (60.0 * cfg_.train.minutes));
  return f;
}

double Trainer::current_lr() const {
  if (!cfg_.ppo.anneal_lr) return cfg_.ppo.lr;
  // Linear annealing to 0 over the budget (detail 1.4): the planned iterations, or the time limit
  // when that comes first.
  return cfg_.ppo.lr * std::max(1.0 - progress(), 0.0);
}

void Trainer::rollout(IterationMetrics& m) {
  torch::NoGradGuard ng;
  using clock = std::chrono::steady_clock;
  auto& b = buf_;
  const bool boot = cfg_.ppo.bootstrap_truncated;
  const torch::Tensor log_std = model_->policy_log_std().detach();
  const torch::Tensor std_dev = log_std.exp();
  double env_s = 0, ret_sum = 0, len_sum = 0;
  std::int64_t episodes = 0, succeeded = 0;
  b.final_values.zero_();
  // obs[0] = the env's current obs; its statistics were updated when it was first seen.
  auto obs0 = b.obs[0];
  obs_norm_.normalize(env_obs_, obs0);
  const bool asym = b.critic_obs.defined();
  if (asym) {
    auto c0 = b.critic_obs[0];
    obs_norm_.normalize(env_true_obs_, c0);
  }
  const torch::Tensor& vin = b.value_input();
  float* env_act = b.env_actions.data_ptr<float>();
  const std::size_t act_count = static_cast<std::size_t>(N_) * act_dim_;
  const int W = updater_.workers();
  double inf_s = 0;
  auto since = [](clock::time_point t) { return std::chrono::duration<double>(clock::now() - t).count(); };
  torch::Tensor obs_mean, obs_var;  // distributed: this step's observation moments over all ranks
  for (int t = 0; t < T_; ++t) {
    // Policy and value of all envs, data-parallel over the update workers (rows split evenly).
    const auto ti = clock::now();
    updater_.for_each_worker([&](int w, ActorCritic& net) {
      torch::NoGradGuard ng_w;  // grad mode is per thread
      const std::int64_t r0 = static_cast<std::int64_t>(N_) * w / W, len = static_cast<std::int64_t>(N_) * (w + 1) / W - r0;
      if (len == 0) return;
      auto ob = b.obs[t].narrow(0, r0, len);
      auto mean = net->action_mean(ob);
      b.values[t].narrow(0, r0, len).copy_(net->value(vin[t].narrow(0, r0, len)));
      auto a = b.actions[t].narrow(0, r0, len);
      at::addcmul_out(a, mean, b.noise[t].narrow(0, r0, len), std_dev);  // a = mean + std * eps
      b.logprobs[t].narrow(0, r0, len).copy_(gaussian_log_prob(a, mean, log_std));
      auto env_a = b.env_actions.narrow(0, r0, len);
      torch::clamp_out(env_a, a, -1.0, 1.0);
    });

    const auto te = clock::now();
    inf_s += std::chrono::duration<double>(te - ti).count();
    env_.step(env_act, act_count);
    env_s += since(te);

    const std::uint8_t* term = env_.terminated();
    const std::uint8_t* trunc = env_.truncated();
    if (comm_) {
      // The returns' moments are merged now, the observations' after the truncation bootstrap
      // below (which normalises final observations with the statistics before this step), as in
      // the single-process order; both in the one allreduce of merge_stats_dist.
      rew_scale_.accumulate(env_.reward());
      dist_moments(env_obs_, true, obs_mean, obs_var);
      rew_scale_.finish(env_.reward(), term, trunc, b.rewards[t].data_ptr<float>());
    } else {
      rew_scale_.scale(env_.reward(), term, trunc, b.rewards[t].data_ptr<float>());
    }
    std::memcpy(b.terminated[t].data_ptr<std::uint8_t>(), term, N_);
    std::memcpy(b.truncated[t].data_ptr<std::uint8_t>(), trunc, N_);
    const auto& fin = env_.finished();
    if (boot && !fin.empty()) {
      // Truncation bootstrap: V(final_obs) of the envs whose episode hit the time limit.
      std::vector<std::int64_t> rows;
      for (const auto& e : fin)
        if (trunc[e.env] && !term[e.env]) rows.push_back(e.env);
      if (!rows.empty()) {
        const auto tb = clock::now();
        auto idx = torch::tensor(rows, torch::kInt64);
        auto fobs = obs_norm_.normalize((asym ? env_final_true_obs_ : env_final_obs_).index_select(0, idx));
        b.final_values[t].index_copy_(0, idx, model_->value(fobs));
        inf_s += since(tb);
      }
    }
    for (const auto& e : fin) {
      ++episodes;
      ret_sum += e.ret;
      len_sum += e.length;
      succeeded += e.success;
    }
    if (comm_) {
      if (obs_mean.defined()) obs_norm_.merge(static_cast<double>(N_total_), obs_mean, obs_var);
    } else {
      obs_norm_.update(env_obs_);
    }
    auto next = b.obs[t + 1];
    obs_norm_.normalize(env_obs_, next);
    if (asym) {
      auto cn = b.critic_obs[t + 1];
      obs_norm_.normalize(env_true_obs_, cn);
    }
  }
  const auto tv = clock::now();
  b.values[T_].copy_(model_->value(vin[T_]));
  inf_s += since(tv);
  bool bad = !torch::isfinite(b.rewards).all().item<bool>() || !torch::isfinite(b.obs).all().item<bool>() ||
             !torch::isfinite(b.values).all().item<bool>();
  std::string where;
  if (comm_) {
    // The job's episode statistics, and whether any rank saw a non-finite value (all stop).
    auto s = torch::tensor({static_cast<double>(episodes), ret_sum, len_sum, static_cast<double>(succeeded), bad ? 1.0 : 0.0},
                           torch::kFloat64);
    comm_->allreduce_sum(s, "episode statistics");
    const double* a = s.data_ptr<double>();
    episodes = static_cast<std::int64_t>(a[0]);
    ret_sum = a[1];
    len_sum = a[2];
    succeeded = static_cast<std::int64_t>(a[3]);
    if (a[4] > 0) where = " on " + std::to_string(static_cast<int>(a[4])) + " rank(s)" + (bad ? ", this one among them" : "");
    bad = a[4] > 0;
  }
  if (bad)
    throw NonFiniteError("rollout of iteration " + std::to_string(iteration_ + 1) + where +
                         ": non-finite reward, observation or value (check the env's diverged counter "
                         "and the normaliser statistics)");
  m.env_s = env_s;
  m.inference_s = inf_s;
  m.episodes = episodes;
  m.mean_return = episodes ? ret_sum / episodes : kNaN;
  m.mean_length = episodes ? len_sum / episodes : kNaN;
  m.success_rate = episodes ? static_cast<double>(succeeded) / episodes : kNaN;
}

IterationMetrics Trainer::iterate() {
  using clock = std::chrono::steady_clock;
  const auto t0 = clock::now();
  IterationMetrics m;
  std::uint64_t seed = cfg_.train.seed;
  if (comm_ && dp_.rank_sampling) seed = rng::mix_seed(seed, kRankStream, static_cast<std::uint64_t>(comm_->rank()));
  auto gen = at::make_generator<at::CPUGeneratorImpl>(rng::mix_seed(seed, kIterStream, iteration_));
  if (comm_ && dp_.rank_sampling) {
    comm_->heartbeat(iteration_ + 1);
    buf_.noise.normal_(0.0, 1.0, gen);
  } else if (comm_) {
    // The noise of all ranks' envs, as one process with N_total envs draws it; this rank's part.
    comm_->heartbeat(iteration_ + 1);
    noise_all_.normal_(0.0, 1.0, gen);
    buf_.noise.copy_(noise_all_.narrow(1, env_offset_, N_));
  } else {
    buf_.noise.normal_(0.0, 1.0, gen);
  }
  const double lr = current_lr();
  rollout(m);
  const auto tg = clock::now();
  compute_gae(buf_, gamma_, lambda_, cfg_.ppo.bootstrap_truncated);
  const auto t1 = clock::now();
  try {
    m.update = updater_.update(buf_, lr, gen, comm_ ? &dp_ : nullptr);
  } catch (const NonFiniteError& e) {
    throw NonFiniteError("iteration " + std::to_string(iteration_ + 1) + ", " + e.what());
  }
  const auto t2 = clock::now();
  ++iteration_;
  global_step_ += static_cast<std::int64_t>(T_) * N_total_;
  m.iteration = iteration_;
  m.global_step = global_step_;
  m.rollout_s = std::chrono::duration<double>(tg - t0).count();
  m.gae_s = std::chrono::duration<double>(t1 - tg).count();
  m.update_s = std::chrono::duration<double>(t2 - t1).count();
  m.iteration_s = std::chrono::duration<double>(t2 - t0).count();
  m.sps = static_cast<double>(T_) * N_total_ / m.iteration_s;
  m.wall_s = wall_offset_ + std::chrono::duration<double>(t2 - start_).count();
  if (comm_) {
    // Rank 0's clock for everyone: the time budget and the learning rate must agree.
    auto w = torch::tensor({m.wall_s}, torch::kFloat64);
    comm_->broadcast(w, 0, "wall time");
    m.wall_s = w.item<double>();
  }
  wall_s_ = m.wall_s;
  m.action_std = model_->policy_log_std().detach().exp().mean().item<double>();
  return m;
}

// Checkpoint layout:
//   meta.*                 format version, net spec, normaliser settings, meta.config_toml (bytes)
//   progress.{iteration, global_step, seed, wall_s}   RNG counters are the seed and the iteration
//   model.<param>          actor.*, critic.*, log_std (float32)
//   optim.<param>.{exp_avg, exp_avg_sq, step}
//   obs_rms.{mean, var, count}, ret_rms.{mean, var, count, returns} (float64)
//   env.state              EnvSnapshot bytes (empty if the env has none)
std::uint64_t Trainer::state_hash() const {
  std::vector<torch::Tensor> ts;
  for (const auto& p : model_->parameters()) ts.push_back(p.detach());
  for (const RunningMeanStd* r : {&obs_norm_.stats(), &rew_scale_.stats()}) {
    ts.push_back(r->mean());
    ts.push_back(r->var());
    ts.push_back(torch::tensor(r->count(), torch::kFloat64));
  }
  ts.push_back(int_tensor(iteration_));
  return hash_tensors(ts);
}

// Distributed checkpoints add dist.world_size and, in rank 0's dictionary, dist.rank_<r>
// (r = 1 .. size-1): rank r's env.state and ret_rms.returns as an encoded dictionary.
TensorDict Trainer::state_dict() const {
  TensorDict d = local_state_dict();
  if (!comm_) return d;
  const int W = comm_->size();
  const auto hs = allgather_int(*comm_, static_cast<std::int64_t>(state_hash()), "parameter check");
  std::string differ;
  for (int r = 1; r < W; ++r)
    if (hs[static_cast<std::size_t>(r)] != hs[0]) differ += (differ.empty() ? "" : ", ") + std::to_string(r);
  if (!differ.empty())
    throw DistError("parameter check at iteration " + std::to_string(iteration_) + ": the parameters or normaliser "
                    "statistics of rank(s) " + differ + " differ from rank 0's: the ranks have diverged, stopping "
                    "(the last checkpoint is kept)");
  const TensorDict own{{"env.state", d.at("env.state")}, {"ret_rms.returns", d.at("ret_rms.returns")}};
  const auto parts = gather_bytes(*comm_, encode_tensors(own), 0, "checkpoint");
  for (int r = 1; r < static_cast<int>(parts.size()); ++r)
    d["dist.rank_" + std::to_string(r)] = bytes_to_tensor(parts[static_cast<std::size_t>(r)]);
  d["dist.world_size"] = int_tensor(W);
  d["dist.rank_sampling"] = int_tensor(dp_.rank_sampling ? 1 : 0);
  return d;
}

TensorDict Trainer::local_state_dict() const {
  TensorDict d;
  save_policy(d, model_, cfg_.ppo);
  d["meta.num_envs"] = int_tensor(N_);
  d["meta.config_toml"] = bytes_to_tensor(to_toml(cfg_));
  d["progress.iteration"] = int_tensor(iteration_);
  d["progress.global_step"] = int_tensor(global_step_);
  d["progress.seed"] = int_tensor(static_cast<std::int64_t>(cfg_.train.seed));
  d["progress.wall_s"] = torch::tensor(wall_s_, torch::kFloat64);
  updater_.save(d);
  obs_norm_.save(d, "obs_rms");
  rew_scale_.save(d, "ret_rms");
  const auto* snap = dynamic_cast<const EnvSnapshot*>(&env_);
  d["env.state"] = bytes_to_tensor(snap ? snap->save_state() : std::string());
  return d;
}

int Trainer::warm_start(const std::string& path) {
  const std::string source = path + " (train.init_from)";
  TensorDict d = load_tensors(path);
  const std::string algo = check_format_version(d, source);
  if (algo != "ppo")
    throw CheckpointError("train.init_from: checkpoint '" + path + "' was written by the " + algo +
                          " learner; a warm start takes a PPO checkpoint");
  // The networks' and normalisers' entries of this run's own checkpoint, compared by name, dtype
  // and shape, and the network's description (activation, hidden sizes, normalisation).
  TensorDict own;
  save_policy(own, model_, cfg_.ppo);
  obs_norm_.save(own, "obs_rms");
  rew_scale_.save(own, "ret_rms");
  // A docking checkpoint whose observation is a prefix of this run's, blocks added at the end (e.g.
  // trained without obs.valid_flags or obs.shaft_speeds): both first layers get zero weights for the
  // new rows, so the networks compute what they computed, and the new rows' normaliser statistics
  // are this run's fresh ones; training then learns to use them.
  int added = 0;
  const std::int64_t ck_obs = tensor_int(require_tensor(d, "meta.obs_dim", source));
  if (ck_obs < obs_dim_) {
    const RunConfig ck = parse_run_config(tensor_to_bytes(require_tensor(d, "meta.config_toml", source)),
                                          source + " (stored config)");
    const auto ct = task::TaskConstants::from(ck.task), nt = task::TaskConstants::from(cfg_.task);
    const auto ob = ct.obs_blocks(), nb = nt.obs_blocks();
    auto names = [](const std::vector<std::string>& b) {
      std::string s;
      for (const auto& x : b) s += (s.empty() ? "" : ", ") + x;
      return s;
    };
    if (ct.obs_dim() != ck_obs || nt.obs_dim() != obs_dim_ || ob.size() >= nb.size() ||
        !std::equal(ob.begin(), ob.end(), nb.begin()))
      throw CheckpointError("train.init_from: checkpoint '" + path + "' observes " + std::to_string(ck_obs) +
                            " rows (" + names(ob) + "), this run " + std::to_string(obs_dim_) + " (" + names(nb) +
                            "): a warm start may only add observation blocks after the checkpoint's (meta.obs_dim)");
    const std::int64_t extra = obs_dim_ - ck_obs;
    for (const char* k : {"model.actor.0.weight", "model.critic.0.weight"}) {
      const torch::Tensor& w = require_tensor(d, k, source);
      if (w.dim() != 2 || w.size(1) != ck_obs)
        throw CheckpointError("train.init_from: checkpoint '" + path + "': tensor '" + k + "' is not (hidden, obs_dim)");
      d[k] = torch::cat({w, torch::zeros({w.size(0), extra}, w.options())}, 1);
    }
    for (const char* k : {"obs_rms.mean", "obs_rms.var"}) {
      const torch::Tensor& m = require_tensor(d, k, source);
      if (m.dim() != 1 || m.size(0) != ck_obs)
        throw CheckpointError("train.init_from: checkpoint '" + path + "': tensor '" + k + "' is not (obs_dim)");
      d[k] = torch::cat({m, own.at(k).narrow(0, ck_obs, extra).to(m.scalar_type())});
    }
    d["meta.obs_dim"] = own.at("meta.obs_dim");
    added = static_cast<int>(extra);
  }
  DictSpec expected;
  TensorDict got;
  for (const auto& [k, v] : own) {
    const bool take = k.rfind("model.", 0) == 0 || k.rfind("obs_rms.", 0) == 0 ||
                      (k.rfind("ret_rms.", 0) == 0 && k != "ret_rms.returns");
    if (!take) continue;
    expected[k] = TensorSpec{v.scalar_type(), v.sizes().vec()};
    got[k] = require_tensor(d, k, source);
  }
  check_layout(got, expected, source);
  for (const char* k : {"meta.obs_dim", "meta.act_dim", "meta.actor_hidden", "meta.critic_hidden", "meta.activation",
                        "meta.norm_obs", "meta.obs_clip"}) {
    const torch::Tensor& a = require_tensor(d, k, source);
    const torch::Tensor& b = own.at(k);
    if (a.scalar_type() != b.scalar_type() || !a.sizes().equals(b.sizes()) || !torch::equal(a, b))
      throw CheckpointError("train.init_from: checkpoint '" + path + "' has another " + std::string(k + 5) +
                            " than this run's networks (" + k + ")");
  }
  for (const auto& [k, v] : got)
    if (v.is_floating_point() && !torch::isfinite(v).all().item<bool>())
      throw CheckpointError("train.init_from: checkpoint '" + path + "': tensor '" + k + "' is not finite");
  load_policy_params(model_, got);
  obs_norm_.load(got, "obs_rms");
  got["ret_rms.returns"] = own.at("ret_rms.returns");  // this run's (zero) running returns
  rew_scale_.load(got, "ret_rms");
  if (comm_)
    merge_obs_dist(env_obs_);
  else
    obs_norm_.update(env_obs_);
  return added;
}

bool Trainer::load_state_dict(const TensorDict& d_in, const std::string& source) {
  check_format_version(d_in, source);
  // A distributed checkpoint: the same number of ranks, and this rank's own part.
  const auto ws = d_in.find("dist.world_size");
  const std::int64_t written_by = ws == d_in.end() ? 1 : tensor_int(ws->second);
  if (written_by != world_size())
    throw CheckpointError("checkpoint '" + source + "' was written by a job of " + std::to_string(written_by) +
                          " rank(s), this job has " + std::to_string(world_size()) + ": resume it with WORLD_SIZE=" +
                          std::to_string(written_by));
  if (comm_) {
    const auto rs = d_in.find("dist.rank_sampling");
    const bool was = rs != d_in.end() && tensor_int(rs->second) != 0;
    if (was != dp_.rank_sampling)
      throw CheckpointError("checkpoint '" + source + "' was written with " + (was ? "--dist-sampling rank" : "--dist-sampling exact") +
                            ", this job has the other mode");
  }
  TensorDict d;
  for (const auto& [k, v] : d_in)
    if (!comm_ || k.rfind("dist.", 0) != 0) d[k] = v;  // a single process keeps them: check_layout names them
  if (rank() > 0) {
    const std::string key = "dist.rank_" + std::to_string(rank());
    const TensorDict own = decode_tensors(tensor_to_bytes(require_tensor(d_in, key, source)), source + " (" + key + ")");
    for (const char* k : {"env.state", "ret_rms.returns"}) {
      auto it = own.find(k);
      if (it == own.end()) throw CheckpointError("checkpoint '" + source + "': " + key + " has no " + k);
      d[k] = it->second;
    }
  }
  DictSpec expected = spec_of(local_state_dict());
  for (const char* var : {"meta.config_toml", "meta.activation", "env.state"}) {
    auto it = d.find(var);
    if (it != d.end()) expected[var].shape = it->second.sizes().vec();
  }
  if (const auto n = tensor_int(require_tensor(d, "meta.num_envs", source)); n != N_)
    throw CheckpointError("checkpoint '" + source + "' was written for " + std::to_string(n) + " envs, this run has " +
                          std::to_string(N_));
  check_layout(d, expected, source);
  if (static_cast<std::uint64_t>(tensor_int(d.at("progress.seed"))) != cfg_.train.seed)
    throw CheckpointError("checkpoint '" + source + "' was written by a run with seed " +
                          std::to_string(tensor_int(d.at("progress.seed"))) + ", this run has seed " +
                          std::to_string(cfg_.train.seed));
  load_policy_params(model_, d);
  updater_.load(d);
  obs_norm_.load(d, "obs_rms");
  rew_scale_.load(d, "ret_rms");
  iteration_ = tensor_int(d.at("progress.iteration"));
  global_step_ = tensor_int(d.at("progress.global_step"));
  wall_offset_ = wall_s_ = d.at("progress.wall_s").item<double>();
  start_ = std::chrono::steady_clock::now();
  // The checkpoint's env snapshot, or fresh episodes drawn deterministically for this iteration.
  if (restore_env(env_, d, rng::mix_seed(cfg_.train.seed, kEnvResetStream, static_cast<std::uint64_t>(iteration_))))
    return true;
  rew_scale_.reset_returns();
  if (comm_)
    merge_obs_dist(env_obs_);
  else
    obs_norm_.update(env_obs_);
  return false;
}

}  // namespace otter::rl
