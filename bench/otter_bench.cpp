// otter_bench: the headline throughput figures in one command.
//
//   otter_bench --summary
//
// stdout, one key=value per line:
//   env_steps_per_second=<n>    the full docking env step (DockingEnv::step: sanitising, float
//                               dynamics, reward, termination, autoreset, sensor noise,
//                               observations) of the configured task (default: case 3, measured
//                               current, DVL noise) at --envs envs on all cores, float; median of
//                               5 timed windows after a warm-up
//   train_steps_per_second=<n>  end-to-end Trainer::iterate() (what otter_train runs) with the
//                               default config and network, after --warmup iterations, over
//                               --iterations iterations: env steps / wall time of those iterations
//   gradient_updates_per_second=<n>  with train.algo = "ddpg" or "td3" only (--set
//                               train.algo=\"td3\"): gradient (critic) updates per second of the
//                               same iterations; the learner is then OffPolicyTrainer, past its
//                               learning_starts before timing, and gae_percent is 0
//   env_step_percent, policy_inference_percent, gae_percent, update_percent, other_percent
//                               where one iteration's time goes (summed over the measured
//                               iterations); "other" is the rollout's bookkeeping (action-noise draw,
//                               reward scaling, observation normaliser, copies, checks)
// With --baseline, also the machine's speed at the same moment (scripts/perf_gate.sh divides by it):
//   aos_env_steps_per_second=<n> the plain array-of-structs env step (bench/aos_env.hpp), same task,
//                               envs and threads, its windows interleaved with the env's
//   gemm_per_second=<n>         a fixed LibTorch GEMM ([4096 x 64] x [64 x 64], float, one thread,
//                               as the learner's ops run) per second, measured before and after
//                               the training iterations (the mean)
//   env_ratio=<r>, train_ratio=<r>  env_steps_per_second / aos_env_steps_per_second and
//                               train_steps_per_second / gemm_per_second
// stderr: what was measured (config, threads, machine load) and the per-iteration spread.
//
// The trainer is set up exactly as otter_train sets it up (configure_threads(train.threads),
// the env on kTrainingEnvThreads OpenMP threads). The machine is shared and noisy: compare figures
// taken in one run, and look at the load printed on stderr. Google Benchmark suites with the sweeps
// are bench_dynamics, bench_env, bench_peak and bench_ppo.
#include <CLI/CLI.hpp>

#include <algorithm>
#include <chrono>
#include <cstdio>
#include <fstream>
#include <memory>
#include <string>
#include <thread>
#include <vector>

#include "aos_env.hpp"
#include "bench_common.hpp"
#include "otter/config.hpp"
#include "otter/docking_env.hpp"
#include "otter_rl/offpolicy.hpp"
#include "otter_rl/threads.hpp"
#include "otter_rl/trainer.hpp"

using namespace otter;
using namespace otter::rl;

