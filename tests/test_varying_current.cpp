// The time-varying current (docs/docking-task.md §3, current.model = "gauss-markov"): speed and
// direction as first-order Gauss-Markov processes about the episode's draw, their statistics
// against theory for two step sizes, saturation, what the physics sees, determinism, and the
// constant default.
#include <gtest/gtest.h>

#include <cmath>
#include <cstring>
#include <string>
#include <vector>

#include "otter/docking_env.hpp"
#include "otter/rng.hpp"
#include "test_util.hpp"

using namespace otter;

namespace {

constexpr double kPi = 3.14159265358979323846;

TaskConfig varying(double h, double V_sigma, double V_tau, double dir_sigma_deg, double dir_tau) {
  TaskConfig c;
  c.sim.h = h;
  c.current.model = CurrentModel::gauss_markov;
  c.current.speed_sigma = V_sigma;
  c.current.speed_tau_s = V_tau;
  c.current.dir_sigma_deg = dir_sigma_deg;
  c.current.dir_tau_s = dir_tau;
  return c;
}

struct Moments {
  double mean, var, corr;
};

// Cross-sectional moments over the envs of x(t1) and x(t2) - x0: mean and variance at t1, and the
// correlation of the deviations at t1 and t2.
Moments moments(const std::vector<double>& a, const std::vector<double>& b) {
  const double n = static_cast<double>(a.size());
  double ma = 0, mb = 0;
  for (std::size_t i = 0; i < a.size(); ++i) {
    ma += a[i];
    mb += b[i];
  }
  ma /= n;
  mb /= n;
  double va = 0, vb = 0, cab = 0;
  for (std::size_t i = 0; i < a.size(); ++i) {
    va += (a[i] - ma) * (a[i] - ma);
    vb += (b[i] - mb) * (b[i] - mb);
    cab += (a[i] - ma) * (b[i] - mb);
  }
  return {ma, va / (n - 1), cab / std::sqrt(va * vb)};
}

// n envs at rest 5 m out on the centreline (zero thrust, so nothing ends the episodes), each
// starting its current at (V0, beta0); the deviations of speed and direction from the start at
// times t1 and t1 + lag.
struct Samples {
  std::vector<double> V1, V2, B1, B2;
};
Samples sample(const TaskConfig& c, int n, double V0, double beta0, double t1, double lag) {
  DockingEnv env(c, n, 21, 1);
  for (int i = 0; i < n; ++i) env.set_fixed_init(i, EpisodeInit{5.0, 0.0, kPi, 0.0, V0, beta0});
  env.reset(21);
  const int k1 = static_cast<int>(std::lround(t1 / c.sim.h)), k2 = static_cast<int>(std::lround((t1 + lag) / c.sim.h));
  std::vector<float> a(2 * n, 0.f);
  Samples s;
  for (int k = 1; k <= k2; ++k) {
    env.step(a.data(), a.size());
    for (int i = 0; i < n; ++i) EXPECT_EQ(env.outcome()[i], 0) << "env " << i << " ended at step " << k;
    if (k == k1 || k == k2) {
      for (int i = 0; i < n; ++i) {
        (k == k1 ? s.V1 : s.V2).push_back(env.current_speed(i) - V0);
        (k == k1 ? s.B1 : s.B2).push_back(env.current_dir(i) - beta0);
      }
    }
  }
  return s;
}

}  // namespace

