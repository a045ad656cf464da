// The full docking env step (DockingEnv::step: action sanitising, float dynamics, reward,
// termination, autoreset, sensor noise, observations) for N x threads, case 3 (measured current,
// DVL noise on). items/s = env-steps per second.
//
//   ./bench_env --benchmark_filter='N:4096/' --benchmark_repetitions=3
//
// Actions: a pool of counter-based random actions in [-1, 1] (rng.hpp, purpose kPolicy), cycled.
#include <benchmark/benchmark.h>

#include <vector>

#include "bench_common.hpp"
#include "otter/docking_env.hpp"

using namespace otter;

namespace {

constexpr int kPool = 4;  // rows of actions, cycled (a policy's fresh output is in cache)
constexpr std::uint64_t kSeed = 12345;

void BM_EnvStep(benchmark::State& state) {
  const int n = static_cast<int>(state.range(0)), threads = static_cast<int>(state.range(1));
  DockingEnv env(bench::case3_config(), n, kSeed, threads);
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

}  // namespace

BENCHMARK(BM_EnvStep)
    ->ArgNames({"N", "threads"})
    ->ArgsProduct({{1, 64, 1024, 4096, 16384}, {1, 2}})
    ->UseRealTime();

BENCHMARK_MAIN();
