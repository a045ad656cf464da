// DDPG and TD3: see offpolicy.hpp.
#include "otter_rl/offpolicy.hpp"

#include <ATen/CPUGeneratorImpl.h>

#include <cmath>
#include <cstring>
#include <limits>
#include <sstream>

#include "otter/rng.hpp"
#include "otter_rl/env_snapshot.hpp"
#include "otter_rl/eval_policy.hpp"
#include "otter_rl/ppo.hpp"
#include "otter_rl/threads.hpp"
#include "otter_rl/trainer.hpp"

namespace otter::rl {
namespace {

constexpr double kNaN = std::numeric_limits<double>::quiet_NaN();
constexpr double kParamNoiseAdapt = 1.01;  // Plappert et al.'s (and OpenAI baselines') adoption coefficient

const RunConfig& checked(const RunConfig& cfg) {
  validate(cfg);
  off_policy_config(cfg);  // throws for ppo
  return cfg;
}

std::vector<torch::Tensor> cat_params(std::vector<torch::Tensor> a, const std::vector<torch::Tensor>& b) {
  a.insert(a.end(), b.begin(), b.end());
  return a;
}

torch::Tensor critic_forward(torch::nn::Sequential& q, const torch::Tensor& obs, const torch::Tensor& action) {
  return q->forward(torch::cat({obs, action}, 1)).squeeze(-1);
}

// Sum of the replicas' gradients into `params` (worker order), creating a gradient where the main
// net has none yet.
void sum_grads(const std::vector<torch::Tensor>& params, const std::vector<OffPolicyNets>& replicas) {
  for (const auto& r : replicas) {
    auto rp = r->parameters();
    for (std::size_t i = 0; i < rp.size(); ++i) {
      if (!rp[i].grad().defined()) continue;
      auto& g = const_cast<torch::Tensor&>(params[i]).mutable_grad();
      if (g.defined()) g.add_(rp[i].grad());
      else g = rp[i].grad().clone();
    }
  }
}

// The parameters of `m` whose names start with `prefix` (names kept whole: "critic1.0.weight").
torch::OrderedDict<std::string, torch::Tensor> named_subset(const torch::nn::Module& m, const std::string& prefix) {
  torch::OrderedDict<std::string, torch::Tensor> out;
  for (const auto& np : m.named_parameters())
    if (np.key().rfind(prefix, 0) == 0) out.insert(np.key(), np.value());
  return out;
}

}  // namespace

const OffPolicyConfig& off_policy_config(const RunConfig& cfg) {
  if (cfg.train.algo == "ddpg") return cfg.ddpg;
  if (cfg.train.algo == "td3") return cfg.td3;
  throw std::invalid_argument("off_policy_config: train.algo = \"" + cfg.train.algo + "\" is not an off-policy learner");
}

std::int64_t replay_capacity(const OffPolicyConfig& p, int num_envs) {
  return std::max<std::int64_t>(p.buffer_size / std::max(1, num_envs), p.n_step);
}

void check_replay_fits(const RunConfig& cfg, int num_envs, int obs_dim, int act_dim) {
  const OffPolicyConfig& p = off_policy_config(cfg);
  const std::int64_t cap = replay_capacity(p, num_envs);
  const std::int64_t need = replay_bytes(cap, num_envs, obs_dim, act_dim);
  const std::int64_t avail = available_memory_bytes();
  constexpr double GiB = 1024.0 * 1024.0 * 1024.0;
  if (avail >= 0 && static_cast<double>(need) + GiB > static_cast<double>(avail)) {
    std::ostringstream os;
    os.precision(3);
    os << cfg.train.algo << ".buffer_size: a replay buffer of " << cap << " slots x " << num_envs << " envs ("
       << cap * num_envs << " transitions) needs " << need / GiB << " GiB, but only " << avail / GiB
       << " GiB are available (1 GiB kept free); lower " << cfg.train.algo << ".buffer_size";
    throw ConfigError(os.str());
  }
}

OffPolicyNetsImpl::OffPolicyNetsImpl(const OffPolicyConfig& p, int obs_dim, int act_dim, bool twin,
                                     std::uint64_t init_seed)
    : twin_(twin) {
  auto gen = at::make_generator<at::CPUGeneratorImpl>(init_seed);
  actor = register_module("actor", make_mlp(obs_dim, p.actor_hidden, act_dim, p.activation, 0.01, gen));
  critic1 = register_module("critic1", make_mlp(obs_dim + act_dim, p.critic_hidden, 1, p.activation, 1.0, gen));
  if (twin) critic2 = register_module("critic2", make_mlp(obs_dim + act_dim, p.critic_hidden, 1, p.activation, 1.0, gen));
}

torch::Tensor OffPolicyNetsImpl::act(const torch::Tensor& obs) { return torch::tanh(actor->forward(obs)); }
torch::Tensor OffPolicyNetsImpl::q1(const torch::Tensor& obs, const torch::Tensor& a) { return critic_forward(critic1, obs, a); }
torch::Tensor OffPolicyNetsImpl::q2(const torch::Tensor& obs, const torch::Tensor& a) { return critic_forward(critic2, obs, a); }
std::vector<torch::Tensor> OffPolicyNetsImpl::actor_parameters() { return actor->parameters(); }
std::vector<torch::Tensor> OffPolicyNetsImpl::critic_parameters() {
  return twin_ ? cat_params(critic1->parameters(), critic2->parameters()) : critic1->parameters();
}

void soft_update(torch::nn::Module& target, const torch::nn::Module& source, double tau) {
  torch::NoGradGuard ng;
  auto t = target.parameters();
  auto s = source.parameters();
  if (t.size() != s.size()) throw std::invalid_argument("soft_update: different module layouts");
  for (std::size_t i = 0; i < t.size(); ++i) t[i].mul_(1.0 - tau).add_(s[i], tau);
}

torch::Tensor td_target(const torch::Tensor& ret, const torch::Tensor& discount, const torch::Tensor& q1_next,
                        const torch::Tensor& q2_next) {
  const torch::Tensor q = q2_next.defined() ? torch::min(q1_next, q2_next) : q1_next;
  return ret + discount * q;
}

OffPolicyTrainer::OffPolicyTrainer(const RunConfig& cfg, VecEnv& env)
    : cfg_(checked(cfg)),
      p_(off_policy_config(cfg_)),
      td3_(cfg_.train.algo == "td3"),
      env_(env),
      N_(env.num_envs()),
      obs_dim_(env.obs_dim()),
      act_dim_(env.act_dim()),
      nets_(p_, obs_dim_, act_dim_, td3_, rng::mix_seed(cfg.train.seed, kInitStream, 0)),
      target_(p_, obs_dim_, act_dim_, td3_, 0),
      perturbed_(p_, obs_dim_, act_dim_, false, 0),
      pool_(std::make_unique<WorkerPool>(resolve_threads(cfg.train.threads))),
      actor_opt_(nets_->actor_parameters(), torch::optim::AdamOptions(p_.actor_lr)),
      critic_opt_(nets_->critic_parameters(), torch::optim::AdamOptions(p_.critic_lr)),
      obs_norm_(obs_dim_, p_.norm_obs, p_.obs_clip),
      buf_((check_replay_fits(cfg, env.num_envs(), env.obs_dim(), env.act_dim()), replay_capacity(p_, env.num_envs())),
           N_, obs_dim_, act_dim_),
      gamma_(step_gamma(p_, cfg.task.sim.h)),
      noise_scale_(step_noise_scale(p_, cfg.task.sim.h)),
      start_(std::chrono::steady_clock::now()) {
  {
    torch::NoGradGuard ng;
    auto t = target_->parameters();
    auto s = nets_->parameters();
    for (std::size_t i = 0; i < t.size(); ++i) t[i].copy_(s[i]);
  }
  const auto params = nets_->parameters();
  for (int w = 1; w < pool_->size(); ++w) {
    OffPolicyNets r(p_, obs_dim_, act_dim_, td3_, 0);
    auto rp = r->parameters();
    for (std::size_t i = 0; i < rp.size(); ++i) rp[i].set_data(params[i].detach());  // shared storage
    replicas_.push_back(r);
  }
  env_obs_ = torch::from_blob(const_cast<float*>(env.obs()), {N_, obs_dim_}, torch::kFloat32);
  env_final_obs_ = torch::from_blob(const_cast<float*>(env.final_obs()), {N_, obs_dim_}, torch::kFloat32);
  obs_prev_ = torch::zeros({N_, obs_dim_});
  obs_n_ = torch::zeros({N_, obs_dim_});
  actions_ = torch::zeros({N_, act_dim_});
  param_sigma_ = p_.param_noise_init;
  // The first episodes' noise stds, from the init stream's generator (iterations draw the rest).
  auto gen = at::make_generator<at::CPUGeneratorImpl>(rng::mix_seed(cfg.train.seed, kInitStream, 1));
  noise_std_ = torch::empty({N_}).uniform_(p_.noise_std_min, p_.noise_std_max, gen) * noise_scale_;
  env_.reset(cfg.train.seed);
  obs_norm_.update(env_obs_);
}

double OffPolicyTrainer::progress() const {
  double f = 0.0;
  if (cfg_.train.total_steps > 0) f = static_cast<double>(global_step_) / static_cast<double>(cfg_.train.total_steps);
  if (cfg_.train.minutes > 0) f = std::max(f, wall_s_ / (60.0 * cfg_.train.minutes));
  return f;
}

double OffPolicyTrainer::parallel_backward(
    std::int64_t B, const std::function<torch::Tensor(OffPolicyNets&, std::int64_t, std::int64_t)>& loss) {
  nets_->zero_grad();
  for (auto& r : replicas_) r->zero_grad();
  const int W = pool_->size();
  std::vector<double> part(static_cast<std::size_t>(W), 0.0);
  pool_->run([&](int w) {
    const std::int64_t r0 = B * w / W, len = B * (w + 1) / W - r0;
    if (len == 0) return;
    OffPolicyNets& m = w == 0 ? nets_ : replicas_[static_cast<std::size_t>(w - 1)];
    torch::Tensor l = loss(m, r0, len);
    l.backward();
    part[static_cast<std::size_t>(w)] = l.item<double>();
  });
  sum_grads(nets_->parameters(), replicas_);
  double total = 0;
  for (double x : part) total += x;
  return total;
}

double OffPolicyTrainer::update(at::Generator& gen) {
  const std::int64_t B = p_.batch_size;
  auto idx = torch::randint(buf_.transitions(), {B}, gen, torch::TensorOptions().dtype(torch::kInt64));
  buf_.sample(idx.data_ptr<std::int64_t>(), B, p_.n_step, gamma_, p_.reward_scale, sample_);
  const torch::Tensor obs = obs_norm_.normalize(sample_.obs);
  const torch::Tensor next = obs_norm_.normalize(sample_.next_obs);
  torch::Tensor smooth;
  if (td3_) smooth = (torch::randn({B, act_dim_}, gen) * p_.policy_noise).clamp(-p_.noise_clip, p_.noise_clip);
  const double inv_b = 1.0 / static_cast<double>(B);

  // Critic(s): squared TD error against the target networks' n-step target.
  const double q_loss = parallel_backward(B, [&](OffPolicyNets& m, std::int64_t r0, std::int64_t len) {
    torch::Tensor y;
    {
      torch::NoGradGuard ng;
      auto nx = next.narrow(0, r0, len);
      auto a2 = target_->act(nx);
      if (td3_) a2 = (a2 + smooth.narrow(0, r0, len)).clamp(-1.0, 1.0);
      y = td_target(sample_.ret.narrow(0, r0, len), sample_.discount.narrow(0, r0, len), target_->q1(nx, a2),
                    td3_ ? target_->q2(nx, a2) : torch::Tensor());
    }
    auto o = obs.narrow(0, r0, len);
    auto a = sample_.actions.narrow(0, r0, len);
    auto l = (m->q1(o, a) - y).square().sum();
    if (td3_) l = l + (m->q2(o, a) - y).square().sum();
    return l * inv_b;
  });
  if (!std::isfinite(q_loss))
    throw NonFiniteError(cfg_.train.algo + " update " + std::to_string(critic_updates_ + 1) + ": non-finite critic loss");
  const auto critic_params = nets_->critic_parameters();
  if (p_.max_grad_norm > 0) torch::nn::utils::clip_grad_norm_(critic_params, p_.max_grad_norm);
  critic_opt_.step();
  ++critic_updates_;

  const int delay = td3_ ? p_.policy_delay : 1;
  if (critic_updates_ % delay == 0) {
    // Actor: maximise Q1(s, pi(s)); only the actor's parameters step.
    actor_loss_ = parallel_backward(B, [&](OffPolicyNets& m, std::int64_t r0, std::int64_t len) {
      auto o = obs.narrow(0, r0, len);
      return -m->q1(o, m->act(o)).sum() * inv_b;
    });
    if (!std::isfinite(actor_loss_))
      throw NonFiniteError(cfg_.train.algo + " update " + std::to_string(critic_updates_) + ": non-finite actor loss");
    if (p_.max_grad_norm > 0) torch::nn::utils::clip_grad_norm_(nets_->actor_parameters(), p_.max_grad_norm);
    actor_opt_.step();
    soft_update(*target_, *nets_, p_.tau);
  }
  return q_loss;
}

void OffPolicyTrainer::perturb_actor(at::Generator& gen) {
  torch::NoGradGuard ng;
  auto dst = perturbed_->actor->parameters();
  auto src = nets_->actor->parameters();
  for (std::size_t i = 0; i < dst.size(); ++i) dst[i].copy_(src[i] + torch::randn(src[i].sizes(), gen) * param_sigma_);
}

void OffPolicyTrainer::adapt_param_noise() {
  torch::NoGradGuard ng;
  const double d = (nets_->act(obs_n_) - perturbed_->act(obs_n_)).square().mean().sqrt().item<double>();
  param_sigma_ = d > p_.param_noise_target ? param_sigma_ / kParamNoiseAdapt : param_sigma_ * kParamNoiseAdapt;
}

void OffPolicyTrainer::act(at::Generator& gen, bool random) {
  torch::NoGradGuard ng;
  if (random) {
    actions_.uniform_(-1.0, 1.0, gen);
    return;
  }
  const bool param = p_.noise == "param";
  torch::Tensor eps;
  if (!param) eps = torch::randn({N_, act_dim_}, gen);
  const int W = pool_->size();
  pool_->run([&](int w) {
    torch::NoGradGuard ng_w;  // grad mode is per thread
    const std::int64_t r0 = static_cast<std::int64_t>(N_) * w / W, len = static_cast<std::int64_t>(N_) * (w + 1) / W - r0;
    if (len == 0) return;
    auto o = obs_n_.narrow(0, r0, len);
    auto out = actions_.narrow(0, r0, len);
    if (param) {
      out.copy_(perturbed_->act(o));  // the perturbed actor is read-only here
    } else {
      OffPolicyNets& m = w == 0 ? nets_ : replicas_[static_cast<std::size_t>(w - 1)];
      auto a = m->act(o) + eps.narrow(0, r0, len) * noise_std_.narrow(0, r0, len).unsqueeze(1);
      torch::clamp_out(out, a, -1.0, 1.0);
    }
  });
}

IterationMetrics OffPolicyTrainer::iterate() {
  using clock = std::chrono::steady_clock;
  auto since = [](clock::time_point t) { return std::chrono::duration<double>(clock::now() - t).count(); };
  const auto t0 = clock::now();
  IterationMetrics m;
  auto gen = at::make_generator<at::CPUGeneratorImpl>(rng::mix_seed(cfg_.train.seed, kIterStream, iteration_));
  if (p_.noise == "param") perturb_actor(gen);
  const std::size_t act_count = static_cast<std::size_t>(N_) * act_dim_;
  const std::size_t obs_bytes = static_cast<std::size_t>(N_) * obs_dim_ * sizeof(float);
  double env_s = 0, inf_s = 0, upd_s = 0, ret_sum = 0, len_sum = 0, q_sum = 0;
  std::int64_t episodes = 0, succeeded = 0, updates = 0;
  for (int s = 0; s < p_.steps_per_iter; ++s) {
    const auto ti = clock::now();
    obs_norm_.normalize(env_obs_, obs_n_);
    act(gen, global_step_ < p_.learning_starts);
    std::memcpy(obs_prev_.data_ptr<float>(), env_.obs(), obs_bytes);
    const auto te = clock::now();
    inf_s += std::chrono::duration<double>(te - ti).count();
    env_.step(actions_.data_ptr<float>(), act_count);
    env_s += since(te);
    const std::uint8_t* term = env_.terminated();
    const std::uint8_t* trunc = env_.truncated();
    buf_.add(obs_prev_.data_ptr<float>(), actions_.data_ptr<float>(), env_.reward(), term, trunc, env_.obs(), env_.final_obs());
    float* sd = noise_std_.data_ptr<float>();
    for (const auto& e : env_.finished()) {
      ++episodes;
      ret_sum += e.ret;
      len_sum += e.length;
      succeeded += e.success;
      // A new episode, a new exploration std (drawn in env order from this iteration's generator).
      sd[e.env] = static_cast<float>(noise_scale_ * (p_.noise_std_min + (p_.noise_std_max - p_.noise_std_min) *
                                                                            torch::rand({1}, gen).item<double>()));
    }
    obs_norm_.update(env_obs_);
    global_step_ += N_;
    if (global_step_ >= p_.learning_starts) {
      const auto tu = clock::now();
      for (int u = 0; u < p_.updates_per_step; ++u, ++updates) q_sum += update(gen);
      upd_s += since(tu);
    }
  }
  if (p_.noise == "param") {
    obs_norm_.normalize(env_obs_, obs_n_);
    adapt_param_noise();
  }
  if (!torch::isfinite(obs_prev_).all().item<bool>())
    throw NonFiniteError("iteration " + std::to_string(iteration_ + 1) + ": non-finite observation");
  ++iteration_;
  m.iteration = iteration_;
  m.global_step = global_step_;
  m.iteration_s = since(t0);
  m.env_s = env_s;
  m.inference_s = inf_s;
  m.update_s = upd_s;
  m.rollout_s = m.iteration_s - upd_s;
  m.gae_s = 0;
  m.sps = static_cast<double>(p_.steps_per_iter) * N_ / m.iteration_s;
  m.wall_s = wall_s_ = wall_offset_ + std::chrono::duration<double>(clock::now() - start_).count();
  m.episodes = episodes;
  m.mean_return = episodes ? ret_sum / episodes : kNaN;
  m.mean_length = episodes ? len_sum / episodes : kNaN;
  m.success_rate = episodes ? static_cast<double>(succeeded) / episodes : kNaN;
  m.action_std = p_.noise == "param" ? param_sigma_ : noise_std_.mean().item<double>();
  // metrics.csv's PPO columns: pg_loss = the actor loss -Q, v_loss = the critic loss (mean over
  // the iteration's updates), minibatches = gradient updates; the PPO-only ones are empty.
  m.update.lr = p_.critic_lr;
  m.update.v_loss = updates ? q_sum / updates : kNaN;
  m.update.pg_loss = actor_loss_;
  m.update.minibatches_done = static_cast<int>(updates);
  m.update.approx_kl = m.update.clip_frac = m.update.entropy = m.update.grad_norm = m.update.explained_variance = kNaN;
  return m;
}

TensorDict OffPolicyTrainer::state_dict(bool with_replay) const {
  TensorDict d;
  save_off_policy_meta(d, cfg_, obs_dim_, act_dim_);
  for (const auto& np : nets_->named_parameters()) d["model." + np.key()] = np.value().detach().clone();
  for (const auto& np : target_->named_parameters()) d["target." + np.key()] = np.value().detach().clone();
  save_adam(d, actor_opt_, named_subset(*nets_, "actor."), "optim.");
  save_adam(d, critic_opt_, named_subset(*nets_, "critic"), "optim.");
  d["meta.num_envs"] = int_tensor(N_);
  d["meta.config_toml"] = bytes_to_tensor(to_toml(cfg_));
  d["progress.iteration"] = int_tensor(iteration_);
  d["progress.global_step"] = int_tensor(global_step_);
  d["progress.seed"] = int_tensor(static_cast<std::int64_t>(cfg_.train.seed));
  d["progress.wall_s"] = torch::tensor(wall_s_, torch::kFloat64);
  d["progress.critic_updates"] = int_tensor(critic_updates_);
  d["explore.noise_std"] = noise_std_.clone();
  d["explore.param_sigma"] = torch::tensor(param_sigma_, torch::kFloat64);
  obs_norm_.save(d, "obs_rms");
  const auto* snap = dynamic_cast<const EnvSnapshot*>(&env_);
  d["env.state"] = bytes_to_tensor(snap ? snap->save_state() : std::string());
  if (with_replay) buf_.save(d);
  return d;
}

bool OffPolicyTrainer::load_state_dict(const TensorDict& d, const std::string& source) {
  check_format_version(d, source);
  if (!d.count("replay.rewards"))
    throw CheckpointError("checkpoint '" + source + "' has no replay buffer (iter_N.pt files hold the policy only); resume from latest.pt");
  DictSpec expected = spec_of(state_dict(false));
  TensorDict got;
  for (const auto& [k, v] : d)
    if (k.rfind("replay.", 0) != 0) got[k] = v;
  for (const char* var : {"meta.config_toml", "meta.activation", "meta.algo", "env.state"}) {
    auto it = d.find(var);
    if (it != d.end()) expected[var].shape = it->second.sizes().vec();
  }
  if (const auto n = tensor_int(require_tensor(d, "meta.num_envs", source)); n != N_)
    throw CheckpointError("checkpoint '" + source + "' was written for " + std::to_string(n) + " envs, this run has " +
                          std::to_string(N_));
  if (const std::string a = tensor_to_bytes(require_tensor(d, "meta.algo", source)); a != cfg_.train.algo)
    throw CheckpointError("checkpoint '" + source + "' was written by " + a + ", this run is " + cfg_.train.algo);
  check_layout(got, expected, source);
  if (static_cast<std::uint64_t>(tensor_int(d.at("progress.seed"))) != cfg_.train.seed)
    throw CheckpointError("checkpoint '" + source + "' was written by a run with seed " +
                          std::to_string(tensor_int(d.at("progress.seed"))) + ", this run has seed " +
                          std::to_string(cfg_.train.seed));
  {
    torch::NoGradGuard ng;
    for (auto& np : nets_->named_parameters()) np.value().copy_(d.at("model." + np.key()));
    for (auto& np : target_->named_parameters()) np.value().copy_(d.at("target." + np.key()));
  }
  load_adam(actor_opt_, named_subset(*nets_, "actor."), d, "optim.");
  load_adam(critic_opt_, named_subset(*nets_, "critic"), d, "optim.");
  obs_norm_.load(d, "obs_rms");
  noise_std_.copy_(d.at("explore.noise_std"));
  param_sigma_ = d.at("explore.param_sigma").item<double>();
  iteration_ = tensor_int(d.at("progress.iteration"));
  global_step_ = tensor_int(d.at("progress.global_step"));
  critic_updates_ = tensor_int(d.at("progress.critic_updates"));
  wall_offset_ = wall_s_ = d.at("progress.wall_s").item<double>();
  start_ = std::chrono::steady_clock::now();
  buf_.load(d, source);
  // The checkpoint's env snapshot, or fresh episodes drawn deterministically for this iteration.
  if (restore_env(env_, d, rng::mix_seed(cfg_.train.seed, kEnvResetStream, static_cast<std::uint64_t>(iteration_))))
    return true;
  obs_norm_.update(env_obs_);
  return false;
}

}  // namespace otter::rl
