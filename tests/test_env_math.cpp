// The vectorisable float math behind the batched env (simd_math.hpp exp/log/sqrt/tanh/logistic,
// rng.hpp normal2f, docking_task.hpp lane forms) and the env's float kernel against the double
// reference functions: accuracy, special values, lane == scalar, noise sigma, and success decisions
// that are exact at their boundaries.
#include <gtest/gtest.h>

#include <cmath>
#include <cstdint>
#include <cstdio>
#include <cstring>
#include <limits>
#include <vector>

#include "otter/docking_env.hpp"
#include "otter/docking_task.hpp"
#include "otter/rng.hpp"
#include "otter/simd_math.hpp"

using namespace otter;

namespace {

// Distance in float ulps between a float result and the exact (double) value.
double ulps(float got, double want) {
  const double ulp = std::ldexp(1.0, std::ilogb(static_cast<float>(want)) - 23);
  return std::abs(static_cast<double>(got) - want) / ulp;
}

std::uint32_t bits(float x) {
  std::uint32_t b;
  std::memcpy(&b, &x, sizeof b);
  return b;
}

// Scalar evaluation, kept out of any vector loop.
__attribute__((noinline)) float exp_s(float x) { return simd::exp(x); }
__attribute__((noinline)) float log_s(float x) { return simd::log(x); }
__attribute__((noinline)) float sqrt_s(float x) { return simd::sqrt(x); }
__attribute__((noinline)) float tanh_s(float x) { return simd::tanh(x); }

std::vector<float> log_grid(float lo, float hi, int n) {
  std::vector<float> v;
  for (int i = 0; i <= n; ++i) v.push_back(static_cast<float>(lo * std::pow(double(hi) / lo, double(i) / n)));
  return v;
}

}  // namespace

TEST(EnvMath, ExpAccuracy) {
  double worst = 0;
  for (int i = 0; i <= 200000; ++i) {
    const float x = static_cast<float>(-87.0 + 175.0 * i / 200000);
    worst = std::max(worst, ulps(simd::exp(x), std::exp(double(x))));
  }
  EXPECT_LE(worst, 2.0);
  EXPECT_EQ(simd::exp(0.f), 1.f);
  // Clamped to [-87, 88]: finite and normal for any finite input; NaN propagates.
  EXPECT_FLOAT_EQ(simd::exp(-1e30f), simd::exp(-87.f));
  EXPECT_TRUE(std::isfinite(simd::exp(1e30f)));
  EXPECT_TRUE(std::isnan(simd::exp(std::numeric_limits<float>::quiet_NaN())));
}

TEST(EnvMath, LogAccuracyAndSpecials) {
  double worst = 0;
  for (float x : log_grid(1e-37f, 1e37f, 200000)) {
    const double want = std::log(double(x));
    if (std::abs(want) < 1e-3) continue;  // relative ulps are meaningless at the zero of log
    worst = std::max(worst, ulps(simd::log(x), want));
  }
  EXPECT_LE(worst, 2.0);
  // Near 1 (Box–Muller's small radii): absolute error well below float resolution of the inputs.
  for (int k = 1; k < 5000; ++k) {
    const float v = 1.0f - k * 0x1.0p-24f;
    EXPECT_NEAR(simd::log(v), std::log(double(v)), 2e-7 * std::abs(std::log(double(v))) + 1e-12);
  }
  EXPECT_EQ(simd::log(1.f), 0.f);
  EXPECT_NEAR(simd::log(1e-40f), std::log(1e-40), 1e-4);  // subnormal
  EXPECT_EQ(simd::log(0.f), -std::numeric_limits<float>::infinity());
  EXPECT_EQ(simd::log(-0.f), -std::numeric_limits<float>::infinity());
  EXPECT_EQ(simd::log(std::numeric_limits<float>::infinity()), std::numeric_limits<float>::infinity());
  EXPECT_TRUE(std::isnan(simd::log(-1.f)));
  EXPECT_TRUE(std::isnan(simd::log(std::numeric_limits<float>::quiet_NaN())));
}

