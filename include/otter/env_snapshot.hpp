// Optional capability of a VecEnv: its whole dynamic state as bytes, so that a resumed training
// run continues bit-exactly. Trainers detect it with dynamic_cast.
#pragma once

#include <string>

namespace otter {

class EnvSnapshot {
 public:
  virtual ~EnvSnapshot() = default;
  // Everything step() depends on (states, episode counters, RNG keys, buffers), as bytes.
  virtual std::string save_state() const = 0;
  // Restore a save_state() of an env built with the same config and size. Throws
  // std::invalid_argument on a mismatch or a damaged snapshot, leaving the env unchanged.
  virtual void load_state(const std::string& bytes) = 0;
};

}  // namespace otter
