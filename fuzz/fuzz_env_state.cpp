// DockingEnv::load_state (training resume): an env snapshot's bytes. Documented error:
// std::invalid_argument ("DockingEnv::load_state: ..."). Property: after a snapshot loads, steps
// give finite observations and rewards whatever the loaded numbers were (non-finite or extreme
// states end as diverged episodes and are reset).
#include <cmath>
#include <cstdint>
#include <stdexcept>
#include <string>
#include <vector>

#include "fuzz_util.hpp"
#include "otter/docking_env.hpp"

extern "C" int LLVMFuzzerTestOneInput(const std::uint8_t* data, std::size_t size) {
  constexpr int kEnvs = 4;
  static otter::DockingEnv env(otter::TaskConfig{}, kEnvs, /*seed=*/1, /*threads=*/1);
  try {
    env.load_state(std::string(reinterpret_cast<const char*>(data), size));
  } catch (const std::invalid_argument& e) {
    otter::fuzz::expect_clear(e);
    return 0;
  }
  const std::vector<float> actions(2 * kEnvs, 0.5f);
  for (int step = 0; step < 3; ++step) {
    env.step(actions.data(), actions.size());
    for (int i = 0; i < kEnvs * env.obs_dim(); ++i)
      if (!std::isfinite(env.obs()[i])) otter::fuzz::finding("non-finite observation after load_state");
    for (int k = 0; k < kEnvs; ++k)
      if (!std::isfinite(env.reward()[k])) otter::fuzz::finding("non-finite reward after load_state");
  }
  return 0;
}
