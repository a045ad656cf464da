// The PPO update (Schulman et al. 2017; Huang et al. 2022 details 1.3-1.11, 2.x): Adam (eps from
// the config, 1e-5 by default), a given learning rate (the caller anneals it), `epochs` passes over
// the batch in `minibatches` shuffled minibatches, advantages normalised per minibatch, clipped
// surrogate, optional clipped value loss, entropy bonus, global gradient-norm clipping and an
// optional approx-KL early stop. A non-finite loss or gradient norm throws NonFiniteError before
// the optimiser touches the parameters.
#pragma once

#include <memory>
#include <stdexcept>
#include <string>

#include <torch/torch.h>

#include "otter/config.hpp"
#include "otter_rl/checkpoint.hpp"
#include "otter_rl/policy.hpp"
#include "otter_rl/rollout.hpp"
#include "otter_rl/worker_pool.hpp"

namespace otter::rl {

struct NonFiniteError : std::runtime_error {
  using std::runtime_error::runtime_error;
};

class Comm;  // dist.hpp

// Data-parallel update (dist.hpp): this rank's buffer holds envs [env_offset, env_offset + N) of
// a job of num_envs_total envs. The minibatches are those of one process with num_envs_total
// envs (the same permutation of all T x num_envs_total samples, from the same generator); each
// rank evaluates the samples of its envs, and one allreduce per minibatch sums the gradients
// (all parameters flattened into one buffer, with the minibatch's loss and KL sums), which are
// then exactly the single-process minibatch gradient up to float rounding: every sample's term is
// divided by the whole minibatch's size. The advantage normalisation uses the moments of the
// whole minibatch (one small allreduce per epoch for all minibatches).
// With rank_sampling, each rank permutes its own T x N samples instead (from its own generator)
// and minibatch k is the union of every rank's k-th share: the same sizes and the same global
// gradient formula, O(1) work per rank in the number of ranks, but not the single-process run.
struct DataParallel {
  Comm* comm = nullptr;
  std::int64_t env_offset = 0, num_envs_total = 0;
  bool rank_sampling = false;
};

// Diagnostics of one update, averaged over the minibatches that were applied.
struct UpdateStats {
  double approx_kl = 0;           // E[(r - 1) - log r], r = pi/pi_old (Schulman's k3 estimator)
  double clip_frac = 0;           // fraction of samples with |r - 1| > clip_coef
  double pg_loss = 0, v_loss = 0; // surrogate (to minimise) and 0.5 * squared value error
  double entropy = 0;             // nats per sample (policy entropy, state-independent)
  double grad_norm = 0;           // global L2 norm of the gradient before clipping
  double explained_variance = 0;  // 1 - Var[returns - V_old] / Var[returns] over the batch
  // ppo.smooth_coef's term before its weight: the mean over samples of ||mean(s_t+1) - mean(s_t)||_2
  // (0 for a sample whose episode ended in step t); 0 when smooth_coef = 0 (not evaluated).
  double smooth_loss = 0;
  // ppo.smooth_spatial_coef's term before its weight: the mean of ||mean(s + sigma z) - mean(s)||_2.
  double smooth_spatial_loss = 0;
  double lr = 0;
  int minibatches_done = 0;
  bool early_stopped = false;     // target_kl reached
};

class PPOUpdater {
 public:
  // workers >= 1: each minibatch is split into `workers` contiguous shares, each evaluated and
  // back-propagated on its own thread with a replica of the model that shares the parameters'
  // storage; the replicas' gradients are summed into the model's in worker order (so the result
  // depends on `workers`, deterministically). Keep LibTorch intra-op threads at 1 (threads.hpp).
  PPOUpdater(ActorCritic model, const PPOConfig& cfg, int workers = 1);

  // One update on buf (which must hold advantages/returns, see compute_gae). Minibatch order is
  // drawn from `gen`. Throws NonFiniteError (naming iteration-local epoch and minibatch).
  // With dp (non-null), a data-parallel update (see DataParallel): every rank must call it.
  UpdateStats update(const RolloutBuffer& buf, double lr, at::Generator& gen, const DataParallel* dp = nullptr);

  // Adam's moments and step counts as named tensors: optim.<param>.{exp_avg,exp_avg_sq,step}.
  void save(TensorDict& d) const;
  void load(const TensorDict& d);

  torch::optim::Adam& optimizer() { return opt_; }
  // Allreduces per update call and the bytes of each gradient allreduce (for the reports).
  std::int64_t grad_allreduce_bytes() const;
  int workers() const { return pool_->size(); }
  // Run f(w, model_w) on every worker at once (model_0 is the model, others its replicas) and
  // wait; for data-parallel inference (the Trainer's rollout). f must not change parameters.
  void for_each_worker(const std::function<void(int, ActorCritic&)>& f);

 private:
  ActorCritic model_;
  PPOConfig cfg_;
  torch::optim::Adam opt_;
  std::vector<torch::Tensor> params_;
  std::vector<ActorCritic> replicas_;  // workers 1.., parameters alias model_'s storage
  std::unique_ptr<WorkerPool> pool_;
};

// Adam's moments and step counts of `params` as <prefix><name>.{exp_avg,exp_avg_sq,step} and back
// (load replaces the state of those parameters; names and shapes already checked).
void save_adam(TensorDict& d, const torch::optim::Adam& opt, const torch::OrderedDict<std::string, torch::Tensor>& params,
               const std::string& prefix);
void load_adam(torch::optim::Adam& opt, const torch::OrderedDict<std::string, torch::Tensor>& params, const TensorDict& d,
               const std::string& prefix);

// 1 - Var[y - y_pred] / Var[y] (NaN if Var[y] == 0), computed in float64.
double explained_variance(const torch::Tensor& y_pred, const torch::Tensor& y);

}  // namespace otter::rl
