// DockingEnv's EnvSnapshot: save, continue, restore, continue again gives the same bits; another
// env or a damaged snapshot is refused and changes nothing.
#include <gtest/gtest.h>

#include <cstring>
#include <vector>

#include "otter/docking_env.hpp"
#include "otter/rng.hpp"

using namespace otter;

namespace {

std::vector<float> run(DockingEnv& env, int k0, int steps) {
  const int n = env.num_envs();
  std::vector<float> a(2 * n), rec;
  for (int k = k0; k < k0 + steps; ++k) {
    for (int i = 0; i < n; ++i) {
      const auto s = rng::Stream::make(5, i, 0, rng::kUser);
      a[2 * i] = static_cast<float>(s.uniform(2 * k, -1, 1));
      a[2 * i + 1] = static_cast<float>(s.uniform(2 * k + 1, -1, 1));
    }
    env.step(a.data(), a.size());
    rec.insert(rec.end(), env.obs(), env.obs() + n * env.obs_dim());
    rec.insert(rec.end(), env.reward(), env.reward() + n);
    for (const auto& e : env.finished()) rec.push_back(static_cast<float>(e.ret));
  }
  return rec;
}

bool same(const std::vector<float>& a, const std::vector<float>& b) {
  return a.size() == b.size() && std::memcmp(a.data(), b.data(), a.size() * sizeof(float)) == 0;
}

}  // namespace

TEST(DockingEnvSnapshot, RestoreContinuesBitExactly) {
  TaskConfig cfg;
  cfg.sim.max_steps = 60;  // episodes end and autoreset within the test
  DockingEnv env(cfg, 37, 4, 2);
  run(env, 0, 90);
  const std::string snap = env.save_state();
  const std::vector<float> after = run(env, 90, 80);
  env.load_state(snap);
  EXPECT_TRUE(same(after, run(env, 90, 80)));
  // A fresh env of the same config and size continues the same way.
  DockingEnv other(cfg, 37, 999, 1);
  other.load_state(snap);
  EXPECT_TRUE(same(after, run(other, 90, 80)));
  EXPECT_EQ(other.counters().clipped_actions, env.counters().clipped_actions);
}

TEST(DockingEnvSnapshot, RefusesAnotherEnvOrDamagedBytes) {
  TaskConfig cfg;
  DockingEnv env(cfg, 8, 1, 1);
  run(env, 0, 10);
  const std::string snap = env.save_state();
  DockingEnv bigger(cfg, 9, 1, 1);
  EXPECT_THROW(bigger.load_state(snap), std::invalid_argument);
  TaskConfig c2 = cfg;
  c2.reward.C_ed = 2.5;
  DockingEnv other_cfg(c2, 8, 1, 1);
  EXPECT_THROW(other_cfg.load_state(snap), std::invalid_argument);
  // Truncated or extended bytes: refused, and the env is unchanged.
  const std::string before = env.save_state();
  EXPECT_THROW(env.load_state(snap.substr(0, snap.size() / 2)), std::invalid_argument);
  EXPECT_THROW(env.load_state(snap + "x"), std::invalid_argument);
  EXPECT_THROW(env.load_state("garbage"), std::invalid_argument);
  EXPECT_EQ(before, env.save_state());
}
