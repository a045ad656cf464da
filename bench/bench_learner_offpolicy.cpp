// Throughput of the off-policy learners (offpolicy.hpp) at their default settings on the real
// DockingEnv (case 3, measured current; the defaults of include/otter/config.hpp):
//   BM_OffPolicyIteration/A/W  a whole OffPolicyTrainer::iterate() (steps_per_iter vectorised env
//                              steps of train.envs envs, each followed by updates_per_step
//                              gradient updates), A = 0 ddpg, 1 td3, W learner workers;
//                              items_per_second = env steps per second, counter updates_per_s =
//                              gradient (critic) updates per second
//   BM_OffPolicyUpdate/A/W     one gradient update alone (sample, n-step targets, critic step,
//                              the actor and targets when due); items_per_second = updates per second
// Run: bench_learner_offpolicy --benchmark_min_time=2 (the buffer is filled and learning_starts passed
// in the set-up, which is not timed).
#include <benchmark/benchmark.h>

#include <ATen/CPUGeneratorImpl.h>

#include "otter/docking_env.hpp"
#include "otter_rl/offpolicy.hpp"
#include "otter_rl/threads.hpp"

using namespace otter;
using namespace otter::rl;

namespace {

RunConfig config(int algo, int workers) {
  RunConfig cfg;
  cfg.train.algo = algo == 0 ? "ddpg" : "td3";
  cfg.train.threads = workers;
  cfg.train.total_steps = 1'000'000'000;
  resolve_envs(cfg);
  return cfg;
}

// A trainer past learning_starts, so that every timed step updates.
struct Warm {
  RunConfig cfg;
  DockingEnv env;
  OffPolicyTrainer tr;
  Warm(int algo, int workers)
      : cfg(config(algo, workers)),
        env(cfg.task, cfg.train.envs, cfg.train.seed, kTrainingEnvThreads),
        tr(cfg, env) {
    while (tr.global_step() < off_policy_config(cfg).learning_starts) tr.iterate();
  }
};

void BM_OffPolicyIteration(benchmark::State& st) {
  configure_threads(static_cast<int>(st.range(1)));
  Warm w(static_cast<int>(st.range(0)), static_cast<int>(st.range(1)));
  std::int64_t steps = 0, updates = 0;
  double secs = 0;
  for (auto _ : st) {
    const IterationMetrics m = w.tr.iterate();
    steps += static_cast<std::int64_t>(off_policy_config(w.cfg).steps_per_iter) * w.cfg.train.envs;
    updates += m.update.minibatches_done;
    secs += m.iteration_s;
  }
  st.counters["updates_per_s"] = static_cast<double>(updates) / secs;
  st.SetItemsProcessed(steps);
}

void BM_OffPolicyUpdate(benchmark::State& st) {
  configure_threads(static_cast<int>(st.range(1)));
  Warm w(static_cast<int>(st.range(0)), static_cast<int>(st.range(1)));
  auto gen = at::make_generator<at::CPUGeneratorImpl>(1);
  for (auto _ : st) benchmark::DoNotOptimize(w.tr.update(gen));
  st.SetItemsProcessed(st.iterations());
}

}  // namespace

BENCHMARK(BM_OffPolicyIteration)->ArgsProduct({{0, 1}, {1, 2}})->Unit(benchmark::kMillisecond)->UseRealTime();
BENCHMARK(BM_OffPolicyUpdate)->ArgsProduct({{0, 1}, {1, 2}})->Unit(benchmark::kMillisecond)->UseRealTime();
BENCHMARK_MAIN();
