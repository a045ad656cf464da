// Truncation bootstrap on an infinite-horizon task cut by a time limit (toy::ConstantReward:
// reward 1 per step, truncated every `limit` steps, the time is not observable). The true value
// is 1 / (1 - gamma) everywhere. With the bootstrap from V(final_obs) GAE targets and the learned
// critic reach it; treating the time limit as terminal they are biased far below it.
#include <gtest/gtest.h>

#include <cmath>

#include "otter_rl/threads.hpp"
#include "otter_rl/trainer.hpp"
#include "rl/toy_envs.hpp"

using namespace otter;
using namespace otter::rl;

namespace {

constexpr double kGamma = 0.9;  // true value 10
constexpr int kLimit = 20;
// Without bootstrap, a state k steps before the limit has value (1 - gamma^k) / (1 - gamma); the
// average over k = 1..20 is about 6.05.
double no_bootstrap_mean() {
  double s = 0;
  for (int k = 1; k <= kLimit; ++k) s += (1 - std::pow(kGamma, k)) / (1 - kGamma);
  return s / kLimit;
}

RunConfig config(bool bootstrap) {
  RunConfig cfg;
  cfg.train.seed = 3;
  cfg.ppo.gamma = kGamma;
  cfg.ppo.steps_per_env = 32;
  cfg.ppo.norm_reward = false;  // keep the value in reward units
  cfg.ppo.anneal_lr = false;
  cfg.ppo.lr = 1e-2;
  cfg.ppo.bootstrap_truncated = bootstrap;
  cfg.train.threads = 1;  // tiny batches: one update worker is fastest
  return cfg;
}

double learned_value(bool bootstrap) {
  toy::ConstantReward env(64, kLimit);
  Trainer tr(config(bootstrap), env);
  for (int i = 0; i < 80; ++i) tr.iterate();
  // V_old of the last rollout, averaged over all states visited.
  return tr.buffer().values.narrow(0, 0, tr.buffer().T).mean().item<double>();
}

}  // namespace

TEST(Bootstrap, GaeTargetsWithExactValues) {
  // One rollout with V == 1/(1-gamma) everywhere: with the bootstrap every return target equals
  // the true value; without it they are the truncated sums.
  const int T = 64, N = 16;
  toy::ConstantReward env(N, kLimit);
  env.reset(1);
  RolloutBuffer b(T, N, 1, 1);
  const float v = static_cast<float>(1 / (1 - kGamma));
  b.values.fill_(v);
  std::vector<float> act(N, 0.f);
  for (int t = 0; t < T; ++t) {
    env.step(act.data(), act.size());
    std::memcpy(b.rewards[t].data_ptr<float>(), env.reward(), N * 4);
    std::memcpy(b.terminated[t].data_ptr<std::uint8_t>(), env.terminated(), N);
    std::memcpy(b.truncated[t].data_ptr<std::uint8_t>(), env.truncated(), N);
    b.final_values[t].fill_(v);  // V(final_obs)
  }
  ASSERT_GT(b.truncated.sum().item<int>(), 0);
  compute_gae(b, kGamma, 0.95, true);
  EXPECT_NEAR(b.returns.min().item<double>(), 10.0, 1e-4);
  EXPECT_NEAR(b.returns.max().item<double>(), 10.0, 1e-4);
  compute_gae(b, kGamma, 0.95, false);
  EXPECT_LT(b.returns.mean().item<double>(), 8.5);
  EXPECT_NEAR(b.returns.min().item<double>(), 1.0, 1e-4);  // the step right before the limit
}

TEST(Bootstrap, LearnedValueNearInfiniteHorizonValue) {
  configure_threads(1);
  const double with = learned_value(true), without = learned_value(false);
  std::printf("learned mean V: with bootstrap %.3f, without %.3f (true 10, no-bootstrap mean %.3f)\n", with,
              without, no_bootstrap_mean());
  EXPECT_NEAR(with, 10.0, 0.5);
  EXPECT_NEAR(without, no_bootstrap_mean(), 1.0);
  EXPECT_LT(without, 8.0);
}
