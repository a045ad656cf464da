// The docking task's pure functions (include/otter/docking_task.hpp): the start draws and psi0
// range of §2, the time base of the shaping terms (reward.time_base_s), the speed limit r_over and
// the observation decoding.
#include <gtest/gtest.h>

#include <cmath>
#include <cstring>

#include "otter/config.hpp"
#include "otter/docking_env.hpp"
#include "otter/docking_task.hpp"
#include "otter/rng.hpp"

using namespace otter;

namespace {
bool same_bits(double a, double b) { return std::memcmp(&a, &b, sizeof a) == 0; }
// The shaping amplitudes, which reward.time_base_s scales.
constexpr double task::TaskConstants::*kAmplitudes[] = {
    &task::TaskConstants::C_ed, &task::TaskConstants::C_edd, &task::TaskConstants::C_epsi, &task::TaskConstants::C_u,
    &task::TaskConstants::C_n,  &task::TaskConstants::C_adot, &task::TaskConstants::alpha,
    &task::TaskConstants::C_over};
}  // namespace

TEST(Psi0Range, BySideIsEquation63) {
  const task::Range left = task::psi0_range(180.0, 30.0, true, -0.5);
  EXPECT_EQ(left.lo, 150.0);
  EXPECT_EQ(left.hi, 180.0);
  const task::Range right = task::psi0_range(180.0, 30.0, true, 0.0);  // y0 >= 0: the right half
  EXPECT_EQ(right.lo, 180.0);
  EXPECT_EQ(right.hi, 210.0);
}

TEST(Psi0Range, EitherSideCoversTheWholeSpan) {
  for (double y0 : {-4.0, 0.0, 4.0}) {
    const task::Range r = task::psi0_range(180.0, 30.0, false, y0);
    EXPECT_EQ(r.lo, 150.0);
    EXPECT_EQ(r.hi, 210.0);
  }
}

// time_base_s = 0 leaves every constant as the config gives it (the thesis); at h equal to the
// period it changes no bit; at h = 0.02 with a 0.05 s period every shaping amplitude is 0.4 times
// as large, so each term is, and the terminal rewards and the shapes (K, s_*, beta) are untouched.
TEST(ShapingPeriod, ScalesEveryShapingTermByHOverThePeriod) {
  TaskConfig c;  // case 3 numbers
  c.sim.h = 0.05;
  c.reward.alpha = 0.5;
  c.reward.C_over = 4.0;
  const task::TaskConstants per_step = task::TaskConstants::from(c);
  c.reward.time_base_s = 0.05;
  const task::TaskConstants same_h = task::TaskConstants::from(c);
  for (auto f : kAmplitudes) EXPECT_TRUE(same_bits(per_step.*f, same_h.*f));

  c.sim.h = 0.02;
  const task::TaskConstants fast = task::TaskConstants::from(c);
  c.reward.time_base_s = 0.0;
  const task::TaskConstants fast_thesis = task::TaskConstants::from(c);
  for (auto f : kAmplitudes) EXPECT_NEAR(fast.*f, 0.4 * (fast_thesis.*f), 1e-15);
  EXPECT_EQ(fast.K, fast_thesis.K);
  EXPECT_EQ(fast.s_ed, fast_thesis.s_ed);
  EXPECT_EQ(fast.beta, fast_thesis.beta);
  EXPECT_EQ(fast.dock_bonus, fast_thesis.dock_bonus);
  EXPECT_EQ(fast.fail_penalty, fast_thesis.fail_penalty);

  // The same second of behaviour earns the same: 2.5 steps of 0.02 s pay what one 0.05 s step pays.
  const task::Errors e = task::errors(fast, 2.0, 0.5, 3.1);
  const task::Reward r50 = task::shaping(fast, e, e.e_d + 0.004, 0.3, 100, 0.0);
  c.sim.h = 0.05;
  c.reward.time_base_s = 0.05;
  const task::TaskConstants slow = task::TaskConstants::from(c);
  const task::Reward r20 = task::shaping(slow, e, e.e_d + 0.01, 0.3, 100, 0.0);  // same e_d_dot
  EXPECT_NEAR(2.5 * (r50.ed + r50.ed_dot + r50.epsi + r50.u), r20.ed + r20.ed_dot + r20.epsi + r20.u, 1e-12);
}

