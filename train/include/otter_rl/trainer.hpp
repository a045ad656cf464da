// The PPO training loop: rollout (T steps of N envs, time-major, straight from the env's
// buffers), GAE with truncation bootstrap, PPO update, diagnostics, and checkpoints that let a run
// continue exactly where it stopped.
//
// Determinism: all randomness of the learner is counter-based. The networks are initialised from
// rng::mix_seed(seed, kInitStream, 0); iteration k (0-based) draws its action noise (T x N x A standard
// normals) and its minibatch permutations from a fresh torch CPU generator seeded with
// rng::mix_seed(seed, kIterStream, k). So the only RNG state to checkpoint is (seed, iteration), and a
// run resumed after K iterations draws the same numbers as one that never stopped. Same seed and
// thread count => same metrics (float reductions depend on the thread count, not on scheduling).
#pragma once

#include <chrono>
#include <cstdint>
#include <memory>
#include <string>

#include <torch/torch.h>

#include "otter/config.hpp"
#include "otter/vec_env.hpp"
#include "otter_rl/checkpoint.hpp"
#include "otter_rl/dist.hpp"
#include "otter_rl/metrics.hpp"
#include "otter_rl/policy.hpp"
#include "otter_rl/ppo.hpp"
#include "otter_rl/rollout.hpp"
#include "otter_rl/running_stats.hpp"

namespace otter::rl {

// The learner's streams of rng::mix_seed(seed, stream, counter).
constexpr std::uint64_t kInitStream = 1, kIterStream = 2, kEnvResetStream = 3, kRankStream = 4;

// The networks that the learner settings describe, for obs_dim inputs and act_dim actions, and
// a task with control period h [s] (0: log_std_init as given, ignoring ppo.time_base_s).
// With ppo.mirror, the networks take `env`'s mirror (std::invalid_argument naming why if it has none).
NetSpec net_spec(const PPOConfig& p, int obs_dim, int act_dim, double h = 0.0, const VecEnv* env = nullptr);

class Trainer {
 public:
  // Resets `env` with cfg.train.seed. env must outlive the Trainer; cfg.train.envs is not used
  // (the env's size is); cfg.train.threads is the number of update workers (see ppo.hpp; call
  // configure_threads first). Throws ConfigError if cfg breaks a rule of validate(RunConfig).
  Trainer(const RunConfig& cfg, VecEnv& env);
  // One rank of a data-parallel job (dist.hpp) when comm has more than one rank (else as above).
  // Every rank has the same config and the same number of envs N, and env holds envs
  // rank*N .. (rank+1)*N-1 of one big env (DockingEnv::set_env_index_offset). The job then follows
  // one process with size*N envs to within float rounding: the action noise and the minibatch
  // permutations are drawn for all size*N envs (each rank uses its part), the normaliser and
  // reward-scaler statistics merge the moments of all ranks at every step (one small allreduce
  // per env step), the gradients are summed with one allreduce per minibatch (PPOUpdater), the
  // episode statistics are summed and the wall time is rank 0's. The initial parameters are
  // broadcast from rank 0. Collective: the constructor, iterate(), state_dict(), load_state_dict()
  // and save_checkpoint() must be called on every rank in the same order. comm must outlive the
  // Trainer. Throws DistError if the ranks' env counts differ.
  // rank_sampling: each rank draws its action noise and minibatch permutations from its own
  // generator, seeded by (seed, rank, iteration), instead of drawing the job's: O(1) work per rank
  // in the number of ranks (the exact draws cost O(ranks)), a run of the same algorithm but no
  // longer the single-process run. Part of the checkpoint (a job resumes in the same mode).
  Trainer(const RunConfig& cfg, VecEnv& env, Comm* comm, bool rank_sampling = false);

  // Rollout + update. Throws NonFiniteError (non-finite loss, gradient, reward or observation);
  // the Trainer's state is then unusable, the caller keeps its last checkpoint.
  IterationMetrics iterate();

  std::int64_t iteration() const { return iteration_; }
  std::int64_t global_step() const { return global_step_; }
  std::int64_t planned_iterations() const { return planned_iters_; }  // from train.total_steps (0: none)
  // Fraction of the budget used, in [0, 1+): the larger of global_step / train.total_steps and
  // wall_s / train.minutes (each only when that limit is set). The learning rate anneals over it.
  double progress() const;
  bool finished() const { return progress() >= 1.0; }
  double current_lr() const;
  double wall_s() const { return wall_s_; }  // training wall time summed over resumed runs [s]
  double gamma() const { return gamma_; }    // per control step (ppo.time_base_s applied)
  double gae_lambda() const { return lambda_; }

