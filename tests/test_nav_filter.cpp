// The navigation filter (obs.nav_filter_tau_s, obs.nav_gate_m; docs/docking-task.md §4a): it
// changes the observed position only, takes the noise of the fix down by sqrt(k / (2 - k)) without
// lagging a moving vessel, dead-reckons through a GNSS dropout, rejects outliers beyond its gate,
// re-acquires the fix after a second of rejections, compensates the fix's latency, is deterministic over threads and snapshots,
// and its keys are checked.
#include <gtest/gtest.h>

#include <cmath>
#include <cstring>
#include <string>
#include <vector>

#include "otter/docking_env.hpp"
#include "otter/rng.hpp"
#include "otter_paths.hpp"
#include "test_util.hpp"

using namespace otter;

namespace {

constexpr double kPi = 3.14159265358979323846;

// Sensor noise on (the case-3 sigmas), no current, a world large enough for long runs.
TaskConfig base() {
  TaskConfig c;
  c.sim.max_steps = 100000;
  c.world.x_max = 1000.0;
  c.world.y_min = -1000.0;
  c.world.y_max = 1000.0;
  c.current.enabled = false;
  c.obs.measured_current = false;
  return c;
}

// Faults on with every kind at zero (the tests switch on the ones they need).
TaskConfig quiet_faults() {
  TaskConfig c = base();
  test_util::faults_on_all_zero(c.faults);
  c.obs.valid_flags = true;
  return c;
}

// n vessels under way at 1 m/s, heading 30 deg, turning gently (both propellers ahead, unequal).
struct UnderWay {
  DockingEnv env;
  std::vector<float> act;
  UnderWay(const TaskConfig& c, int n, std::uint64_t seed) : env(c, n, seed, 1), act(2 * n) {
    for (int i = 0; i < n; ++i) {
      env.set_fixed_init(i, EpisodeInit{500.0, 0.0, kPi / 6, 1.0, 0.0, 0.0});
      act[2 * i] = 0.55f;
      act[2 * i + 1] = 0.45f;
    }
    env.reset(seed);
  }
  void step() { env.step(act.data(), act.size()); }
  // The observed position's error [m] against the true one, north and east.
  void error(int i, double& ex, double& ey) const {
    const TaskConfig& c = env.config();
    const float* o = env.obs() + static_cast<std::size_t>(i) * env.obs_dim();
    const VesselState s = env.true_state(i);
    ex = o[0] * c.obs.pos_scale + c.world.x_d - s.eta[0];
    ey = o[1] * c.obs.pos_scale + c.world.y_d - s.eta[1];
  }
};

std::vector<float> random_actions(int n, std::uint64_t step) {
  std::vector<float> a(2 * n);
  for (int i = 0; i < n; ++i)
    for (int j = 0; j < 2; ++j) a[2 * i + j] = rng::random_action(11, i, step, j);
  return a;
}

}  // namespace

TEST(NavFilter, OffByDefaultAndInTheShippedCases) {
  EXPECT_EQ(TaskConfig{}.obs.nav_filter_tau_s, 0.0);
  EXPECT_EQ(TaskConfig{}.obs.nav_gate_m, 0.0);
  for (const char* name : {"case1", "case2", "case3_dvl", "case3_unknown"}) {
    const TaskConfig c = load_task_config(std::string(OTTER_SOURCE_DIR) + "/configs/" + name + ".toml");
    EXPECT_EQ(c.obs.nav_filter_tau_s, 0.0) << name;
    EXPECT_EQ(c.obs.nav_gate_m, 0.0) << name;
  }
}