// r_over = C_over max(0, |u| - u_over): nothing up to the limit, linear above it, either direction,
// and nothing at all with C_over = 0 (the thesis).
TEST(SpeedLimit, CostsOnlyAboveTheLimit) {
  TaskConfig c;
  c.reward.C_over = 4.0;
  c.reward.u_over = 1.5;
  const task::TaskConstants t = task::TaskConstants::from(c);
  const task::Errors e = task::errors(t, 6.0, 1.0, 3.0);
  auto over = [&](double u) { return task::shaping(t, e, e.e_d + 0.01, u, 10, 0.0).over; };
  EXPECT_EQ(over(0.0), 0.0);
  EXPECT_EQ(over(1.5), 0.0);
  EXPECT_EQ(over(-1.5), 0.0);
  EXPECT_NEAR(over(2.0), 4.0 * 0.5, 1e-12);
  EXPECT_NEAR(over(3.0), 4.0 * 1.5, 1e-12);
  EXPECT_NEAR(over(-2.5), 4.0 * 1.0, 1e-12);
  // It enters the total as a cost.
  const task::Reward r = task::shaping(t, e, e.e_d + 0.01, 2.5, 10, 0.0);
  EXPECT_NEAR(r.total(), r.ed + r.ed_dot + r.epsi + r.u - r.n - r.adot - 4.0, 1e-12);
  c.reward.C_over = 0.0;
  const task::TaskConstants off = task::TaskConstants::from(c);
  EXPECT_EQ(task::shaping(off, e, e.e_d + 0.01, 3.0, 10, 0.0).over, 0.0);
}

// heading_target(): r_epsi's target is 0 in the thesis's task, and with reward.epsi_to_current the
// heading error closest to 0 whose cross current is at most epsi_cross_max, within the limit.
TEST(HeadingTarget, PointsDownCurrentOnlyAsFarAsTheCrossCurrentNeeds) {
  TaskConfig c;
  const double deg = task::kPi / 180.0;
  const task::TaskConstants off = task::TaskConstants::from(c);
  EXPECT_EQ(task::heading_target(off, 0.5, 120.0 * deg), 0.0);
  c.reward.epsi_to_current = true;  // epsi_cross_max 0.1 m/s, epsi_target_max 40 deg, psi_d 180 deg
  const task::TaskConstants t = task::TaskConstants::from(c);
  auto target_deg = [&](double V, double beta_deg) { return task::heading_target(t, V, beta_deg * deg) / deg; };
  // Along the dock line, or too weak to matter: straight in.
  EXPECT_EQ(target_deg(0.5, 180.0), 0.0);
  EXPECT_EQ(target_deg(0.1, 120.0), 0.0);
  EXPECT_EQ(target_deg(0.0, 200.0), 0.0);
  // 0.5 m/s towards 150 deg: d = ssa(180 - 150) = 30 deg, band half width asin(0.2) = 11.54 deg.
  const double w = std::asin(0.2) / deg;
  EXPECT_NEAR(target_deg(0.5, 150.0), 30.0 - w, 1e-9);
  EXPECT_NEAR(target_deg(0.5, 210.0), -(30.0 - w), 1e-9);  // mirror image
  // At the target the cross current is exactly epsi_cross_max.
  const double e = task::heading_target(t, 0.5, 150.0 * deg), psi = t.psi_d - e;
  EXPECT_NEAR(std::abs(0.5 * std::sin(150.0 * deg - psi)), 0.1, 1e-12);
  // 0.2 m/s towards 140 deg: a wide band, asin(0.5) = 30 deg, so only 10 deg down-current.
  EXPECT_NEAR(target_deg(0.2, 140.0), 10.0, 1e-9);
  // 0.5 m/s towards 120 deg wants 60 - 11.5 = 48.5 deg: limited to 40.
  EXPECT_NEAR(target_deg(0.5, 120.0), 40.0, 1e-9);
  EXPECT_NEAR(target_deg(0.5, 240.0), -40.0, 1e-9);
  // r_epsi pays its full amplitude at the target and less straight in.
  const task::Errors at = task::errors(t, 2.0, 0.0, t.psi_d - 40.0 * deg);
  const task::Errors straight = task::errors(t, 2.0, 0.0, t.psi_d);
  EXPECT_NEAR(task::shaping(t, at, 2.1, 0.2, 10, 0.0, 40.0 * deg).epsi, t.C_epsi, 1e-12);
  EXPECT_LT(task::shaping(t, straight, 2.1, 0.2, 10, 0.0, 40.0 * deg).epsi, 1e-3 * t.C_epsi);  // exp(-8.4)
  EXPECT_NEAR(task::shaping(t, straight, 2.1, 0.2, 10, 0.0).epsi, t.C_epsi, 1e-12);
}