TEST(EnvMath, SqrtWithinOneUlp) {
  double worst = 0;
  for (float x : log_grid(1e-38f, 3e38f, 200000)) worst = std::max(worst, ulps(simd::sqrt(x), std::sqrt(double(x))));
  EXPECT_LE(worst, 1.0);
  for (float x : {0.25f, 1.f, 3.f, 4.f, 9.f, 16.f, 1e-15f, 1e15f}) EXPECT_EQ(simd::sqrt(x * x), x);
  EXPECT_EQ(bits(simd::sqrt(0.f)), bits(0.f));
  EXPECT_EQ(bits(simd::sqrt(-0.f)), bits(-0.f));
  EXPECT_EQ(simd::sqrt(std::numeric_limits<float>::infinity()), std::numeric_limits<float>::infinity());
  EXPECT_TRUE(std::isnan(simd::sqrt(-1e-30f)));
  EXPECT_TRUE(std::isnan(simd::sqrt(std::numeric_limits<float>::quiet_NaN())));
  EXPECT_NEAR(simd::sqrt(1e-44f), std::sqrt(double(1e-44f)), 1e-6 * std::sqrt(double(1e-44f)));  // subnormal
}

TEST(EnvMath, TanhAndLogistic) {
  double worst = 0;
  for (int i = 0; i <= 100000; ++i) {
    const float x = static_cast<float>(-12.0 + 24.0 * i / 100000);
    const double want = std::tanh(double(x));
    worst = std::max(worst, std::abs(simd::tanh(x) - want) / std::max(std::abs(want), 1e-30));
  }
  EXPECT_LE(worst, 4e-7);
  EXPECT_EQ(simd::tanh(100.f), 1.f);
  EXPECT_EQ(simd::tanh(-100.f), -1.f);
  for (int i = 0; i <= 10000; ++i) {
    const float x = static_cast<float>(-60.0 + 120.0 * i / 10000);
    const double want = 1.0 / (1.0 + std::exp(-double(x)));
    ASSERT_NEAR(simd::logistic(x), want, 3e-7 * want) << x;
  }
}

TEST(EnvMath, VectorLaneEqualsScalar) {
  // Same bits in a vectorised loop as in scalar code (the env relies on it only through "every
  // env runs the same code", but it documents that the functions are pure arithmetic).
  constexpr int n = 4096;
  std::vector<float> x(n), ve(n), vl(n), vs(n), vt(n);
  for (int i = 0; i < n; ++i) x[i] = static_cast<float>(std::ldexp(1.0 + (i % 97) / 97.0, i % 60 - 30));
  const float* __restrict px = x.data();
  float *__restrict pe = ve.data(), *__restrict pl = vl.data(), *__restrict ps = vs.data(), *__restrict pt = vt.data();
#pragma omp simd
  for (int i = 0; i < n; ++i) {
    pe[i] = simd::exp(px[i] * 1e-8f * (i % 7 - 3));
    pl[i] = simd::log(px[i]);
    ps[i] = simd::sqrt(px[i]);
    pt[i] = simd::tanh(px[i] * 1e-8f * (i % 7 - 3));
  }
  for (int i = 0; i < n; ++i) {
    ASSERT_EQ(bits(ve[i]), bits(exp_s(x[i] * 1e-8f * (i % 7 - 3)))) << i;
    ASSERT_EQ(bits(vl[i]), bits(log_s(x[i]))) << i;
    ASSERT_EQ(bits(vs[i]), bits(sqrt_s(x[i]))) << i;
    ASSERT_EQ(bits(vt[i]), bits(tanh_s(x[i] * 1e-8f * (i % 7 - 3)))) << i;
  }
}

TEST(EnvMath, CounterBasedNormalsHaveUnitSigma) {
  // normal2f: two normals per 64-bit draw; both halves must be N(0, 1) and uncorrelated.
  const rng::Stream s = rng::Stream::make(42, 7, 3, rng::kSensor);
  const int n = 1 << 20;
  double m[2] = {}, m2[2] = {}, m4[2] = {}, cross = 0;
  long tail = 0;
  for (int c = 0; c < n; ++c) {
    float z[2];
    s.normal2f(c, z[0], z[1]);
    for (int j = 0; j < 2; ++j) {
      m[j] += z[j];
      m2[j] += double(z[j]) * z[j];
      m4[j] += double(z[j]) * z[j] * z[j] * z[j];
      tail += std::abs(z[j]) > 3.0f;
    }
    cross += double(z[0]) * z[1];
  }
  for (int j = 0; j < 2; ++j) {
    const double mean = m[j] / n, var = m2[j] / n - mean * mean;
    EXPECT_NEAR(mean, 0.0, 5.0 / std::sqrt(double(n)));
    EXPECT_NEAR(std::sqrt(var), 1.0, 0.005);  // sigma within 0.5 % (statistical: ~0.07 %)
    EXPECT_NEAR(m4[j] / n / (var * var), 3.0, 0.05);  // Gaussian kurtosis
  }
  EXPECT_NEAR(cross / n, 0.0, 5.0 / std::sqrt(double(n)));
  EXPECT_NEAR(tail / (2.0 * n), 0.0027, 0.0003);  // P(|z| > 3)
}

