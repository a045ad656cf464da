// Evaluation policies: the batch Policy interface (LibTorch checkpoints adapt to it in
// train/include/otter_rl/eval_policy.hpp) and the scripted line-of-sight reference controller.
#pragma once

#include <cstdint>
#include <string>

#include "otter/config.hpp"
#include "otter/docking_task.hpp"

namespace otter::eval {

// A batch policy: raw observations (as the env gives them) -> actions in [-1, 1].
class Policy {
 public:
  virtual ~Policy() = default;
  virtual std::string name() const = 0;
  // obs: n x obs_dim (row-major), actions: n x 2. keys[k] (may be ignored) is a counter-based key
  // unique to row k's (episode, step), for policies that draw noise: use rng::Stream{keys[k]}.
  virtual void act(const float* obs, int n, float* actions, const std::uint64_t* keys) = 0;
  // Expected observation size (-1: any).
  virtual int obs_dim() const { return -1; }
};

// A scripted reference controller: two legs of line-of-sight guidance, first to an approach point
// 3.5 m up the line into the dock (the ground track of a 0.12 m/s final approach in the measured
// current, x2 observations only; pulled inside the area), then along that line (lookahead 1.5 m),
// heading kept within 40 deg of psi_d inside 3.5 m of the dock; surge/yaw feedback with a
// steady-thrust feed-forward.
// Desired surge 1.0 m/s far out, ramping to 0.12 m/s between e_d = 4.5 and 2.5 m. Decodes the
// scaled observation with the task's constants; deterministic.
class ScriptedPolicy final : public Policy {
 public:
  explicit ScriptedPolicy(const TaskConfig& cfg);
  std::string name() const override { return "scripted"; }
  void act(const float* obs, int n, float* actions, const std::uint64_t* keys) override;
  int obs_dim() const override { return obs_dim_; }

 private:
  task::TaskConstants tc_;
  int obs_dim_;
  double D11_, k_pos_, k_neg_, n_max_, n_min_;
};

}  // namespace otter::eval
