// Sensor faults ([faults], docs/docking-task.md §4a): each kind against its model (dropouts hold
// the previous measurement exactly and occupy the fraction the Markov chain predicts, outliers have
// the set size, the bias walks as sigma sqrt(t) whatever h, a frozen heading holds, a DVL outage
// holds or zeroes, the delay returns the position of k steps before), the validity flags, faults
// that change the observations only, determinism over threads and batch sizes, snapshots taken
// mid-fault, the suite, and the config errors.
#include <gtest/gtest.h>

#include <cmath>
#include <cstring>
#include <string>
#include <vector>

#include "otter/docking_env.hpp"
#include "otter/eval/suite.hpp"
#include "otter/rng.hpp"
#include "otter_paths.hpp"
#include "test_util.hpp"

using namespace otter;

namespace {

constexpr double kPi = 3.14159265358979323846;

// Faults on with every kind at zero; the tests switch on the kind they look at.
TaskConfig quiet(double h = 0.05) {
  TaskConfig c;
  c.sim.h = h;
  c.sim.max_steps = 100000;
  test_util::faults_on_all_zero(c.faults);
  c.obs.valid_flags = true;
  // A large world: a vessel left with zero thrust creeps ahead (its trim pitch gives a little
  // surge force), so the parked vessels of the long runs start far from every boundary.
  c.world.x_max = 1000.0;
  c.world.y_min = -1000.0;
  c.world.y_max = 1000.0;
  return c;
}

// Every kind on, strongly, for the determinism and snapshot tests.
TaskConfig all_on() {
  TaskConfig c;
  c.faults.enabled = true;
  c.faults.pos_dropout_rate = 0.5;
  c.faults.pos_dropout_mean_s = 1.0;
  c.faults.pos_outlier_prob = 0.05;
  c.faults.pos_bias_sigma = 0.1;
  c.faults.pos_delay_steps = 3;
  c.faults.psi_freeze_rate = 0.5;
  c.faults.psi_freeze_mean_s = 1.0;
  c.faults.dvl_dropout_rate = 0.5;
  c.faults.dvl_dropout_mean_s = 1.0;
  c.obs.valid_flags = true;
  return c;
}

// n vessels at rest x0 out, heading north, away from the dock, no current: with zero thrust they
// creep ahead at under 0.1 m/s, so in quiet()'s world nothing ends them.
void park(DockingEnv& env, std::uint64_t seed, double x0 = 500.0) {
  for (int i = 0; i < env.num_envs(); ++i) env.set_fixed_init(i, EpisodeInit{x0, 0.0, 0.0, 0.0, 0.0, 0.0});
  env.reset(seed);
}

std::vector<float> row(const DockingEnv& env, int i) {
  const float* o = env.obs() + static_cast<std::size_t>(i) * env.obs_dim();
  return std::vector<float>(o, o + env.obs_dim());
}

bool same_bits(float a, float b) { return std::memcmp(&a, &b, sizeof a) == 0; }

// Two runs' observation rows, bit for bit.
void expect_same_observations(const std::vector<std::vector<float>>& a, const std::vector<std::vector<float>>& b) {
  ASSERT_EQ(a.size(), b.size());
  for (std::size_t k = 0; k < a.size(); ++k)
    for (std::size_t j = 0; j < a[k].size(); ++j)
      ASSERT_TRUE(same_bits(a[k][j], b[k][j])) << "observation " << k << " entry " << j;
}

std::vector<float> random_actions(int n, std::uint64_t step) {
  std::vector<float> a(2 * n);
  for (int i = 0; i < n; ++i)
    for (int j = 0; j < 2; ++j) a[2 * i + j] = rng::random_action(7, i, step, j);
  return a;
}

// The stationary-start-corrected expected faulty fraction of observations 0..T of a two-state
// chain that starts valid, cannot fault at 0, and moves with p_on / p_off per observation:
// P(faulty at n) = pi (1 - rho^n), pi = p_on / (p_on + p_off), rho = 1 - p_on - p_off.
double expected_fraction(double rate, double mean_s, double h, int T) {
  const double p_on = -std::expm1(-rate * h), p_off = -std::expm1(-h / mean_s);
  const double pi = p_on / (p_on + p_off), rho = 1 - p_on - p_off;
  double s = 0;
  for (int n = 0; n <= T; ++n) s += pi * (1 - std::pow(rho, n));
  return s / (T + 1);
}

// Mean and standard error of per-env values.
void mean_se(const std::vector<double>& v, double& m, double& se) {
  m = 0;
  for (double x : v) m += x;
  m /= v.size();
  double var = 0;
  for (double x : v) var += (x - m) * (x - m);
  var /= (v.size() - 1);
  se = std::sqrt(var / v.size());
}

}  // namespace

