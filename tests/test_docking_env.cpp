// The batched docking env: determinism, seeding, autoreset/truncation, reward terms, success
// boundaries, reset distributions, currents, sensor noise and bad input.
#include <gtest/gtest.h>

#include <cmath>
#include <cstring>
#include <limits>
#include <map>
#include <string>
#include <utility>
#include <vector>

#include "otter/docking_env.hpp"
#include "otter/rng.hpp"

using namespace otter;

namespace {

TaskConfig case3(bool dvl = true) {
  TaskConfig c;  // defaults are case 3 (measured current)
  c.obs.measured_current = dvl;
  return c;
}

// Deterministic pseudo-random actions for env `env` at step `k`, independent of the batch.
void fill_actions(std::vector<float>& a, int n, int k, int env_offset = 0) {
  for (int i = 0; i < n; ++i) {
    const rng::Stream s = rng::Stream::make(77, i + env_offset, 0, rng::kUser);
    a[2 * i] = static_cast<float>(s.uniform(2 * k, -1, 1));
    a[2 * i + 1] = static_cast<float>(s.uniform(2 * k + 1, -1, 1));
  }
}

struct Trace {
  std::vector<float> obs, reward;
  std::vector<std::uint8_t> term, trunc;
};

// Run `steps` steps of a batch of n envs, recording env rows [0, record).
Trace run(const TaskConfig& cfg, int n, int steps, std::uint64_t seed, int threads, int record) {
  DockingEnv env(cfg, n, seed, threads);
  std::vector<float> a(2 * n);
  Trace t;
  const int d = env.obs_dim();
  for (int k = 0; k < steps; ++k) {
    fill_actions(a, n, k);
    env.step(a.data(), a.size());
    t.obs.insert(t.obs.end(), env.obs(), env.obs() + record * d);
    t.reward.insert(t.reward.end(), env.reward(), env.reward() + record);
    t.term.insert(t.term.end(), env.terminated(), env.terminated() + record);
    t.trunc.insert(t.trunc.end(), env.truncated(), env.truncated() + record);
  }
  return t;
}

bool same_bits(const std::vector<float>& a, const std::vector<float>& b) {
  return a.size() == b.size() && std::memcmp(a.data(), b.data(), a.size() * sizeof(float)) == 0;
}

}  // namespace

TEST(DockingEnv, ShapesAndObsDim) {
  DockingEnv x2(case3(true), 3, 1, 1);
  EXPECT_EQ(x2.obs_dim(), 10);
  EXPECT_EQ(x2.act_dim(), 2);
  DockingEnv x1(case3(false), 3, 1, 1);
  EXPECT_EQ(x1.obs_dim(), 8);
}

TEST(DockingEnv, BitwiseSameForAnyThreadCount) {
  const int n = 300, steps = 400;
  const Trace t1 = run(case3(), n, steps, 5, 1, n);
  const Trace t2 = run(case3(), n, steps, 5, 2, n);
  const Trace t7 = run(case3(), n, steps, 5, 7, n);
  EXPECT_TRUE(same_bits(t1.obs, t2.obs));
  EXPECT_TRUE(same_bits(t1.obs, t7.obs));
  EXPECT_TRUE(same_bits(t1.reward, t7.reward));
  EXPECT_EQ(t1.term, t7.term);
  EXPECT_EQ(t1.trunc, t2.trunc);
}

TEST(DockingEnv, EnvTrajectoryIndependentOfBatchSize) {
  // The first 5 envs of batches of 5, 37 and 1000 see the same actions and must be identical.
  const int steps = 300;
  const Trace a = run(case3(), 5, steps, 9, 2, 5);
  const Trace b = run(case3(), 37, steps, 9, 2, 5);
  const Trace c = run(case3(), 1000, steps, 9, 1, 5);
  EXPECT_TRUE(same_bits(a.obs, b.obs));
  EXPECT_TRUE(same_bits(a.obs, c.obs));
  EXPECT_TRUE(same_bits(a.reward, c.reward));
}

TEST(DockingEnv, SeedingContract) {
  const int n = 16, steps = 50;
  const Trace a = run(case3(), n, steps, 3, 2, n);
  const Trace b = run(case3(), n, steps, 3, 2, n);
  const Trace c = run(case3(), n, steps, 4, 2, n);
  EXPECT_TRUE(same_bits(a.obs, b.obs));
  EXPECT_FALSE(same_bits(a.obs, c.obs));

  // reset() with the same seed repeats everything, including after episodes have ended.
  DockingEnv env(case3(), n, 3, 2);
  std::vector<float> act(2 * n);
  std::vector<float> first, second;
  for (int pass = 0; pass < 2; ++pass) {
    env.reset(3);
    auto& rec = pass == 0 ? first : second;
    for (int k = 0; k < steps; ++k) {
      fill_actions(act, n, k);
      env.step(act.data(), act.size());
      rec.insert(rec.end(), env.obs(), env.obs() + n * env.obs_dim());
    }
  }
  EXPECT_TRUE(same_bits(first, second));
  EXPECT_TRUE(same_bits(first, a.obs));
}

