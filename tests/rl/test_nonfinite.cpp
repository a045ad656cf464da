// A non-finite reward/observation or loss/gradient stops training with a clear NonFiniteError
// (and otter_train then keeps the last good checkpoint instead of writing a poisoned one).
#include <gtest/gtest.h>

#include <limits>

#include "otter_rl/threads.hpp"
#include "otter_rl/trainer.hpp"
#include "rl/toy_envs.hpp"

using namespace otter;
using namespace otter::rl;

namespace {

// PointMass whose reward turns NaN from step `bad_from` on.
class PoisonedPointMass final : public VecEnv {
 public:
  PoisonedPointMass(int n, int bad_from) : env_(n), bad_from_(bad_from), rew_(n) {}
  int num_envs() const override { return env_.num_envs(); }
  int obs_dim() const override { return env_.obs_dim(); }
  int act_dim() const override { return env_.act_dim(); }
  void reset(std::uint64_t seed) override { env_.reset(seed); }
  void step(const float* a, std::size_t c) override {
    env_.step(a, c);
    std::copy(env_.reward(), env_.reward() + num_envs(), rew_.begin());
    if (++steps_ >= bad_from_) rew_[0] = std::numeric_limits<float>::quiet_NaN();
  }
  const float* obs() const override { return env_.obs(); }
  const float* final_obs() const override { return env_.final_obs(); }
  const float* reward() const override { return rew_.data(); }
  const std::uint8_t* terminated() const override { return env_.terminated(); }
  const std::uint8_t* truncated() const override { return env_.truncated(); }
  const std::vector<EpisodeStats>& finished() const override { return env_.finished(); }

 private:
  toy::PointMass env_;
  int bad_from_, steps_ = 0;
  std::vector<float> rew_;
};

RunConfig small() {
  RunConfig cfg;
  cfg.ppo.steps_per_env = 16;
  cfg.train.threads = 1;
  return cfg;
}

std::string nonfinite_message(Trainer& tr, int max_iters) {
  try {
    for (int i = 0; i < max_iters; ++i) tr.iterate();
  } catch (const NonFiniteError& e) {
    return e.what();
  }
  return "<no NonFiniteError>";
}

}  // namespace

TEST(NonFinite, NanRewardStopsTheRolloutWithAClearMessage) {
  configure_threads(1);
  for (bool scale : {true, false}) {
    PoisonedPointMass env(32, 20);  // poisoned during iteration 2
    RunConfig cfg = small();
    cfg.ppo.norm_reward = scale;
    Trainer tr(cfg, env);
    const auto msg = nonfinite_message(tr, 3);
    EXPECT_NE(msg.find("non-finite reward, observation or value"), std::string::npos) << msg;
    EXPECT_EQ(tr.iteration(), 1);  // the first iteration completed, the poisoned one did not
  }
}

TEST(NonFinite, DivergingUpdateStopsBeforeTheOptimiserStep) {
  configure_threads(1);
  toy::PointMass env(32);
  RunConfig cfg = small();
  cfg.ppo.lr = 1e30;  // Adam moves every parameter by ~lr per step: overflow follows at once
  cfg.ppo.max_grad_norm = 1e30;
  Trainer tr(cfg, env);
  const auto msg = nonfinite_message(tr, 3);
  EXPECT_NE(msg.find("PPO update: non-finite"), std::string::npos) << msg;
  EXPECT_NE(msg.find("epoch"), std::string::npos) << msg;
}
