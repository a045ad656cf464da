// Dynamics alone: the SoA batched kernel (src/dynamics.cpp) against a plain array-of-structs
// baseline (aos_baseline.hpp), float and double, N x threads. items/s = vessel-steps per second.
//
//   ./bench_dynamics --benchmark_filter='N:4096/' --benchmark_repetitions=3
//
// Each iteration loads the next row of a pool of counter-based random commands into the batch and
// steps every vessel once (case 3: h = 0.05 s, instant propellers, current on).
#include <benchmark/benchmark.h>
#include <omp.h>

#include <algorithm>
#include <cmath>
#include <vector>

#include "aos_baseline.hpp"
#include "bench_common.hpp"
#include "otter/dynamics.hpp"

using namespace otter;

namespace {

constexpr int kPool = 4;  // rows of random commands, cycled (kept small: fresh commands are in cache)
constexpr std::uint64_t kSeed = 12345;

template <class T>
struct CommandPool {
  std::vector<AlignedVector<T>> c[2];
  CommandPool(const OtterModel& md, int n) {
    const auto pool = bench::action_pool(n, kPool, kSeed);
    for (int j = 0; j < 2; ++j) {
      c[j].resize(kPool);
      for (int k = 0; k < kPool; ++k) {
        c[j][k].resize(n);
        for (int i = 0; i < n; ++i) c[j][k][i] = static_cast<T>(bench::action_to_n(md, pool[k][2 * i + j]));
      }
    }
  }
};

template <class T>
void BM_DynamicsSoA(benchmark::State& state) {
  const int n = static_cast<int>(state.range(0)), threads = static_cast<int>(state.range(1));
  const TaskConfig cfg = bench::case3_config();
  const OtterModel md = make_model();
  const KernelConstants<T> k = make_kernel_constants<T>(md);
  const StepOptions opts = bench::step_options(cfg);
  BatchState<T> st(n);
  bench::init_fleet(st, cfg, md, kSeed);
  const CommandPool<T> pool(md, n);
  std::int64_t it = 0, flagged = 0;
  for (auto _ : state) {
    const int r = static_cast<int>(it++ % kPool);
    std::copy(pool.c[0][r].begin(), pool.c[0][r].end(), st.n_cmd[0].begin());
    std::copy(pool.c[1][r].begin(), pool.c[1][r].end(), st.n_cmd[1].begin());
    flagged += step(k, st, opts, threads);
    benchmark::ClobberMemory();
  }
  if (flagged) state.SkipWithError("vessels diverged");
  state.SetItemsProcessed(state.iterations() * n);
  state.counters["sec/vessel"] = benchmark::Counter(static_cast<double>(state.iterations()) * n,
                                                   benchmark::Counter::kIsRate | benchmark::Counter::kInvert,
                                                   benchmark::Counter::kIs1000);
}

// Largest |difference| of vessel states between the AoS baseline and the SoA kernel after `steps`
// steps from the same start and commands (the two must compute the same thing).
template <class T>
double aos_vs_soa(const KernelConstants<T>& k, const OtterModel& md, const TaskConfig& cfg, int n, int steps) {
  const StepOptions opts = bench::step_options(cfg);
  BatchState<T> st(n);
  bench::init_fleet(st, cfg, md, kSeed);
  std::vector<bench::VesselT<T>> fleet(n);
  for (int i = 0; i < n; ++i) {
    for (int j = 0; j < 6; ++j) {
      fleet[i].eta[j] = st.eta[j][i];
      fleet[i].nu[j] = st.nu[j][i];
    }
    fleet[i].cur_n = st.cur_n[i];
    fleet[i].cur_e = st.cur_e[i];
  }
  const CommandPool<T> pool(md, n);
  const bool instant = opts.propeller == PropellerModel::instant;
  for (int s = 0; s < steps; ++s) {
    for (int i = 0; i < n; ++i) {
      for (int j = 0; j < 2; ++j) st.n_cmd[j][i] = fleet[i].n_cmd[j] = pool.c[j][s % kPool][i];
      bench::aos_step(k, fleet[i], static_cast<T>(opts.h), instant);
    }
    step(k, st, opts, 1);
  }
  double worst = 0;
  for (int i = 0; i < n; ++i)
    for (int j = 0; j < 6; ++j) {
      worst = std::max(worst, std::abs(double(fleet[i].eta[j]) - double(st.eta[j][i])));
      worst = std::max(worst, std::abs(double(fleet[i].nu[j]) - double(st.nu[j][i])));
    }
  return worst;
}

template <class T>
void BM_DynamicsAoS(benchmark::State& state) {
  const int n = static_cast<int>(state.range(0)), threads = static_cast<int>(state.range(1));
  const TaskConfig cfg = bench::case3_config();
  const OtterModel md = make_model();
  const KernelConstants<T> k = make_kernel_constants<T>(md);
  const StepOptions opts = bench::step_options(cfg);
  const double diff = aos_vs_soa(k, md, cfg, std::min(n, 64), 200);
  if (!(diff < (sizeof(T) == 8 ? 1e-9 : 1e-3))) state.SkipWithError("AoS baseline disagrees with the SoA kernel");
  BatchState<T> st0(n);
  bench::init_fleet(st0, cfg, md, kSeed);
  std::vector<bench::VesselT<T>> fleet(n);
  for (int i = 0; i < n; ++i) {
    for (int j = 0; j < 6; ++j) {
      fleet[i].eta[j] = st0.eta[j][i];
      fleet[i].nu[j] = st0.nu[j][i];
    }
    fleet[i].cur_n = st0.cur_n[i];
    fleet[i].cur_e = st0.cur_e[i];
  }
  const CommandPool<T> pool(md, n);
  const T h = static_cast<T>(opts.h);
  const bool instant = opts.propeller == PropellerModel::instant;
  std::int64_t it = 0;
  for (auto _ : state) {
    const int r = static_cast<int>(it++ % kPool);
    const T* c0 = pool.c[0][r].data();
    const T* c1 = pool.c[1][r].data();
    bench::VesselT<T>* f = fleet.data();
#pragma omp parallel for num_threads(threads) schedule(static)
    for (int i = 0; i < n; ++i) {
      f[i].n_cmd[0] = c0[i];
      f[i].n_cmd[1] = c1[i];
      bench::aos_step(k, f[i], h, instant);
    }
    benchmark::ClobberMemory();
  }
  state.SetItemsProcessed(state.iterations() * n);
  state.counters["max_diff_vs_soa"] = diff;
  state.counters["sec/vessel"] = benchmark::Counter(static_cast<double>(state.iterations()) * n,
                                                   benchmark::Counter::kIsRate | benchmark::Counter::kInvert,
                                                   benchmark::Counter::kIs1000);
}

void Args(benchmark::internal::Benchmark* b) {
  b->ArgNames({"N", "threads"})->ArgsProduct({{1, 64, 1024, 4096, 16384}, {1, 2}})->UseRealTime();
}

}  // namespace

BENCHMARK_TEMPLATE(BM_DynamicsSoA, float)->Apply(Args);
BENCHMARK_TEMPLATE(BM_DynamicsSoA, double)->Apply(Args);
BENCHMARK_TEMPLATE(BM_DynamicsAoS, float)->Apply(Args);
BENCHMARK_TEMPLATE(BM_DynamicsAoS, double)->Apply(Args);

BENCHMARK_MAIN();