TEST(SensorFaults, OffByDefaultAndInTheShippedCases) {
  EXPECT_FALSE(TaskConfig{}.faults.enabled);
  EXPECT_FALSE(TaskConfig{}.obs.valid_flags);
  for (const char* name : {"case1", "case2", "case3_dvl", "case3_unknown"}) {
    const TaskConfig c = load_task_config(std::string(OTTER_SOURCE_DIR) + "/configs/" + name + ".toml");
    EXPECT_FALSE(c.faults.enabled) << name;
    EXPECT_FALSE(c.obs.valid_flags) << name;
    // The files list the documented defaults (the faults suite's strengths).
    FaultConfig d;
    EXPECT_EQ(c.faults.pos_dropout_rate, d.pos_dropout_rate) << name;
    EXPECT_EQ(c.faults.dvl_dropout_mean_s, d.dvl_dropout_mean_s) << name;
    EXPECT_EQ(c.faults.pos_delay_steps, d.pos_delay_steps) << name;
  }
}

// Disabled faults, whatever their strengths, and enabled faults with every kind at zero both give
// the observations of the default env bit for bit (the off path is the code of before).
TEST(SensorFaults, OffAndAllZeroAreBitwiseTheDefault) {
  TaskConfig base;
  TaskConfig off = all_on();
  off.faults.enabled = false;
  off.obs.valid_flags = false;
  TaskConfig zero = quiet(base.sim.h);
  zero.sim.max_steps = base.sim.max_steps;
  zero.world = base.world;
  zero.obs.valid_flags = false;
  const int n = 37;
  DockingEnv a(base, n, 5, 1), b(off, n, 5, 1), c(zero, n, 5, 1);
  for (int k = 0; k < 300; ++k) {
    ASSERT_EQ(std::memcmp(a.obs(), b.obs(), sizeof(float) * n * a.obs_dim()), 0) << "step " << k;
    ASSERT_EQ(std::memcmp(a.obs(), c.obs(), sizeof(float) * n * a.obs_dim()), 0) << "step " << k;
    const std::vector<float> act = random_actions(n, k);
    a.step(act.data(), act.size());
    b.step(act.data(), act.size());
    c.step(act.data(), act.size());
    ASSERT_EQ(std::memcmp(a.reward(), c.reward(), sizeof(float) * n), 0);
  }
}

// Faults change what the policy sees, never the true state, reward or outcome.
TEST(SensorFaults, TrueStateRewardAndOutcomeUntouched) {
  TaskConfig clean = all_on();
  clean.faults.enabled = false;
  const int n = 40;
  DockingEnv a(clean, n, 3, 1), b(all_on(), n, 3, 1);
  bool obs_differ = false;
  for (int k = 0; k < 600; ++k) {
    const std::vector<float> act = random_actions(n, k);
    a.step(act.data(), act.size());
    b.step(act.data(), act.size());
    ASSERT_EQ(std::memcmp(a.reward(), b.reward(), sizeof(float) * n), 0) << "step " << k;
    ASSERT_EQ(std::memcmp(a.outcome(), b.outcome(), n), 0);
    for (int i = 0; i < n; ++i) ASSERT_EQ(a.state().eta[0][i], b.state().eta[0][i]);
    obs_differ |= std::memcmp(a.obs(), b.obs(), sizeof(float) * n * a.obs_dim()) != 0;
  }
  EXPECT_TRUE(obs_differ);
}

TEST(SensorFaults, ValidityFlagsLayout) {
  for (bool mc : {false, true}) {
    TaskConfig c;
    c.obs.measured_current = mc;
    c.obs.valid_flags = true;
    DockingEnv env(c, 20, 1, 1);
    const int base = mc ? 10 : 8;
    ASSERT_EQ(env.obs_dim(), base + 2);
    EXPECT_EQ(task::TaskConstants::from(c).obs_dim(), base + 2);
    // Without faults both flags are 1, and the leading entries are those of the flagless env.
    c.obs.valid_flags = false;
    DockingEnv ref(c, 20, 1, 1);
    for (int k = 0; k < 50; ++k) {
      for (int i = 0; i < 20; ++i) {
        const std::vector<float> r = row(env, i), q = row(ref, i);
        EXPECT_EQ(r[base], 1.f);
        EXPECT_EQ(r[base + 1], 1.f);
        for (int j = 0; j < base; ++j) ASSERT_TRUE(same_bits(r[j], q[j]));
      }
      const std::vector<float> act = random_actions(20, k);
      env.step(act.data(), act.size());
      ref.step(act.data(), act.size());
    }
  }
}

