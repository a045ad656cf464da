// The batched evaluation runner: every episode of a suite once, in one DockingEnv per seed,
// recording trajectories and metrics.
#pragma once

#include <cstdint>
#include <functional>
#include <vector>

#include "otter/config.hpp"
#include "otter/eval/metrics.hpp"
#include "otter/eval/policy.hpp"
#include "otter/eval/suite.hpp"
#include "otter/vec_env.hpp"

namespace otter::eval {

struct RunOptions {
  std::uint64_t seed = 1;        // env seed of episodes without their own
  int threads = 1;               // DockingEnv threads
  bool keep_trajectories = true; // keep every trajectory in RunResult
  // Called once per episode as it ends (in the order they end), e.g. to write its CSV.
  std::function<void(int episode, const Trajectory&, const EpisodeMetrics&)> on_episode;
};

struct RunResult {
  std::vector<EpisodeMetrics> episodes;      // input order
  std::vector<Trajectory> trajectories;      // input order (empty if !keep_trajectories)
  InputCounters counters;                    // summed over the envs used
  std::int64_t env_steps = 0;                // vessel-steps simulated (incl. finished envs)
  double wall_s = 0;
};

// Runs every episode of `suite` once with `policy` (batched, one DockingEnv per distinct seed).
RunResult run_suite(const TaskConfig& cfg, const Suite& suite, Policy& policy, const RunOptions& opt);

}  // namespace otter::eval
