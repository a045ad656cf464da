// DDPG (Lillicrap et al. 2016) and TD3 (Fujimoto et al. 2018) on a batched VecEnv, in the manner of
// FastTD3 (Seo et al. 2025) for thousands of envs: every iteration steps all N envs
// steps_per_iter times, each step adds one row of N transitions to the replay buffer
// (replay_buffer.hpp) and is followed by updates_per_step gradient updates on batches of
// batch_size transitions with n-step targets. TD3 adds clipped double Q (the smaller of two target
// critics), target policy smoothing (clipped Gaussian noise on the target action) and delayed
// actor and target updates (every policy_delay critic updates); DDPG has one critic and updates
// everything every step. Targets: soft (Polyak) updates with tau.
//
// Networks: actor obs -> tanh(MLP) in [-1, 1]^act_dim; critics [obs, action] -> MLP -> Q (B). The
// actor's Linear layers are model.actor.<i> as in PPO's ActorCritic, so DeterministicPolicy runs
// it (with the tanh) from a checkpoint. Observations are normalised by running statistics
// (updated with every env observation, applied when acting and when sampling raw observations
// from the buffer; frozen in evaluation).
//
// Exploration (off_policy_config: noise): "gaussian", per-env std drawn from U[noise_std_min,
// noise_std_max] (times sqrt(time_base_s / h)) when the env's episode starts; "param", one
// perturbed copy of the actor per iteration with adaptive sigma (Plappert et al. 2018). Before
// learning_starts env steps, actions are uniform in [-1, 1] and nothing is updated.
//
// Determinism: as the PPO Trainer. Iteration k draws everything (noise, random actions, batch
// indices, smoothing noise, per-env noise stds, parameter perturbation) from a CPU generator
// seeded with rng::mix_seed(seed, kIterStream, k); the networks from kInitStream. Updates split
// each batch over the worker pool (contiguous shares, gradients summed in worker order), every
// LibTorch op single-threaded: the same seed and worker count give the same run bit for bit, and a
// run resumed from latest.pt (replay buffer included) continues exactly.
#pragma once

#include <chrono>
#include <cstdint>
#include <memory>
#include <string>
#include <vector>

#include <torch/torch.h>

#include "otter/config.hpp"
#include "otter/vec_env.hpp"
#include "otter_rl/checkpoint.hpp"
#include "otter_rl/metrics.hpp"
#include "otter_rl/policy.hpp"
#include "otter_rl/replay_buffer.hpp"
#include "otter_rl/running_stats.hpp"
#include "otter_rl/worker_pool.hpp"

namespace otter::rl {

// train.algo's off-policy table: cfg.ddpg or cfg.td3 (std::invalid_argument for "ppo").
const OffPolicyConfig& off_policy_config(const RunConfig& cfg);
// Slots per env of the replay buffer: buffer_size / envs, at least n_step.
std::int64_t replay_capacity(const OffPolicyConfig& p, int num_envs);
// ConfigError "<algo>.buffer_size: ... needs X GiB, Y GiB available" unless the buffer fits in
// the memory the system has available now (with 1 GiB to spare).
void check_replay_fits(const RunConfig& cfg, int num_envs, int obs_dim, int act_dim);

// Actor and one or two critics.
class OffPolicyNetsImpl : public torch::nn::Module {
 public:
  OffPolicyNetsImpl(const OffPolicyConfig& p, int obs_dim, int act_dim, bool twin, std::uint64_t init_seed);
  torch::Tensor act(const torch::Tensor& obs);                               // (B, act_dim) in [-1, 1]
  torch::Tensor q1(const torch::Tensor& obs, const torch::Tensor& action);   // (B)
  torch::Tensor q2(const torch::Tensor& obs, const torch::Tensor& action);   // (B); twin only
  std::vector<torch::Tensor> actor_parameters();
  std::vector<torch::Tensor> critic_parameters();
  bool twin() const { return twin_; }

  torch::nn::Sequential actor{nullptr}, critic1{nullptr}, critic2{nullptr};