TEST(DockingEnv, ConsecutiveEpisodesDiffer) {
  TaskConfig cfg = case3();
  cfg.sim.max_steps = 3;  // end episodes quickly
  DockingEnv env(cfg, 4, 11, 1);
  std::vector<float> zero(8, 0.f);
  std::vector<EpisodeInit> inits;
  for (int ep = 0; ep < 4; ++ep) {
    inits.push_back(env.episode_init(0));
    for (int k = 0; k < 3; ++k) env.step(zero.data(), zero.size());
    EXPECT_EQ(env.episode_index(0), ep + 1);
  }
  for (size_t i = 1; i < inits.size(); ++i) {
    EXPECT_NE(inits[i].x0, inits[i - 1].x0);
    EXPECT_NE(inits[i].V_c, inits[i - 1].V_c);
  }
  // Envs differ from each other too.
  EXPECT_NE(env.episode_init(0).y0, env.episode_init(1).y0);
}

TEST(DockingEnv, TruncationAfterExactlyMaxStepsWithFinalObservation) {
  TaskConfig cfg = case3();
  cfg.sim.max_steps = 40;
  cfg.sensors.enabled = false;
  DockingEnv env(cfg, 8, 2, 2);
  const int d = env.obs_dim();
  // Half ahead at low thrust keeps every start inside the area for 40 steps (2 s).
  std::vector<float> act(16, 0.3f);
  for (int k = 1; k <= 40; ++k) {
    env.step(act.data(), act.size());
    for (int i = 0; i < 8; ++i) {
      ASSERT_EQ(env.terminated()[i], 0) << "env " << i << " step " << k;
      ASSERT_EQ(env.truncated()[i], k == 40 ? 1 : 0) << "env " << i << " step " << k;
    }
    if (k < 40) {
      EXPECT_TRUE(env.finished().empty());
      EXPECT_NEAR(env.obs()[7], 2.0 * k / 40 - 1.0, 1e-6);
    }
  }
  ASSERT_EQ(env.finished().size(), 8u);
  for (int i = 0; i < 8; ++i) {
    const EpisodeStats& s = env.finished()[i];
    EXPECT_EQ(s.env, i);
    EXPECT_EQ(s.length, 40);
    EXPECT_EQ(outcome_of(s), Outcome::step_limit);
    EXPECT_FALSE(s.success);
    EXPECT_EQ(env.outcome()[i], static_cast<std::uint8_t>(Outcome::step_limit));
    // final_obs: last step of the old episode (n = n_max -> +1); obs: first of the new one (-1).
    EXPECT_FLOAT_EQ(env.final_obs()[i * d + 7], 1.f);
    EXPECT_FLOAT_EQ(env.obs()[i * d + 7], -1.f);
    EXPECT_EQ(env.episode_step(i), 0);
    // The new episode starts where its init says (no noise in this config).
    EXPECT_NEAR(env.obs()[i * d + 0] * cfg.obs.pos_scale, env.episode_init(i).x0, 1e-5);
    // The final observation is where the old episode ended, not the new start.
    EXPECT_GT(std::abs(env.final_obs()[i * d + 0] - env.obs()[i * d + 0]), 1e-4);
  }
  // The step-limit step pays f in its terminal term.
  EXPECT_FLOAT_EQ(env.reward_term(kRewTerminal)[0], static_cast<float>(cfg.reward.fail_penalty));
}

// final_state() / final_command() are the true state and commands the ended episode reached: the
// same as those of a twin env that does not end there (constant actions, so the step limit, the
// only difference, changes no physics), while state() already holds the new episode's start.
TEST(DockingEnv, FinalStateIsTheStateTheEpisodeEndedIn) {
  TaskConfig cfg = case3();
  cfg.sim.max_steps = 40;
  TaskConfig longer = cfg;
  longer.sim.max_steps = 1000;
  DockingEnv env(cfg, 8, 2, 2), twin(longer, 8, 2, 2);
  std::vector<float> act(16);
  for (int i = 0; i < 8; ++i) act[2 * i] = 0.3f, act[2 * i + 1] = 0.1f * i - 0.2f;
  for (int k = 1; k <= 40; ++k) {
    env.step(act.data(), act.size());
    twin.step(act.data(), act.size());
  }
  ASSERT_EQ(env.finished().size(), 8u);
  for (int i = 0; i < 8; ++i) {
    const VesselState f = env.final_state(i), t = twin.true_state(i);
    for (int k = 0; k < 6; ++k) {
      EXPECT_EQ(f.eta[k], t.eta[k]) << "env " << i << " eta " << k;
      EXPECT_EQ(f.nu[k], t.nu[k]) << "env " << i << " nu " << k;
    }
    EXPECT_EQ(env.final_command(i)[0], twin.state().n_cmd[0][i]);
    EXPECT_EQ(env.final_command(i)[1], twin.state().n_cmd[1][i]);
    EXPECT_EQ(env.final_command(i)[0], static_cast<float>(env.action_to_n(act[2 * i])));
    // The env itself has moved on to the next episode's start.
    EXPECT_NE(env.true_state(i).eta[0], f.eta[0]);
    EXPECT_DOUBLE_EQ(env.true_state(i).eta[0], static_cast<float>(env.episode_init(i).x0));
  }
}