// Only the position rows (x~, y~ and e_d) change; heading, velocities, step and current are the
// raw ones bit for bit, and the first observation is the first fix as it is.
TEST(NavFilter, ChangesThePositionRowsOnly) {
  TaskConfig off = base();
  off.current.enabled = true;
  off.obs.measured_current = true;
  TaskConfig on = off;
  on.obs.nav_filter_tau_s = 0.5;
  const int n = 40;
  DockingEnv a(off, n, 5, 1), b(on, n, 5, 1);
  const int D = a.obs_dim();
  ASSERT_EQ(D, b.obs_dim());
  ASSERT_EQ(std::memcmp(a.obs(), b.obs(), sizeof(float) * n * D), 0) << "the first observation";
  int differ = 0;
  for (int k = 0; k < 300; ++k) {
    const std::vector<float> act = random_actions(n, k);
    a.step(act.data(), act.size());
    b.step(act.data(), act.size());
    for (int i = 0; i < n; ++i) {
      const float *ra = a.obs() + i * D, *rb = b.obs() + i * D;
      for (int j = 0; j < D; ++j) {
        const bool pos_row = j == 0 || j == 1 || j == 6;
        if (!pos_row) ASSERT_EQ(std::memcmp(ra + j, rb + j, sizeof(float)), 0) << "row " << j << " step " << k;
        else differ += ra[j] != rb[j];
      }
    }
  }
  EXPECT_GT(differ, 1000);
}

// The white noise of the fix (sigma_pos 0.02 m) comes down to sqrt(k / (2 - k)) of it, and the
// estimate does not fall behind a vessel at 1 m/s (the prediction uses the measured velocity).
TEST(NavFilter, TakesTheNoiseDownWithoutLag) {
  const int n = 32, T = 1200;
  double sd[2], mean_along[2];
  for (int f = 0; f < 2; ++f) {
    TaskConfig c = base();
    c.obs.nav_filter_tau_s = f == 1 ? 0.5 : 0.0;
    UnderWay w(c, n, 3);
    double s2 = 0, along = 0;
    long cnt = 0;
    for (int k = 1; k <= T; ++k) {
      w.step();
      if (k < 100) continue;  // past the filter's start
      for (int i = 0; i < n; ++i) {
        ASSERT_EQ(w.env.outcome()[i], 0);
        double ex, ey;
        w.error(i, ex, ey);
        const VesselState s = w.env.true_state(i);
        s2 += ex * ex + ey * ey;
        along += ex * std::cos(s.eta[5]) + ey * std::sin(s.eta[5]);
        ++cnt;
      }
    }
    sd[f] = std::sqrt(s2 / (2.0 * cnt));
    mean_along[f] = along / cnt;
  }
  const double k = -std::expm1(-0.05 / 0.5);
  EXPECT_NEAR(sd[0], 0.02, 0.002) << "the raw fix";
  EXPECT_NEAR(sd[1], 0.02 * std::sqrt(k / (2 - k)), 0.0015) << "filtered, k = " << k;
  EXPECT_LT(std::abs(mean_along[1]), 0.003) << "the estimate's mean along-track error [m]";
}

// Through a GNSS dropout the filter dead-reckons: it stays within centimetres of the vessel.
TEST(NavFilter, DeadReckonsThroughADropout) {
  TaskConfig c = quiet_faults();
  c.faults.pos_dropout_rate = 0.2;
  c.faults.pos_dropout_mean_s = 2.0;
  c.obs.nav_filter_tau_s = 0.5;
  const int n = 16, T = 1200;
  UnderWay w(c, n, 17);
  double err_max = 0;
  long dropped = 0;
  for (int k = 1; k <= T; ++k) {
    w.step();
    for (int i = 0; i < n; ++i) {
      if (!(w.env.fault_flags(i) & (1u << kFaultPosDropout))) continue;
      double ex, ey;
      w.error(i, ex, ey);
      err_max = std::max(err_max, std::hypot(ex, ey));
      ++dropped;
    }
  }
  ASSERT_GT(dropped, 1000);
  EXPECT_LT(err_max, 0.1) << "largest error through the dropouts";
}

// Outliers of 5 m: without a gate each moves the estimate by k * 5 m; a 1 m gate rejects them.
TEST(NavFilter, TheGateRejectsOutliers) {
  double err_max[2] = {0, 0};
  long outliers = 0;
  for (int g = 0; g < 2; ++g) {
    TaskConfig c = quiet_faults();
    c.faults.pos_outlier_prob = 0.02;
    c.obs.nav_filter_tau_s = 0.5;
    c.obs.nav_gate_m = g == 1 ? 1.0 : 0.0;
    const int n = 16, T = 1200;
    UnderWay w(c, n, 29);
    for (int k = 1; k <= T; ++k) {
      w.step();
      for (int i = 0; i < n; ++i) {
        if (g == 0) outliers += (w.env.fault_flags(i) & (1u << kFaultPosOutlier)) != 0;
        double ex, ey;
        w.error(i, ex, ey);
        err_max[g] = std::max(err_max[g], std::hypot(ex, ey));
      }
    }
  }
  ASSERT_GT(outliers, 200);
  const double k = -std::expm1(-0.05 / 0.5);
  EXPECT_GT(err_max[0], 0.8 * k * 5.0) << "no gate";
  EXPECT_LT(err_max[1], 0.1) << "gated";
}