// GNSS dropout: while it lasts the position entries repeat the previous observation exactly and
// the validity flag is 0; the faulty fraction and the mean outage match the Markov chain.
TEST(SensorFaults, PositionDropoutHoldsAndMatchesTheChain) {
  TaskConfig c = quiet();
  c.faults.pos_dropout_rate = 0.2;
  c.faults.pos_dropout_mean_s = 2.0;
  const int n = 64, T = 2000;
  DockingEnv env(c, n, 11, 1);
  park(env, 11);
  std::vector<std::vector<float>> prev(n);
  for (int i = 0; i < n; ++i) prev[i] = row(env, i);
  std::vector<double> frac(n, 0.0);
  std::vector<float> zero(2 * n, 0.f);
  long held = 0, fresh_differs = 0, fresh = 0;
  for (int k = 1; k <= T; ++k) {
    env.step(zero.data(), zero.size());
    for (int i = 0; i < n; ++i) {
      ASSERT_EQ(env.outcome()[i], 0) << "env " << i << " step " << k << " x " << env.final_state(i).eta[0] << " u "
                                     << env.final_state(i).nu[0];
      const std::vector<float> r = row(env, i);
      const bool drop = env.fault_flags(i) & (1u << kFaultPosDropout);
      EXPECT_EQ(r[10], drop ? 0.f : 1.f);
      EXPECT_EQ(r[11], 1.f);
      if (drop) {
        ++held;
        for (int j : {0, 1, 6}) ASSERT_TRUE(same_bits(r[j], prev[i][j])) << "env " << i << " step " << k;
      } else {
        ++fresh;
        fresh_differs += r[0] != prev[i][0];
      }
      EXPECT_EQ(env.fault_flags(i) & ~1u, 0u);
      frac[i] += drop;
      prev[i] = r;
    }
  }
  EXPECT_GT(held, 1000);
  EXPECT_GT(fresh_differs, 0.99 * fresh);  // valid measurements carry fresh noise
  for (double& f : frac) f /= (T + 1);
  double m, se;
  mean_se(frac, m, se);
  const double want = expected_fraction(0.2, 2.0, 0.05, T);
  EXPECT_NEAR(m, want, 4 * se) << "faulty fraction, chain predicts " << want;
  // Mean outage: faulty observations per onset, against 1 / p_off steps (outages cut by the end
  // of the run make it a little shorter; the bound is a few standard errors of the geometric law).
  long events = 0, steps = 0;
  for (int i = 0; i < n; ++i) {
    events += env.fault_record(i).events[kFaultPosDropout];
    steps += env.fault_record(i).steps[kFaultPosDropout];
  }
  const double p_off = -std::expm1(-0.05 / 2.0), mean_steps = 1 / p_off;
  const double sd = std::sqrt(1 - p_off) / p_off;
  EXPECT_NEAR(static_cast<double>(steps) / events, mean_steps, 5 * sd / std::sqrt(events)) << events << " outages";
}

// obs.dead_reckoning: through a GNSS dropout the observed position follows the moving vessel (the
// last fix propagated with the measured u, v and psi), where the plain hold falls behind it; away
// from dropouts, and with the key off, the observations are the hold's bit for bit.
TEST(SensorFaults, DeadReckoningFollowsTheVesselThroughADropout) {
  double err_max[2] = {0, 0}, err_sum[2] = {0, 0};
  long held[2] = {0, 0};
  std::vector<std::vector<float>> fresh_obs[2];
  for (int dr = 0; dr < 2; ++dr) {
    TaskConfig c = quiet();
    c.faults.pos_dropout_rate = 0.2;
    c.faults.pos_dropout_mean_s = 2.0;
    c.obs.dead_reckoning = dr == 1;
    const int n = 16, T = 1200;
    DockingEnv env(c, n, 17, 1);
    // Under way at 1 m/s, heading 30 deg, turning gently (both propellers ahead, unequal).
    for (int i = 0; i < n; ++i) env.set_fixed_init(i, EpisodeInit{500.0, 0.0, kPi / 6, 1.0, 0.0, 0.0});
    env.reset(17);
    std::vector<float> act(2 * n);
    for (int i = 0; i < n; ++i) {
      act[2 * i] = 0.55f;
      act[2 * i + 1] = 0.45f;
    }
    const double pos = c.obs.pos_scale;
    for (int k = 1; k <= T; ++k) {
      env.step(act.data(), act.size());
      for (int i = 0; i < n; ++i) {
        ASSERT_EQ(env.outcome()[i], 0) << "env " << i << " step " << k;
        const std::vector<float> r = row(env, i);
        const bool drop = env.fault_flags(i) & (1u << kFaultPosDropout);
        EXPECT_EQ(r[10], drop ? 0.f : 1.f);
        if (!drop) {
          if (i == 0) fresh_obs[dr].push_back(r);
          continue;
        }
        const VesselState s = env.true_state(i);
        const double ex = r[0] * pos + c.world.x_d - s.eta[0], ey = r[1] * pos + c.world.y_d - s.eta[1];
        const double e = std::hypot(ex, ey);
        err_max[dr] = std::max(err_max[dr], e);
        err_sum[dr] += e;
        ++held[dr];
      }
    }
  }
  ASSERT_GT(held[0], 1000);
  EXPECT_EQ(held[0], held[1]);  // the same dropouts: dead reckoning draws nothing
  // The hold is metres behind a vessel at about 1 m/s; dead reckoning stays within a few of the
  // fix's noise (0.02 m) plus the float rounding of the integration.
  EXPECT_GT(err_sum[0] / held[0], 0.5);
  EXPECT_LT(err_sum[1] / held[1], 0.05) << "mean error through the dropouts";
  EXPECT_LT(err_max[1], 0.15) << "largest error through the dropouts";
  expect_same_observations(fresh_obs[0], fresh_obs[1]);  // valid fixes: the same with or without the key
}