TEST(DockingEnv, RewardIsTheSumOfItsTerms) {
  DockingEnv env(case3(), 64, 8, 2);
  std::vector<float> act(128);
  int nonzero_terms[kNumRewardTerms] = {};
  for (int k = 0; k < 600; ++k) {
    fill_actions(act, 64, k);
    env.step(act.data(), act.size());
    for (int i = 0; i < 64; ++i) {
      const double sum = double(env.reward_term(kRewDistance)[i]) + env.reward_term(kRewApproachRate)[i] +
                         env.reward_term(kRewHeading)[i] + env.reward_term(kRewSurge)[i] - env.reward_term(kRewTime)[i] -
                         env.reward_term(kRewThrustRate)[i] - env.reward_term(kRewOverspeed)[i] + env.reward_term(kRewTerminal)[i];
      ASSERT_NEAR(env.reward()[i], sum, 1e-4 * (1 + std::abs(sum)));
      for (int t = 0; t < kNumRewardTerms; ++t) nonzero_terms[t] += env.reward_term(t)[i] != 0.f;
    }
  }
  // Every term is exercised (random actions approach, overshoot and end episodes).
  for (int t = 0; t < kNumRewardTerms; ++t) EXPECT_GT(nonzero_terms[t], 0) << reward_term_name(t);
}

TEST(DockingTask, RewardTermsMatchTheFormulas) {
  TaskConfig cfg = case3();
  const task::TaskConstants tc = task::TaskConstants::from(cfg);
  // Approaching (e_d falls), heading within 90 deg, close to the dock.
  const task::Errors e{2.0, 0.5, std::sqrt(4.25), 0.1};
  const double e_prev = e.e_d + 0.01, u = 0.5;
  const task::Reward r = task::shaping(tc, e, e_prev, u, 100, 0.3);
  const double edd = (e.e_d - e_prev) / cfg.sim.h;
  EXPECT_DOUBLE_EQ(r.ed, 2.0 * std::exp(-4.25 / (2 * 2.5 * 2.5)));
  EXPECT_DOUBLE_EQ(r.ed_dot, -0.5 * (std::tanh(20 * edd) + 1));
  EXPECT_DOUBLE_EQ(r.epsi, 1.5 * std::exp(-0.01 / (2 * 0.17 * 0.17)));
  EXPECT_DOUBLE_EQ(r.u, 2.0 * std::exp(-(0.3 * 0.3) / (2 * 0.05 * 0.05)));  // u_d = 0.2 near
  EXPECT_DOUBLE_EQ(r.n, 3.0 * std::pow(100.0 / 3000.0, 1.5));
  EXPECT_DOUBLE_EQ(r.adot, 0.02 * 0.3 / 0.05);
  EXPECT_DOUBLE_EQ(r.over, tc.C_over * std::max(0.0, u - tc.u_over));
  // Moving away: r_ed and r_epsi vanish, r_u is paid (the thesis); far away u_d = 1.
  const task::Reward away = task::shaping(tc, task::Errors{5, 0, 5, 0.1}, 4.9, 1.0, 1, 0);
  EXPECT_EQ(away.ed, 0.0);
  EXPECT_EQ(away.epsi, 0.0);
  EXPECT_DOUBLE_EQ(away.u, 2.0);
  // reward.u_only_approaching: r_u's reward only while approaching, the offset alpha always.
  TaskConfig only = cfg;
  only.reward.u_only_approaching = true;
  const task::TaskConstants tt = task::TaskConstants::from(only);
  EXPECT_EQ(task::shaping(tt, task::Errors{5, 0, 5, 0.1}, 4.9, 1.0, 1, 0).u, 0.0);
  EXPECT_DOUBLE_EQ(task::shaping(tt, task::Errors{5, 0, 5, 0.1}, 5.1, 1.0, 1, 0).u, 2.0);  // approaching
  TaskConfig offset = only;
  offset.reward.alpha = 0.5;
  const task::TaskConstants to = task::TaskConstants::from(offset);
  EXPECT_DOUBLE_EQ(task::shaping(to, task::Errors{5, 0, 5, 0.1}, 4.9, 1.0, 1, 0).u, -0.5);
  EXPECT_DOUBLE_EQ(task::shaping(to, task::Errors{5, 0, 5, 0.1}, 5.1, 1.0, 1, 0).u, 2.0);
  // Heading beyond 90 deg: no r_ed even when approaching.
  EXPECT_EQ(task::shaping(tc, task::Errors{2, 0, 2, 1.7}, 2.1, 0.5, 1, 0).ed, 0.0);
}