// An estimate left far off (a GNSS dropout dead-reckoned with the DVL zeroed, so on u = v = 0 while
// the vessel moves on at 1 m/s) is rejected by the gate for a second, then the fix is taken again:
// from 1.05 s after each dropout's end, the estimate is back with the vessel. Back, not on it: on
// u = v = 0 the filter trails a vessel at speed U by U h / k in the steady state (0.53 m at 1 m/s);
// without the re-acquisition every fix would stay rejected and the estimate metres behind for good.
TEST(NavFilter, ReacquiresTheFixAfterASecondOfRejections) {
  TaskConfig c = quiet_faults();
  c.faults.pos_dropout_rate = 0.2;
  c.faults.pos_dropout_mean_s = 3.0;
  c.faults.dvl_dropout_rate = 1000.0;  // the DVL lost from step 1 on, for good
  c.faults.dvl_dropout_mean_s = 1e6;
  c.faults.dvl_dropout = DvlDropoutMode::zero;
  c.obs.nav_filter_tau_s = 0.5;
  c.obs.nav_gate_m = 1.0;
  const int n = 16, T = 2000;
  UnderWay w(c, n, 31);
  std::vector<int> since_fix(n, 0);
  double far_max = 0, settled_max = 0;
  long settled = 0;
  for (int k = 1; k <= T; ++k) {
    w.step();
    for (int i = 0; i < n; ++i) {
      ASSERT_EQ(w.env.outcome()[i], 0);
      const bool drop = w.env.fault_flags(i) & (1u << kFaultPosDropout);
      since_fix[i] = drop ? 0 : since_fix[i] + 1;
      double ex, ey;
      w.error(i, ex, ey);
      const double e = std::hypot(ex, ey);
      far_max = std::max(far_max, e);
      if (k > 100 && since_fix[i] > 21) {
        settled_max = std::max(settled_max, e);
        ++settled;
      }
    }
  }
  EXPECT_GT(far_max, 2.0) << "the dropouts must leave the estimate beyond the gate";
  ASSERT_GT(settled, 10000);
  const double k = -std::expm1(-0.05 / 0.5), trail = 1.0 * 0.05 / k;
  EXPECT_LT(settled_max, 1.5 * trail) << "from 1.05 s after a dropout";
}

// A fix 2 steps old trails a vessel at 1 m/s by 0.1 m; moved forward over the receiver's latency
// (obs.nav_latency_comp, faults.pos_delay_steps = 2), the estimate is back on the vessel. Without
// faults there is no latency, and the key changes nothing.
TEST(NavFilter, CompensatesTheFixLatency) {
  double along[2];
  for (int lat = 0; lat < 2; ++lat) {
    TaskConfig c = quiet_faults();
    c.faults.pos_delay_steps = 2;
    c.obs.nav_filter_tau_s = 0.5;
    c.obs.nav_latency_comp = lat == 1;
    const int n = 16, T = 1200;
    UnderWay w(c, n, 37);
    double sum = 0;
    long cnt = 0;
    for (int k = 1; k <= T; ++k) {
      w.step();
      if (k < 100) continue;
      for (int i = 0; i < n; ++i) {
        double ex, ey;
        w.error(i, ex, ey);
        const VesselState s = w.env.true_state(i);
        sum += ex * std::cos(s.eta[5]) + ey * std::sin(s.eta[5]);
        ++cnt;
      }
    }
    along[lat] = sum / cnt;
  }
  EXPECT_LT(along[0], -0.07) << "the delayed fix trails [m]";
  EXPECT_LT(std::abs(along[1]), 0.005) << "compensated [m]";
  TaskConfig off = base();
  off.obs.nav_filter_tau_s = 0.5;
  TaskConfig on = off;
  on.obs.nav_latency_comp = true;
  UnderWay a(off, 8, 41), b(on, 8, 41);
  for (int k = 0; k < 200; ++k) {
    ASSERT_EQ(std::memcmp(a.env.obs(), b.env.obs(), sizeof(float) * 8 * a.env.obs_dim()), 0) << "step " << k;
    a.step();
    b.step();
  }
}

