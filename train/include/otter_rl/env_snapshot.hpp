// The env snapshot capability lives in otter_core (DockingEnv implements it); see
// include/otter/env_snapshot.hpp.
#pragma once

#include "otter/env_snapshot.hpp"

namespace otter::rl {
using otter::EnvSnapshot;
}  // namespace otter::rl