TEST(DockingTask, SuccessConditionsAtTheirBoundaries) {
  const task::TaskConstants tc = task::TaskConstants::from(case3());
  const double lim = tc.dock_e_psi_max;  // 45 deg
  auto up = [](double v) { return std::nextafter(v, 1e9); };
  auto down = [](double v) { return std::nextafter(v, -1e9); };
  // e_d = 1.0 m exactly (x~ = 1, y~ = 0) docks; a hair more does not.
  EXPECT_TRUE(task::docked(tc, task::errors(tc, 1.0, 0.0, task::kPi), 0.1));
  EXPECT_FALSE(task::docked(tc, task::Errors{up(1.0), 0, up(1.0), 0}, 0.1));
  // x = 0 docks, x slightly behind the dock does not.
  EXPECT_TRUE(task::docked(tc, task::Errors{0.0, 0.5, 0.5, 0}, 0.1));
  EXPECT_FALSE(task::docked(tc, task::Errors{down(0.0), 0.5, 0.5, 0}, 0.1));
  // u in [0, 0.2] inclusive.
  EXPECT_TRUE(task::docked(tc, task::Errors{0.5, 0, 0.5, 0}, 0.2));
  EXPECT_FALSE(task::docked(tc, task::Errors{0.5, 0, 0.5, 0}, up(0.2)));
  EXPECT_TRUE(task::docked(tc, task::Errors{0.5, 0, 0.5, 0}, 0.0));
  EXPECT_FALSE(task::docked(tc, task::Errors{0.5, 0, 0.5, 0}, down(0.0)));
  // |e_psi| <= 45 deg, both signs.
  EXPECT_TRUE(task::docked(tc, task::Errors{0.5, 0, 0.5, lim}, 0.1));
  EXPECT_TRUE(task::docked(tc, task::Errors{0.5, 0, 0.5, -lim}, 0.1));
  EXPECT_FALSE(task::docked(tc, task::Errors{0.5, 0, 0.5, up(lim)}, 0.1));
  EXPECT_NEAR(lim, 45.0 * task::kPi / 180.0, 1e-15);
  // Out of bounds is strict outside [-2, 10] x [-5, 5].
  EXPECT_FALSE(task::out_of_bounds(tc, -2.0, 5.0));
  EXPECT_TRUE(task::out_of_bounds(tc, down(-2.0), 0.0));
  EXPECT_TRUE(task::out_of_bounds(tc, 0.0, up(5.0)));
}

TEST(DockingTask, SsaWrapsIntoMinusPiPi) {
  EXPECT_NEAR(task::ssa(3 * task::kPi / 2), -task::kPi / 2, 1e-15);
  EXPECT_NEAR(task::ssa(-3 * task::kPi / 2), task::kPi / 2, 1e-15);
  EXPECT_NEAR(task::ssa(0.3 + 20 * task::kPi), 0.3, 1e-12);
  EXPECT_DOUBLE_EQ(task::ssa(task::kPi), -task::kPi);
}

TEST(DockingEnv, DockingEpisodeEndsDockedWithBonus) {
  // Place a vessel inside the acceptance region, slow, heading south: the first step docks it.
  TaskConfig cfg = case3();
  DockingEnv env(cfg, 2, 1, 1);
  EpisodeInit in;
  in.x0 = 0.5;
  in.y0 = 0.2;
  in.psi0 = task::kPi;
  in.u0 = 0.1;
  env.set_fixed_init(0, in);
  env.reset(1);
  std::vector<float> act(4, 0.f);
  env.step(act.data(), act.size());
  EXPECT_EQ(env.terminated()[0], 1);
  EXPECT_EQ(env.outcome()[0], static_cast<std::uint8_t>(Outcome::docked));
  EXPECT_FLOAT_EQ(env.reward_term(kRewTerminal)[0], static_cast<float>(cfg.reward.dock_bonus));
  ASSERT_FALSE(env.finished().empty());
  EXPECT_EQ(outcome_of(env.finished()[0]), Outcome::docked);
  EXPECT_TRUE(env.finished()[0].success);
  EXPECT_EQ(env.finished()[0].length, 1);
}

// psi0 on either side of the dock (the default, init.psi0_by_side = false): the whole
// [150, 210] deg on both sides, both halves drawn on each.
TEST(DockingEnv, ResetDistributionsEitherSide) {
  const int n = 4000;
  TaskConfig cfg = case3();
  ASSERT_FALSE(cfg.init.psi0_by_side);
  DockingEnv env(cfg, n, 21, 2);
  int crossed[2] = {0, 0};  // y0 < 0 with psi0 > 180, y0 >= 0 with psi0 < 180
  for (int i = 0; i < n; ++i) {
    const EpisodeInit& in = env.episode_init(i);
    const double psi_deg = in.psi0 * 180 / task::kPi;
    ASSERT_GE(psi_deg, 150 - 1e-9);
    ASSERT_LE(psi_deg, 210 + 1e-9);
    crossed[0] += in.y0 < 0 && psi_deg > 180;
    crossed[1] += in.y0 >= 0 && psi_deg < 180;
  }
  EXPECT_GT(crossed[0], n / 8);  // about n / 4 each
  EXPECT_GT(crossed[1], n / 8);
}

