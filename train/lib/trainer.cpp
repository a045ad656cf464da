#include "otter_rl/trainer.hpp"

#include <ATen/CPUGeneratorImpl.h>

#include <cmath>
#include <cstring>
#include <iomanip>
#include <limits>
#include <sstream>
#include <stdexcept>

#include "otter_rl/env_snapshot.hpp"
#include "otter_rl/threads.hpp"

namespace otter::rl {
namespace {

constexpr std::int64_t kFormatVersion = 1;
constexpr double kNaN = std::numeric_limits<double>::quiet_NaN();

std::uint64_t splitmix64(std::uint64_t x) {
  x += 0x9e3779b97f4a7c15ull;
  x = (x ^ (x >> 30)) * 0xbf58476d1ce4e5b9ull;
  x = (x ^ (x >> 27)) * 0x94d049bb133111ebull;
  return x ^ (x >> 31);
}

torch::Tensor int_vec(const std::vector<int>& v) {
  std::vector<std::int64_t> w(v.begin(), v.end());
  return torch::tensor(w, torch::kInt64).reshape({static_cast<std::int64_t>(w.size())});
}
std::vector<int> vec_int(const torch::Tensor& t) {
  auto c = t.to(torch::kInt64).contiguous();
  return std::vector<int>(c.data_ptr<std::int64_t>(), c.data_ptr<std::int64_t>() + c.numel());
}

// Meta tensors shared by Trainer checkpoints and DeterministicPolicy.
void save_net_meta(TensorDict& d, const NetSpec& s, const PPOConfig& p) {
  d["meta.format_version"] = int_tensor(kFormatVersion);
  d["meta.obs_dim"] = int_tensor(s.obs_dim);
  d["meta.act_dim"] = int_tensor(s.act_dim);
  d["meta.actor_hidden"] = int_vec(s.actor_hidden);
  d["meta.critic_hidden"] = int_vec(s.critic_hidden);
  d["meta.activation"] = bytes_to_tensor(s.activation);
  d["meta.norm_obs"] = int_tensor(p.norm_obs ? 1 : 0);
  d["meta.obs_clip"] = torch::tensor(p.obs_clip, torch::kFloat64);
}

const torch::Tensor& need(const TensorDict& d, const std::string& key, const std::string& source) {
  auto it = d.find(key);
  if (it == d.end()) throw CheckpointError("checkpoint '" + source + "': missing tensor(s): " + key);
  return it->second;
}

void check_version(const TensorDict& d, const std::string& source) {
  const auto v = tensor_int(need(d, "meta.format_version", source));
  if (v != kFormatVersion)
    throw CheckpointError("checkpoint '" + source + "' has format version " + std::to_string(v) +
                          ", this build reads " + std::to_string(kFormatVersion));
}

void load_params(torch::nn::Module& m, const TensorDict& d) {
  torch::NoGradGuard ng;
  for (auto& np : m.named_parameters()) np.value().copy_(d.at("model." + np.key()));
}

std::string fmt(double v, int prec = 6) {
  if (std::isnan(v)) return "";
  std::ostringstream os;
  os << std::setprecision(prec) << v;
  return os.str();
}

}  // namespace

NetSpec net_spec(const PPOConfig& p, int obs_dim, int act_dim, double h) {
  NetSpec s;
  s.obs_dim = obs_dim;
  s.act_dim = act_dim;
  s.actor_hidden = p.actor_hidden;
  s.critic_hidden = p.critic_hidden;
  s.activation = p.activation;
  s.log_std_init = h > 0 ? step_log_std_init(p, h) : p.log_std_init;
  return s;
}

std::uint64_t mix_seed(std::uint64_t seed, std::uint64_t stream, std::uint64_t counter) {
  return splitmix64(splitmix64(splitmix64(seed) ^ stream) ^ counter);
}

std::string metrics_csv_header() {
  return "iteration,global_step,wall_s,sps,rollout_s,env_s,update_s,episodes,mean_return,success_rate,"
         "mean_length,action_std,lr,approx_kl,clip_frac,pg_loss,v_loss,entropy,grad_norm,"
         "explained_variance,minibatches,early_stopped,iteration_s,inference_s,gae_s";
}

std::string metrics_csv_row(const IterationMetrics& m) {
  const auto& u = m.update;
  std::ostringstream os;
  os << m.iteration << ',' << m.global_step << ',' << fmt(m.wall_s) << ',' << fmt(m.sps) << ','
     << fmt(m.rollout_s) << ',' << fmt(m.env_s) << ',' << fmt(m.update_s) << ',' << m.episodes << ','
     << fmt(m.mean_return) << ',' << fmt(m.success_rate) << ',' << fmt(m.mean_length) << ','
     << fmt(m.action_std) << ',' << fmt(u.lr) << ',' << fmt(u.approx_kl) << ',' << fmt(u.clip_frac) << ','
     << fmt(u.pg_loss) << ',' << fmt(u.v_loss) << ',' << fmt(u.entropy) << ',' << fmt(u.grad_norm) << ','
     << fmt(u.explained_variance) << ',' << u.minibatches_done << ',' << (u.early_stopped ? 1 : 0) << ','
     << fmt(m.iteration_s) << ',' << fmt(m.inference_s) << ',' << fmt(m.gae_s);
  return os.str();
}

Trainer::Trainer(const RunConfig& cfg, VecEnv& env)
    : cfg_(cfg),
      env_(env),
      N_(env.num_envs()),
      T_(cfg.ppo.steps_per_env),
      obs_dim_(env.obs_dim()),
      act_dim_(env.act_dim()),
      model_(net_spec(cfg.ppo, obs_dim_, act_dim_, cfg.task.sim.h), mix_seed(cfg.train.seed, kInitStream, 0)),
      updater_(model_, cfg.ppo, resolve_threads(cfg.train.threads)),
      obs_norm_(obs_dim_, cfg.ppo.norm_obs, cfg.ppo.obs_clip),
      rew_scale_(N_, step_gamma(cfg.ppo, cfg.task.sim.h), cfg.ppo.norm_reward, cfg.ppo.reward_clip),
      buf_(T_, N_, obs_dim_, act_dim_),
      gamma_(step_gamma(cfg.ppo, cfg.task.sim.h)),
      lambda_(step_lambda(cfg.ppo, cfg.task.sim.h)),
      start_(std::chrono::steady_clock::now()) {
  const auto& p = cfg.ppo;
  if (p.epochs < 1 || p.minibatches < 1) throw std::invalid_argument("ppo.epochs and ppo.minibatches must be >= 1");
  if (!(p.gamma > 0 && p.gamma <= 1) || !(p.gae_lambda >= 0 && p.gae_lambda <= 1))
    throw std::invalid_argument("ppo.gamma must be in (0, 1] and ppo.gae_lambda in [0, 1]");
  const std::int64_t batch = static_cast<std::int64_t>(T_) * N_;
  if (cfg.train.total_steps > 0) planned_iters_ = std::max<std::int64_t>(1, (cfg.train.total_steps + batch - 1) / batch);
  else if (!(cfg.train.minutes > 0))
    throw std::invalid_argument("train.total_steps = 0 (no step limit) needs train.minutes > 0");
  env_obs_ = torch::from_blob(const_cast<float*>(env.obs()), {N_, obs_dim_}, torch::kFloat32);
  env_final_obs_ = torch::from_blob(const_cast<float*>(env.final_obs()), {N_, obs_dim_}, torch::kFloat32);
  env_.reset(cfg.train.seed);
  obs_norm_.update(env_obs_);  // every raw observation enters the statistics once, when first seen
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
  const torch::Tensor log_std = model_->log_std.detach();
  const torch::Tensor std_dev = log_std.exp();
  double env_s = 0, ret_sum = 0, len_sum = 0;
  std::int64_t episodes = 0, docked = 0;
  b.final_values.zero_();
  // obs[0] = the env's current obs; its statistics were updated when it was first seen.
  auto obs0 = b.obs[0];
  obs_norm_.normalize(env_obs_, obs0);
  float* env_act = b.env_actions.data_ptr<float>();
  const std::size_t act_count = static_cast<std::size_t>(N_) * act_dim_;
  const int W = updater_.workers();
  double inf_s = 0;
  auto since = [](clock::time_point t) { return std::chrono::duration<double>(clock::now() - t).count(); };
  for (int t = 0; t < T_; ++t) {
    // Policy and value of all envs, data-parallel over the update workers (rows split evenly).
    const auto ti = clock::now();
    updater_.for_each_worker([&](int w, ActorCritic& net) {
      torch::NoGradGuard ng_w;  // grad mode is per thread
      const std::int64_t r0 = static_cast<std::int64_t>(N_) * w / W, len = static_cast<std::int64_t>(N_) * (w + 1) / W - r0;
      if (len == 0) return;
      auto ob = b.obs[t].narrow(0, r0, len);
      auto mean = net->action_mean(ob);
      b.values[t].narrow(0, r0, len).copy_(net->value(ob));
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
    rew_scale_.scale(env_.reward(), term, trunc, b.rewards[t].data_ptr<float>());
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
        auto fobs = obs_norm_.normalize(env_final_obs_.index_select(0, idx));
        b.final_values[t].index_copy_(0, idx, model_->value(fobs));
        inf_s += since(tb);
      }
    }
    for (const auto& e : fin) {
      ++episodes;
      ret_sum += e.ret;
      len_sum += e.length;
      docked += e.outcome == Outcome::docked;
    }
    obs_norm_.update(env_obs_);
    auto next = b.obs[t + 1];
    obs_norm_.normalize(env_obs_, next);
  }
  const auto tv = clock::now();
  b.values[T_].copy_(model_->value(b.obs[T_]));
  inf_s += since(tv);
  if (!torch::isfinite(b.rewards).all().item<bool>() || !torch::isfinite(b.obs).all().item<bool>() ||
      !torch::isfinite(b.values).all().item<bool>())
    throw NonFiniteError("rollout of iteration " + std::to_string(iteration_ + 1) +
                         ": non-finite reward, observation or value (check the env's diverged counter "
                         "and the normaliser statistics)");
  m.env_s = env_s;
  m.inference_s = inf_s;
  m.episodes = episodes;
  m.mean_return = episodes ? ret_sum / episodes : kNaN;
  m.mean_length = episodes ? len_sum / episodes : kNaN;
  m.success_rate = episodes ? static_cast<double>(docked) / episodes : kNaN;
}

IterationMetrics Trainer::iterate() {
  using clock = std::chrono::steady_clock;
  const auto t0 = clock::now();
  IterationMetrics m;
  auto gen = at::make_generator<at::CPUGeneratorImpl>(mix_seed(cfg_.train.seed, kIterStream, iteration_));
  buf_.noise.normal_(0.0, 1.0, gen);
  const double lr = current_lr();
  rollout(m);
  const auto tg = clock::now();
  compute_gae(buf_, gamma_, lambda_, cfg_.ppo.bootstrap_truncated);
  const auto t1 = clock::now();
  try {
    m.update = updater_.update(buf_, lr, gen);
  } catch (const NonFiniteError& e) {
    throw NonFiniteError("iteration " + std::to_string(iteration_ + 1) + ", " + e.what());
  }
  const auto t2 = clock::now();
  ++iteration_;
  global_step_ += static_cast<std::int64_t>(T_) * N_;
  m.iteration = iteration_;
  m.global_step = global_step_;
  m.rollout_s = std::chrono::duration<double>(tg - t0).count();
  m.gae_s = std::chrono::duration<double>(t1 - tg).count();
  m.update_s = std::chrono::duration<double>(t2 - t1).count();
  m.iteration_s = std::chrono::duration<double>(t2 - t0).count();
  m.sps = static_cast<double>(T_) * N_ / m.iteration_s;
  m.wall_s = wall_s_ = wall_offset_ + std::chrono::duration<double>(t2 - start_).count();
  m.action_std = model_->log_std.detach().exp().mean().item<double>();
  return m;
}

// Checkpoint layout:
//   meta.*                 format version, net spec, normaliser settings, meta.config_toml (bytes)
//   progress.{iteration, global_step, seed, wall_s}   RNG counters are the seed and the iteration
//   model.<param>          actor.*, critic.*, log_std (float32)
//   optim.<param>.{exp_avg, exp_avg_sq, step}
//   obs_rms.{mean, var, count}, ret_rms.{mean, var, count, returns} (float64)
//   env.state              EnvSnapshot bytes (empty if the env has none)
TensorDict Trainer::state_dict() const {
  TensorDict d;
  save_net_meta(d, model_->spec(), cfg_.ppo);
  d["meta.num_envs"] = int_tensor(N_);
  d["meta.config_toml"] = bytes_to_tensor(to_toml(cfg_));
  d["progress.iteration"] = int_tensor(iteration_);
  d["progress.global_step"] = int_tensor(global_step_);
  d["progress.seed"] = int_tensor(static_cast<std::int64_t>(cfg_.train.seed));
  d["progress.wall_s"] = torch::tensor(wall_s_, torch::kFloat64);
  for (const auto& np : model_->named_parameters()) d["model." + np.key()] = np.value().detach().clone();
  updater_.save(d);
  obs_norm_.save(d, "obs_rms");
  rew_scale_.save(d, "ret_rms");
  const auto* snap = dynamic_cast<const EnvSnapshot*>(&env_);
  d["env.state"] = bytes_to_tensor(snap ? snap->save_state() : std::string());
  return d;
}

bool Trainer::load_state_dict(const TensorDict& d, const std::string& source) {
  check_version(d, source);
  DictSpec expected = spec_of(state_dict());
  for (const char* var : {"meta.config_toml", "meta.activation", "env.state"}) {
    auto it = d.find(var);
    if (it != d.end()) expected[var].shape = it->second.sizes().vec();
  }
  if (const auto n = tensor_int(need(d, "meta.num_envs", source)); n != N_)
    throw CheckpointError("checkpoint '" + source + "' was written for " + std::to_string(n) + " envs, this run has " +
                          std::to_string(N_));
  check_layout(d, expected, source);
  if (static_cast<std::uint64_t>(tensor_int(d.at("progress.seed"))) != cfg_.train.seed)
    throw CheckpointError("checkpoint '" + source + "' was written by a run with seed " +
                          std::to_string(tensor_int(d.at("progress.seed"))) + ", this run has seed " +
                          std::to_string(cfg_.train.seed));
  load_params(*model_, d);
  updater_.load(d);
  obs_norm_.load(d, "obs_rms");
  rew_scale_.load(d, "ret_rms");
  iteration_ = tensor_int(d.at("progress.iteration"));
  global_step_ = tensor_int(d.at("progress.global_step"));
  wall_offset_ = wall_s_ = d.at("progress.wall_s").item<double>();
  start_ = std::chrono::steady_clock::now();
  const std::string env_state = tensor_to_bytes(d.at("env.state"));
  auto* snap = dynamic_cast<EnvSnapshot*>(&env_);
  if (snap && !env_state.empty()) {
    snap->load_state(env_state);
    return true;
  }
  // No snapshot: start fresh episodes, deterministically for this iteration.
  env_.reset(mix_seed(cfg_.train.seed, kEnvResetStream, static_cast<std::uint64_t>(iteration_)));
  rew_scale_.reset_returns();
  obs_norm_.update(env_obs_);
  return false;
}

DeterministicPolicy::DeterministicPolicy(const NetSpec& spec, bool norm_obs, double obs_clip)
    : spec_(spec), model_(spec, 0), norm_(spec.obs_dim, norm_obs, obs_clip) {}

DeterministicPolicy DeterministicPolicy::load(const std::string& path) {
  const TensorDict d = load_tensors(path);
  check_version(d, path);
  NetSpec s;
  s.obs_dim = static_cast<int>(tensor_int(need(d, "meta.obs_dim", path)));
  s.act_dim = static_cast<int>(tensor_int(need(d, "meta.act_dim", path)));
  s.actor_hidden = vec_int(need(d, "meta.actor_hidden", path));
  s.critic_hidden = vec_int(need(d, "meta.critic_hidden", path));
  s.activation = tensor_to_bytes(need(d, "meta.activation", path));
  DeterministicPolicy p(s, tensor_int(need(d, "meta.norm_obs", path)) != 0,
                        need(d, "meta.obs_clip", path).item<double>());
  // Same layout check as training, restricted to what evaluation needs.
  DictSpec expected;
  TensorDict mine;
  for (const auto& np : p.model_->named_parameters()) mine["model." + np.key()] = np.value();
  p.norm_.save(mine, "obs_rms");
  TensorDict got;
  for (const auto& [k, v] : mine) {
    expected[k] = TensorSpec{v.scalar_type(), v.sizes().vec()};
    auto it = d.find(k);
    if (it != d.end()) got[k] = it->second;
  }
  check_layout(got, expected, path);
  load_params(*p.model_, d);
  p.norm_.load(d, "obs_rms");
  p.config_toml_ = tensor_to_bytes(need(d, "meta.config_toml", path));
  p.global_step_ = tensor_int(need(d, "progress.global_step", path));
  p.model_->eval();
  return p;
}

void DeterministicPolicy::act(const float* obs, int batch, float* actions) {
  torch::NoGradGuard ng;
  auto o = torch::from_blob(const_cast<float*>(obs), {batch, spec_.obs_dim}, torch::kFloat32);
  auto out = torch::from_blob(actions, {batch, spec_.act_dim}, torch::kFloat32);
  torch::clamp_out(out, model_->action_mean(norm_.normalize(o)), -1.0, 1.0);
}

std::string checkpoint_config_toml(const std::string& path) {
  const TensorDict d = load_tensors(path);
  return tensor_to_bytes(need(d, "meta.config_toml", path));
}

}  // namespace otter::rl