// obs.gnss_velocity: through a DVL dropout the observed u, v are the GNSS receiver's, within its
// noise of the vessel's, where the held values fall behind an accelerating, turning vessel; outside
// DVL dropouts the observations are the hold's bit for bit.
TEST(SensorFaults, GnssVelocityFollowsTheVesselThroughADvlDropout) {
  double err_sum[2] = {0, 0}, err_max[2] = {0, 0};
  long out[2] = {0, 0};
  std::vector<std::vector<float>> valid_obs[2];
  for (int gv = 0; gv < 2; ++gv) {
    TaskConfig c = quiet();
    c.faults.dvl_dropout_rate = 0.3;
    c.faults.dvl_dropout_mean_s = 3.0;
    c.obs.gnss_velocity = gv == 1;
    const int n = 16, T = 800;
    DockingEnv env(c, n, 19, 1);
    // From rest, both propellers ahead and unequal: the vessel speeds up to over 1 m/s while it
    // turns, so the velocity of a dropout's start is soon stale.
    for (int i = 0; i < n; ++i) env.set_fixed_init(i, EpisodeInit{500.0, 0.0, 0.0, 0.0, 0.0, 0.0});
    env.reset(19);
    std::vector<float> act(2 * n);
    for (int k = 1; k <= T; ++k) {
      const float a = k < 400 ? 0.9f : -0.3f;  // then it slows down again
      for (int i = 0; i < n; ++i) {
        act[2 * i] = a;
        act[2 * i + 1] = 0.8f * a;
      }
      env.step(act.data(), act.size());
      for (int i = 0; i < n; ++i) {
        ASSERT_EQ(env.outcome()[i], 0) << "env " << i << " step " << k;
        const std::vector<float> r = row(env, i);
        for (float x : r) ASSERT_TRUE(std::isfinite(x));
        const bool dd = env.fault_flags(i) & (1u << kFaultDvlDropout);
        EXPECT_EQ(r[11], dd ? 0.f : 1.f);
        if (!dd) {
          if (i == 0) valid_obs[gv].push_back(r);
          continue;
        }
        const VesselState s = env.true_state(i);
        const double e = std::hypot(r[3] * c.obs.u_scale - s.nu[0], r[4] * c.obs.v_scale - s.nu[1]);
        err_sum[gv] += e;
        err_max[gv] = std::max(err_max[gv], e);
        ++out[gv];
      }
    }
  }
  ASSERT_GT(out[0], 1000);
  EXPECT_EQ(out[0], out[1]);  // the same dropouts: the receiver's noise has its own draws
  std::printf("DVL dropouts: %ld observations; |error| of u, v: held mean %.3f max %.3f, GNSS velocity mean %.3f max %.3f m/s\n",
              out[0], err_sum[0] / out[0], err_max[0], err_sum[1] / out[1], err_max[1]);
  // The magnitude of a 2-D normal error of 0.05 m/s per component has a mean of 0.063 m/s.
  EXPECT_GT(err_sum[0] / out[0], 0.15);
  EXPECT_NEAR(err_sum[1] / out[1], 0.05 * std::sqrt(kPi / 2), 0.01);
  EXPECT_LT(err_sum[1] / out[1], 0.5 * err_sum[0] / out[0]);
  expect_same_observations(valid_obs[0], valid_obs[1]);
}

