// The full docking env step (DockingEnv::step: action sanitising, float dynamics, reward,
// termination, autoreset, sensor noise, observations) for N x threads, case 3 (measured current,
// DVL noise on). items/s = env-steps per second.
//
//   BM_EnvStep     the structure-of-arrays DockingEnv
//   BM_EnvStepAoS  the same step written per vessel, one env at a time, scalar (aos_env.hpp): the
//                  baseline the SoA path must beat. threads = 2 is a plain `omp parallel for` over
//                  envs (and, as DockingEnv, one thread below 128 envs a thread).
//   BM_EnvStepRealism  BM_EnvStep with the dock's body tested (dock.collision = "report") and the
//                  Gauss-Markov current (current.model = "gauss-markov"), docs/docking-task.md
//                  §3 and §8: what the two cost when they are on (off, BM_EnvStep, they cost nothing)
//   BM_EnvStepRandomized  BM_EnvStep with model uncertainty ([randomize] enabled at its default
//                  strengths, §12): the kernel reads each env's model constants per lane, and every
//                  episode start draws a model (make_model, M^-1, the hydrostatic equilibrium).
//                  Issue #14 allows at most 1.3 x BM_EnvStep's time.
//   BM_EnvStepFaults  BM_EnvStep with every sensor fault on at its default strength and the
//                  validity flags ([faults], obs.valid_flags; docs/docking-task.md §4a)
//   BM_EnvStepFaultsNav  BM_EnvStepFaults with the navigation through the dropouts on
//                  (obs.dead_reckoning, obs.gnss_velocity), as models/case3_robust.pt is trained;
//                  off (BM_EnvStepFaults) they cost nothing
//   BM_EnvStepNav  BM_EnvStep with the navigation filter (obs.nav_filter_tau_s = 0.5 s, obs.nav_gate_m
//                  = 1 m; §4a): its state per env and a sincos per observation; off it costs nothing
//   BM_EnvStepFaultsTrueObs  BM_EnvStepFaults with the true-state observation of an asymmetric
//                  critic (ppo.asymmetric_critic): a second, noise-free observation pass
//
//   ./bench_env --benchmark_filter='N:4096/' --benchmark_repetitions=3
//
// Actions: a pool of counter-based random actions in [-1, 1] (rng.hpp, purpose kPolicy), cycled.
#include <benchmark/benchmark.h>

#include <type_traits>
#include <vector>

#include "aos_env.hpp"
#include "bench_common.hpp"
#include "otter/docking_env.hpp"

using namespace otter;

namespace {

constexpr int kPool = 4;  // rows of actions, cycled (a policy's fresh output is in cache)
constexpr std::uint64_t kSeed = 12345;

// One env type's step at N envs x threads; Env(config, n, seed, threads) as DockingEnv.
template <class Env>
void step_env(benchmark::State& state, const TaskConfig& cfg = bench::case3_config(), bool true_obs = false) {
  const int n = static_cast<int>(state.range(0)), threads = static_cast<int>(state.range(1));
  Env env(cfg, n, kSeed, threads);
  if constexpr (std::is_same_v<Env, DockingEnv>) env.enable_true_obs(true_obs);
  const auto pool = bench::action_pool(n, kPool, kSeed);
  std::int64_t it = 0, episodes = 0;
  for (auto _ : state) {
    const std::vector<float>& a = pool[it++ % kPool];
    env.step(a.data(), a.size());
    episodes += static_cast<std::int64_t>(env.finished().size());
    benchmark::ClobberMemory();
  }
  state.SetItemsProcessed(state.iterations() * n);
  state.counters["sec/env"] = benchmark::Counter(static_cast<double>(state.iterations()) * n,
                                                 benchmark::Counter::kIsRate | benchmark::Counter::kInvert,
                                                 benchmark::Counter::kIs1000);
  state.counters["episodes/step"] = static_cast<double>(episodes) / static_cast<double>(state.iterations());
}

void BM_EnvStep(benchmark::State& state) { step_env<DockingEnv>(state); }
void BM_EnvStepAoS(benchmark::State& state) { step_env<bench::AosDockingEnv>(state); }
void BM_EnvStepRealism(benchmark::State& state) {
  TaskConfig cfg = bench::case3_config();
  cfg.dock.collision = CollisionMode::report;
  cfg.current.model = CurrentModel::gauss_markov;
  step_env<DockingEnv>(state, cfg);
}

void BM_EnvStepRandomized(benchmark::State& state) {
  TaskConfig cfg = bench::case3_config();
  cfg.randomize.enabled = true;
  step_env<DockingEnv>(state, cfg);
}

void BM_EnvStepFaults(benchmark::State& state) {
  TaskConfig cfg = bench::case3_config();
  cfg.faults.enabled = true;
  cfg.obs.valid_flags = true;
  step_env<DockingEnv>(state, cfg);
}

void BM_EnvStepFaultsNav(benchmark::State& state) {
  TaskConfig cfg = bench::case3_config();
  cfg.faults.enabled = true;
  cfg.obs.valid_flags = true;
  cfg.obs.dead_reckoning = true;
  cfg.obs.gnss_velocity = true;
  step_env<DockingEnv>(state, cfg);
}

void BM_EnvStepNav(benchmark::State& state) {
  TaskConfig cfg = bench::case3_config();
  cfg.obs.nav_filter_tau_s = 0.5;
  cfg.obs.nav_gate_m = 1.0;
  step_env<DockingEnv>(state, cfg);
}

// BM_EnvStepFaults plus the true-state observation of an asymmetric critic (ppo.asymmetric_critic).
void BM_EnvStepFaultsTrueObs(benchmark::State& state) {
  TaskConfig cfg = bench::case3_config();
  cfg.faults.enabled = true;
  cfg.obs.valid_flags = true;
  step_env<DockingEnv>(state, cfg, true);
}

}  // namespace

BENCHMARK(BM_EnvStep)
    ->ArgNames({"N", "threads"})
    ->ArgsProduct({{1, 64, 1024, 4096, 16384}, {1, 2}})
    ->UseRealTime();
BENCHMARK(BM_EnvStepAoS)
    ->ArgNames({"N", "threads"})
    ->ArgsProduct({{1, 64, 1024, 4096, 16384}, {1, 2}})
    ->UseRealTime();

BENCHMARK(BM_EnvStepRealism)->ArgNames({"N", "threads"})->Args({4096, 1})->UseRealTime();
BENCHMARK(BM_EnvStepRandomized)->ArgNames({"N", "threads"})->Args({4096, 1})->UseRealTime();
BENCHMARK(BM_EnvStepFaults)->ArgNames({"N", "threads"})->Args({4096, 1})->UseRealTime();
BENCHMARK(BM_EnvStepFaultsNav)->ArgNames({"N", "threads"})->Args({4096, 1})->UseRealTime();
BENCHMARK(BM_EnvStepNav)->ArgNames({"N", "threads"})->Args({4096, 1})->UseRealTime();
BENCHMARK(BM_EnvStepFaultsTrueObs)->ArgNames({"N", "threads"})->Args({4096, 1})->UseRealTime();

BENCHMARK_MAIN();