TEST(EnvTaskF, SsaFloatLeavesSmallAnglesAlone) {
  for (int i = 0; i <= 100000; ++i) {
    const float a = static_cast<float>(-task::kPi + 2 * task::kPi * i / 100000);
    if (std::abs(a) > 3.14159265358979323846) continue;
    ASSERT_EQ(bits(task::ssa_f(a)), bits(a)) << a;
  }
  for (int i = 0; i <= 100000; ++i) {
    const float a = static_cast<float>(-100.0 + 200.0 * i / 100000);
    const double want = task::ssa(double(a));
    const double got = task::ssa_f(a);
    // Equal up to float rounding, modulo 2 pi at the +-pi seam.
    const double d = std::abs(got - want);
    ASSERT_LT(std::min(d, std::abs(d - 2 * task::kPi)), 2e-6) << a;
  }
}

TEST(EnvTaskF, FloatThresholdsDecideLikeDouble) {
  const rng::Stream s = rng::Stream::make(1, 2, 3, rng::kUser);
  for (int k = 0; k < 20000; ++k) {
    const double b = s.uniform(2 * k, -20, 20) * (k % 3 == 0 ? 1e-3 : 1.0);
    const float lo = task::float_at_least(b), hi = task::float_at_most(b);
    float v = static_cast<float>(b);
    for (int j = 0; j < 4; ++j) v = std::nextafter(v, -1e9f);
    for (int j = 0; j < 9; ++j, v = std::nextafter(v, 1e9f)) {
      ASSERT_EQ(double(v) >= b, v >= lo) << b << " " << v;
      ASSERT_EQ(double(v) <= b, v <= hi) << b << " " << v;
    }
  }
}

TEST(EnvTaskF, ShapingMatchesTheDoubleFormulas) {
  const task::TaskConstants tc = task::TaskConstants::from(TaskConfig{});
  const task::TaskConstantsF tf = task::TaskConstantsF::from(tc);
  const rng::Stream s = rng::Stream::make(5, 0, 0, rng::kUser);
  for (int k = 0; k < 20000; ++k) {
    const float x = static_cast<float>(s.uniform(8 * k, -2, 10)), y = static_cast<float>(s.uniform(8 * k + 1, -5, 5));
    const float psi = static_cast<float>(s.uniform(8 * k + 2, 0, 7)), u = static_cast<float>(s.uniform(8 * k + 3, -0.5, 2));
    const float da = static_cast<float>(s.uniform(8 * k + 4, 0, 2));
    const task::ErrorsF ef = task::errors_f(tf, x, y, psi);
    const float e_prev = ef.e_d + static_cast<float>(s.uniform(8 * k + 5, -0.1, 0.1));
    const task::RewardF rf = task::shaping_f(tf, ef.e_d2, ef.e_d, ef.e_psi, ef.e_psi, e_prev, u, da);
    const task::Errors e = task::errors(tc, x, y, psi);
    const task::Reward r = task::shaping(tc, e, e_prev, u, 1, da);
    // Skip points where a condition flips within float rounding.
    if (std::abs(e.e_d - tc.e_d_near) < 1e-5 || std::abs(std::abs(e.e_psi) - task::kPi / 2) < 1e-5 ||
        std::abs(e.e_d - e_prev) < 1e-5)
      continue;
    const double tol = 2e-6;
    EXPECT_NEAR(rf.ed, r.ed, tol * (1 + std::abs(r.ed))) << k;
    // e_d_dot = (e_d - e_prev) / h turns the float rounding of e_d (1 ulp, up to 1e-6 m) into up to
    // 2e-5 m/s, and K = 20 multiplies it again: about 1e-3 relative in the tails of the logistic.
    EXPECT_NEAR(rf.ed_dot, r.ed_dot, 1e-5 + 2e-3 * std::abs(r.ed_dot)) << k;
    EXPECT_NEAR(rf.epsi, r.epsi, tol * (1 + std::abs(r.epsi))) << k;
    EXPECT_NEAR(rf.u, r.u, tol * (1 + std::abs(r.u))) << k;
    EXPECT_NEAR(rf.adot, r.adot, tol * (1 + std::abs(r.adot))) << k;
    EXPECT_NEAR(rf.over, r.over, tol * (1 + std::abs(r.over))) << k;
  }
}