// Outliers: exactly the set size from the true position (noise off), one observation each, at the
// set probability, in directions without a preference.
TEST(SensorFaults, OutliersHaveTheSetSize) {
  TaskConfig c = quiet();
  c.sensors.enabled = false;
  c.faults.pos_outlier_prob = 0.05;
  c.faults.pos_outlier_size = 4.0;
  const int n = 50, T = 1000;
  DockingEnv env(c, n, 4, 1);
  park(env, 4);
  const task::TaskConstants tc = task::TaskConstants::from(c);
  std::vector<float> zero(2 * n, 0.f);
  long outliers = 0, total = 0;
  double sum_dx = 0, sum_dy = 0;
  for (int k = 1; k <= T; ++k) {
    env.step(zero.data(), zero.size());
    for (int i = 0; i < n; ++i) {
      const VesselState s = env.true_state(i);
      const task::Errors e = task::errors(tc, s.eta[0], s.eta[1], s.eta[5]);
      const std::vector<float> r = row(env, i);
      const double dx = r[0] * tc.pos_scale - e.x_t, dy = r[1] * tc.pos_scale - e.y_t;
      const double d = std::hypot(dx, dy);
      const bool out = env.fault_flags(i) & (1u << kFaultPosOutlier);
      EXPECT_NEAR(d, out ? 4.0 : 0.0, 2e-5 * tc.pos_scale) << "env " << i << " step " << k;
      EXPECT_EQ(r[10], 1.f);  // an outlier is not flagged
      if (out) {
        ++outliers;
        sum_dx += dx / d;
        sum_dy += dy / d;
      }
      ++total;
    }
  }
  const double p = static_cast<double>(outliers) / total;
  EXPECT_NEAR(p, 0.05, 5 * std::sqrt(0.05 * 0.95 / total));
  // Uniform directions: the mean unit vector has a standard error of sqrt(1 / (2 K)) per axis.
  EXPECT_NEAR(sum_dx / outliers, 0.0, 5 * std::sqrt(0.5 / outliers));
  EXPECT_NEAR(sum_dy / outliers, 0.0, 5 * std::sqrt(0.5 / outliers));
}

// The bias random walk: var b(t) = sigma^2 t at two times and two step sizes; the observed position
// is the true one moved by exactly the bias.
TEST(SensorFaults, BiasWalkScalesWithSqrtTimeWhateverH) {
  for (double h : {0.05, 0.02}) {
    SCOPED_TRACE("h = " + std::to_string(h));
    TaskConfig c = quiet(h);
    c.sensors.enabled = false;
    c.faults.pos_bias_sigma = 0.1;
    const int n = 2000;
    DockingEnv env(c, n, 8, 1);
    park(env, 8);
    const task::TaskConstants tc = task::TaskConstants::from(c);
    std::vector<float> zero(2 * n, 0.f);
    for (double t : {10.0, 40.0}) {
      const int k_end = static_cast<int>(std::lround(t / h));
      while (env.episode_step(0) < k_end) env.step(zero.data(), zero.size());
      double vx = 0, vy = 0, mx = 0;
      for (int i = 0; i < n; ++i) {
        const double bx = env.fault_bias_x(i), by = env.fault_bias_y(i);
        mx += bx;
        vx += bx * bx;
        vy += by * by;
        const VesselState s = env.true_state(i);
        const task::Errors e = task::errors(tc, s.eta[0], s.eta[1], s.eta[5]);
        const std::vector<float> r = row(env, i);
        EXPECT_NEAR(std::hypot(r[0] * tc.pos_scale - e.x_t, r[1] * tc.pos_scale - e.y_t), std::hypot(bx, by), 1e-4);
      }
      const double want = 0.01 * t;  // sigma^2 t
      const double se = want * std::sqrt(2.0 / n);
      EXPECT_NEAR(vx / n, want, 5 * se) << "t = " << t;
      EXPECT_NEAR(vy / n, want, 5 * se) << "t = " << t;
      EXPECT_NEAR(mx / n, 0.0, 5 * std::sqrt(want / n));
    }
  }
}

// A frozen heading repeats the previous e_psi exactly (noise on) and is not flagged; the other
// entries go on.
TEST(SensorFaults, FrozenHeadingHolds) {
  TaskConfig c = quiet();
  c.faults.psi_freeze_rate = 0.3;
  c.faults.psi_freeze_mean_s = 2.0;
  const int n = 32, T = 1500;
  DockingEnv env(c, n, 12, 1);
  park(env, 12);
  std::vector<std::vector<float>> prev(n);
  for (int i = 0; i < n; ++i) prev[i] = row(env, i);
  std::vector<float> zero(2 * n, 0.f);
  long frozen = 0, moved = 0, free_steps = 0, free_differs = 0;
  std::vector<double> frac(n, 0.0);
  for (int k = 1; k <= T; ++k) {
    env.step(zero.data(), zero.size());
    for (int i = 0; i < n; ++i) {
      const std::vector<float> r = row(env, i);
      const bool fr = env.fault_flags(i) & (1u << kFaultPsiFrozen);
      EXPECT_EQ(r[10], 1.f);
      EXPECT_EQ(r[11], 1.f);
      if (fr) {
        ++frozen;
        ASSERT_TRUE(same_bits(r[2], prev[i][2])) << "env " << i << " step " << k;
        moved += r[0] != prev[i][0];
      } else {
        ++free_steps;
        free_differs += r[2] != prev[i][2];
      }
      frac[i] += fr;
      prev[i] = r;
    }
  }
  EXPECT_GT(frozen, 1000);
  EXPECT_GT(moved, 0.99 * frozen);  // the position is still measured
  EXPECT_GT(free_differs, 0.99 * free_steps);
  for (double& f : frac) f /= (T + 1);
  double m, se;
  mean_se(frac, m, se);
  EXPECT_NEAR(m, expected_fraction(0.3, 2.0, 0.05, T), 4 * se);
}

