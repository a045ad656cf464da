// A batched environment interface that any trainer can drive without copies.
//
// N environments step in lock-step. The caller passes actions (N x act_dim, float, row-major) and
// reads the results from buffers the environment owns, which stay at the same addresses for the
// environment's lifetime (wrap them, e.g. with torch::from_blob, once).
//
// Autoreset: same-step. When env i's episode ends in step(), terminated[i] or truncated[i] is 1,
// final_obs row i holds the last observation of the ended episode, and obs row i already holds the
// first observation of env i's next episode. Rows of final_obs for envs that did not end are
// unspecified.
#pragma once

#include <cstdint>
#include <optional>
#include <stdexcept>
#include <string>
#include <vector>

namespace otter {

// Statistics of one finished episode, reported in the step it ended.
struct EpisodeStats {
  int env = 0;
  std::int64_t episode = 0;  // per-env episode counter (0-based)
  double ret = 0.0;          // undiscounted return
  int length = 0;            // control steps
  bool success = false;      // the task's goal was reached (what a trainer's success rate counts)
  std::uint8_t outcome = 0;  // how it ended, in the env's own codes (DockingEnv: otter::Outcome)
};

// Counters of bad input since the last reset().
struct InputCounters {
  std::int64_t nonfinite_actions = 0;  // NaN/inf action components replaced by 0
  std::int64_t clipped_actions = 0;    // components clipped into [-1, 1]
  std::int64_t diverged = 0;           // vessels whose state went non-finite
};

// A mirror symmetry of a task: a reflection S of the world onto itself (for the docking task, about
// the dock's axis) that maps every trajectory to a trajectory of the same probability and reward
// when observations and actions are mapped with it:
//   (S obs)[i] = obs_sign[i] * obs[obs_index[i]],   (S act)[j] = act_sign[j] * act[act_index[j]].
// S is an involution (S S = identity): index[index[i]] == i and sign[i] * sign[index[i]] == 1.
// A trainer may use it to make a policy equivariant, pi(S obs) = S pi(obs) (ppo.mirror).
struct Mirror {
  std::vector<int> obs_index;
  std::vector<float> obs_sign;  // +1 or -1
  std::vector<int> act_index;
  std::vector<float> act_sign;  // +1 or -1
};
// "" if `m` is a valid mirror of an env with these dimensions, else what is wrong with it.
std::string mirror_problem(const Mirror& m, int obs_dim, int act_dim);

class VecEnv {
 public:
  virtual ~VecEnv() = default;

  virtual int num_envs() const = 0;
  virtual int obs_dim() const = 0;
  virtual int act_dim() const = 0;

  // Start every env afresh. The same seed repeats everything that follows.
  virtual void reset(std::uint64_t seed) = 0;
  // Step all envs with actions (num_envs x act_dim, row-major). Throws std::invalid_argument if
  // `count` != num_envs * act_dim.
  virtual void step(const float* actions, std::size_t count) = 0;

  // Buffers written by reset()/step(), owned by the env, fixed addresses.
  virtual const float* obs() const = 0;          // num_envs x obs_dim
  virtual const float* final_obs() const = 0;    // num_envs x obs_dim (rows of ended episodes)
  virtual const float* reward() const = 0;       // num_envs
  virtual const std::uint8_t* terminated() const = 0;  // num_envs, 0/1
  virtual const std::uint8_t* truncated() const = 0;   // num_envs, 0/1
  // Episodes that ended in the last step(), in env order.
  virtual const std::vector<EpisodeStats>& finished() const = 0;

  // Privileged input of an asymmetric critic: the observation of the true state, in obs()'s layout
  // (num_envs x obs_dim), and of the episodes that ended in the last step (like final_obs()); both
  // nullptr until enable_true_obs(true), then written by reset() and step(). An env without one
  // throws std::invalid_argument from enable_true_obs(true).
  virtual void enable_true_obs(bool on) {
    if (on) throw std::invalid_argument("this environment has no observation of the true state (enable_true_obs)");
  }
  virtual const float* true_obs() const { return nullptr; }
  virtual const float* final_true_obs() const { return nullptr; }

  // The task's mirror symmetry (above), or nullopt when it has none; then *why_not (if given)
  // says why (for DockingEnv: which config key breaks the symmetry).
  virtual std::optional<Mirror> mirror(std::string* why_not = nullptr) const {
    if (why_not) *why_not = "this environment defines no mirror symmetry";
    return std::nullopt;
  }
};

}  // namespace otter
