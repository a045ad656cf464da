// The benchmark's array-of-structs baseline (bench/aos_env.hpp) is the same task as DockingEnv:
// from the same starts and with the same actions, true states, rewards, observations and episode
// ends agree up to float rounding (the two are not bitwise equal: float lane math vs double
// reference math, simd_math vs libm). Also: bad actions are sanitised as DockingEnv does, and the
// baseline's results do not depend on its thread count.
#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <cstring>
#include <limits>
#include <vector>

#include "aos_env.hpp"
#include "bench_common.hpp"
#include "otter/docking_env.hpp"

using namespace otter;

namespace {

constexpr double kDeg = 3.14159265358979323846 / 180.0;

// Largest differences seen while stepping both envs side by side.
struct Diff {
  double pos = 0, reward = 0, obs = 0;
  int flag_mismatch = 0, steps = 0, ended = 0;
};

// Step both envs `steps` times with `act` (N x 2 per step, from `actions(k)`), comparing every env
// after every step. Returns the largest differences.
template <class ActionFn>
Diff side_by_side(DockingEnv& soa, bench::AosDockingEnv& aos, int steps, ActionFn actions) {
  const int n = soa.num_envs(), D = soa.obs_dim();
  Diff d;
  std::vector<float> a(2 * static_cast<std::size_t>(n));
  for (int k = 0; k < steps; ++k) {
    actions(k, a);
    soa.step(a.data(), a.size());
    aos.step(a.data(), a.size());
    ++d.steps;
    for (int i = 0; i < n; ++i) {
      const VesselState s = soa.true_state(i);
      const auto& v = aos.env(i).v;
      d.pos = std::max({d.pos, std::abs(s.eta[0] - v.eta[0]), std::abs(s.eta[1] - v.eta[1])});
      d.reward = std::max(d.reward, static_cast<double>(std::abs(soa.reward()[i] - aos.reward()[i])));
      for (int j = 0; j < D; ++j)
        d.obs = std::max(d.obs, static_cast<double>(std::abs(soa.obs()[i * D + j] - aos.obs()[i * D + j])));
      const bool end_s = soa.terminated()[i] || soa.truncated()[i];
      if (soa.terminated()[i] != aos.terminated()[i] || soa.truncated()[i] != aos.truncated()[i]) ++d.flag_mismatch;
      if (end_s) {
        ++d.ended;
        for (int j = 0; j < D; ++j)
          d.obs = std::max(d.obs, static_cast<double>(std::abs(soa.final_obs()[i * D + j] - aos.final_obs()[i * D + j])));
      }
    }
  }
  return d;
}

EpisodeInit make_init(double x0, double y0, double psi0_deg, double u0, double Vc = 0, double beta_deg = 180) {
  EpisodeInit in;
  in.x0 = x0;
  in.y0 = y0;
  in.psi0 = psi0_deg * kDeg;
  in.u0 = u0;
  in.V_c = Vc;
  in.beta_c = beta_deg * kDeg;
  return in;
}

struct Scenario {
  const char* name;
  EpisodeInit init;
  float a0, a1;
  Outcome expected;  // outcome of the first episode
  int max_steps;     // episode limit (config)
};

}  // namespace

