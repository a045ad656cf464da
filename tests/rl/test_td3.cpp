// DDPG/TD3 (offpolicy.hpp): soft target updates, the clipped double-Q target, one critic update
// against a hand computation, determinism, resume equality, the checkpoint as an evaluation
// policy, and the CLI (otter_train --algo td3, otter_eval on its checkpoint, bad input).
#include <gtest/gtest.h>

#include <ATen/CPUGeneratorImpl.h>

#include <filesystem>

#include "otter/rng.hpp"
#include "otter_rl/eval_policy.hpp"
#include "otter_rl/export_policy.hpp"
#include "otter_rl/offpolicy.hpp"
#include "otter_rl/threads.hpp"
#include "otter_rl/trainer.hpp"
#include "test_util.hpp"
#include "toy_envs.hpp"

using namespace otter;
using namespace otter::rl;
namespace fs = std::filesystem;

namespace {

// A tiny TD3 (or DDPG) run on the point mass: 16 envs, updates from the second iteration on.
RunConfig small(const std::string& algo, int threads = 1) {
  RunConfig c;
  c.train.algo = algo;
  c.train.threads = threads;
  c.train.seed = 7;
  c.train.total_steps = 1'000'000;
  OffPolicyConfig& p = algo == "ddpg" ? c.ddpg : c.td3;
  p.actor_hidden = {16, 16};
  p.critic_hidden = {16, 16};
  p.batch_size = 32;
  p.buffer_size = 16 * 64;
  p.steps_per_iter = 8;
  p.learning_starts = 16 * 8;
  p.updates_per_step = 1;
  return c;
}

std::vector<torch::Tensor> params(OffPolicyNets& n) {
  std::vector<torch::Tensor> v;
  for (auto& p : n->parameters()) v.push_back(p.detach().clone());
  return v;
}

bool same_params(const std::vector<torch::Tensor>& a, const std::vector<torch::Tensor>& b) {
  if (a.size() != b.size()) return false;
  for (std::size_t i = 0; i < a.size(); ++i)
    if (!torch::equal(a[i], b[i])) return false;
  return true;
}

}  // namespace

TEST(Td3, SoftUpdateMovesEveryTargetParameterByTau) {
  OffPolicyConfig p;
  p.actor_hidden = p.critic_hidden = {4};
  OffPolicyNets a(p, 3, 2, true, 1), b(p, 3, 2, true, 2);
  auto ta = params(a), sb = params(b);
  soft_update(*a, *b, 0.25);
  auto pa = a->parameters();
  ASSERT_EQ(pa.size(), ta.size());
  for (std::size_t i = 0; i < pa.size(); ++i)
    EXPECT_TRUE(torch::allclose(pa[i], 0.75 * ta[i] + 0.25 * sb[i], 1e-6, 1e-7)) << i;
  soft_update(*a, *b, 1.0);
  EXPECT_TRUE(same_params(params(a), sb));
}

TEST(Td3, ClippedDoubleQTargetTakesTheSmallerCriticAndStopsAtTermination) {
  auto ret = torch::tensor({1.0f, 2.0f, -1.0f}), disc = torch::tensor({0.5f, 0.0f, 0.25f});
  auto q1 = torch::tensor({3.0f, -1.0f, 8.0f}), q2 = torch::tensor({2.0f, 5.0f, 4.0f});
  auto y = td_target(ret, disc, q1, q2);
  EXPECT_FLOAT_EQ(y[0].item<float>(), 1.0f + 0.5f * 2.0f);
  EXPECT_FLOAT_EQ(y[1].item<float>(), 2.0f);  // terminated: discount 0
  EXPECT_FLOAT_EQ(y[2].item<float>(), -1.0f + 0.25f * 4.0f);
  auto y1 = td_target(ret, disc, q1, torch::Tensor());  // DDPG: one critic
  EXPECT_FLOAT_EQ(y1[0].item<float>(), 1.0f + 0.5f * 3.0f);
  EXPECT_FLOAT_EQ(y1[2].item<float>(), -1.0f + 0.25f * 8.0f);
}

