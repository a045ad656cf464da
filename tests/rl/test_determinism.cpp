// Same seed and thread count -> identical metrics and parameters; a run resumed from a checkpoint
// after K iterations == the run that never stopped (bit for bit).
#include <gtest/gtest.h>

#include <cmath>
#include <filesystem>

#include "otter/docking_env.hpp"
#include "otter_rl/threads.hpp"
#include "otter_rl/trainer.hpp"
#include "rl/toy_envs.hpp"

using namespace otter;
using namespace otter::rl;

namespace {

RunConfig cfg_with_seed(std::uint64_t seed, int threads = 1) {
  RunConfig cfg;
  cfg.train.seed = seed;
  cfg.train.threads = threads;  // update workers
  cfg.ppo.steps_per_env = 16;
  cfg.train.total_steps = 64 * 16 * 6;  // 6 iterations planned (LR annealing depends on it)
  return cfg;
}

// Every learned number of an iteration (not the timings).
std::vector<double> numbers(const IterationMetrics& m) {
  const auto& u = m.update;
  return {double(m.iteration), double(m.global_step), double(m.episodes), m.mean_return, m.success_rate,
          m.mean_length, m.action_std, u.lr, u.approx_kl, u.clip_frac, u.pg_loss, u.v_loss, u.entropy,
          u.grad_norm, u.explained_variance, double(u.minibatches_done)};
}

std::vector<std::vector<double>> run(std::uint64_t seed, int iters, int threads = 1) {
  toy::PointMass env(64);
  Trainer tr(cfg_with_seed(seed, threads), env);
  std::vector<std::vector<double>> out;
  for (int i = 0; i < iters; ++i) out.push_back(numbers(tr.iterate()));
  return out;
}

void expect_same_params(Trainer& a, Trainer& b) {
  const auto da = a.state_dict(), db = b.state_dict();
  ASSERT_EQ(da.size(), db.size());
  for (const auto& [k, t] : da)
    if (k != "progress.wall_s") {  // all but the clock
      EXPECT_TRUE(torch::equal(t, db.at(k))) << k;
    }
}

}  // namespace

TEST(Determinism, SameSeedSameMetrics) {
  for (int threads : {1, 2}) {
    configure_threads(threads);
    const auto a = run(5, 3, threads), b = run(5, 3, threads);
    for (std::size_t i = 0; i < a.size(); ++i) EXPECT_EQ(a[i], b[i]) << "iteration " << i + 1 << ", threads " << threads;
  }
  configure_threads(1);
  EXPECT_NE(run(5, 1)[0], run(6, 1)[0]);  // and the seed matters
}

TEST(Determinism, ResumeAfterKEqualsUninterrupted) {
  configure_threads(1);
  const int K = 2, total = 5;
  const auto path = (std::filesystem::temp_directory_path() / ("otter_rl_resume_" + std::to_string(::getpid()) + ".pt")).string();

  toy::PointMass env_a(64);
  Trainer a(cfg_with_seed(9), env_a);
  std::vector<std::vector<double>> straight;
  for (int i = 0; i < total; ++i) straight.push_back(numbers(a.iterate()));

  {
    toy::PointMass env_b(64);
    Trainer b(cfg_with_seed(9), env_b);
    for (int i = 0; i < K; ++i) EXPECT_EQ(numbers(b.iterate()), straight[i]);
    b.save_checkpoint(path);
  }  // the first process "stops"
  toy::PointMass env_c(64);
  Trainer c(cfg_with_seed(9), env_c);
  ASSERT_TRUE(c.load_checkpoint(path));
  for (int i = K; i < total; ++i) EXPECT_EQ(numbers(c.iterate()), straight[i]) << "iteration " << i + 1;
  expect_same_params(a, c);
  std::filesystem::remove(path);
}

TEST(Determinism, ResumeOnTheDockingEnvEqualsUninterrupted) {
  configure_threads(1);
  RunConfig cfg = cfg_with_seed(4);
  cfg.task.sim.max_steps = 40;  // episodes end (and autoreset) within the test
  const auto path = (std::filesystem::temp_directory_path() /
                     ("otter_rl_resume_dock_" + std::to_string(::getpid()) + ".pt")).string();
  DockingEnv env_a(cfg.task, 64, 0, 1);
  Trainer a(cfg, env_a);
  std::vector<std::vector<double>> straight;
  for (int i = 0; i < 5; ++i) straight.push_back(numbers(a.iterate()));
  {
    DockingEnv env_b(cfg.task, 64, 0, 1);
    Trainer b(cfg, env_b);
    for (int i = 0; i < 2; ++i) b.iterate();
    b.save_checkpoint(path);
  }
  DockingEnv env_c(cfg.task, 64, 0, 1);
  Trainer c(cfg, env_c);
  ASSERT_TRUE(c.load_checkpoint(path));  // exact: DockingEnv is an EnvSnapshot
  // NaN (no episode ended in an iteration) must match NaN.
  auto bits = [](std::vector<double> v) {
    for (double& x : v) x = std::isnan(x) ? -12345.0 : x;
    return v;
  };
  for (int i = 2; i < 5; ++i) EXPECT_EQ(bits(numbers(c.iterate())), bits(straight[i])) << "iteration " << i + 1;
  expect_same_params(a, c);
  std::filesystem::remove(path);
}
