// A checkpoint's deterministic actor for the dependency-free otter_policy library (embedded/,
// docs/export.md): what otter_export writes.
//
// The exported policy holds, from the checkpoint: the actor's Linear layers (weights transposed to
// otter_policy's input-major layout, float32 as trained), the activation and hidden sizes
// (meta.*), the frozen observation normaliser (obs_rms.mean, obs_rms.var as float64, kNormEps,
// meta.obs_clip, meta.norm_obs) and the global step; from the checkpoint's stored task config
// (meta.config_toml): the observation constants of docs/docking-task.md §5 as task::TaskConstants
// derives them (control period, n_max, dock, desired heading, reciprocal scales, x1/x2) and the
// config's name; from the Otter model (otter-model.md §3): the propeller limits n_max, n_min the
// actions map to.
#pragma once

#include <cstdint>
#include <string>
#include <vector>

#include "otter_policy_writer.h"
#include "otter_rl/eval_policy.hpp"

namespace otter::rl {

// Throws CheckpointError (missing, corrupt or foreign file, as DeterministicPolicy::load, or a
// stored config whose observation does not match the network) or ConfigError (stored config).
otter_policy::PolicyData export_policy(const std::string& checkpoint_path);
// The same from a loaded policy; `source` is recorded as where it came from.
otter_policy::PolicyData export_policy(DeterministicPolicy& policy, const std::string& source);  // reads only

// Observations to compare an export with its checkpoint on, row-major n x obs_dim: mean + s z std
// per entry with the normaliser's statistics, z ~ N(0, 1) from `seed`, and s cycling through
// 0.5, 1, 3, 30 (the last far outside the normaliser's clip, 10 standard deviations).
std::vector<float> probe_observations(const DeterministicPolicy& policy, int n, std::uint64_t seed);

// The largest |a_exported - a_libtorch| over the n observations (row-major n x obs_dim).
double max_action_difference(DeterministicPolicy& reference, const otter_policy::Policy& exported,
                             const float* obs, int n);

}  // namespace otter::rl
