// ppo.smooth_coef and ppo.smooth_spatial_coef, the smoothness terms of PPO's loss (CAPS). The
// temporal one's reported value is the mean over the rollout of ||mean(s_t+1) - mean(s_t)||_2 with
// episode ends cut; alone in the loss it makes the policy's mean vary less from step to step; it
// never bridges an episode's end. The spatial one's is the mean of ||mean(s + sigma z) - mean(s)||
// for the perturbations the update draws; alone in the loss it makes the policy less sensitive to
// them. Either is not evaluated at 0.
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

// sensitivity(m, obs, sigma, z): mean over rows of ||mean(obs + sigma z) - mean(obs)||.
namespace {
double sensitivity(ActorCritic& m, const torch::Tensor& o, const torch::Tensor& pert) {
  torch::NoGradGuard ng;
  return (m->action_mean(o + pert) - m->action_mean(o)).square().sum(1).add(1e-8).sqrt().mean().item<double>();
}
}  // namespace

TEST(PpoSmoothness, SpatialTermIsTheSensitivityToTheDrawnPerturbations) {
  configure_threads(1);
  RolloutBuffer b = make_buffer();
  ActorCritic m = make_model(true);
  fill_from_model(b, m);
  PPOConfig c = base_config();
  c.smooth_spatial_coef = 0.5;
  c.smooth_spatial_sigma = 0.3;
  // The update's draws, in its order: the epoch's permutation, then the minibatch's perturbations.
  auto g2 = at::make_generator<at::CPUGeneratorImpl>(1);
  auto perm = torch::randperm(kT * kN, g2, torch::TensorOptions().dtype(torch::kInt64));
  auto pert = torch::randn({kT * kN, kObs}, g2) * c.smooth_spatial_sigma;
  auto o = b.obs.narrow(0, 0, kT).reshape({kT * kN, kObs}).index_select(0, perm);
  const double want = sensitivity(m, o, pert);
  ASSERT_GT(want, 1e-4);
  PPOUpdater up(m, c, 1);
  auto gen = at::make_generator<at::CPUGeneratorImpl>(1);
  const UpdateStats s = up.update(b, 1e-3, gen);
  EXPECT_NEAR(s.smooth_spatial_loss, want, 1e-5 * want);
  EXPECT_EQ(s.smooth_loss, 0.0);  // the temporal term is off
}

TEST(PpoSmoothness, SpatialTermAloneMakesThePolicyLessSensitive) {
  configure_threads(1);
  RolloutBuffer b = make_buffer();
  ActorCritic m = make_model(true);
  fill_from_model(b, m);
  auto g = at::make_generator<at::CPUGeneratorImpl>(9);
  auto o = b.obs.narrow(0, 0, kT).reshape({kT * kN, kObs});
  auto pert = torch::randn({kT * kN, kObs}, g) * 0.3;  // fresh perturbations, not the update's
  const double before = sensitivity(m, o, pert);
  PPOConfig c = base_config();
  c.smooth_spatial_coef = 1.0;
  c.smooth_spatial_sigma = 0.3;
  c.epochs = 4;
  c.minibatches = 4;
  PPOUpdater up(m, c, 2);
  auto gen = at::make_generator<at::CPUGeneratorImpl>(1);
  UpdateStats s;
  for (int k = 0; k < 10; ++k) s = up.update(b, 3e-3, gen);
  EXPECT_GT(s.smooth_spatial_loss, 0.0);
  EXPECT_LT(sensitivity(m, o, pert), 0.5 * before) << "before " << before;
}