// DVL outage: u, v and the measured current hold their last values ("hold") or read 0 ("zero");
// the yaw rate and the position go on; the DVL flag is 0 during it.
TEST(SensorFaults, DvlDropoutHoldsOrZeroes) {
  for (DvlDropoutMode mode : {DvlDropoutMode::hold, DvlDropoutMode::zero}) {
    SCOPED_TRACE(to_string(mode));
    TaskConfig c = quiet();
    c.faults.dvl_dropout_rate = 0.3;
    c.faults.dvl_dropout_mean_s = 3.0;
    c.faults.dvl_dropout = mode;
    const int n = 32, T = 1500;
    DockingEnv env(c, n, 13, 1);
    // A current, so that the measured current is not 0 by itself.
    for (int i = 0; i < n; ++i) env.set_fixed_init(i, EpisodeInit{500.0, 0.0, 0.0, 0.0, 0.3, kPi});
    env.reset(13);
    std::vector<std::vector<float>> prev(n);
    for (int i = 0; i < n; ++i) prev[i] = row(env, i);
    std::vector<float> zero(2 * n, 0.f);
    long out = 0, r_moves = 0;
    for (int k = 1; k <= T && out < 3000; ++k) {
      env.step(zero.data(), zero.size());
      for (int i = 0; i < n; ++i) {
        ASSERT_EQ(env.outcome()[i], 0);
        const std::vector<float> r = row(env, i);
        const bool dd = env.fault_flags(i) & (1u << kFaultDvlDropout);
        EXPECT_EQ(r[11], dd ? 0.f : 1.f);
        EXPECT_EQ(r[10], 1.f);
        if (dd) {
          ++out;
          for (int j : {3, 4, 8, 9}) {
            if (mode == DvlDropoutMode::hold) ASSERT_TRUE(same_bits(r[j], prev[i][j])) << "entry " << j << " step " << k;
            else ASSERT_EQ(r[j], 0.f) << "entry " << j;
          }
          r_moves += r[5] != prev[i][5];
        } else if (mode == DvlDropoutMode::zero) {
          EXPECT_NE(r[8], 0.f);
        }
        prev[i] = r;
      }
    }
    EXPECT_GT(out, 1000);
    EXPECT_GT(r_moves, 0.99 * out);
  }
}

// Latency: with noise off, the observed position at step n is the true one of step max(n - k, 0).
TEST(SensorFaults, DelayReturnsThePositionOfKStepsBefore) {
  for (int k : {1, 5}) {
    SCOPED_TRACE("delay " + std::to_string(k));
    TaskConfig c = quiet();
    c.sensors.enabled = false;
    c.faults.pos_delay_steps = k;
    const int n = 20, T = 100;
    DockingEnv env(c, n, 2, 1);
    for (int i = 0; i < n; ++i) env.set_fixed_init(i, EpisodeInit{8.0, -3.0 + 0.1 * i, kPi / 2, 0.5, 0.0, 0.0});
    env.reset(2);
    const task::TaskConstants tc = task::TaskConstants::from(c);
    std::vector<std::vector<VesselState>> truth(n);
    std::vector<float> zero(2 * n, 0.f);
    for (int s = 0; s <= T; ++s) {
      if (s > 0) env.step(zero.data(), zero.size());
      for (int i = 0; i < n; ++i) {
        ASSERT_EQ(env.outcome()[i], 0);
        truth[i].push_back(env.true_state(i));
        const VesselState& d = truth[i][s >= k ? s - k : 0];
        const task::Errors e = task::errors(tc, d.eta[0], d.eta[1], d.eta[5]);
        const std::vector<float> r = row(env, i);
        ASSERT_NEAR(r[0] * tc.pos_scale, e.x_t, 1e-4) << "env " << i << " step " << s;
        ASSERT_NEAR(r[1] * tc.pos_scale, e.y_t, 1e-4) << "env " << i << " step " << s;
        if (s >= k + 2) {  // and not the current one (the vessel moves)
          const VesselState& now = truth[i][s];
          EXPECT_GT(std::hypot(now.eta[0] - d.eta[0], now.eta[1] - d.eta[1]), 1e-3);
        }
      }
    }
  }
}