TEST(NavFilter, DeterministicAcrossThreadsAndSnapshots) {
  TaskConfig c;
  c.faults.enabled = true;
  c.faults.pos_dropout_rate = 0.5;
  c.faults.pos_dropout_mean_s = 1.0;
  c.faults.pos_outlier_prob = 0.05;
  c.faults.dvl_dropout_rate = 0.5;
  c.faults.dvl_dropout_mean_s = 1.0;
  c.obs.valid_flags = true;
  c.obs.nav_filter_tau_s = 0.3;
  c.obs.nav_gate_m = 1.0;
  c.faults.pos_delay_steps = 2;
  c.obs.nav_latency_comp = true;
  for (bool faults : {true, false}) {
    TaskConfig d = c;
    d.faults.enabled = faults;
    const int n = 200;
    DockingEnv a(d, n, 17, 1), b(d, n, 17, 2);
    const std::size_t D = a.obs_dim();
    std::string snap;
    for (int k = 0; k < 300; ++k) {
      ASSERT_EQ(std::memcmp(a.obs(), b.obs(), sizeof(float) * n * D), 0) << "threads, step " << k;
      if (k == 150) snap = a.save_state();
      const std::vector<float> act = random_actions(n, k);
      a.step(act.data(), act.size());
      b.step(act.data(), act.size());
    }
    DockingEnv r(d, n, 99, 2);
    r.load_state(snap);
    DockingEnv a2(d, n, 17, 1);
    for (int k = 0; k < 300; ++k) {
      if (k >= 150) {
        ASSERT_EQ(std::memcmp(a2.obs(), r.obs(), sizeof(float) * n * D), 0) << "snapshot, step " << k;
      }
      const std::vector<float> act = random_actions(n, k);
      a2.step(act.data(), act.size());
      if (k >= 150) r.step(act.data(), act.size());
    }
    // Another filter does not take the snapshot.
    TaskConfig e = d;
    e.obs.nav_filter_tau_s = 0.0;
    DockingEnv x(e, n, 17, 1);
    EXPECT_THROW(x.load_state(snap), std::invalid_argument);
  }
}

TEST(NavFilter, ConfigErrorsNameTheKey) {
  auto expect_error = [](const std::string& text, const std::string& key) {
    const std::string m = test_util::task_config_error(text);
    EXPECT_NE(m.find(key), std::string::npos) << text << ": " << m;
  };
  expect_error("[obs]\nnav_filter_tau_s = -0.5\n", "obs.nav_filter_tau_s");
  expect_error("[obs]\nnav_filter_tau_s = nan\n", "obs.nav_filter_tau_s");
  expect_error("[obs]\nnav_filter_tau_s = inf\n", "obs.nav_filter_tau_s");
  expect_error("[obs]\nnav_filter_tau_s = true\n", "obs.nav_filter_tau_s");
  expect_error("[obs]\nnav_gate_m = -1.0\n", "obs.nav_gate_m");
  expect_error("[obs]\nnav_gate_m = nan\n", "obs.nav_gate_m");
  expect_error("[obs]\nnav_latency_comp = 2\n", "obs.nav_latency_comp");
  const TaskConfig c = parse_task_config("[obs]\nnav_filter_tau_s = 0.5\nnav_gate_m = 1.0\nnav_latency_comp = true\n", "t.toml");
  EXPECT_EQ(c.obs.nav_filter_tau_s, 0.5);
  EXPECT_TRUE(c.obs.nav_latency_comp);
  EXPECT_EQ(c.obs.nav_gate_m, 1.0);
  EXPECT_EQ(parse_task_config(to_toml(c), "again"), c);
}