// eq. 6.3 (init.psi0_by_side = true) and the rest of §2 and §3.
TEST(DockingEnv, ResetDistributions) {
  const int n = 20000;
  TaskConfig cfg = case3();
  cfg.init.psi0_by_side = true;
  DockingEnv env(cfg, n, 21, 2);
  double sx = 0, su = 0, sV = 0, sb = 0;
  double xmin = 1e9, xmax = -1e9, Vmax = -1, bmin = 1e9, bmax = -1e9;
  int left = 0;
  for (int i = 0; i < n; ++i) {
    const EpisodeInit& in = env.episode_init(i);
    ASSERT_GE(in.x0, 5.0);
    ASSERT_LE(in.x0, 9.5);
    ASSERT_GE(in.y0, -4.0);
    ASSERT_LE(in.y0, 4.0);
    ASSERT_GE(in.u0, 0.8);
    ASSERT_LE(in.u0, 1.2);
    const double psi_deg = in.psi0 * 180 / task::kPi;
    if (in.y0 < 0) {
      ++left;
      ASSERT_GE(psi_deg, 150 - 1e-9);
      ASSERT_LE(psi_deg, 180 + 1e-9);
    } else {
      ASSERT_GE(psi_deg, 180 - 1e-9);
      ASSERT_LE(psi_deg, 210 + 1e-9);
    }
    const double b = in.beta_c * 180 / task::kPi;
    ASSERT_GE(in.V_c, 0.0);
    ASSERT_LE(in.V_c, 0.5);
    ASSERT_GE(b, 120 - 1e-9);
    ASSERT_LE(b, 240 + 1e-9);
    sx += in.x0; su += in.u0; sV += in.V_c; sb += b;
    xmin = std::min(xmin, in.x0); xmax = std::max(xmax, in.x0);
    Vmax = std::max(Vmax, in.V_c); bmin = std::min(bmin, b); bmax = std::max(bmax, b);
    // Starts at the hydrostatic equilibrium, at rest apart from u0.
    const VesselState s = env.true_state(i);
    ASSERT_NEAR(s.eta[2], 0.0375, 2e-3);
    ASSERT_NEAR(s.eta[4], -0.025, 2e-3);
    ASSERT_EQ(s.nu[1], 0.0);
    ASSERT_EQ(s.nu[5], 0.0);
  }
  // Uniform: means within ~4 standard errors, ranges nearly covered.
  EXPECT_NEAR(sx / n, 7.25, 4 * 1.3 / std::sqrt(n));
  EXPECT_NEAR(su / n, 1.0, 4 * 0.1155 / std::sqrt(n));
  EXPECT_NEAR(sV / n, 0.25, 4 * 0.1443 / std::sqrt(n));
  EXPECT_NEAR(sb / n, 180, 4 * 34.64 / std::sqrt(n));
  EXPECT_NEAR(left / double(n), 0.5, 0.02);
  EXPECT_LT(xmin, 5.01);
  EXPECT_GT(xmax, 9.49);
  EXPECT_GT(Vmax, 0.499);
  EXPECT_LT(bmin, 120.1);
  EXPECT_GT(bmax, 239.9);

  // No current in case 2.
  TaskConfig c2 = case3(false);
  c2.current.enabled = false;
  DockingEnv e2(c2, 100, 21, 1);
  for (int i = 0; i < 100; ++i) EXPECT_EQ(e2.episode_init(i).V_c, 0.0);
}

TEST(DockingEnv, CurrentDecompositionAndDrift) {
  TaskConfig cfg = case3();
  cfg.sensors.enabled = false;
  cfg.sim.max_steps = 100000;
  cfg.world.x_min = -1e3; cfg.world.x_max = 1e3; cfg.world.y_min = -1e3; cfg.world.y_max = 1e3;
  DockingEnv env(cfg, 1, 1, 1);
  EpisodeInit in;
  in.x0 = 5; in.y0 = 0; in.psi0 = task::kPi / 2; in.u0 = 0;  // heading east
  in.V_c = 0.4; in.beta_c = 150 * task::kPi / 180;           // flows towards SSE
  env.set_fixed_init(0, in);
  env.reset(1);
  // NED components of the current.
  EXPECT_NEAR(env.state().cur_n[0], 0.4 * std::cos(in.beta_c), 1e-7);
  EXPECT_NEAR(env.state().cur_e[0], 0.4 * std::sin(in.beta_c), 1e-7);
  // With zero thrust the hull is carried with the water: after 60 s its NED velocity is the
  // current plus the small payload drift along the hull.
  std::vector<float> act(2, 0.f);
  for (int k = 0; k < 1200; ++k) env.step(act.data(), act.size());
  const VesselState s = env.true_state(0);
  const double c = std::cos(s.eta[5]), sn = std::sin(s.eta[5]);
  const double vn = c * s.nu[0] - sn * s.nu[1], ve = sn * s.nu[0] + c * s.nu[1];
  const double drift = 0.0826;
  EXPECT_NEAR(vn, 0.4 * std::cos(in.beta_c) + drift * c, 0.02);
  EXPECT_NEAR(ve, 0.4 * std::sin(in.beta_c) + drift * sn, 0.02);
}