// No fault makes a non-finite observation: every kind at its strongest, random actions (vessels
// leave the world and restart), many episodes.
TEST(SensorFaults, ObservationsStayFinite) {
  TaskConfig c = all_on();
  c.faults.pos_outlier_prob = 1.0;
  c.faults.pos_outlier_size = 1e4;
  c.faults.pos_bias_sigma = 10.0;
  c.faults.pos_delay_steps = kMaxFaultDelaySteps;
  c.faults.pos_dropout_rate = 100.0;
  c.faults.pos_dropout_mean_s = 1e-3;
  c.faults.dvl_dropout = DvlDropoutMode::zero;
  c.sim.max_steps = 300;
  const int n = 33;
  DockingEnv env(c, n, 9, 1);
  for (int k = 0; k < 2000; ++k) {
    const std::vector<float> act = random_actions(n, k);
    env.step(act.data(), act.size());
    for (int j = 0; j < n * env.obs_dim(); ++j) {
      ASSERT_TRUE(std::isfinite(env.obs()[j])) << "step " << k;
      ASSERT_TRUE(std::isfinite(env.final_obs()[j])) << "step " << k;
    }
  }
}

// Bitwise the same whatever the thread count and the batch size (env i of a big batch is env i of
// a small one), and with an env index offset env offset + i of the big one.
TEST(SensorFaults, DeterministicAcrossThreadsAndBatchSizes) {
  const TaskConfig c = all_on();
  const int n = 300, m = 40, off = 100;
  DockingEnv a(c, n, 17, 1), b(c, n, 17, 2), s(c, m, 17, 1), o(c, m, 17, 1);
  o.set_env_index_offset(off);
  o.reset(17);
  const std::size_t D = a.obs_dim();
  for (int k = 0; k < 400; ++k) {
    ASSERT_EQ(std::memcmp(a.obs(), b.obs(), sizeof(float) * n * D), 0) << "threads, step " << k;
    ASSERT_EQ(std::memcmp(a.obs(), s.obs(), sizeof(float) * m * D), 0) << "batch, step " << k;
    ASSERT_EQ(std::memcmp(a.obs() + off * D, o.obs(), sizeof(float) * m * D), 0) << "offset, step " << k;
    for (int i = 0; i < m; ++i) ASSERT_EQ(a.fault_flags(i), s.fault_flags(i));
    // The same actions for the same global env.
    const std::vector<float> act = random_actions(n, k);
    a.step(act.data(), act.size());
    b.step(act.data(), act.size());
    s.step(act.data(), 2 * m);
    o.step(act.data() + 2 * off, 2 * m);
  }
}

// A snapshot taken while faults are active (dropouts, freezes, the delay line full) continues
// exactly as the env it came from.
TEST(SensorFaults, SnapshotMidFaultContinuesIdentically) {
  const TaskConfig c = all_on();
  const int n = 50;
  DockingEnv a(c, n, 23, 1);
  for (int k = 0; k < 150; ++k) {
    const std::vector<float> act = random_actions(n, k);
    a.step(act.data(), act.size());
  }
  std::uint32_t any = 0;
  for (int i = 0; i < n; ++i) any |= a.fault_flags(i);
  ASSERT_NE(any & (1u << kFaultPosDropout), 0u);
  ASSERT_NE(any & (1u << kFaultDvlDropout), 0u);
  const std::string snap = a.save_state();
  DockingEnv b(c, n, 99, 2);
  b.load_state(snap);
  for (int k = 150; k < 450; ++k) {
    const std::vector<float> act = random_actions(n, k);
    a.step(act.data(), act.size());
    b.step(act.data(), act.size());
    ASSERT_EQ(std::memcmp(a.obs(), b.obs(), sizeof(float) * n * a.obs_dim()), 0) << "step " << k;
    for (int i = 0; i < n; ++i) {
      ASSERT_EQ(a.fault_flags(i), b.fault_flags(i));
      ASSERT_EQ(a.fault_record(i).events[kFaultPosOutlier], b.fault_record(i).events[kFaultPosOutlier]);
    }
  }
  // An env without faults does not take the snapshot (another config), nor one with another delay.
  TaskConfig d = c;
  d.faults.pos_delay_steps = 4;
  DockingEnv e(d, n, 23, 1);
  EXPECT_THROW(e.load_state(snap), std::invalid_argument);
}

// Episode records: events and active observations per kind; the ended episode's in final_*.
TEST(SensorFaults, RecordsCountEventsAndCarryOverEpisodeEnds) {
  TaskConfig c = all_on();
  c.sim.max_steps = 200;
  const int n = 20;
  DockingEnv env(c, n, 6, 1);
  park(env, 6, 5.0);
  std::vector<float> zero(2 * n, 0.f);
  std::vector<long> steps(n, 0);
  for (int k = 1; k <= 200; ++k) {
    env.step(zero.data(), zero.size());
    for (int i = 0; i < n; ++i) {
      const bool ended = env.outcome()[i] != 0;
      const std::uint32_t f = ended ? env.final_fault_flags(i) : env.fault_flags(i);
      steps[i] += (f >> kFaultPosDropout) & 1u;
      if (ended) {
        ASSERT_EQ(k, 200);
        EXPECT_EQ(env.final_fault_record(i).steps[kFaultPosDropout], steps[i]);
        EXPECT_GE(env.final_fault_record(i).events[kFaultPosDropout], 1);
        EXPECT_EQ(env.fault_record(i).steps[kFaultPosDropout], 0);  // the new episode
        EXPECT_EQ(env.fault_flags(i), 0u);                          // no fault at step 0
      }
    }
  }
}

