// The learner's network arithmetic alone, one thread (issue #17 item 1):
//   BM_MlpForwardBackward/<kernel>/<net>/<rows>  forward and backward of one MLP of PPO's default
//       shape on a chunk of rows (the update's unit of work: 8192 rows), with LibTorch's modules
//       (kernel 0) or the fused kernels of fused_mlp.hpp (kernel 1); net 0 = actor 10-64-64-2,
//       1 = critic 10-64-64-1
//   BM_MlpForward/<kernel>/<rows>  the actor's forward without autograd (rollout inference: 2048
//       rows per worker per step)
//   BM_TorchGemm/<shape>  each GEMM LibTorch runs for those layers, alone (the shapes below)
// items_per_second = rows per second; GFLOPS = the GEMMs' flops (2 m n k each; activations and
// bias not counted) per second, to compare with bench_peak's float peak.
// Run: bench_learner_mlp --benchmark_min_time=1
#include <benchmark/benchmark.h>

#include <ATen/CPUGeneratorImpl.h>
#include <torch/torch.h>

#include "otter_rl/fused_mlp.hpp"
#include "otter_rl/policy.hpp"
#include "otter_rl/threads.hpp"

using namespace otter::rl;

namespace {

constexpr int kIn = 10, kHidden = 64;

// Flops of the GEMMs of forward (+ backward: every weight gradient, and the input gradient of
// every layer but the first) for `rows` rows.
double mlp_flops(int out, std::int64_t rows, bool backward) {
  const double f = 2.0 * rows * (kIn * kHidden + kHidden * kHidden + kHidden * out);
  return backward ? f + f + (f - 2.0 * rows * kIn * kHidden) : f;
}

torch::nn::Sequential make_net(int out) {
  auto gen = at::make_generator<at::CPUGeneratorImpl>(1);
  return make_mlp(kIn, {kHidden, kHidden}, out, "tanh", 1.0, gen);
}

torch::Tensor run(torch::nn::Sequential& net, bool fused, const torch::Tensor& x) {
  return fused ? fused_mlp_forward(net, "tanh", x) : net->forward(x);
}

void set_rate(benchmark::State& st, std::int64_t rows, double flops) {
  st.SetItemsProcessed(st.iterations() * rows);
  st.counters["GFLOPS"] = benchmark::Counter(flops * static_cast<double>(st.iterations()) * 1e-9,
                                             benchmark::Counter::kIsRate);
}

void BM_MlpForwardBackward(benchmark::State& st) {
  otter::rl::configure_threads(1);
  const bool fused = st.range(0) != 0;
  const int out = st.range(1) == 0 ? 2 : 1;
  const std::int64_t rows = st.range(2);
  auto net = make_net(out);
  auto x = torch::randn({rows, kIn});
  auto w = torch::randn({rows, out});
  for (auto _ : st) {
    net->zero_grad();
    (run(net, fused, x) * w).sum().backward();
    benchmark::DoNotOptimize(net->parameters()[0].grad().data_ptr<float>());
  }
  set_rate(st, rows, mlp_flops(out, rows, true));
}

void BM_MlpForward(benchmark::State& st) {
  otter::rl::configure_threads(1);
  const bool fused = st.range(0) != 0;
  const std::int64_t rows = st.range(1);
  auto net = make_net(2);
  auto x = torch::randn({rows, kIn});
  torch::NoGradGuard ng;
  for (auto _ : st) benchmark::DoNotOptimize(run(net, fused, x).data_ptr<float>());
  set_rate(st, rows, mlp_flops(2, rows, false));
}

// C (m x n) = A B as LibTorch's Linear and its backward call them (torch::mm on the transposed
// views they use): shape 0 = forward of layer 1 (8192x10 . 10x64), 1 = forward of layer 2
// (8192x64 . 64x64), 2 = forward of the output layer (8192x64 . 64x2), 3 = layer 2's input
// gradient (8192x64 . 64x64), 4 = layer 2's weight gradient (64x8192 . 8192x64), 5 = layer 1's
// weight gradient (64x8192 . 8192x10).
void BM_TorchGemm(benchmark::State& st) {
  otter::rl::configure_threads(1);
  constexpr std::int64_t R = 8192;
  torch::Tensor a, b;
  switch (st.range(0)) {
    case 0: a = torch::randn({R, kIn}), b = torch::randn({kHidden, kIn}).t(); break;
    case 1: a = torch::randn({R, kHidden}), b = torch::randn({kHidden, kHidden}).t(); break;
    case 2: a = torch::randn({R, kHidden}), b = torch::randn({2, kHidden}).t(); break;
    case 3: a = torch::randn({R, kHidden}), b = torch::randn({kHidden, kHidden}); break;
    case 4: a = torch::randn({R, kHidden}).t(), b = torch::randn({R, kHidden}); break;
    default: a = torch::randn({R, kHidden}).t(), b = torch::randn({R, kIn}); break;
  }
  for (auto _ : st) benchmark::DoNotOptimize(torch::mm(a, b).data_ptr<float>());
  st.counters["GFLOPS"] = benchmark::Counter(
      2.0 * static_cast<double>(a.size(0) * a.size(1) * b.size(1)) * static_cast<double>(st.iterations()) * 1e-9,
      benchmark::Counter::kIsRate);
}

}  // namespace

BENCHMARK(BM_MlpForwardBackward)
    ->ArgNames({"fused", "critic", "rows"})
    ->ArgsProduct({{0, 1}, {0, 1}, {8192}})
    ->Args({0, 0, 1024})
    ->Args({1, 0, 1024})
    ->Unit(benchmark::kMicrosecond);
BENCHMARK(BM_MlpForward)->ArgNames({"fused", "rows"})->ArgsProduct({{0, 1}, {2048}})->Unit(benchmark::kMicrosecond);
BENCHMARK(BM_TorchGemm)->ArgName("shape")->DenseRange(0, 5)->Unit(benchmark::kMicrosecond);
BENCHMARK_MAIN();