TEST(DockingEnv, SensorNoiseHasItsSigma) {
  TaskConfig cfg = case3();
  const int n = 2000, steps = 10;
  DockingEnv env(cfg, n, 5, 2);
  const int d = env.obs_dim();
  const ObsConfig& o = cfg.obs;
  std::vector<double> sum(7, 0), sum2(7, 0);
  long cnt = 0;
  std::vector<float> act(2 * n, 0.2f);
  for (int k = 0; k < steps; ++k) {
    env.step(act.data(), act.size());
    for (int i = 0; i < n; ++i) {
      if (env.terminated()[i] || env.truncated()[i]) continue;
      const float* row = env.obs() + i * d;
      const VesselState s = env.true_state(i);
      const EpisodeInit& in = env.episode_init(i);
      const double psi_m = task::kPi - row[2] * task::kPi;  // e_psi = ssa(psi_d - psi)
      const double err[7] = {row[0] * o.pos_scale - s.eta[0], row[1] * o.pos_scale - s.eta[1],
                             task::ssa(psi_m - s.eta[5]),     row[3] * o.u_scale - s.nu[0],
                             row[4] * o.v_scale - s.nu[1],    row[5] * o.r_scale - s.nu[5],
                             row[8] * o.current_speed_scale - in.V_c};
      for (int j = 0; j < 7; ++j) {
        sum[j] += err[j];
        sum2[j] += err[j] * err[j];
      }
      ++cnt;
    }
  }
  const SensorConfig& sc = cfg.sensors;
  const double sigma[7] = {sc.sigma_pos, sc.sigma_pos, sc.sigma_psi_deg * task::kPi / 180, sc.sigma_u,
                           sc.sigma_v, sc.sigma_r_deg_s * task::kPi / 180, sc.sigma_current_speed};
  for (int j = 0; j < 7; ++j) {
    const double mean = sum[j] / cnt, sd = std::sqrt(sum2[j] / cnt - mean * mean);
    EXPECT_NEAR(sd, sigma[j], 0.05 * sigma[j]) << "component " << j;
    EXPECT_NEAR(mean, 0.0, 5 * sigma[j] / std::sqrt(double(cnt))) << "component " << j;
  }
  // Case 1: no noise at all.
  TaskConfig c1 = case3(false);
  c1.sensors.enabled = false;
  DockingEnv e1(c1, 4, 5, 1);
  EXPECT_NEAR(e1.obs()[0] * c1.obs.pos_scale, e1.true_state(0).eta[0], 1e-5);
}

TEST(DockingEnv, BadActionsAreSanitisedAndCounted) {
  const int n = 6;
  DockingEnv env(case3(), n, 3, 1), ref(case3(), n, 3, 1);
  const float nan = std::numeric_limits<float>::quiet_NaN(), inf = std::numeric_limits<float>::infinity();
  std::vector<float> bad = {nan, 0.5f, -inf, inf, 2.0f, -3.0f, 0.1f, 0.2f, 1.0f, -1.0f, 0.f, 0.f};
  std::vector<float> good = {0.f, 0.5f, 0.f, 0.f, 1.0f, -1.0f, 0.1f, 0.2f, 1.0f, -1.0f, 0.f, 0.f};
  env.step(bad.data(), bad.size());
  ref.step(good.data(), good.size());
  EXPECT_EQ(env.counters().nonfinite_actions, 3);
  EXPECT_EQ(env.counters().clipped_actions, 2);
  for (int i = 0; i < n * env.obs_dim(); ++i) ASSERT_EQ(env.obs()[i], ref.obs()[i]) << i;
  for (int i = 0; i < n; ++i) ASSERT_TRUE(std::isfinite(env.reward()[i]));
  // Wrong shape is an error, and changes nothing.
  EXPECT_THROW(env.step(bad.data(), bad.size() - 1), std::invalid_argument);
  EXPECT_EQ(env.episode_step(0), 1);
}

