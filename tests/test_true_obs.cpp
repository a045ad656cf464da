// DockingEnv::true_obs (the asymmetric critic's input, VecEnv::true_obs): off (nullptr) by default;
// once enabled it is, bit for bit, the observation an env with no sensor noise, no faults and no
// navigation filter gives of the same episodes (final rows of ended episodes included); enabling it
// changes nothing else; it does not depend on the thread count and follows load_state().
#include <gtest/gtest.h>

#include <cstring>
#include <random>
#include <string>
#include <vector>

#include "otter/docking_env.hpp"

using namespace otter;

namespace {

// Every measurement-side feature on: noise, faults (default kinds and rates), the navigation filter
// and dead reckoning, validity flags, shaft speeds, a varying current, a randomised model, lag.
TaskConfig noisy() {
  TaskConfig c;
  c.sim.max_steps = 120;  // short episodes: many truncations (final rows) in a short test
  c.sim.propeller = PropellerModel::lag;
  c.faults.enabled = true;
  c.obs.valid_flags = true;
  c.obs.shaft_speeds = true;
  c.obs.dead_reckoning = true;
  c.obs.nav_filter_tau_s = 0.5;
  c.obs.nav_gate_m = 1.0;
  c.current.model = CurrentModel::gauss_markov;
  c.randomize.enabled = true;
  return c;
}

// The same world and episodes, measured exactly.
TaskConfig clean() {
  TaskConfig c = noisy();
  c.sensors.enabled = false;
  c.faults.enabled = false;
  c.obs.dead_reckoning = false;
  c.obs.nav_filter_tau_s = 0.0;
  c.obs.nav_gate_m = 0.0;
  return c;
}

constexpr int kN = 100;  // not a multiple of the block: padded lanes too

std::vector<float> actions(std::mt19937& g) {
  std::uniform_real_distribution<float> u(-1.f, 1.f);
  std::vector<float> a(2 * kN);
  for (auto& x : a) x = u(g);
  return a;
}

bool same_rows(const float* a, const float* b, int rows, int dim) {
  return std::memcmp(a, b, sizeof(float) * static_cast<std::size_t>(rows) * dim) == 0;
}

}  // namespace

TEST(TrueObs, OffByDefault) {
  DockingEnv env(noisy(), 8, 1, 1);
  EXPECT_EQ(env.true_obs(), nullptr);
  EXPECT_EQ(env.final_true_obs(), nullptr);
  env.enable_true_obs(true);
  EXPECT_NE(env.true_obs(), nullptr);
  env.enable_true_obs(false);
  EXPECT_EQ(env.true_obs(), nullptr);
}

TEST(TrueObs, IsTheObservationOfAnExactlyMeasuredEnv) {
  DockingEnv a(noisy(), kN, 3, 1), b(clean(), kN, 3, 1);
  ASSERT_EQ(a.obs_dim(), b.obs_dim());
  const int D = a.obs_dim();
  a.enable_true_obs(true);
  a.reset(3);
  b.reset(3);
  ASSERT_TRUE(same_rows(a.true_obs(), b.obs(), kN, D));
  std::mt19937 g(5);
  int ended = 0, differs = 0;
  for (int t = 0; t < 400; ++t) {
    const auto act = actions(g);
    a.step(act.data(), act.size());
    b.step(act.data(), act.size());
    ASSERT_TRUE(same_rows(a.true_obs(), b.obs(), kN, D)) << "step " << t;
    ASSERT_EQ(a.finished().size(), b.finished().size()) << "step " << t;
    for (const auto& e : a.finished()) {
      const std::size_t o = static_cast<std::size_t>(e.env) * D;
      ASSERT_TRUE(same_rows(a.final_true_obs() + o, b.final_obs() + o, 1, D)) << "env " << e.env << ", step " << t;
      ++ended;
    }
    differs += !same_rows(a.obs(), a.true_obs(), kN, D);
  }
  EXPECT_GT(ended, kN);       // every env ended at least once (120-step limit)
  EXPECT_EQ(differs, 400);    // what the policy observes is not the true state
}

TEST(TrueObs, EnablingItChangesNothingElse) {
  DockingEnv a(noisy(), kN, 7, 1), c(noisy(), kN, 7, 1);
  a.enable_true_obs(true);
  a.reset(7);
  c.reset(7);
  const int D = a.obs_dim();
  std::mt19937 g(8);
  for (int t = 0; t < 300; ++t) {
    const auto act = actions(g);
    a.step(act.data(), act.size());
    c.step(act.data(), act.size());
    ASSERT_TRUE(same_rows(a.obs(), c.obs(), kN, D)) << "step " << t;
    ASSERT_EQ(0, std::memcmp(a.reward(), c.reward(), sizeof(float) * kN)) << "step " << t;
    ASSERT_EQ(0, std::memcmp(a.terminated(), c.terminated(), kN)) << "step " << t;
    ASSERT_EQ(0, std::memcmp(a.truncated(), c.truncated(), kN)) << "step " << t;
  }
  EXPECT_EQ(a.save_state(), c.save_state());  // the snapshot does not carry it
}

TEST(TrueObs, DoesNotDependOnThreadsAndFollowsLoadState) {
  DockingEnv one(noisy(), 512, 11, 1), two(noisy(), 512, 11, 2);
  for (auto* e : {&one, &two}) {
    e->enable_true_obs(true);
    e->reset(11);
  }
  const int D = one.obs_dim();
  std::mt19937 g(12);
  std::vector<std::vector<float>> acts;
  std::string snap;
  std::vector<float> at_snap;
  for (int t = 0; t < 200; ++t) {
    std::uniform_real_distribution<float> u(-1.f, 1.f);
    std::vector<float> act(2 * 512);
    for (auto& x : act) x = u(g);
    one.step(act.data(), act.size());
    two.step(act.data(), act.size());
    ASSERT_TRUE(same_rows(one.true_obs(), two.true_obs(), 512, D)) << "step " << t;
    if (t == 99) {
      snap = one.save_state();
      at_snap.assign(one.true_obs(), one.true_obs() + 512 * D);
    }
  }
  ASSERT_FALSE(same_rows(one.true_obs(), at_snap.data(), 512, D));
  one.load_state(snap);
  EXPECT_TRUE(same_rows(one.true_obs(), at_snap.data(), 512, D));
}
