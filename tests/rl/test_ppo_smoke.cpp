// A small learning smoke test: PPO with the project's defaults (except batch size, gamma and the
// learning rate) must learn the 1-D point mass of toy_envs.hpp. Judged by a deterministic
// evaluation of the first episode of 256 fixed starts (not by the biased training-window returns).
#include <gtest/gtest.h>

#include <chrono>
#include <cmath>

#include "otter_rl/threads.hpp"
#include "otter_rl/trainer.hpp"
#include "rl/toy_envs.hpp"

using namespace otter;
using namespace otter::rl;

namespace {

// Mean return and success rate of the first episode of each env, actions = clip(mean, -1, 1).
std::pair<double, double> evaluate(Trainer& tr) {
  torch::NoGradGuard ng;
  toy::PointMass env(256);
  env.reset(12345);
  std::vector<double> ret(256, NAN);
  std::vector<int> docked(256, 0);
  std::vector<float> act(256);
  for (int t = 0; t < 100; ++t) {
    auto obs = torch::from_blob(const_cast<float*>(env.obs()), {256, 2});
    auto a = tr.model()->action_mean(tr.obs_normalizer().normalize(obs)).clamp(-1, 1).contiguous();
    std::copy(a.data_ptr<float>(), a.data_ptr<float>() + 256, act.begin());
    env.step(act.data(), act.size());
    for (const auto& e : env.finished())
      if (std::isnan(ret[e.env])) ret[e.env] = e.ret, docked[e.env] = e.success;
  }
  double s = 0, d = 0;
  for (int i = 0; i < 256; ++i) s += ret[i], d += docked[i];
  return {s / 256, d / 256};
}

}  // namespace

TEST(PpoSmoke, PointMassBeatsThreshold) {
  configure_threads(1);
  RunConfig cfg;
  cfg.train.seed = 7;
  cfg.ppo.steps_per_env = 32;
  cfg.ppo.gamma = 0.99;
  cfg.ppo.lr = 3e-3;
  cfg.train.total_steps = 300'000;
  cfg.train.threads = 1;  // one update worker: robust timing on a busy machine
  toy::PointMass env(128);
  Trainer tr(cfg, env);
  const auto [ret0, succ0] = evaluate(tr);
  const auto t0 = std::chrono::steady_clock::now();
  while (!tr.finished()) tr.iterate();
  const double secs = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
  const auto [ret1, succ1] = evaluate(tr);
  std::printf("deterministic eval: before %.2f (docked %.2f), after %.2f (docked %.2f); %ld steps in %.1f s\n",
              ret0, succ0, ret1, succ1, (long)tr.global_step(), secs);
  EXPECT_LT(ret0, -20.0);  // the initial policy is far from the threshold
  EXPECT_GT(ret1, -6.0);   // the learned one beats it
  EXPECT_GT(succ1, 0.95);
  EXPECT_LT(secs, 45.0);
}