// decode_observation() undoes observation() (x2 and x1) up to float rounding of the scaled row.
TEST(Observation, DecodeInvertsTheScaling) {
  for (bool measured : {true, false}) {
    TaskConfig c;
    c.obs.measured_current = measured;
    const task::TaskConstants t = task::TaskConstants::from(c);
    float row[10] = {};
    task::observation(t, 4.0, -1.5, 3.0, 0.9, -0.05, 0.1, 0.35, 2.5, 120, row);
    const task::Measured m = task::decode_observation(t, row);
    EXPECT_NEAR(m.x_t, 4.0, 1e-6);
    EXPECT_NEAR(m.y_t, -1.5, 1e-6);
    EXPECT_NEAR(m.e_d, std::hypot(4.0, 1.5), 1e-6);
    EXPECT_NEAR(m.e_psi, task::ssa(t.psi_d - 3.0), 1e-6);
    EXPECT_NEAR(m.u, 0.9, 1e-6);
    EXPECT_NEAR(m.v, -0.05, 1e-6);
    EXPECT_NEAR(m.r, 0.1, 1e-6);
    EXPECT_NEAR(m.V_c, measured ? 0.35 : 0.0, 1e-6);
    EXPECT_NEAR(m.beta_c, measured ? 2.5 : 0.0, 1e-6);
  }
}

// draw_init(): every draw inside its range, psi0 by side when asked, no current when disabled; and
// it is what the env starts its episodes from.
TEST(DrawInit, DrawsInsideTheRangesAndIsWhatTheEnvUses) {
  TaskConfig c;
  c.init.psi0_by_side = true;
  const task::TaskConstants t = task::TaskConstants::from(c);
  for (std::uint64_t e = 0; e < 2000; ++e) {
    const EpisodeInit in = task::draw_init(t, rng::Stream::make(3, e, 0, rng::kInit));
    EXPECT_GE(in.x0, 5.0);
    EXPECT_LE(in.x0, 9.5);
    EXPECT_GE(in.y0, -4.0);
    EXPECT_LE(in.y0, 4.0);
    const double lo = in.y0 < 0 ? task::deg2rad(150) : task::deg2rad(180);
    EXPECT_GE(in.psi0, lo - 1e-12);
    EXPECT_LE(in.psi0, lo + task::deg2rad(30) + 1e-12);
    EXPECT_GE(in.u0, 0.8);
    EXPECT_LE(in.u0, 1.2);
    EXPECT_GE(in.V_c, 0.0);
    EXPECT_LE(in.V_c, 0.5);
    EXPECT_GE(in.beta_c, task::deg2rad(120) - 1e-12);
    EXPECT_LE(in.beta_c, task::deg2rad(240) + 1e-12);
  }
  c.current.enabled = false;
  const task::TaskConstants still = task::TaskConstants::from(c);
  const EpisodeInit calm = task::draw_init(still, rng::Stream::make(3, 0, 0, rng::kInit));
  EXPECT_EQ(calm.V_c, 0.0);
  EXPECT_EQ(calm.beta_c, task::deg2rad(c.obs.current_dir_center_deg));

  DockingEnv env(c, 20, 11, 1);
  env.reset(11);
  for (int i = 0; i < 20; ++i) {
    const EpisodeInit want = task::draw_init(still, rng::Stream::make(11, static_cast<std::uint64_t>(i), 0, rng::kInit));
    EXPECT_EQ(env.episode_init(i).x0, want.x0);
    EXPECT_EQ(env.episode_init(i).psi0, want.psi0);
    EXPECT_EQ(env.episode_init(i).u0, want.u0);
  }
}