// Var = sigma^2 and corr(tau) = exp(-1) for the stationary process (the samples are taken after
// ten correlation times, where the start's zero deviation is forgotten to 2e-9), for h = 0.05 s
// and 0.02 s: the noise is scaled with the step so that the statistics do not depend on it.
TEST(VaryingCurrent, StationaryVarianceAndCorrelationTimeMatchTheoryForTwoStepSizes) {
  const int n = 4096;
  const double sV = 0.02, tauV = 1.0, sB_deg = 10.0, tauB = 2.0;
  for (double h : {0.05, 0.02}) {
    const TaskConfig c = varying(h, sV, tauV, sB_deg, tauB);
    // Speed: 0.15 m/s, 7.5 sigma from the saturation at 0 (so it never saturates), flowing north,
    // away from the dock (the vessels drift about 3 m in the 22 s).
    const Samples sv = sample(c, n, 0.15, 0.0, 10 * tauV, tauV);
    const Moments mv = moments(sv.V1, sv.V2);
    // Sampling errors of n = 4096: mean sigma / 64, variance sqrt(2 / n) = 2.2 %, correlation
    // (1 - rho^2) / sqrt(n) = 0.0135. Bounds at about 4 of them.
    EXPECT_NEAR(mv.mean, 0.0, 4 * sV / 64) << "h " << h;
    EXPECT_NEAR(mv.var / (sV * sV), 1.0, 0.09) << "h " << h;
    EXPECT_NEAR(mv.corr, std::exp(-1.0), 0.055) << "h " << h;
    // Direction, its own correlation time: corr at lag tau_B is exp(-1) too, at lag tau_V exp(-1/2).
    const Samples sb = sample(c, n, 0.15, 0.0, 10 * tauB, tauB);
    const Moments mb = moments(sb.B1, sb.B2);
    const double sB = sB_deg * kPi / 180;
    EXPECT_NEAR(mb.mean, 0.0, 4 * sB / 64) << "h " << h;
    EXPECT_NEAR(mb.var / (sB * sB), 1.0, 0.09) << "h " << h;
    EXPECT_NEAR(mb.corr, std::exp(-1.0), 0.055) << "h " << h;
    const Moments mb_half = moments(sv.B1, sv.B2);  // lag tau_V = tau_B / 2
    EXPECT_NEAR(mb_half.corr, std::exp(-0.5), 0.045) << "h " << h;
  }
}

TEST(VaryingCurrent, StartsAtTheDrawSaturatesAndIsWhatThePhysicsSees) {
  TaskConfig c = varying(0.05, 0.3, 5.0, 20.0, 5.0);
  c.current.speed_limit = 0.6;
  const int n = 256;
  DockingEnv env(c, n, 4, 1);
  for (int i = 0; i < n; ++i) env.set_fixed_init(i, EpisodeInit{5.0, 0.0, kPi, 0.0, 0.3, kPi});
  env.reset(4);
  for (int i = 0; i < n; ++i) {
    EXPECT_EQ(env.current_speed(i), 0.3f);
    EXPECT_EQ(env.current_dir(i), static_cast<float>(kPi));
  }
  std::vector<float> a(2 * n, 0.f);
  int at_zero = 0, at_limit = 0;
  for (int k = 0; k < 200; ++k) {
    env.step(a.data(), a.size());
    for (int i = 0; i < n; ++i) {
      if (env.outcome()[i]) continue;  // a new episode started at its draw
      const float V = env.current_speed(i), B = env.current_dir(i);
      ASSERT_GE(V, 0.f);
      ASSERT_LE(V, 0.6f);
      at_zero += V == 0.f;
      at_limit += V == 0.6f;
      // The physics' current components (NED, flowing towards beta) follow the process.
      EXPECT_NEAR(env.state().cur_n[i], V * std::cos(B), 2e-6f);
      EXPECT_NEAR(env.state().cur_e[i], V * std::sin(B), 2e-6f);
    }
  }
  EXPECT_GT(at_zero, 100);   // sigma 0.3 about 0.3 m/s: both bounds are hit often
  EXPECT_GT(at_limit, 100);
}

TEST(VaryingCurrent, ConstantIsTheDefaultAndHolds) {
  TaskConfig c;  // case 3 defaults
  EXPECT_EQ(c.current.model, CurrentModel::constant);
  const int n = 64;
  DockingEnv env(c, n, 8, 1);
  std::vector<float> V0(n), B0(n);
  for (int i = 0; i < n; ++i) {
    V0[i] = env.current_speed(i);
    B0[i] = env.current_dir(i);
  }
  std::vector<float> a(2 * n, 0.f);
  for (int k = 0; k < 100; ++k) {
    env.step(a.data(), a.size());
    for (int i = 0; i < n; ++i) {
      if (env.outcome()[i]) continue;
      ASSERT_EQ(env.current_speed(i), V0[i]);
      ASSERT_EQ(env.current_dir(i), B0[i]);
    }
  }
}

