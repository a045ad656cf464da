// The docking task's pure functions (include/otter/docking_task.hpp): the psi0 range of §2 and the
// time base of the shaping terms (reward.time_base_s).
#include <gtest/gtest.h>

#include <cmath>
#include <cstring>

#include "otter/config.hpp"
#include "otter/docking_task.hpp"

using namespace otter;

namespace {
bool same_bits(double a, double b) { return std::memcmp(&a, &b, sizeof a) == 0; }
// The shaping amplitudes, which reward.time_base_s scales.
constexpr double task::TaskConstants::*kAmplitudes[] = {
    &task::TaskConstants::C_ed, &task::TaskConstants::C_edd, &task::TaskConstants::C_epsi, &task::TaskConstants::C_u,
    &task::TaskConstants::C_n,  &task::TaskConstants::C_adot, &task::TaskConstants::alpha};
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
