// A random-policy rollout of the installed otter-dock package: 256 Otters in one DockingEnv,
// case 3 with measured current, uniform random propeller commands, 2000 control steps.
//
//   random_rollout [CONFIG.toml]     (default: the installed configs/case3_dvl.toml)
//
// Prints the episodes that ended, by outcome, and the mean return; exit status 0 when every
// observation and reward stayed finite.
#include <cmath>
#include <cstdio>
#include <map>
#include <random>
#include <string>
#include <vector>

#include "otter/config.hpp"
#include "otter/docking_env.hpp"

int main(int argc, char** argv) {
  const std::string path = argc > 1 ? argv[1] : std::string(OTTER_CONFIG_DIR) + "/case3_dvl.toml";
  try {
    const otter::TaskConfig cfg = otter::load_task_config(path);
    const int n = 256, steps = 2000;
    otter::DockingEnv env(cfg, n, /*seed=*/7, /*threads=*/1);
    env.reset(7);
    std::mt19937 gen(7);
    std::uniform_real_distribution<float> u(-1.f, 1.f);
    std::vector<float> actions(2 * n);
    std::map<std::string, int> outcomes;
    double ret = 0;
    int episodes = 0;
    bool finite = true;
    for (int k = 0; k < steps; ++k) {
      for (float& a : actions) a = u(gen);
      env.step(actions.data(), actions.size());
      for (int i = 0; i < n * env.obs_dim(); ++i) finite = finite && std::isfinite(env.obs()[i]);
      for (int i = 0; i < n; ++i) finite = finite && std::isfinite(env.reward()[i]);
      for (const otter::EpisodeStats& e : env.finished()) {
        ++outcomes[otter::to_string(otter::outcome_of(e))];
        ret += e.ret;
        ++episodes;
      }
    }
    std::printf("config %s: %d envs x %d steps, %d episodes ended, mean return %.1f\n", cfg.name.c_str(), n, steps,
                episodes, episodes ? ret / episodes : 0.0);
    for (const auto& [name, count] : outcomes) std::printf("  %-14s %d\n", name.c_str(), count);
    std::printf(finite ? "all observations and rewards finite\n" : "NON-FINITE output\n");
    return finite && episodes > 0 ? 0 : 1;
  } catch (const std::exception& e) {
    std::fprintf(stderr, "random_rollout: %s\n", e.what());
    return 1;
  }
}
