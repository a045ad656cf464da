// Latency of an exported policy per control tick on one core (embedded/otter_policy.h), linked
// with the embedded library alone as on the boat:
//   BM_Observe   measurement -> observation (docs/docking-task.md §5)
//   BM_Act       observation -> normalised -> actor MLP -> actions in [-1, 1]
//   BM_Control   the whole tick: observe + act + propeller commands [rad/s]
// items_per_second = calls per second; Time = time per call. The policy is models/case3_dvl.pt
// exported at build time (10 -> 64x64 tanh -> 2) when the build has LibTorch, else a network of
// the same shape with made-up weights (the cost does not depend on the weights' values).
// Measurements cycle through 1024 points of the case-3 start region and approach.
// Run: taskset -c 1 build/bench_policy --benchmark_repetitions=5 --benchmark_min_time=0.5
#include <benchmark/benchmark.h>

#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <vector>

#include "otter_policy.h"
#ifdef OTTER_POLICY_HEADER
#include OTTER_POLICY_HEADER
#else
#include "otter_policy_writer.h"
#endif

namespace {

constexpr int kPoints = 1024;

#ifndef OTTER_POLICY_HEADER
// 10 -> 64x64 tanh -> 2 with small made-up weights, the case-3 observation constants.
const otter_policy::PolicyData& synthetic() {
  static const otter_policy::PolicyData d = [] {
    otter_policy::PolicyData p;
    p.obs_dim = 10;
    p.hidden = {64, 64};
    p.norm_obs = true;
    p.obs_clip = 10;
    p.norm_eps = 1e-8;
    p.norm_mean.assign(10, 0.1);
    p.norm_var.assign(10, 0.2);
    const std::uint32_t w[] = {10, 64, 64, 2};
    std::uint32_t state = 12345;
    auto next = [&state] {
      state = state * 1664525u + 1013904223u;
      return static_cast<float>(state >> 8) / 16777216.0f - 0.5f;
    };
    for (int l = 0; l < 3; ++l) {
      p.weight.emplace_back(w[l] * w[l + 1]);
      p.bias.emplace_back(w[l + 1]);
      for (float& x : p.weight.back()) x = 0.3f * next();
      for (float& x : p.bias.back()) x = 0.1f * next();
    }
    p.obs = {0.05, 3000, true, 0, 0, 3.14159265358979, 0.1, 0.5, 1, 1, 0.1, 2, 3.14159265358979, 0.954929658551372};
    p.action = {103.9, -101.7};
    p.config_name = "synthetic";
    return p;
  }();
  return d;
}
#endif

const otter_policy::Policy& policy() {
  static otter_policy::Policy p;
  static const bool loaded = [] {
    otter_policy::Error err;
#ifdef OTTER_POLICY_HEADER
    const otter_policy::PolicyView v = OTTER_POLICY_NAMESPACE::view();
#else
    const otter_policy::PolicyView v = synthetic().view();
#endif
    if (p.load_view(v, &err) != otter_policy::Status::ok) {
      std::fprintf(stderr, "bench_policy: %s\n", err.message);
      std::exit(1);
    }
    return true;
  }();
  (void)loaded;
  return p;
}

std::vector<otter_policy::Measurement> measurements() {
  std::vector<otter_policy::Measurement> ms(kPoints);
  for (int k = 0; k < kPoints; ++k) {
    const double s = static_cast<double>(k) / kPoints;
    otter_policy::Measurement& m = ms[k];
    m.x = 9.5 - 9.0 * s;
    m.y = 4.0 * std::sin(17.0 * s);
    m.psi = 3.14159265358979 + 0.5 * std::sin(29.0 * s);
    m.u = 1.2 - s;
    m.v = 0.1 * std::sin(7.0 * s);
    m.r = 0.2 * std::cos(11.0 * s);
    m.current_speed = 0.5 * s;
    m.current_dir = 2.1 + 2.0 * s;
    m.step = k;
  }
  return ms;
}

void set_counters(benchmark::State& state) {
  state.SetItemsProcessed(state.iterations());
  state.SetLabel(policy().config_name());
}

void BM_Observe(benchmark::State& state) {
  const otter_policy::Policy& p = policy();
  const auto ms = measurements();
  float obs[otter_policy::kMaxObsDim];
  int k = 0;
  for (auto _ : state) {
    p.observe(ms[k], obs);
    benchmark::DoNotOptimize(obs);
    benchmark::ClobberMemory();
    k = (k + 1) & (kPoints - 1);
  }
  set_counters(state);
}
BENCHMARK(BM_Observe);

void BM_Act(benchmark::State& state) {
  const otter_policy::Policy& p = policy();
  const auto ms = measurements();
  std::vector<float> obs(static_cast<std::size_t>(kPoints) * p.obs_dim());
  for (int k = 0; k < kPoints; ++k) p.observe(ms[k], obs.data() + static_cast<std::size_t>(k) * p.obs_dim());
  float a[2];
  int k = 0;
  for (auto _ : state) {
    benchmark::DoNotOptimize(p.act(obs.data() + static_cast<std::size_t>(k) * p.obs_dim(), a));
    benchmark::DoNotOptimize(a);
    benchmark::ClobberMemory();
    k = (k + 1) & (kPoints - 1);
  }
  set_counters(state);
}
BENCHMARK(BM_Act);

void BM_Control(benchmark::State& state) {
  const otter_policy::Policy& p = policy();
  const auto ms = measurements();
  otter_policy::PropellerCommand cmd;
  int k = 0;
  for (auto _ : state) {
    benchmark::DoNotOptimize(p.control(ms[k], cmd));
    benchmark::DoNotOptimize(cmd);
    benchmark::ClobberMemory();
    k = (k + 1) & (kPoints - 1);
  }
  set_counters(state);
}
BENCHMARK(BM_Control);

}  // namespace

BENCHMARK_MAIN();