TEST(EnvTaskF, NearBoundaryCoversEveryFloatDisagreement) {
  // Wherever the float decision could differ from the double one, near_boundary() must say so (the
  // env then decides with the double functions).
  const task::TaskConstants tc = task::TaskConstants::from(TaskConfig{});
  const task::TaskConstantsF tf = task::TaskConstantsF::from(tc);
  const rng::Stream s = rng::Stream::make(6, 0, 0, rng::kUser);
  int disagree = 0, near = 0;
  for (int k = 0; k < 300000; ++k) {
    // States clustered around the boundaries: e_d ~ 1, x ~ 0, |e_psi| ~ 45 deg, u ~ 0 / 0.2.
    const double ang = s.uniform(6 * k, 0, 2 * task::kPi);
    const double r = 1.0 + (s.uniform(6 * k + 1) - 0.5) * (k % 2 ? 1e-5 : 1e-1);
    float x = static_cast<float>(k % 3 == 0 ? r * std::abs(std::cos(ang)) : (s.uniform(6 * k + 2) - 0.5) * 1e-6);
    float y = static_cast<float>(r * std::sin(ang));
    const double lim = 45.0 * task::kPi / 180.0;
    const double epsi = (k % 4 < 2 ? 1 : -1) * (lim + (s.uniform(6 * k + 3) - 0.5) * (k % 5 ? 1e-6 : 1e-2));
    const float psi = static_cast<float>(task::kPi - epsi);
    const float u = static_cast<float>(k % 2 ? 0.2 + (s.uniform(6 * k + 4) - 0.5) * 1e-6 : s.uniform(6 * k + 4, -0.01, 0.21));
    const task::ErrorsF ef = task::errors_f(tf, x, y, psi);
    const bool df = task::docked_f(tf, ef.e_d, ef.x_t, ef.e_psi, u);
    const bool dd = task::docked(tc, task::errors(tc, x, y, psi), u);
    const bool nb = task::near_boundary(tf, ef.e_d, ef.x_t, ef.e_psi, x, y, psi) != 0;
    near += nb;
    if (df != dd) {
      ++disagree;
      ASSERT_TRUE(nb) << "x=" << x << " y=" << y << " psi=" << psi << " u=" << u;
    }
  }
  EXPECT_GT(disagree, 0);     // the test does reach the float/double disagreements
  EXPECT_LT(near, 300000 * 9 / 10);  // and near_boundary is not simply always on
  std::printf("near %d, float/double disagreements %d of 300000\n", near, disagree);
}