 private:
  bool twin_;
};
TORCH_MODULE(OffPolicyNets);

// target <- tau * source + (1 - tau) * target, parameter by parameter (same module layout).
void soft_update(torch::nn::Module& target, const torch::nn::Module& source, double tau);

// The clipped double-Q target y = ret + discount * min(q1', q2') (TD3; q1' alone when q2_next is
// undefined: DDPG). All (B).
torch::Tensor td_target(const torch::Tensor& ret, const torch::Tensor& discount, const torch::Tensor& q1_next,
                        const torch::Tensor& q2_next);

class OffPolicyTrainer {
 public:
  // cfg.train.algo must be "ddpg" or "td3". Resets env with cfg.train.seed. Throws ConfigError
  // (bad config, a replay buffer that does not fit in memory).
  OffPolicyTrainer(const RunConfig& cfg, VecEnv& env);

  IterationMetrics iterate();  // steps_per_iter env steps and their updates

  std::int64_t iteration() const { return iteration_; }
  std::int64_t global_step() const { return global_step_; }
  std::int64_t gradient_updates() const { return critic_updates_; }
  double progress() const;  // as Trainer::progress (no learning-rate schedule here)
  bool finished() const { return progress() >= 1.0; }
  double wall_s() const { return wall_s_; }
  double gamma() const { return gamma_; }  // per control step

  // Checkpoint layout (meta.format_version 2, meta.algo "ddpg" | "td3"):
  //   meta.*  as PPO's policy part (eval_policy.hpp) plus meta.algo, meta.num_envs, meta.config_toml
  //   model.{actor,critic1,critic2}.*, target.*   online and target networks (float32)
  //   optim.actor.*, optim.critic.*                Adam states
  //   obs_rms.*, progress.{iteration, global_step, seed, wall_s, critic_updates}
  //   explore.noise_std (N) float32, explore.param_sigma (float64)
  //   env.state, replay.* (with_replay; latest.pt has it, iter_N.pt files are the policy only)
  TensorDict state_dict(bool with_replay = true) const;
  bool load_state_dict(const TensorDict& d, const std::string& source = "<dict>");
  bool load_checkpoint(const std::string& path) { return load_state_dict(load_tensors(path), path); }

  OffPolicyNets& nets() { return nets_; }
  OffPolicyNets& target() { return target_; }
  const ReplayBuffer& replay() const { return buf_; }
  const ObsNormalizer& obs_normalizer() const { return obs_norm_; }
  const torch::Tensor& noise_std() const { return noise_std_; }  // (N) per-env exploration std
  const RunConfig& config() const { return cfg_; }
  int workers() const { return pool_->size(); }

  // One gradient update (critic; actor and targets when due) on a batch drawn with `gen`.
  // Returns the critic loss; the last actor loss is in last_actor_loss().
  double update(at::Generator& gen);
  double last_actor_loss() const { return actor_loss_; }

 private:
  void act(at::Generator& gen, bool random);
  // Data-parallel forward/backward: loss(w, rows r0..r0+len) on each worker's nets (0: nets_),
  // each returning its share of sum / B; the replicas' gradients summed into nets_ in worker order.
  double parallel_backward(std::int64_t B, const std::function<torch::Tensor(OffPolicyNets&, std::int64_t, std::int64_t)>& loss);
  void perturb_actor(at::Generator& gen);
  void adapt_param_noise();

  RunConfig cfg_;
  OffPolicyConfig p_;
  bool td3_;
  VecEnv& env_;
  int N_, obs_dim_, act_dim_;
  OffPolicyNets nets_, target_, perturbed_;
  std::vector<OffPolicyNets> replicas_;  // workers 1.., parameters alias nets_'s storage
  std::unique_ptr<WorkerPool> pool_;
  torch::optim::Adam actor_opt_, critic_opt_;
  ObsNormalizer obs_norm_;
  ReplayBuffer buf_;
  ReplaySample sample_;
  torch::Tensor env_obs_, env_final_obs_;  // from_blob views of the env's buffers
  torch::Tensor obs_prev_, obs_n_, actions_;  // (N, D) raw obs before the step, (N, D) normalised, (N, A)
  torch::Tensor noise_std_;                 // (N) float32
  double param_sigma_ = 0;
  double gamma_, noise_scale_;
  double actor_loss_ = std::numeric_limits<double>::quiet_NaN();
  std::int64_t iteration_ = 0, global_step_ = 0, critic_updates_ = 0;
  double wall_offset_ = 0, wall_s_ = 0;
  std::chrono::steady_clock::time_point start_;
};

}  // namespace otter::rl