// Single envs from fixed starts, constant actions, no sensor noise: the first episode of each
// scenario ends the same way at the same step in both envs, and everything on the way agrees.
TEST(AosEnv, SameTaskAsDockingEnvNoNoise) {
  const Scenario scenarios[] = {
      {"dock", make_init(1.8, 0.3, 180, 0.35), 0.f, 0.f, Outcome::docked, 3000},
      {"dock_current", make_init(2.5, -0.5, 170, 0.3, 0.1, 180), 0.f, 0.f, Outcome::docked, 3000},
      {"out_of_bounds_turn", make_init(9, 2, 200, 1.0, 0.3, 150), 0.3f, 0.35f, Outcome::out_of_bounds, 3000},
      {"out_of_bounds_east", make_init(9, 0, 90, 1.0), 0.5f, 0.5f, Outcome::out_of_bounds, 3000},
      {"step_limit", make_init(9, 0, 180, 0.8, 0.2, 200), 0.02f, -0.02f, Outcome::step_limit, 300},
  };
  for (const Scenario& sc : scenarios) {
    SCOPED_TRACE(sc.name);
    TaskConfig cfg = bench::case3_config();
    cfg.sensors.enabled = false;
    cfg.sim.max_steps = sc.max_steps;
    DockingEnv soa(cfg, 1, 7, 1);
    bench::AosDockingEnv aos(cfg, 1, 7, 1);
    soa.set_fixed_init(0, sc.init);
    aos.set_fixed_init(0, sc.init);
    soa.reset(7);
    aos.reset(7);
    int end_soa = -1, end_aos = -1;
    Outcome out_soa = Outcome::running, out_aos = Outcome::running;
    double ret_soa = 0, ret_aos = 0;
    Diff d;
    std::vector<float> a = {sc.a0, sc.a1};
    for (int k = 0; k < 3000 && (end_soa < 0 || end_aos < 0); ++k) {
      const Diff dk = side_by_side(soa, aos, 1, [&](int, std::vector<float>& act) { act = a; });
      d.pos = std::max(d.pos, dk.pos);
      d.reward = std::max(d.reward, dk.reward);
      d.obs = std::max(d.obs, dk.obs);
      d.flag_mismatch += dk.flag_mismatch;
      if (end_soa < 0 && !soa.finished().empty()) {
        end_soa = soa.finished()[0].length;
        out_soa = outcome_of(soa.finished()[0]);
        ret_soa = soa.finished()[0].ret;
      }
      if (end_aos < 0 && !aos.finished().empty()) {
        end_aos = aos.finished()[0].length;
        out_aos = outcome_of(aos.finished()[0]);
        ret_aos = aos.finished()[0].ret;
      }
    }
    std::printf("  %-20s %-14s soa end %4d aos end %4d  max |dpos| %.2e m  |dr| %.2e  |dobs| %.2e  return %.4f vs %.4f\n",
                sc.name, to_string(out_soa), end_soa, end_aos, d.pos, d.reward, d.obs, ret_soa, ret_aos);
    EXPECT_EQ(out_soa, sc.expected);
    EXPECT_EQ(out_aos, sc.expected);
    EXPECT_EQ(end_soa, end_aos);
    EXPECT_EQ(d.flag_mismatch, 0);
    EXPECT_LT(d.pos, 1e-3);
    EXPECT_LT(d.reward, 1e-2);
    EXPECT_LT(d.obs, 1e-4);
    EXPECT_NEAR(ret_soa, ret_aos, 1e-3 * std::max(1.0, std::abs(ret_soa)));
  }
}

// The benchmark's own set-up: case 3 with sensor noise and currents, random starts, the benchmark's
// random actions, autoreset. Both envs draw the same starts and (up to rounding) the same noise.
TEST(AosEnv, SameTaskAsDockingEnvBenchmarkConfig) {
  const int n = 64, steps = 1500;
  const std::uint64_t seed = 12345;
  const TaskConfig cfg = bench::case3_config();
  DockingEnv soa(cfg, n, seed, 1);
  bench::AosDockingEnv aos(cfg, n, seed, 1);
  // Same first observations (same starts, same noise draws).
  double d0 = 0;
  for (int j = 0; j < n * soa.obs_dim(); ++j) d0 = std::max(d0, static_cast<double>(std::abs(soa.obs()[j] - aos.obs()[j])));
  EXPECT_LT(d0, 1e-5);
  const auto pool = bench::action_pool(n, 4, seed);
  std::int64_t ended_soa = 0, ended_aos = 0;
  Diff d;
  for (int k = 0; k < steps; ++k) {
    const Diff dk = side_by_side(soa, aos, 1, [&](int, std::vector<float>& act) { act = pool[k % 4]; });
    d.pos = std::max(d.pos, dk.pos);
    d.reward = std::max(d.reward, dk.reward);
    d.obs = std::max(d.obs, dk.obs);
    d.flag_mismatch += dk.flag_mismatch;
    ended_soa += static_cast<std::int64_t>(soa.finished().size());
    ended_aos += static_cast<std::int64_t>(aos.finished().size());
    ASSERT_EQ(soa.finished().size(), aos.finished().size()) << "step " << k;
    for (std::size_t e = 0; e < soa.finished().size(); ++e) {
      EXPECT_EQ(soa.finished()[e].env, aos.finished()[e].env);
      EXPECT_EQ(soa.finished()[e].length, aos.finished()[e].length);
      EXPECT_EQ(soa.finished()[e].outcome, aos.finished()[e].outcome);
    }
  }
  std::printf("  %d envs x %d steps: episodes ended %lld vs %lld  max |dpos| %.2e m  |dr| %.2e  |dobs| %.2e\n", n,
              steps, static_cast<long long>(ended_soa), static_cast<long long>(ended_aos), d.pos, d.reward, d.obs);
  EXPECT_GT(ended_soa, 0);
  EXPECT_EQ(d.flag_mismatch, 0);
  EXPECT_LT(d.pos, 1e-3);
  EXPECT_LT(d.reward, 1e-2);
  EXPECT_LT(d.obs, 1e-4);
  EXPECT_EQ(soa.counters().clipped_actions, aos.counters().clipped_actions);
}