TEST(DockingEnv, DivergedVesselIsResetAndOthersUntouched) {
  const int n = 40;
  DockingEnv env(case3(), n, 8, 2), ref(case3(), n, 8, 2);
  std::vector<float> act(2 * n);
  for (int k = 0; k < 20; ++k) {
    fill_actions(act, n, k);
    env.step(act.data(), act.size());
    ref.step(act.data(), act.size());
  }
  VesselState broken = env.true_state(17);
  broken.nu[5] = std::numeric_limits<double>::quiet_NaN();
  env.set_true_state(17, broken);
  const std::int64_t ep = env.episode_index(17);
  fill_actions(act, n, 20);
  env.step(act.data(), act.size());
  ref.step(act.data(), act.size());
  EXPECT_EQ(env.outcome()[17], static_cast<std::uint8_t>(Outcome::diverged));
  EXPECT_EQ(env.terminated()[17], 1);
  EXPECT_EQ(env.counters().diverged, 1);
  EXPECT_EQ(env.episode_index(17), ep + 1);
  EXPECT_TRUE(std::isfinite(env.reward()[17]));
  for (int j = 0; j < env.obs_dim(); ++j) EXPECT_TRUE(std::isfinite(env.obs()[17 * env.obs_dim() + j]));
  bool found = false;
  for (const auto& s : env.finished()) found |= (s.env == 17 && outcome_of(s) == Outcome::diverged && !s.success);
  EXPECT_TRUE(found);
  // Every other env is bitwise what it would have been.
  for (int i = 0; i < n; ++i) {
    if (i == 17) continue;
    for (int j = 0; j < env.obs_dim(); ++j) ASSERT_EQ(env.obs()[i * env.obs_dim() + j], ref.obs()[i * ref.obs_dim() + j]);
    ASSERT_EQ(env.reward()[i], ref.reward()[i]);
  }
  // And the batch keeps running.
  for (int k = 21; k < 60; ++k) {
    fill_actions(act, n, k);
    env.step(act.data(), act.size());
  }
  for (int i = 0; i < n * env.obs_dim(); ++i) ASSERT_TRUE(std::isfinite(env.obs()[i]));
}

// A huge but finite state (1e20 m, set mid-episode) is a diverged vessel: counted, reset, a finite
// failure reward. (With the old bound of 1e30 it passed the dynamics' check and its squared
// distance overflowed float in the reward.)
TEST(DockingEnv, HugeFiniteStateIsDiverged) {
  const int n = 16;
  DockingEnv env(case3(), n, 3, 1);
  std::vector<float> act(2 * n, 0.f);
  env.step(act.data(), act.size());
  VesselState far = env.true_state(5);
  far.eta[0] = 1e20;
  env.set_true_state(5, far);
  env.step(act.data(), act.size());
  EXPECT_EQ(env.outcome()[5], static_cast<std::uint8_t>(Outcome::diverged));
  EXPECT_EQ(env.counters().diverged, 1);
  EXPECT_TRUE(std::isfinite(env.reward()[5]));
  for (int t = 0; t < kNumRewardTerms; ++t) EXPECT_TRUE(std::isfinite(env.reward_term(t)[5])) << t;
  EXPECT_EQ(env.episode_step(5), 0);
}

TEST(DockingEnv, SetFixedInitChecksItsArguments) {
  DockingEnv env(case3(), 4, 1, 1);
  EpisodeInit ok;
  EXPECT_THROW(env.set_fixed_init(4, ok), std::out_of_range);
  EXPECT_THROW(env.set_fixed_init(-1, ok), std::out_of_range);
  for (double EpisodeInit::*f : {&EpisodeInit::x0, &EpisodeInit::y0, &EpisodeInit::psi0, &EpisodeInit::u0,
                                 &EpisodeInit::V_c, &EpisodeInit::beta_c}) {
    EpisodeInit bad = ok;
    bad.*f = std::numeric_limits<double>::quiet_NaN();
    EXPECT_THROW(env.set_fixed_init(1, bad), std::invalid_argument);
    bad.*f = std::numeric_limits<double>::infinity();
    EXPECT_THROW(env.set_fixed_init(1, bad), std::invalid_argument);
  }
  EpisodeInit neg = ok;
  neg.V_c = -0.1;
  EXPECT_THROW(env.set_fixed_init(1, neg), std::invalid_argument);
  EpisodeInit spun = ok;
  spun.psi0 = 2e5;
  EXPECT_THROW(env.set_fixed_init(1, spun), std::invalid_argument);
  // A refused init changes nothing; a valid one applies at the next reset.
  env.reset(1);
  EXPECT_NE(env.episode_init(1).x0, 7.5);
  EpisodeInit mine = ok;
  mine.x0 = 7.5;
  env.set_fixed_init(1, mine);
  env.reset(1);
  EXPECT_EQ(env.episode_init(1).x0, 7.5);
}