namespace {

using Clock = std::chrono::steady_clock;
double seconds_since(Clock::time_point t) { return std::chrono::duration<double>(Clock::now() - t).count(); }

std::string loadavg() {
  std::ifstream in("/proc/loadavg");
  std::string a, b, c;
  in >> a >> b >> c;
  return a.empty() ? "unknown" : a + " " + b + " " + c;
}

double measure_gemm();

// Times `iterations` iterations of a warm learner and prints the training lines of the summary.
// env_ratio > 0 (--baseline): a fixed LibTorch GEMM is timed before and after the iterations and
// the ratios of the env to the AoS env and of training to the GEMM are printed too.
template <class Learner>
void time_iterations(Learner& tr, int iterations, double steps_per_iteration, bool updates, double env_ratio) {
  const double gemm0 = env_ratio > 0 ? measure_gemm() : 0.0;
  double env_s = 0, inf_s = 0, gae_s = 0, upd_s = 0, iter_s = 0, n_updates = 0;
  std::vector<double> sps;
  const auto t0 = Clock::now();
  for (int i = 0; i < iterations; ++i) {
    const IterationMetrics m = tr.iterate();
    env_s += m.env_s, inf_s += m.inference_s, gae_s += m.gae_s, upd_s += m.update_s, iter_s += m.iteration_s;
    n_updates += m.update.minibatches_done;
    sps.push_back(m.sps);
  }
  const double wall = seconds_since(t0);
  std::sort(sps.begin(), sps.end());
  std::fprintf(stderr, "  %d iterations in %.3f s; per iteration min %.4g, max %.4g env-steps/s\n", iterations, wall,
               sps.front(), sps.back());
  const double train_sps = iterations * steps_per_iteration / wall;
  std::printf("train_steps_per_second=%.0f\n", train_sps);
  if (updates) std::printf("gradient_updates_per_second=%.1f\n", n_updates / wall);
  if (env_ratio > 0) {
    const double gemm1 = measure_gemm();
    const double gemm = 0.5 * (gemm0 + gemm1);
    std::fprintf(stderr, "  GEMM [4096x64]x[64x64]: %.4g/s before, %.4g/s after the training iterations\n", gemm0, gemm1);
    std::printf("gemm_per_second=%.1f\nenv_ratio=%.6g\ntrain_ratio=%.6g\n", gemm, env_ratio, train_sps / gemm);
  }
  const double other = std::max(0.0, iter_s - env_s - inf_s - gae_s - upd_s);
  auto pct = [&](double v) { return 100.0 * v / iter_s; };
  std::printf("env_step_percent=%.2f\npolicy_inference_percent=%.2f\ngae_percent=%.2f\nupdate_percent=%.2f\nother_percent=%.2f\n",
              pct(env_s), pct(inf_s), pct(gae_s), pct(upd_s), pct(other));
}

struct Options {
  std::vector<std::string> configs, sets;
  int envs = 0;  // 0: train.envs, or the learner's default
  int iterations = 3, warmup = 1;
  double env_seconds = 3.0;
  int threads = -1;      // learner workers (train.threads); -1 = the config's
  int env_threads = 0;   // OpenMP threads of the env measurement; 0 = all cores
  bool summary = false;
  bool baseline = false;
};

// Median env-steps/s of 5 windows of env_seconds / 5 each. With `aos`, the AoS baseline env is
// measured too, one window of it after each window of the env (so both see the same machine
// load); its median goes to *aos_sps.
double measure_env(const RunConfig& cfg, int envs, int threads, double seconds, double* aos_sps = nullptr) {
  DockingEnv env(cfg.task, envs, cfg.train.seed, threads);
  env.reset(cfg.train.seed);
  std::unique_ptr<bench::AosDockingEnv> aos;
  if (aos_sps) aos = std::make_unique<bench::AosDockingEnv>(cfg.task, envs, cfg.train.seed, threads);
  constexpr int kPool = 4, kWindows = 5;
  const auto pool = bench::action_pool(envs, kPool, cfg.train.seed);
  std::int64_t k = 0;
  auto step = [&] {
    const auto& a = pool[k++ % kPool];
    env.step(a.data(), a.size());
  };
  std::int64_t ka = 0;
  auto step_aos = [&] {
    const auto& a = pool[ka++ % kPool];
    aos->step(a.data(), a.size());
  };
  for (const auto t0 = Clock::now(); k < 20 || seconds_since(t0) < 0.1;) step();  // warm-up
  if (aos)
    for (const auto t0 = Clock::now(); ka < 5 || seconds_since(t0) < 0.1;) step_aos();
  auto window = [&](auto&& f) {
    std::int64_t n = 0;
    const auto t0 = Clock::now();
    double dt = 0;
    do {
      f();
      ++n;
    } while ((dt = seconds_since(t0)) < seconds / kWindows);
    return static_cast<double>(n) * envs / dt;
  };
  std::vector<double> rates, aos_rates;
  for (int w = 0; w < kWindows; ++w) {
    rates.push_back(window(step));
    if (aos) aos_rates.push_back(window(step_aos));
  }
  std::sort(rates.begin(), rates.end());
  std::fprintf(stderr, "  env windows: min %.4g, median %.4g, max %.4g env-steps/s\n", rates.front(),
               rates[kWindows / 2], rates.back());
  if (aos) {
    std::sort(aos_rates.begin(), aos_rates.end());
    std::fprintf(stderr, "  AoS baseline windows: min %.4g, median %.4g, max %.4g env-steps/s\n", aos_rates.front(),
                 aos_rates[kWindows / 2], aos_rates.back());
    *aos_sps = aos_rates[kWindows / 2];
  }
  return rates[kWindows / 2];
}

// GEMMs per second of a fixed [4096 x 64] x [64 x 64] float product (LibTorch, on the calling
// thread's settings: one thread after configure_threads), median of 5 windows of 0.1 s.
double measure_gemm() {
  torch::manual_seed(0);
  const torch::Tensor a = torch::randn({4096, 64}), b = torch::randn({64, 64});
  torch::Tensor c = torch::mm(a, b);
  std::vector<double> rates;
  for (int w = 0; w < 5; ++w) {
    std::int64_t n = 0;
    const auto t0 = Clock::now();
    double dt = 0;
    do {
      torch::mm_out(c, a, b);
      ++n;
    } while ((dt = seconds_since(t0)) < 0.1);
    rates.push_back(static_cast<double>(n) / dt);
  }
  std::sort(rates.begin(), rates.end());
  return rates[2];
}

}  // namespace