// Non-finite actions become 0 and out-of-range ones are clipped, counted as DockingEnv counts them;
// the state stays finite and is exactly that of the sanitised actions.
TEST(AosEnv, BadActionsAreSanitised) {
  const float nan = std::numeric_limits<float>::quiet_NaN(), inf = std::numeric_limits<float>::infinity();
  const TaskConfig cfg = bench::case3_config();
  const std::vector<float> bad = {nan, inf, -inf, 0.5f, 5.f, -7.f, nan, -0.25f};
  const std::vector<float> clean = {0.f, 0.f, 0.f, 0.5f, 1.f, -1.f, 0.f, -0.25f};
  bench::AosDockingEnv aos_bad(cfg, 4, 3, 1), aos_clean(cfg, 4, 3, 1);
  DockingEnv soa(cfg, 4, 3, 1);
  for (int k = 0; k < 200; ++k) {
    aos_bad.step(bad.data(), bad.size());
    aos_clean.step(clean.data(), clean.size());
    soa.step(bad.data(), bad.size());
  }
  for (int i = 0; i < 4; ++i) {
    const auto& v = aos_bad.env(i).v;
    for (int j = 0; j < 6; ++j) {
      ASSERT_TRUE(std::isfinite(v.eta[j]) && std::isfinite(v.nu[j])) << "env " << i;
      EXPECT_EQ(v.eta[j], aos_clean.env(i).v.eta[j]);
      EXPECT_EQ(v.nu[j], aos_clean.env(i).v.nu[j]);
    }
  }
  for (int j = 0; j < 4 * aos_bad.obs_dim(); ++j) ASSERT_TRUE(std::isfinite(aos_bad.obs()[j]));
  for (int i = 0; i < 4; ++i) ASSERT_TRUE(std::isfinite(aos_bad.reward()[i]));
  EXPECT_EQ(aos_bad.counters().nonfinite_actions, 4 * 200);
  EXPECT_EQ(aos_bad.counters().clipped_actions, 2 * 200);
  EXPECT_EQ(aos_bad.counters().diverged, 0);
  EXPECT_EQ(aos_bad.counters().nonfinite_actions, soa.counters().nonfinite_actions);
  EXPECT_EQ(aos_bad.counters().clipped_actions, soa.counters().clipped_actions);
  EXPECT_THROW(aos_bad.step(bad.data(), bad.size() - 1), std::invalid_argument);
}

// The baseline's `omp parallel for` path gives the same results as its single-thread path.
TEST(AosEnv, ThreadCountDoesNotChangeResults) {
  const int n = 256;  // two threads need >= 128 envs each
  const TaskConfig cfg = bench::case3_config();
  bench::AosDockingEnv one(cfg, n, 9, 1), two(cfg, n, 9, 2);
  const auto pool = bench::action_pool(n, 4, 9);
  std::size_t ended = 0;
  for (int k = 0; k < 300; ++k) {
    one.step(pool[k % 4].data(), pool[k % 4].size());
    two.step(pool[k % 4].data(), pool[k % 4].size());
    ASSERT_EQ(std::memcmp(one.obs(), two.obs(), sizeof(float) * n * one.obs_dim()), 0) << "step " << k;
    ASSERT_EQ(std::memcmp(one.reward(), two.reward(), sizeof(float) * n), 0) << "step " << k;
    ASSERT_EQ(one.finished().size(), two.finished().size());
    for (std::size_t e = 0; e < one.finished().size(); ++e) ASSERT_EQ(one.finished()[e].env, two.finished()[e].env);
    ended += one.finished().size();
  }
  std::printf("  episodes ended: %zu\n", ended);
}