TEST(SensorFaults, FaultsSuiteIsTheCurrentGridUnderFaults) {
  TaskConfig cfg;
  cfg.faults.pos_outlier_size = 7.5;  // --set changes the strengths
  const eval::Suite grid = eval::make_suite("current-grid", eval::SuiteOptions{}, cfg);
  const eval::Suite f = eval::make_suite("faults", eval::SuiteOptions{}, cfg);
  ASSERT_EQ(f.episodes.size(), 270u);
  ASSERT_EQ(f.episodes.size(), grid.episodes.size());
  for (std::size_t i = 0; i < f.episodes.size(); ++i) EXPECT_EQ(f.episodes[i].init.x0, grid.episodes[i].init.x0);
  EXPECT_TRUE(f.faults);
  EXPECT_FALSE(grid.faults);
  const TaskConfig run = eval::suite_task_config(f, cfg);
  EXPECT_TRUE(run.faults.enabled);
  EXPECT_EQ(run.faults.pos_outlier_size, 7.5);
  EXPECT_FALSE(eval::suite_task_config(grid, cfg).faults.enabled);
  EXPECT_NE(f.description.find("7.5 m"), std::string::npos) << f.description;
}

// Every new key is checked, and the error names it.
TEST(SensorFaults, ConfigErrorsNameTheKey) {
  auto expect_error = [](const std::string& text, const std::string& key) {
    const std::string m = test_util::task_config_error(text);
    EXPECT_NE(m.find(key), std::string::npos) << text << ": " << m;
  };
  expect_error("[faults]\npos_outlier_prob = 1.5\n", "faults.pos_outlier_prob");
  expect_error("[faults]\npos_outlier_prob = -0.1\n", "faults.pos_outlier_prob");
  expect_error("[faults]\npos_dropout_rate = -1.0\n", "faults.pos_dropout_rate");
  expect_error("[faults]\npos_dropout_mean_s = 0.0\n", "faults.pos_dropout_mean_s");
  expect_error("[faults]\npos_outlier_size = -5.0\n", "faults.pos_outlier_size");
  expect_error("[faults]\npos_bias_sigma = -0.01\n", "faults.pos_bias_sigma");
  expect_error("[faults]\npos_bias_sigma = inf\n", "faults.pos_bias_sigma");
  expect_error("[faults]\npos_delay_steps = -1\n", "faults.pos_delay_steps");
  expect_error("[faults]\npos_delay_steps = 101\n", "faults.pos_delay_steps");
  expect_error("[faults]\npos_delay_steps = 1.5\n", "faults.pos_delay_steps");
  expect_error("[faults]\npsi_freeze_rate = nan\n", "faults.psi_freeze_rate");
  expect_error("[faults]\npsi_freeze_mean_s = -2.0\n", "faults.psi_freeze_mean_s");
  expect_error("[faults]\ndvl_dropout_rate = -0.5\n", "faults.dvl_dropout_rate");
  expect_error("[faults]\ndvl_dropout_mean_s = 0.0\n", "faults.dvl_dropout_mean_s");
  expect_error("[faults]\ndvl_dropout = \"off\"\n", "faults.dvl_dropout");
  expect_error("[faults]\nenabled = 1\n", "faults.enabled");
  expect_error("[faults]\nstuck = true\n", "faults.stuck");
  expect_error("[obs]\nvalid_flags = \"yes\"\n", "obs.valid_flags");
  expect_error("[obs]\ndead_reckoning = 1\n", "obs.dead_reckoning");
  expect_error("[obs]\ngnss_velocity = \"on\"\n", "obs.gnss_velocity");
  expect_error("[obs]\ngnss_velocity_sigma = -0.05\n", "obs.gnss_velocity_sigma");
  expect_error("[obs]\ngnss_velocity_sigma = nan\n", "obs.gnss_velocity_sigma");
  // The good values parse, and round-trip.
  const TaskConfig c = parse_task_config("[faults]\nenabled = true\ndvl_dropout = \"zero\"\npos_delay_steps = 100\n", "t.toml");
  EXPECT_TRUE(c.faults.enabled);
  EXPECT_EQ(c.faults.dvl_dropout, DvlDropoutMode::zero);
  EXPECT_EQ(parse_task_config(to_toml(c), "again") , c);
}
