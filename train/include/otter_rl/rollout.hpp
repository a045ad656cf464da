// Time-major rollout storage (T steps x N envs) and GAE (Schulman et al. 2016; Huang et al. 2022
// detail 1.5) with the truncation bootstrap of Pardo et al. 2018: an episode that ended by a time
// limit (truncated) continues with gamma * V(final_obs); one that terminated continues with 0.
// All tensors are preallocated once, contiguous, float32 unless noted; row [t] of each is the
// batch of all N envs at step t, so slices [t] are written in place during the rollout.
#pragma once

#include <torch/torch.h>

namespace otter::rl {

struct RolloutBuffer {
  RolloutBuffer(int steps, int num_envs, int obs_dim, int act_dim);

  int T, N, obs_dim, act_dim;
  torch::Tensor obs;           // (T+1, N, obs_dim) normalised; obs[T] is the obs after the last step
  torch::Tensor noise;         // (T, N, act_dim) standard normal draws of this iteration
  torch::Tensor actions;       // (T, N, act_dim) sampled (unclipped) actions: mean + std * noise
  torch::Tensor env_actions;   // (N, act_dim) actions[t] clipped to [-1, 1], handed to the env
  torch::Tensor logprobs;      // (T, N) log pi_old(a | s)
  torch::Tensor values;        // (T+1, N) V_old(obs[t]); values[T] bootstraps the last step
  torch::Tensor rewards;       // (T, N) scaled rewards
  torch::Tensor terminated;    // (T, N) uint8: episode ended in step t by a terminal state
  torch::Tensor truncated;     // (T, N) uint8: episode ended in step t by a time limit
  torch::Tensor final_values;  // (T, N) V_old(final_obs) where truncated[t], else 0
  torch::Tensor advantages;    // (T, N) written by compute_gae
  torch::Tensor returns;       // (T, N) advantages + values[0:T]
  // ppo.asymmetric_critic: the value network's input, (T+1, N, obs_dim) normalised observations of
  // the true state; undefined otherwise (the value network then reads obs).
  torch::Tensor critic_obs;
  const torch::Tensor& value_input() const { return critic_obs.defined() ? critic_obs : obs; }
};

// GAE over a time-major batch. Inputs are contiguous CPU tensors of the shapes above:
// rewards, values (T+1, N), terminated, truncated (uint8), final_values. Writes advantages and
// returns (T, N). With bootstrap_truncated == false, truncation is treated like termination.
//   delta_t = r_t + gamma * next_t - V(s_t), next_t = V(s_{t+1}) if the episode goes on,
//             V(final_obs_t) if truncated (and bootstrapping), 0 if terminated;
//   A_t = delta_t + gamma * lambda * (episode goes on) * A_{t+1}.
void compute_gae(const torch::Tensor& rewards, const torch::Tensor& values, const torch::Tensor& terminated,
                 const torch::Tensor& truncated, const torch::Tensor& final_values, double gamma, double lambda,
                 bool bootstrap_truncated, torch::Tensor& advantages, torch::Tensor& returns);

// Convenience: compute_gae on a buffer's own tensors.
void compute_gae(RolloutBuffer& buf, double gamma, double lambda, bool bootstrap_truncated);

}  // namespace otter::rl