TEST(VaryingCurrent, SameForAnyThreadCountAndBatchPosition) {
  const TaskConfig c = varying(0.05, 0.1, 20.0, 15.0, 20.0);
  auto run = [&](int n, int threads) {
    DockingEnv env(c, n, 13, threads);
    std::vector<float> a(2 * n);
    std::vector<float> out;
    for (int k = 0; k < 400; ++k) {
      for (int i = 0; i < n; ++i) {
        a[2 * i] = rng::random_action(6, i, k, 0);
        a[2 * i + 1] = rng::random_action(6, i, k, 1);
      }
      env.step(a.data(), a.size());
      for (int i = 0; i < 100; ++i) {
        out.push_back(env.current_speed(i));
        out.push_back(env.current_dir(i));
      }
      out.insert(out.end(), env.obs(), env.obs() + 100 * env.obs_dim());
    }
    return out;
  };
  const std::vector<float> one = run(300, 1);
  const std::vector<float> two = run(300, 2), five = run(300, 5), bigger = run(1000, 2);
  EXPECT_EQ(std::memcmp(one.data(), two.data(), one.size() * sizeof(float)), 0);
  EXPECT_EQ(std::memcmp(one.data(), five.data(), one.size() * sizeof(float)), 0);
  EXPECT_EQ(std::memcmp(one.data(), bigger.data(), one.size() * sizeof(float)), 0);
}

TEST(VaryingCurrent, ObservedCurrentFollowsTheProcess) {
  // With measured current (x2) and no sensor noise the observed V_c is the process's value.
  TaskConfig c = varying(0.05, 0.1, 5.0, 15.0, 5.0);
  c.sensors.enabled = false;
  const int n = 32;
  DockingEnv env(c, n, 2, 1);
  std::vector<float> a(2 * n, 0.f);
  bool changed = false;
  const float first = env.current_speed(0);
  for (int k = 0; k < 50; ++k) {
    env.step(a.data(), a.size());
    for (int i = 0; i < n; ++i) {
      const float* o = env.obs() + i * env.obs_dim();
      EXPECT_FLOAT_EQ(o[8], env.current_speed(i) / 0.5f);
    }
    changed |= env.current_speed(0) != first;
  }
  EXPECT_TRUE(changed);
}

TEST(VaryingCurrent, ConfigKeysAreValidated) {
  RunConfig c;
  apply_override(c, "current.model=\"gauss-markov\"");
  EXPECT_EQ(c.task.current.model, CurrentModel::gauss_markov);
  EXPECT_EQ(parse_task_config(to_toml(c.task)), c.task);
  const auto error_of = [](const std::string& set, RunConfig d = RunConfig{}) { return test_util::override_error(set, d); };
  EXPECT_NE(error_of("current.model=\"random-walk\"").find("current.model: expected \"constant\" or \"gauss-markov\""),
            std::string::npos);
  EXPECT_NE(error_of("current.model=1").find("current.model"), std::string::npos);
  EXPECT_NE(error_of("current.speed_sigma=-0.1").find("current.speed_sigma: must be >= 0"), std::string::npos);
  EXPECT_NE(error_of("current.dir_sigma_deg=-1").find("current.dir_sigma_deg: must be >= 0"), std::string::npos);
  EXPECT_NE(error_of("current.speed_tau_s=0").find("current.speed_tau_s: must be > 0"), std::string::npos);
  EXPECT_NE(error_of("current.dir_tau_s=inf").find("current.dir_tau_s: must be finite"), std::string::npos);
  EXPECT_NE(error_of("current.speed_limit=0").find("current.speed_limit: must be > 0"), std::string::npos);
  EXPECT_NE(error_of("current.speed_tau=3").find("unknown key 'current.speed_tau'"), std::string::npos);
  // The saturation must hold the draws (only checked when the current varies).
  EXPECT_EQ(error_of("current.speed_limit=0.3"), "no error");
  EXPECT_NE(error_of("current.speed_limit=0.3", c).find("current.speed_limit: must be >= current.speed_max"),
            std::string::npos)
      << error_of("current.speed_limit=0.3", c);
}