TEST(DockingEnvFast, SuccessDecisionsMatchTheDoubleReferenceAtBoundaries) {
  // Vessels placed so that after one step they sit within a few float ulps of e_d = 1, u = 0.2 or
  // e_psi = +-45 deg (everything else inside the acceptance region): the env's outcome must be the
  // double reference's decision on the post-step state, computed here with a copy of the kernel.
  // Some of these cases are decided wrongly by float arithmetic alone (checked below), so this
  // exercises the env's near-boundary fallback to the double functions.
  TaskConfig cfg;
  cfg.sensors.enabled = false;
  const int n = 576;
  DockingEnv env(cfg, n, 1, 2);
  const task::TaskConstants tc = task::TaskConstants::from(cfg);
  const KernelConstants<float> kc = make_kernel_constants<float>(env.model());
  StepOptions opts;
  opts.h = cfg.sim.h;
  opts.substeps = cfg.sim.substeps;
  opts.propeller = cfg.sim.propeller;
  EpisodeInit calm;  // no current, so the kernel copy needs none either
  calm.V_c = 0;
  for (int i = 0; i < n; ++i) env.set_fixed_init(i, calm);
  env.reset(1);

  BatchState<float> copy(1);
  auto one_step = [&](const VesselState& v) {
    copy.set_vessel(0, v);
    copy.set_current(0, 0.0, 0.0);
    copy.n_cmd[0][0] = copy.n_cmd[1][0] = 0.f;
    step(kc, copy, opts, 1);
    return copy.vessel(0);
  };
  std::vector<VesselState> start(n), after(n);
  const rng::Stream rs = rng::Stream::make(11, 0, 0, rng::kUser);
  for (int i = 0; i < n; ++i) {
    const int kind = i % 4, off = (i / 4) % 9 - 4;  // target offset, in float ulps of the quantity
    VesselState v = env.true_state(i);
    v.eta[0] = 0.6; v.eta[1] = 0.2; v.eta[5] = task::kPi; v.nu[0] = 0.1;
    for (int j = 1; j < 6; ++j) v.nu[j] = 0;
    const double ang = rs.uniform(i, -1.0, 1.0);  // direction of the dock -> vessel line (e_d kind)
    for (int it = 0; it < 5; ++it) {  // Newton on the start value to land on the target
      const VesselState a = one_step(v);
      if (kind == 0) {  // e_d = 1 (double) + off ulps, along a random direction
        const double want = 1.0 + off * 0x1.0p-24, have = std::hypot(a.eta[0], a.eta[1]);
        v.eta[0] += (want - have) * std::cos(ang);
        v.eta[1] += (want - have) * std::sin(ang);
        if (it == 0) { v.eta[0] = std::cos(ang); v.eta[1] = std::sin(ang); }
      } else if (kind == 1) {  // u = 0.2
        float t = 0.2f;
        for (int j = 0; j < std::abs(off); ++j) t = std::nextafter(t, off > 0 ? 1.f : 0.f);
        v.nu[0] += t - static_cast<float>(a.nu[0]);
      } else {  // e_psi = -45 deg (psi = pi + 45 deg) or +45 deg
        const double b = task::kPi + (kind == 2 ? 1 : -1) * 45.0 * task::kPi / 180.0;
        float t = static_cast<float>(b);
        for (int j = 0; j < std::abs(off); ++j) t = std::nextafter(t, off > 0 ? 9.f : 0.f);
        v.eta[5] += t - static_cast<float>(a.eta[5]);
      }
      for (int j : {0, 1, 5}) v.eta[j] = static_cast<float>(v.eta[j]);
      v.nu[0] = static_cast<float>(v.nu[0]);
    }
    start[i] = v;
    after[i] = one_step(v);
    env.set_true_state(i, v);
  }
  // Where a plain float decision would be wrong: the cases that need the env's double fallback.
  const task::TaskConstantsF tf = task::TaskConstantsF::from(tc);
  int float_wrong = 0;
  for (int i = 0; i < n; ++i) {
    const VesselState& a = after[i];
    const task::ErrorsF ef = task::errors_f(tf, a.eta[0], a.eta[1], a.eta[5]);
    float_wrong += task::docked_f(tf, ef.e_d, ef.x_t, ef.e_psi, a.nu[0]) !=
                   task::docked(tc, task::errors(tc, a.eta[0], a.eta[1], a.eta[5]), a.nu[0]);
  }
  EXPECT_GT(float_wrong, 0);
  std::vector<float> zero(2 * n, 0.f);
  env.step(zero.data(), zero.size());
  int docked = 0, not_docked = 0;
  for (int i = 0; i < n; ++i) {
    const VesselState& a = after[i];
    const task::Errors e = task::errors(tc, a.eta[0], a.eta[1], a.eta[5]);
    Outcome want = Outcome::running;
    if (task::docked(tc, e, a.nu[0])) want = Outcome::docked;
    else if (task::out_of_bounds(tc, a.eta[0], a.eta[1])) want = Outcome::out_of_bounds;
    ASSERT_EQ(env.outcome()[i], static_cast<std::uint8_t>(want))
        << "env " << i << " kind " << i % 4 << " x=" << a.eta[0] << " u=" << a.nu[0] << " psi=" << a.eta[5];
    (want == Outcome::docked ? docked : not_docked)++;
  }
  // Both sides of every boundary are reached.
  EXPECT_GT(docked, n / 4);
  EXPECT_GT(not_docked, n / 4);
}