// One critic update's loss, recomputed by hand from the same draws: batch indices, smoothing
// noise, n-step targets, min of the target critics, squared errors of both critics.
TEST(Td3, CriticLossMatchesAHandComputation) {
  configure_threads(1);
  RunConfig c = small("td3");
  c.td3.learning_starts = 1'000'000;  // fill only
  toy::PointMass env(16);
  OffPolicyTrainer tr(c, env);
  for (int i = 0; i < 3; ++i) tr.iterate();
  const OffPolicyConfig& p = c.td3;
  const std::int64_t B = p.batch_size;
  torch::Tensor expected;
  {
    torch::NoGradGuard ng;
    auto gen = at::make_generator<at::CPUGeneratorImpl>(99);
    auto idx = torch::randint(tr.replay().transitions(), {B}, gen, torch::TensorOptions().dtype(torch::kInt64));
    ReplaySample s;
    tr.replay().sample(idx.data_ptr<std::int64_t>(), B, p.n_step, tr.gamma(), p.reward_scale, s);
    auto noise = (torch::randn({B, 1}, gen) * p.policy_noise).clamp(-p.noise_clip, p.noise_clip);
    auto o = tr.obs_normalizer().normalize(s.obs), nx = tr.obs_normalizer().normalize(s.next_obs);
    auto a2 = (tr.target()->act(nx) + noise).clamp(-1, 1);
    auto y = s.ret + s.discount * torch::min(tr.target()->q1(nx, a2), tr.target()->q2(nx, a2));
    expected = (tr.nets()->q1(o, s.actions) - y).square().mean() + (tr.nets()->q2(o, s.actions) - y).square().mean();
  }
  auto gen = at::make_generator<at::CPUGeneratorImpl>(99);
  const auto before = params(tr.nets());
  const double loss = tr.update(gen);
  EXPECT_NEAR(loss, expected.item<double>(), 1e-5 * std::max(1.0, std::fabs(loss)));
  EXPECT_FALSE(same_params(params(tr.nets()), before));  // the critics stepped
  EXPECT_EQ(tr.gradient_updates(), 1);
}

TEST(Td3, TheSameSeedAndWorkerCountGiveTheSameRunBitForBit) {
  configure_threads(2);
  for (const char* algo : {"td3", "ddpg"}) {
    std::vector<std::vector<torch::Tensor>> runs;
    std::vector<double> losses;
    for (int r = 0; r < 2; ++r) {
      toy::PointMass env(16);
      OffPolicyTrainer tr(small(algo, 2), env);
      IterationMetrics m;
      for (int i = 0; i < 4; ++i) m = tr.iterate();
      EXPECT_GT(tr.gradient_updates(), 0);
      runs.push_back(params(tr.nets()));
      losses.push_back(m.update.v_loss);
    }
    EXPECT_TRUE(same_params(runs[0], runs[1])) << algo;
    EXPECT_EQ(losses[0], losses[1]) << algo;
  }
}

TEST(Td3, AResumedRunContinuesExactly) {
  configure_threads(1);
  for (const char* algo : {"td3", "ddpg"}) {
    RunConfig c = small(algo);
    if (std::string(algo) == "ddpg") c.ddpg.noise = "param";
    toy::PointMass env_a(16);
    OffPolicyTrainer a(c, env_a);
    for (int i = 0; i < 5; ++i) a.iterate();

    toy::PointMass env_b(16);
    OffPolicyTrainer b(c, env_b);
    for (int i = 0; i < 3; ++i) b.iterate();
    const TensorDict d = decode_tensors(encode_tensors(b.state_dict()), "mem");
    toy::PointMass env_c(16);
    OffPolicyTrainer r(c, env_c);
    ASSERT_TRUE(r.load_state_dict(d, "mem"));
    EXPECT_EQ(r.iteration(), 3);
    for (int i = 0; i < 2; ++i) r.iterate();
    EXPECT_TRUE(same_params(params(a.nets()), params(r.nets()))) << algo;
    EXPECT_TRUE(same_params(params(a.target()), params(r.target()))) << algo;
    EXPECT_TRUE(torch::equal(a.noise_std(), r.noise_std())) << algo;
    EXPECT_EQ(a.global_step(), r.global_step());
    // A checkpoint without its replay buffer (iter_N.pt) cannot be resumed.
    toy::PointMass env_d(16);
    OffPolicyTrainer q(c, env_d);
    EXPECT_THROW(q.load_state_dict(b.state_dict(false), "policy-only"), CheckpointError);
  }
}

TEST(Td3, PerEnvNoiseStdsLieInTheirRangeAndAreRedrawnAtEpisodeEnds) {
  configure_threads(1);
  RunConfig c = small("td3");
  c.td3.noise_std_min = 0.1;
  c.td3.noise_std_max = 0.3;
  c.td3.time_base_s = 0;  // no control-rate scaling
  toy::ConstantReward env(16, 5);
  OffPolicyTrainer tr(c, env);
  const torch::Tensor first = tr.noise_std().clone();
  EXPECT_GE(first.min().item<float>(), 0.1f);
  EXPECT_LE(first.max().item<float>(), 0.3f);
  tr.iterate();  // 8 steps of 5-step episodes: every env ended one
  EXPECT_FALSE(torch::equal(first, tr.noise_std()));
  EXPECT_GE(tr.noise_std().min().item<float>(), 0.1f);
  EXPECT_LE(tr.noise_std().max().item<float>(), 0.3f);
}

