// What one training iteration reports, and its row of a run's metrics.csv.
#pragma once

#include <cstdint>
#include <string>

#include "otter_rl/ppo.hpp"

namespace otter::rl {

// One training iteration's report.
struct IterationMetrics {
  std::int64_t iteration = 0;    // iterations completed (1 after the first)
  std::int64_t global_step = 0;  // env steps so far (T * N per iteration)
  double wall_s = 0;             // training wall time [s], summed over resumed runs
  double sps = 0;                // env steps per second of this iteration (T * N / iteration_s)
  // Time of the phases [s]. iteration_s = rollout_s + gae_s + update_s; env_s (VecEnv::step) and
  // inference_s (policy and value forward passes, incl. truncation bootstrap) are parts of
  // rollout_s, whose remainder is bookkeeping (noise draw, reward scaling, normaliser, copies).
  double iteration_s = 0, rollout_s = 0, env_s = 0, inference_s = 0, gae_s = 0, update_s = 0;
  std::int64_t episodes = 0;     // episodes that finished during the rollout
  double mean_return = 0;        // their mean undiscounted, unscaled return (NaN if none)
  double success_rate = 0;       // fraction that succeeded (EpisodeStats::success) (NaN if none)
  double mean_length = 0;        // mean length [steps] (NaN if none)
  double action_std = 0;         // mean exp(log_std)
  UpdateStats update;
};

// CSV of IterationMetrics: a header line and one row per iteration (no trailing newline). NaN
// fields are empty.
std::string metrics_csv_header();
std::string metrics_csv_row(const IterationMetrics& m);

}  // namespace otter::rl