// Each float term of the env equals the double formula evaluated on its true states (within float
// rounding), away from the measure-zero switching points of its conditions, over 300 steps of
// random actions. shifted_paid: how many checked steps paid r_epsi with a target heading other than 0.
void expect_reward_terms_follow_the_formulas(const TaskConfig& cfg, int& shifted_paid) {
  const int n = 256;
  shifted_paid = 0;
  DockingEnv env(cfg, n, 4, 2);
  const task::TaskConstants tc = task::TaskConstants::from(cfg);
  std::vector<float> act(2 * n), prev_act(2 * n);
  std::vector<double> e_prev(n);
  for (int i = 0; i < n; ++i) {
    const VesselState v = env.true_state(i);
    e_prev[i] = task::errors(tc, v.eta[0], v.eta[1], v.eta[5]).e_d;
  }
  int checked = 0;
  for (int k = 0; k < 300; ++k) {
    for (int i = 0; i < n; ++i) {
      act[2 * i] = rng::random_action(3, i, k, 0);
      act[2 * i + 1] = rng::random_action(3, i, k, 1);
    }
    std::vector<int> steps_before(n);
    std::vector<double> target(n);  // r_epsi's target from the current acting during the step
    for (int i = 0; i < n; ++i) {
      steps_before[i] = env.episode_step(i);
      target[i] = task::heading_target(tc, env.current_speed(i), env.current_dir(i));
    }
    env.step(act.data(), act.size());
    for (int i = 0; i < n; ++i) {
      if (env.outcome()[i] != 0 || steps_before[i] == 0) {  // ended, or first step (a_prev from init)
        const VesselState v = env.true_state(i);
        e_prev[i] = task::errors(tc, v.eta[0], v.eta[1], v.eta[5]).e_d;
        continue;
      }
      const VesselState v = env.true_state(i);
      const task::Errors e = task::errors(tc, v.eta[0], v.eta[1], v.eta[5]);
      const double da = std::abs(double(act[2 * i]) - prev_act[2 * i]) + std::abs(double(act[2 * i + 1]) - prev_act[2 * i + 1]);
      const task::Reward r = task::shaping(tc, e, e_prev[i], v.nu[0], env.episode_step(i), da, target[i]);
      const bool switching = std::abs(e.e_d - e_prev[i]) < 1e-5 || std::abs(e.e_d - tc.e_d_near) < 1e-5 ||
                             std::abs(std::abs(e.e_psi) - task::kPi / 2) < 1e-5;
      e_prev[i] = e.e_d;
      if (switching) continue;
      const double tol = 1e-5;
      ASSERT_NEAR(env.reward_term(kRewDistance)[i], r.ed, tol * (1 + std::abs(r.ed)));
      // e_d_dot = (e_d - e_prev) / h amplifies the float rounding of e_d by 1 / h = 20 (times K).
      ASSERT_NEAR(env.reward_term(kRewApproachRate)[i], r.ed_dot, 2e-4 * (1 + std::abs(r.ed_dot)));
      ASSERT_NEAR(env.reward_term(kRewHeading)[i], r.epsi, tol * (1 + std::abs(r.epsi)));
      ASSERT_NEAR(env.reward_term(kRewSurge)[i], r.u, 1e-4 * (1 + std::abs(r.u)));
      ASSERT_NEAR(env.reward_term(kRewTime)[i], r.n, tol * (1 + std::abs(r.n)));
      ASSERT_NEAR(env.reward_term(kRewThrustRate)[i], r.adot, tol * (1 + std::abs(r.adot)));
      ASSERT_NEAR(env.reward_term(kRewOverspeed)[i], r.over, tol * (1 + std::abs(r.over)));
      ++checked;
      if (r.epsi > 1e-3 && target[i] != 0.0) ++shifted_paid;
    }
    prev_act = act;
  }
  EXPECT_GT(checked, 300 * n / 2);
}

TEST(DockingEnvFast, RewardTermsFollowTheFormulasOnTheTrueState) {
  int shifted = -1;
  expect_reward_terms_follow_the_formulas(TaskConfig{}, shifted);
  EXPECT_EQ(shifted, 0);  // the thesis's target: e_psi = 0
}

TEST(DockingEnvFast, HeadingRewardFollowsItsTargetInTheCurrent) {
  // reward.epsi_to_current: r_epsi pays for the heading target of the current acting during the
  // step (task::heading_target()). Starts within e_d_near of the dock, so that r_epsi is paid, in
  // strong cross currents, so that the target is mostly not 0.
  TaskConfig cfg;
  cfg.reward.epsi_to_current = true;
  cfg.init.x0_min = 1.5;
  cfg.init.x0_max = 2.5;
  cfg.init.y0_min = -1.5;
  cfg.init.y0_max = 1.5;
  cfg.current.speed_min = 0.3;
  int shifted = 0;
  expect_reward_terms_follow_the_formulas(cfg, shifted);
  EXPECT_GT(shifted, 1000);
}