int main(int argc, char** argv) {
  CLI::App app{"Headline throughput of otter-dock: env steps/s and training steps/s (see the file's header)."};
  Options o;
  app.add_flag("--summary", o.summary, "print the headline figures (the default and only mode)");
  app.add_flag("--baseline", o.baseline,
               "also measure the machine's speed now: the AoS env and a fixed LibTorch GEMM, and the ratios to them");
  app.add_option("--config", o.configs, "TOML config file(s), merged in order (default: built-in defaults = case 3)");
  app.add_option("--set", o.sets, "override one key, TOML value syntax: --set ppo.epochs=2 (repeatable)");
  app.add_option("--envs", o.envs, "envs for both measurements (default: train.envs, or the learner's: 4096 for ppo, 128 for ddpg and td3)")->check(CLI::PositiveNumber);
  app.add_option("--iterations", o.iterations, "timed training iterations")->check(CLI::PositiveNumber);
  app.add_option("--warmup", o.warmup, "training iterations run before timing")->check(CLI::NonNegativeNumber);
  app.add_option("--env-seconds", o.env_seconds, "time spent measuring the env step [s]")->check(CLI::PositiveNumber);
  app.add_option("--threads", o.threads, "learner worker threads (train.threads; 0 = all cores)")->check(CLI::NonNegativeNumber);
  app.add_option("--env-threads", o.env_threads, "OpenMP threads of the env-step measurement (0 = all cores)")
      ->check(CLI::NonNegativeNumber);
  CLI11_PARSE(app, argc, argv);

  RunConfig cfg;
  try {
    if (!o.configs.empty()) cfg = load_run_config_files(o.configs);
    apply_overrides(cfg, o.sets);
    if (o.envs > 0) cfg.train.envs = o.envs;
    resolve_envs(cfg);
    if (o.threads >= 0) cfg.train.threads = o.threads;
    validate(cfg);
  } catch (const std::exception& e) {
    std::fprintf(stderr, "otter_bench: %s\n", e.what());
    return 1;
  }

  try {
    const int cores = static_cast<int>(std::max(1u, std::thread::hardware_concurrency()));
    const int env_threads = o.env_threads > 0 ? o.env_threads : cores;
    std::fprintf(stderr, "otter_bench: task %s, %d envs, load average %s, %d cores\n", cfg.task.name.c_str(), cfg.train.envs,
                 loadavg().c_str(), cores);

    // 1. The env step alone, all cores (before the learner's thread settings are applied).
    std::fprintf(stderr, "env step: %d OpenMP threads, float, %.1f s\n", env_threads, o.env_seconds);
    double aos_sps = 0;
    const double env_sps = measure_env(cfg, cfg.train.envs, env_threads, o.env_seconds, o.baseline ? &aos_sps : nullptr);
    std::printf("env_steps_per_second=%.0f\n", env_sps);
    if (o.baseline) std::printf("aos_env_steps_per_second=%.0f\n", aos_sps);
    std::fflush(stdout);

    // 2. Training iterations, set up as otter_train does.
    const int workers = configure_threads(cfg.train.threads);
    DockingEnv env(cfg.task, cfg.train.envs, cfg.train.seed, kTrainingEnvThreads);
    if (cfg.train.algo == "ppo") {
      Trainer tr(cfg, env);
      std::fprintf(stderr, "training: %d envs x %d steps, %d epochs x %d minibatches, learner workers %d, env threads %d, %s\n",
                   cfg.train.envs, cfg.ppo.steps_per_env, cfg.ppo.epochs, cfg.ppo.minibatches, workers,
                   kTrainingEnvThreads, thread_info().c_str());
      for (int i = 0; i < o.warmup; ++i) tr.iterate();
      time_iterations(tr, o.iterations, cfg.ppo.steps_per_env * static_cast<double>(cfg.train.envs), false,
                      o.baseline ? env_sps / aos_sps : 0.0);
    } else {
      OffPolicyTrainer tr(cfg, env);
      const OffPolicyConfig& p = off_policy_config(cfg);
      std::fprintf(stderr, "training: %s, %d envs x %d steps, %d updates of %d per step, learner workers %d, env threads %d, %s\n",
                   cfg.train.algo.c_str(), cfg.train.envs, p.steps_per_iter, p.updates_per_step, p.batch_size, workers,
                   kTrainingEnvThreads, thread_info().c_str());
      while (tr.global_step() < p.learning_starts) tr.iterate();
      for (int i = 0; i < o.warmup; ++i) tr.iterate();
      time_iterations(tr, o.iterations, p.steps_per_iter * static_cast<double>(cfg.train.envs), true,
                      o.baseline ? env_sps / aos_sps : 0.0);
    }
    return 0;
  } catch (const std::exception& e) {
    std::fprintf(stderr, "otter_bench: %s\n", e.what());
    return 3;
  }
}
