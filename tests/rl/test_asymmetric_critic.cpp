// ppo.asymmetric_critic: the value network is trained on, and evaluated at, the observation of the
// true state (RolloutBuffer::critic_obs, from VecEnv::true_obs), the policy on the observation as
// before; an env without a true-state observation is refused with the key's name.
#include <gtest/gtest.h>

#include <string>

#include "otter/docking_env.hpp"
#include "otter_rl/policy.hpp"
#include "otter_rl/ppo.hpp"
#include "otter_rl/rollout.hpp"
#include "otter_rl/threads.hpp"
#include "otter_rl/trainer.hpp"
#include "rl/toy_envs.hpp"

using namespace otter;
using namespace otter::rl;

namespace {

constexpr int kT = 8, kN = 64, kObs = 6, kAct = 2;

ActorCritic small_model() {
  NetSpec spec;
  spec.obs_dim = kObs;
  spec.act_dim = kAct;
  return ActorCritic(spec, 21);
}

void expect_same_params(ActorCritic& a, ActorCritic& b) {
  auto pa = a->named_parameters(), pb = b->named_parameters();
  ASSERT_EQ(pa.size(), pb.size());
  for (std::size_t i = 0; i < pa.size(); ++i) EXPECT_TRUE(torch::equal(pa[i].value(), pb[i].value())) << pa[i].key();
}

}  // namespace

// With zero advantages only the value loss has a gradient. An update on (obs = Y, critic_obs = X)
// must then equal, bit for bit, an update on (obs = X) without critic_obs, and differ from one on
// (obs = Y): the value loss reads critic_obs.
TEST(AsymmetricCritic, TheValueLossReadsTheCriticObservation) {
  configure_threads(1);
  auto g = at::make_generator<at::CPUGeneratorImpl>(4);
  const auto X = torch::randn({kT + 1, kN, kObs}, g), Y = torch::randn({kT + 1, kN, kObs}, g);
  const auto ret = torch::randn({kT, kN}, g);
  auto fill = [&](RolloutBuffer& b, const torch::Tensor& obs) {
    b.obs.copy_(obs);
    b.actions.zero_();
    b.returns.copy_(ret);
    b.advantages.zero_();
  };
  PPOConfig cfg;
  cfg.epochs = 2;
  cfg.minibatches = 2;
  auto update = [&](RolloutBuffer& b) {
    ActorCritic m = small_model();
    {
      torch::NoGradGuard ng;
      auto flat = b.obs.narrow(0, 0, kT).reshape({kT * kN, kObs});
      b.logprobs.copy_(gaussian_log_prob(b.actions.reshape({kT * kN, kAct}), m->action_mean(flat), m->policy_log_std())
                           .reshape({kT, kN}));
      b.values.copy_(m->value(b.value_input().reshape({(kT + 1) * kN, kObs})).reshape({kT + 1, kN}));
    }
    PPOUpdater u(m, cfg, 1);
    auto gen = at::make_generator<at::CPUGeneratorImpl>(9);
    u.update(b, 1e-2, gen);
    return m;
  };
  RolloutBuffer asym(kT, kN, kObs, kAct), onx(kT, kN, kObs, kAct), ony(kT, kN, kObs, kAct);
  fill(asym, Y);
  asym.critic_obs = X.clone();
  fill(onx, X);
  fill(ony, Y);
  ActorCritic ma = update(asym), mx = update(onx), my = update(ony);
  expect_same_params(ma, mx);
  EXPECT_FALSE(torch::equal(ma->critic->parameters()[0], my->critic->parameters()[0]));
}

// The trainer's rollout: values from the true-state observation, actions from the noisy one.
TEST(AsymmetricCritic, TheTrainerFeedsTheValueNetworkTheTrueState) {
  configure_threads(1);
  RunConfig cfg;
  cfg.train.seed = 2;
  cfg.train.threads = 1;
  cfg.ppo.steps_per_env = 16;
  cfg.ppo.lr = 1e-12;  // the update leaves the model (nearly) as it was at the rollout
  cfg.ppo.asymmetric_critic = true;
  cfg.task.faults.enabled = true;
  cfg.task.obs.valid_flags = true;
  DockingEnv env(cfg.task, 64, 0, 1);
  Trainer tr(cfg, env);
  tr.iterate();
  const RolloutBuffer& b = tr.buffer();
  ASSERT_TRUE(b.critic_obs.defined());
  ASSERT_EQ(b.critic_obs.sizes(), b.obs.sizes());
  torch::NoGradGuard ng;
  auto flat = [&](const torch::Tensor& o) { return o.reshape({-1, b.obs_dim}); };
  auto v_true = tr.model()->value(flat(b.critic_obs)).reshape({b.T + 1, b.N});
  auto v_obs = tr.model()->value(flat(b.obs)).reshape({b.T + 1, b.N});
  EXPECT_LT((v_true - b.values).abs().max().item<double>(), 1e-5);
  EXPECT_GT((v_obs - b.values).abs().max().item<double>(), 1e-3);
  EXPECT_FALSE(torch::equal(b.critic_obs, b.obs));
}

TEST(AsymmetricCritic, AnEnvWithoutTheTrueStateIsRefused) {
  configure_threads(1);
  RunConfig cfg;
  cfg.ppo.asymmetric_critic = true;
  toy::PointMass env(16);
  try {
    Trainer tr(cfg, env);
    FAIL() << "no error";
  } catch (const std::invalid_argument& e) {
    EXPECT_NE(std::string(e.what()).find("ppo.asymmetric_critic"), std::string::npos) << e.what();
  }
}
