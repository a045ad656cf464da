// The env snapshot capability lives in otter_core (DockingEnv implements it); see
// include/otter/env_snapshot.hpp.
#pragma once

#include <cstdint>

#include "otter/env_snapshot.hpp"
#include "otter/vec_env.hpp"
#include "otter_rl/checkpoint.hpp"

namespace otter::rl {
using otter::EnvSnapshot;

// Resume, for every learner: load the checkpoint's env snapshot (d["env.state"]) into env when
// the env can take one and the checkpoint has one, and return true (the run continues bit for
// bit); otherwise reset env with reset_seed and return false (fresh episodes).
inline bool restore_env(VecEnv& env, const TensorDict& d, std::uint64_t reset_seed) {
  const std::string state = tensor_to_bytes(d.at("env.state"));
  auto* snap = dynamic_cast<EnvSnapshot*>(&env);
  if (snap && !state.empty()) {
    snap->load_state(state);
    return true;
  }
  env.reset(reset_seed);
  return false;
}
}  // namespace otter::rl