  // Complete state as named tensors (see trainer.cpp for the names) and back. load checks the
  // layout first (names every missing/extra tensor). Returns false if the env could not be
  // restored exactly (no EnvSnapshot): it was reset, so the resumed run is not bit-identical.
  // Distributed: state_dict() is collective; it first checks that every rank holds the same
  // parameters and statistics (a hash of them from every rank, DistError naming the ranks that
  // differ from rank 0) and gathers every rank's own part (env snapshot, running returns) into
  // rank 0's dictionary as dist.rank_<r> (r >= 1); the other ranks get their own state only.
  // load_state_dict on rank r takes its own part from such a dictionary.
  TensorDict state_dict() const;
  bool load_state_dict(const TensorDict& d, const std::string& source = "<dict>");
  void save_checkpoint(const std::string& path) const { save_tensors(path, state_dict()); }
  bool load_checkpoint(const std::string& path) { return load_state_dict(load_tensors(path), path); }
  // train.init_from, for a new run (not on resume, which loads everything): the actor, critic,
  // log_std and the normaliser statistics (observations and returns) of the PPO checkpoint at
  // `path`; the first observations then enter the loaded statistics. The optimiser, iteration and
  // schedules stay fresh. CheckpointError (naming train.init_from) if it is not a PPO checkpoint
  // of the same networks and observation size, except that a docking checkpoint may observe a
  // prefix of this run's blocks (x1, V_c and beta_c, obs.valid_flags, obs.shaft_speeds, in that
  // order): the new rows then get zero weights in both first layers and fresh normaliser
  // statistics. Returns the number of observation rows so added (0: the same observation).
  // Distributed: collective, every rank reads `path`.
  int warm_start(const std::string& path);

  ActorCritic& model() { return model_; }
  const ObsNormalizer& obs_normalizer() const { return obs_norm_; }
  const RunConfig& config() const { return cfg_; }
  const RolloutBuffer& buffer() const { return buf_; }
  Comm* comm() const { return comm_; }
  int rank() const { return comm_ ? comm_->rank() : 0; }
  int world_size() const { return comm_ ? comm_->size() : 1; }
  std::int64_t num_envs_total() const { return N_total_; }
  // Distributed: the collectives of one iterate() (without a KL early stop) and the size of one
  // gradient allreduce [bytes]; see docs/training.md for the cost model.
  int collectives_per_iteration() const;
  std::int64_t gradient_allreduce_bytes() const { return updater_.grad_allreduce_bytes(); }

 private:
  void rollout(IterationMetrics& m);
  TensorDict local_state_dict() const;
  // Distributed, one allreduce: the moments of every rank's observations raw_obs (returned in
  // obs_mean, obs_var, not yet merged; undefined when observation normalisation is off) and, with
  // with_returns, of the reward scaler's running returns (merged into its statistics).
  void dist_moments(const torch::Tensor& raw_obs, bool with_returns, torch::Tensor& obs_mean, torch::Tensor& obs_var);
  void merge_obs_dist(const torch::Tensor& raw_obs);  // dist_moments, then merge the observations'
  std::uint64_t state_hash() const;

  RunConfig cfg_;
  VecEnv& env_;
  Comm* comm_ = nullptr;  // null or size 1: single process
  int N_, T_, obs_dim_, act_dim_;
  std::int64_t N_total_, env_offset_;  // all ranks' envs; this rank's first env
  DataParallel dp_;
  torch::Tensor noise_all_;  // distributed: (T, N_total, act_dim) action noise of all ranks
  ActorCritic model_;
  PPOUpdater updater_;
  ObsNormalizer obs_norm_;
  RewardScaler rew_scale_;
  RolloutBuffer buf_;
  torch::Tensor env_obs_, env_final_obs_;  // from_blob views of the env's buffers
  torch::Tensor env_true_obs_, env_final_true_obs_;  // the same of true_obs() (ppo.asymmetric_critic)
  double gamma_, lambda_;  // per control step
  std::int64_t iteration_ = 0, global_step_ = 0, planned_iters_ = 0;
  double wall_offset_ = 0;  // wall time of the runs before a resume [s]
  double wall_s_ = 0;       // wall time at the end of the last iteration [s] (checkpointed)
  std::chrono::steady_clock::time_point start_;
};

}  // namespace otter::rl