TEST(Td3, ACheckpointIsAnEvaluationPolicyRunningTheTanhActor) {
  configure_threads(1);
  const fs::path dir = otter::test_util::fresh_temp_dir("otter_td3", "ckpt");
  toy::PointMass env(16);
  OffPolicyTrainer tr(small("td3"), env);
  for (int i = 0; i < 3; ++i) tr.iterate();
  const std::string path = (dir / "policy.pt").string();
  save_tensors(path, tr.state_dict(false));
  DeterministicPolicy p = DeterministicPolicy::load(path);
  EXPECT_EQ(p.algo(), "td3");
  EXPECT_EQ(p.obs_dim(), 2);
  EXPECT_EQ(p.global_step(), tr.global_step());
  auto obs = torch::tensor({0.5f, -0.2f, -1.5f, 0.3f, 30.0f, 10.0f}).reshape({3, 2});
  std::vector<float> act(3);
  p.act(obs.data_ptr<float>(), 3, act.data());
  torch::NoGradGuard ng;
  auto want = tr.nets()->act(tr.obs_normalizer().normalize(obs)).contiguous();
  for (int k = 0; k < 3; ++k) EXPECT_FLOAT_EQ(act[k], want.data_ptr<float>()[k]) << k;
  EXPECT_THROW(CheckpointPolicy::load(path, /*stochastic=*/true), CheckpointError);
  try {
    export_policy(path);
    ADD_FAILURE() << "export of a td3 actor should be refused";
  } catch (const CheckpointError& e) {
    EXPECT_NE(std::string(e.what()).find("tanh"), std::string::npos) << e.what();
  }
  fs::remove_all(dir);
}

TEST(Td3, AReplayBufferThatDoesNotFitIsRefusedWithItsSize) {
  RunConfig c = small("td3");
  c.td3.buffer_size = std::int64_t(1) << 42;
  try {
    check_replay_fits(c, 16, 10, 2);
    ADD_FAILURE() << "no error";
  } catch (const ConfigError& e) {
    const std::string m = e.what();
    EXPECT_NE(m.find("td3.buffer_size"), std::string::npos) << m;
    EXPECT_NE(m.find("GiB"), std::string::npos) << m;
  }
  c.td3.buffer_size = 1000;
  EXPECT_NO_THROW(check_replay_fits(c, 16, 10, 2));
}

// The programs end to end: a tiny td3 run on case 1, resumed, then otter_eval on its checkpoint.
TEST(Td3, OtterTrainAndOtterEvalEndToEnd) {
  const std::string bin = OTTER_BUILD_DIR;
  if (!fs::exists(bin + "/otter_train") || !fs::exists(bin + "/otter_eval")) GTEST_SKIP() << "programs not built";
  const fs::path dir = otter::test_util::fresh_temp_dir("otter_td3", "cli");
  const std::string run = (dir / "run").string();
  const std::string common = bin + "/otter_train --config " + std::string(OTTER_SOURCE_DIR) +
                             "/configs/case1.toml --algo td3 --envs 32 --threads 1 --set td3.batch_size=64 "
                             "--set td3.learning_starts=256 --set td3.buffer_size=8192 --set td3.steps_per_iter=16 "
                             "--set train.checkpoint_every=1 ";
  auto r = otter::test_util::run_shell(common + "--total-steps 1024 --run-dir " + run);
  ASSERT_EQ(r.status, 0) << r.output;
  EXPECT_NE(r.output.find("q_loss"), std::string::npos) << r.output;
  r = otter::test_util::run_shell(bin + "/otter_train --resume " + run + " --total-steps 1536");
  ASSERT_EQ(r.status, 0) << r.output;
  EXPECT_NE(r.output.find("resumed"), std::string::npos) << r.output;
  const RunConfig cfg = load_run_config(run + "/config.toml");
  EXPECT_EQ(cfg.train.algo, "td3");
  EXPECT_EQ(cfg.td3.batch_size, 64);
  r = otter::test_util::run_shell(bin + "/otter_eval --policy " + run + "/checkpoints/latest.pt --suite thesis-7.1 --out " +
                                  (dir / "eval").string());
  EXPECT_EQ(r.status, 0) << r.output;
  EXPECT_TRUE(fs::exists(dir / "eval" / "summary.json")) << r.output;
  // Bad input: an unknown learner names the valid ones; a buffer too big is refused with its size.
  r = otter::test_util::run_shell(bin + "/otter_train --algo sac --run-dir " + (dir / "bad").string());
  EXPECT_EQ(r.status, 1) << r.output;
  EXPECT_NE(r.output.find("\"ppo\", \"ddpg\", \"td3\""), std::string::npos) << r.output;
  r = otter::test_util::run_shell(bin + "/otter_train --algo td3 --set td3.buffer_size=1000000000000 --run-dir " +
                                  (dir / "big").string());
  EXPECT_EQ(r.status, 1) << r.output;
  EXPECT_NE(r.output.find("GiB"), std::string::npos) << r.output;
  r = otter::test_util::run_shell(bin + "/otter_train --algo td3 --set ppo.lr=1e-4 --run-dir " + (dir / "mix").string());
  EXPECT_EQ(r.status, 1) << r.output;
  EXPECT_NE(r.output.find("ppo.lr"), std::string::npos) << r.output;
  fs::remove_all(dir);
}
