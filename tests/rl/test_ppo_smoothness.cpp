// ppo.smooth_coef, the temporal smoothness term of PPO's loss (CAPS): its reported value is the
// mean over the rollout of ||mean(s_t+1) - mean(s_t)||_2 with episode ends cut; alone in the loss it
// makes the policy's mean vary less from step to step; it never bridges an episode's end; and with
// smooth_coef = 0 it is not evaluated.
#include <gtest/gtest.h>

#include <cmath>

#include "otter_rl/policy.hpp"
#include "otter_rl/ppo.hpp"
#include "otter_rl/rollout.hpp"
#include "otter_rl/threads.hpp"

using namespace otter;
using namespace otter::rl;

namespace {

constexpr int kT = 16, kN = 64, kObs = 6, kAct = 2;

// A rollout of random observations that drift slowly along each env's time axis (as a vessel's
// do), with every other env's episode ending at t = 7.
RolloutBuffer make_buffer() {
  RolloutBuffer b(kT, kN, kObs, kAct);
  auto g = at::make_generator<at::CPUGeneratorImpl>(3);
  auto start = torch::randn({1, kN, kObs}, g);
  auto steps = 0.1 * torch::randn({kT + 1, kN, kObs}, g);
  b.obs.copy_(start + steps.cumsum(0));
  b.actions.copy_(torch::randn({kT, kN, kAct}, g).clamp(-1, 1));
  for (int i = 0; i < kN; i += 2) b.terminated[7][i] = 1;
  return b;
}

ActorCritic make_model(bool fused) {
  NetSpec spec;
  spec.obs_dim = kObs;
  spec.act_dim = kAct;
  spec.fused = fused;
  return ActorCritic(spec, 11);
}

// The rollout's log-probabilities, values and returns under `m`, with zero advantages: the
// surrogate and the value loss then have no gradient at the start, so only the smoothness term
// moves the actor.
void fill_from_model(RolloutBuffer& b, ActorCritic& m) {
  torch::NoGradGuard ng;
  auto o = b.obs.narrow(0, 0, kT).reshape({kT * kN, kObs});
  auto mean = m->action_mean(o);
  b.logprobs.copy_(gaussian_log_prob(b.actions.reshape({kT * kN, kAct}), mean, m->policy_log_std()).reshape({kT, kN}));
  auto v = m->value(b.obs.reshape({(kT + 1) * kN, kObs})).reshape({kT + 1, kN});
  b.values.copy_(v);
  b.returns.copy_(v.narrow(0, 0, kT));
  b.advantages.zero_();
}

// mean over t, env of ||mean(obs[t+1]) - mean(obs[t])|| where the episode goes on after step t.
double temporal_variation(ActorCritic& m, const RolloutBuffer& b) {
  torch::NoGradGuard ng;
  auto mean = m->action_mean(b.obs.reshape({(kT + 1) * kN, kObs})).reshape({kT + 1, kN, kAct});
  auto d = (mean.narrow(0, 1, kT) - mean.narrow(0, 0, kT)).square().sum(2).add(1e-8).sqrt();
  auto cont = b.terminated.logical_or(b.truncated).logical_not().to(torch::kFloat32);
  return (d * cont).sum().item<double>() / (kT * kN);
}

PPOConfig base_config() {
  PPOConfig c;
  c.epochs = 1;
  c.minibatches = 1;
  c.ent_coef = 0.0;
  c.max_grad_norm = 1e9;  // no clipping: the term's own gradient
  return c;
}

}  // namespace

TEST(PpoSmoothness, ReportsTheMeanStepToStepChangeOfTheMean) {
  configure_threads(1);
  for (bool fused : {false, true}) {
    SCOPED_TRACE(fused ? "fused" : "torch");
    RolloutBuffer b = make_buffer();
    ActorCritic m = make_model(fused);
    fill_from_model(b, m);
    const double want = temporal_variation(m, b);
    ASSERT_GT(want, 1e-4);  // the initial output layer is small (gain 0.01)
    PPOConfig c = base_config();
    c.smooth_coef = 0.5;
    PPOUpdater up(m, c, 1);
    auto gen = at::make_generator<at::CPUGeneratorImpl>(1);
    const UpdateStats s = up.update(b, 1e-3, gen);
    // One minibatch of the whole rollout: the term at the parameters before the step.
    EXPECT_NEAR(s.smooth_loss, want, 1e-5 * want);
  }
}

TEST(PpoSmoothness, AloneInTheLossItSmoothsThePolicy) {
  configure_threads(1);
  RolloutBuffer b = make_buffer();
  ActorCritic m = make_model(true);
  fill_from_model(b, m);
  const double before = temporal_variation(m, b);
  PPOConfig c = base_config();
  c.smooth_coef = 1.0;
  c.epochs = 4;
  c.minibatches = 4;
  PPOUpdater up(m, c, 2);
  auto gen = at::make_generator<at::CPUGeneratorImpl>(1);
  for (int k = 0; k < 10; ++k) up.update(b, 3e-3, gen);
  const double after = temporal_variation(m, b);
  EXPECT_LT(after, 0.5 * before) << "before " << before;
  // Without the term, the same updates leave the variation where it was (zero advantages, exact
  // value targets: nothing else moves the actor).
  RolloutBuffer b0 = make_buffer();
  ActorCritic m0 = make_model(true);
  fill_from_model(b0, m0);
  PPOUpdater up0(m0, base_config(), 2);
  auto gen0 = at::make_generator<at::CPUGeneratorImpl>(1);
  const UpdateStats s0 = up0.update(b0, 3e-3, gen0);
  EXPECT_EQ(s0.smooth_loss, 0.0);  // off: not evaluated
  EXPECT_NEAR(temporal_variation(m0, b0), before, 0.05 * before);
}

TEST(PpoSmoothness, NeverBridgesAnEpisodeEnd) {
  configure_threads(1);
  RolloutBuffer b = make_buffer();
  b.terminated.fill_(1);  // every step ends its episode: no pair of consecutive steps
  b.truncated.zero_();
  ActorCritic m = make_model(true);
  fill_from_model(b, m);
  std::vector<torch::Tensor> p0;
  for (const auto& p : m->parameters()) p0.push_back(p.detach().clone());
  PPOConfig c = base_config();
  c.smooth_coef = 10.0;
  PPOUpdater up(m, c, 1);
  auto gen = at::make_generator<at::CPUGeneratorImpl>(1);
  const UpdateStats s = up.update(b, 1e-3, gen);
  EXPECT_EQ(s.smooth_loss, 0.0);
  // Zero advantages, exact values, no term: the actor's gradient is zero and Adam does not move it.
  const auto ps = m->parameters();
  for (std::size_t i = 0; i < ps.size(); ++i) EXPECT_TRUE(torch::equal(ps[i], p0[i])) << "parameter " << i;
}
