#include "otter_rl/trainer.hpp"

#include <ATen/CPUGeneratorImpl.h>

#include <cmath>
#include <cstring>
#include <limits>
#include <stdexcept>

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

Trainer::Trainer(const RunConfig& cfg, VecEnv& env)
    : cfg_(validated(cfg)),
      env_(env),
      N_(env.num_envs()),
      T_(cfg.ppo.steps_per_env),
      obs_dim_(env.obs_dim()),
      act_dim_(env.act_dim()),
      model_(net_spec(cfg.ppo, obs_dim_, act_dim_, cfg.task.sim.h), rng::mix_seed(cfg.train.seed, kInitStream, 0)),
      updater_(model_, cfg.ppo, resolve_threads(cfg.train.threads)),
      obs_norm_(obs_dim_, cfg.ppo.norm_obs, cfg.ppo.obs_clip),
      rew_scale_(N_, step_gamma(cfg.ppo, cfg.task.sim.h), cfg.ppo.norm_reward, cfg.ppo.reward_clip),
      buf_(T_, N_, obs_dim_, act_dim_),
      gamma_(step_gamma(cfg.ppo, cfg.task.sim.h)),
      lambda_(step_lambda(cfg.ppo, cfg.task.sim.h)),
      start_(std::chrono::steady_clock::now()) {
  const std::int64_t batch = static_cast<std::int64_t>(T_) * N_;
  if (cfg.train.total_steps > 0) planned_iters_ = std::max<std::int64_t>(1, (cfg.train.total_steps + batch - 1) / batch);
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
  std::int64_t episodes = 0, succeeded = 0;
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
      succeeded += e.success;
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
  m.success_rate = episodes ? static_cast<double>(succeeded) / episodes : kNaN;
}

IterationMetrics Trainer::iterate() {
  using clock = std::chrono::steady_clock;
  const auto t0 = clock::now();
  IterationMetrics m;
  auto gen = at::make_generator<at::CPUGeneratorImpl>(rng::mix_seed(cfg_.train.seed, kIterStream, iteration_));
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

bool Trainer::load_state_dict(const TensorDict& d, const std::string& source) {
  check_format_version(d, source);
  DictSpec expected = spec_of(state_dict());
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
  obs_norm_.update(env_obs_);
  return false;
}

}  // namespace otter::rl