// The mirror (reflection about the dock's axis) maps a trajectory onto the trajectory from the
// mirrored start under the mirrored actions: observations, rewards and ends, noise off, with lag,
// the validity flags and the shaft speeds observed so that every row of the map is exercised.
TEST(DockingEnv, MirrorMapsTrajectoriesOntoMirroredTrajectories) {
  TaskConfig c = case3();
  c.sensors.enabled = false;
  c.sim.propeller = PropellerModel::lag;
  c.obs.valid_flags = true;
  c.obs.shaft_speeds = true;
  DockingEnv env(c, 2, 3, 1);
  std::string why;
  const auto m = env.mirror(&why);
  ASSERT_TRUE(m) << why;
  const int d = env.obs_dim();
  ASSERT_EQ(mirror_problem(*m, d, 2), "");
  const double deg = 3.14159265358979323846 / 180;
  EpisodeInit a{8.5, 2.0, 200 * deg, 1.0, 0.35, 150 * deg};
  EpisodeInit b = a;
  b.y0 = -a.y0;
  b.psi0 = 360 * deg - a.psi0;
  b.beta_c = 360 * deg - a.beta_c;
  env.set_fixed_init(0, a);
  env.set_fixed_init(1, b);
  env.reset(5);
  std::vector<float> act(4);
  int compared = 0;
  for (int k = 0; k < 240; ++k) {
    const rng::Stream s = rng::Stream::make(91, 0, 0, rng::kUser);
    act[0] = static_cast<float>(s.uniform(2 * k, -0.2, 1));
    act[1] = static_cast<float>(s.uniform(2 * k + 1, -0.2, 1));
    act[2] = act[m->act_index[0]] * m->act_sign[0];
    act[3] = act[m->act_index[1]] * m->act_sign[1];
    env.step(act.data(), act.size());
    ASSERT_EQ(env.terminated()[0], env.terminated()[1]) << "step " << k;
    ASSERT_EQ(env.truncated()[0], env.truncated()[1]) << "step " << k;
    if (env.terminated()[0]) break;
    const float* o = env.obs();
    for (int i = 0; i < d; ++i) {
      const float want = m->obs_sign[i] * o[m->obs_index[i]];
      ASSERT_NEAR(o[d + i], want, 2e-4f + 2e-4f * std::fabs(want)) << "obs " << i << " at step " << k;
    }
    EXPECT_NEAR(env.reward()[1], env.reward()[0], 1e-3f + 1e-3f * std::fabs(env.reward()[0])) << "step " << k;
    ++compared;
  }
  EXPECT_GT(compared, 100);
  // The start is not symmetric itself: the map is not the identity on it.
  const float* o = env.obs();
  EXPECT_GT(std::fabs(o[1]), 0.05f);
}

TEST(DockingEnv, MirrorIsRefusedWhenTheConfigIsNotSymmetric) {
  std::string why;
  {
    DockingEnv env(case3(false), 1);
    const auto m = env.mirror(&why);
    ASSERT_TRUE(m) << why;
    EXPECT_EQ(m->obs_index.size(), 8u);
    EXPECT_EQ(mirror_problem(*m, 8, 2), "");
  }
  auto refused = [&](TaskConfig c, const char* key) {
    DockingEnv env(c, 1);
    why.clear();
    EXPECT_FALSE(env.mirror(&why)) << key;
    EXPECT_NE(why.find(key), std::string::npos) << why;
  };
  const std::pair<const char*, void (*)(TaskConfig&)> breaks[] = {
      {"world.y_d", [](TaskConfig& c) { c.world.y_d = 0.5; }},
      {"world.psi_d_deg", [](TaskConfig& c) { c.world.psi_d_deg = 90; }},
      {"world.y_min", [](TaskConfig& c) { c.world.y_min = -4; }},
      {"init.y0_min", [](TaskConfig& c) { c.init.y0_max = 3; }},
      {"current.dir_min_deg", [](TaskConfig& c) { c.current.dir_min_deg = 100; }},
      {"obs.current_dir_center_deg", [](TaskConfig& c) { c.obs.current_dir_center_deg = 170; }},
  };
  for (const auto& [key, change] : breaks) {
    TaskConfig c = case3();
    change(c);
    refused(c, key);
  }
  TaskConfig c = case3();
  c.current.enabled = false;
  c.current.dir_min_deg = 100;  // no current drawn: the range does not matter
  DockingEnv env(c, 1);
  EXPECT_TRUE(env.mirror(&why)) << why;
}

TEST(VecEnvMirror, MirrorProblemNamesWhatIsWrong) {
  Mirror m{{1, 0, 2}, {1, 1, -1}, {1, 0}, {1, 1}};
  EXPECT_EQ(mirror_problem(m, 3, 2), "");
  EXPECT_NE(mirror_problem(m, 4, 2).find("4 entries"), std::string::npos);
  Mirror bad = m;
  bad.obs_index = {1, 2, 0};
  EXPECT_NE(mirror_problem(bad, 3, 2).find("involution"), std::string::npos);
  bad = m;
  bad.obs_index = {0, 1, 7};
  EXPECT_NE(mirror_problem(bad, 3, 2).find("out of range"), std::string::npos);
  bad = m;
  bad.obs_sign = {1, -1, -1};
  EXPECT_NE(mirror_problem(bad, 3, 2).find("swapped"), std::string::npos);
  bad = m;
  bad.act_sign = {0.5f, 0.5f};
  EXPECT_NE(mirror_problem(bad, 3, 2).find("act_sign"), std::string::npos);
}
