// The machine's peak floating-point rate: independent FMA chains on GCC vector types (no memory
// traffic), float and double, 512/256-bit vectors, 1 and 2 threads. One FMA = 2 flops per lane.
// counters: FLOPS = flops per second (all threads), FLOP/cycle is not reported (no cycle counter
// in this VM); divide by the clock if known.
//
//   ./bench_peak
#include <benchmark/benchmark.h>
#include <omp.h>

#include <cstdint>

namespace {

template <class T, int Bytes>
struct Vec {
  typedef T type __attribute__((vector_size(Bytes)));
  static constexpr int lanes = Bytes / sizeof(T);
};

constexpr int kChains = 16;            // independent accumulators: > latency x FMA pipes
constexpr std::int64_t kInner = 1 << 14;

// kChains * kInner FMAs on `lanes`-wide vectors; returns a value so nothing is optimised away.
template <class T, int Bytes>
__attribute__((noinline)) T fma_loop(T seed) {
  using V = typename Vec<T, Bytes>::type;
  V acc[kChains];
  for (int c = 0; c < kChains; ++c) acc[c] = V{} + (seed + T(c) * T(1e-3));
  const V a = V{} + T(0.999999), b = V{} + T(1e-7);
  for (std::int64_t i = 0; i < kInner; ++i) {
#pragma GCC unroll 16
    for (int c = 0; c < kChains; ++c) acc[c] = acc[c] * a + b;  // contracted to one FMA (-ffp-contract=fast)
  }
  V s = acc[0];
  for (int c = 1; c < kChains; ++c) s += acc[c];
  T r = 0;
  for (int l = 0; l < Vec<T, Bytes>::lanes; ++l) r += s[l];
  return r;
}

template <class T, int Bytes>
void BM_PeakFMA(benchmark::State& state) {
  const int threads = static_cast<int>(state.range(0));
  double sink = 0;
  for (auto _ : state) {
    double part = 0;
#pragma omp parallel num_threads(threads) reduction(+ : part)
    part += static_cast<double>(fma_loop<T, Bytes>(static_cast<T>(omp_get_thread_num() + 1)));
    sink += part;
  }
  benchmark::DoNotOptimize(sink);
  const double flops = 2.0 * Vec<T, Bytes>::lanes * kChains * kInner * threads;
  state.counters["FLOPS"] = benchmark::Counter(flops * state.iterations(), benchmark::Counter::kIsRate);
}

}  // namespace

BENCHMARK_TEMPLATE(BM_PeakFMA, float, 64)->ArgName("threads")->Arg(1)->Arg(2)->UseRealTime();
BENCHMARK_TEMPLATE(BM_PeakFMA, float, 32)->ArgName("threads")->Arg(1)->Arg(2)->UseRealTime();
BENCHMARK_TEMPLATE(BM_PeakFMA, double, 64)->ArgName("threads")->Arg(1)->Arg(2)->UseRealTime();
BENCHMARK_TEMPLATE(BM_PeakFMA, double, 32)->ArgName("threads")->Arg(1)->Arg(2)->UseRealTime();

BENCHMARK_MAIN();
