// Replay buffer of the off-policy learners: structure of arrays, preallocated once, one ring of
// `capacity` slots per env, all envs written in lock-step (slot = the same env step for every env).
//
// Shapes (time-major, so one env step is one contiguous row of each array; float32 unless noted):
//   obs (C, N, obs_dim)       raw observation before the step (as the env gave it)
//   next_obs (C, N, obs_dim)  raw observation after it: the env's obs(), or final_obs() where the
//                             episode ended in that step (same-step autoreset: obs() is already
//                             the next episode's first)
//   actions (C, N, act_dim)   the actions handed to the env, in [-1, 1]
//   rewards (C, N)            raw rewards
//   terminated, truncated (C, N) uint8
// add() copies the env's buffers into the row at the write head (no allocation).
//
// n-step targets (sample()): for slot s of env i, m = the number of steps up to and including the
// first that ended the episode, at most n and at most the steps written after s (the newest data
// cut the window short). G = sum_{k<m} gamma^k r_{s+k}; the bootstrap observation is next_obs of
// step s+m-1 and its discount gamma^m, or 0 if that step terminated: truncation bootstraps (from
// the final observation), termination does not.
#pragma once

#include <cstdint>
#include <string>

#include <torch/torch.h>

#include "otter_rl/checkpoint.hpp"

namespace otter::rl {

// Bytes that a buffer of capacity x num_envs transitions holds (the preallocated arrays).
std::int64_t replay_bytes(std::int64_t capacity, int num_envs, int obs_dim, int act_dim);
// Physical memory the system reports available now (MemAvailable of /proc/meminfo) [bytes], or -1.
std::int64_t available_memory_bytes();

// A sampled minibatch; rows in sample order.
struct ReplaySample {
  torch::Tensor obs;       // (B, obs_dim) raw
  torch::Tensor actions;   // (B, act_dim)
  torch::Tensor ret;       // (B) n-step discounted sum of raw rewards (times reward_scale)
  torch::Tensor discount;  // (B) gamma^m, or 0 if the window ended in a termination
  torch::Tensor next_obs;  // (B, obs_dim) raw bootstrap observation
};

class ReplayBuffer {
 public:
  // capacity >= 1 slots per env. Throws std::invalid_argument on non-positive sizes.
  ReplayBuffer(std::int64_t capacity, int num_envs, int obs_dim, int act_dim);

  // One env step of all N envs: obs before it, the actions taken, and the env's buffers after it
  // (reward, terminated, truncated, obs, final_obs: N, N, N, N x obs_dim, N x obs_dim).
  void add(const float* obs, const float* actions, const float* reward, const std::uint8_t* terminated,
           const std::uint8_t* truncated, const float* next_obs, const float* final_obs);

  // n-step targets of the transitions (slot age, env) given by flat indices idx[b] in
  // [0, size() * num_envs): age = idx / N (0 = newest), env = idx % N. Writes into `out`
  // (preallocated by make_sample, or allocated here if its tensors are undefined).
  void sample(const std::int64_t* idx, std::int64_t B, int n_step, double gamma, double reward_scale,
              ReplaySample& out) const;

  std::int64_t capacity() const { return C_; }
  std::int64_t size() const { return size_; }      // filled slots per env
  std::int64_t transitions() const { return size_ * N_; }
  std::int64_t head() const { return pos_; }       // next slot to write
  int num_envs() const { return N_; }
  // The slot of age `age` (0 = the newest).
  std::int64_t slot(std::int64_t age) const { return ((pos_ - 1 - age) % C_ + C_) % C_; }

  torch::Tensor obs, next_obs, actions, rewards, terminated, truncated;

  // The filled part, oldest first, as replay.* tensors (resume continues bit-exactly), and back.
  void save(TensorDict& d) const;
  void load(const TensorDict& d, const std::string& source);

 private:
  std::int64_t C_;
  int N_, D_, A_;
  std::int64_t pos_ = 0, size_ = 0;
};

}  // namespace otter::rl
