// The dock as a solid body (docs/docking-task.md §8): the hull's footprint against the dock's
// body (task::hull_touches_dock, task::collision and the float lane form), and the env's
// dock.collision modes "off", "report" and "fail".
#include <gtest/gtest.h>

#include <cmath>
#include <cstring>
#include <vector>

#include "otter/docking_env.hpp"
#include "otter/rng.hpp"
#include "test_util.hpp"

using namespace otter;

namespace {

constexpr double kPi = 3.14159265358979323846;

TaskConfig with_collision(CollisionMode m) {
  TaskConfig c;  // case 3, measured current
  c.dock.collision = m;
  c.current.enabled = false;
  c.sensors.enabled = false;
  return c;
}

task::TaskConstants constants(const TaskConfig& c) { return task::TaskConstants::from(c); }

// Env 0 started at (x0, y0, psi0, u0), no current; the others far away.
DockingEnv one_env(const TaskConfig& c, double x0, double y0, double psi0, double u0) {
  DockingEnv env(c, 1, 3, 1);
  env.set_fixed_init(0, EpisodeInit{x0, y0, psi0, u0, 0.0, kPi});
  env.reset(3);
  return env;
}

struct Ending {
  Outcome outcome = Outcome::running;
  int steps = 0;
  float terminal = 0;
  bool terminated = false;
  CollisionRecord record;
};

// Step env 0 with a constant action until its episode ends (at most max_steps steps).
Ending run_until_end(DockingEnv& env, float a_left, float a_right, int max_steps = 3000) {
  std::vector<float> a{a_left, a_right};
  Ending e;
  for (int k = 0; k < max_steps; ++k) {
    env.step(a.data(), a.size());
    if (env.outcome()[0] != 0) {
      e.outcome = static_cast<Outcome>(env.outcome()[0]);
      e.steps = k + 1;
      e.terminal = env.reward_term(kRewTerminal)[0];
      e.terminated = env.terminated()[0] != 0;
      e.record = env.final_collisions(0);
      return e;
    }
  }
  e.record = env.collisions(0);
  return e;
}

}  // namespace

TEST(DockCollision, FootprintAgainstTheBody) {
  const task::TaskConstants t = constants(TaskConfig{});
  // Heading south (psi = 180 deg) on the centreline: the bow is 1 m ahead of the centre.
  EXPECT_FALSE(task::hull_touches_dock(t, 1.05, 0.0, kPi));
  EXPECT_TRUE(task::hull_touches_dock(t, 0.95, 0.0, kPi));
  // Heading east: 0.54 m (half the beam) from the centre to the side that faces the dock.
  EXPECT_FALSE(task::hull_touches_dock(t, 0.6, 0.0, kPi / 2));
  EXPECT_TRUE(task::hull_touches_dock(t, 0.5, 0.0, kPi / 2));
  // Beside the dock, heading south: its side 0.54 m from the centre, the body's edge at 1.6 m.
  EXPECT_FALSE(task::hull_touches_dock(t, 0.0, 2.2, kPi));
  EXPECT_TRUE(task::hull_touches_dock(t, 0.0, 2.1, kPi));
  EXPECT_TRUE(task::hull_touches_dock(t, 0.0, -2.1, kPi));
  // Behind the body (x < -2 m - 1 m) and far in front: nothing.
  EXPECT_FALSE(task::hull_touches_dock(t, -3.1, 0.0, kPi));
  EXPECT_FALSE(task::hull_touches_dock(t, 5.0, 0.0, kPi));
  // Heading 45 deg off south near the corner (y = 1.6 + 0.1): the corner region needs the real
  // rectangle test (the axis-aligned boxes overlap, the rectangles do not).
  const double c = std::cos(kPi / 4), s = std::sin(kPi / 4);
  const double reach = 1.0 * c + 0.54 * s;  // half extent of the rotated hull along x and y
  EXPECT_TRUE(task::hull_touches_dock(t, reach - 0.05, 1.0, 3 * kPi / 4));
  EXPECT_FALSE(task::hull_touches_dock(t, reach - 0.05, 1.6 + reach - 0.05, 3 * kPi / 4));
  // The body's size follows the config.
  TaskConfig wide;
  wide.dock.body_half_width = 3.0;
  EXPECT_TRUE(task::hull_touches_dock(constants(wide), 0.0, 3.4, kPi));
  EXPECT_FALSE(task::hull_touches_dock(t, 0.0, 3.4, kPi));
}

TEST(DockCollision, ContactIsACollisionUnlessSlowAlignedAndInFront) {
  const task::TaskConstants t = constants(TaskConfig{});
  auto coll = [&](double x, double y, double psi, double u, double v = 0.0) {
    return task::collision(t, task::errors(t, x, y, psi), psi, u, v);
  };
  EXPECT_FALSE(coll(0.99, 0.0, kPi, 0.15));          // a slow aligned berthing
  EXPECT_FALSE(coll(0.99, 0.3, kPi + 0.3, 0.2));     // off the centreline, 17 deg, at the docking speed
  EXPECT_TRUE(coll(0.99, 0.0, kPi, 0.5));            // too fast
  EXPECT_TRUE(coll(0.99, 0.0, kPi, 0.1, 0.25));      // sliding sideways: speed over ground 0.27 m/s
  EXPECT_TRUE(coll(0.99, 0.0, kPi, -0.1));           // backing in (u < u_min)
  EXPECT_TRUE(coll(0.5, 0.0, kPi / 2, 0.1));         // side on (e_psi = 90 deg)
  EXPECT_TRUE(coll(0.0, 2.1, kPi, 0.1));             // beside the dock: not where the acceptance region is
  EXPECT_TRUE(coll(-0.5, 0.0, kPi, 0.1));            // the centre behind the face
  EXPECT_FALSE(coll(1.5, 0.0, kPi, 2.0));            // no contact, however fast
}

TEST(DockCollision, FloatLanesAgreeWithTheReference) {
  TaskConfig cfg;
  task::TaskConstants t = constants(cfg);
  const task::TaskConstantsF f = task::TaskConstantsF::from(t);
  const rng::Stream r = rng::Stream::make(5, 0, 0, rng::kUser);
  int touching = 0, colliding = 0, berthing = 0;
  for (int k = 0; k < 30000; ++k) {
    // The first 20 000 anywhere around the body; the rest near the face, slow and roughly aligned,
    // where berthing contacts are.
    const bool face = k >= 20000;
    const float x = static_cast<float>(face ? r.uniform(6 * k, 0.5, 1.3) : r.uniform(6 * k, -3.5, 2.5));
    const float y = static_cast<float>(face ? r.uniform(6 * k + 1, -1.3, 1.3) : r.uniform(6 * k + 1, -3.5, 3.5));
    const float psi = static_cast<float>(face ? r.uniform(6 * k + 2, kPi - 1.0, kPi + 1.0) : r.uniform(6 * k + 2, -4.0, 8.0));
    const float u = static_cast<float>(face ? r.uniform(6 * k + 3, -0.05, 0.25) : r.uniform(6 * k + 3, -0.3, 0.6));
    const float v = static_cast<float>(face ? r.uniform(6 * k + 4, -0.15, 0.15) : r.uniform(6 * k + 4, -0.2, 0.2));
    float sp, cp;
    simd::sincos(psi, sp, cp);
    const task::ErrorsF e = task::errors_f(f, x, y, psi);
    const bool lane = task::collision_f(f, x, y, sp, cp, u, v, e.x_t, e.y_t, e.e_psi) != 0;
    const bool ref = task::collision(t, task::errors(t, x, y, psi), psi, u, v);
    const bool lane_berth = task::contact_f(f, x, y, sp, cp, u, v, e.x_t, e.y_t, e.e_psi) == task::kContactBerthing;
    const bool ref_berth = task::berthing(t, task::errors(t, x, y, psi), psi, u, v);
    touching += task::hull_touches_dock(t, x, y, psi);
    colliding += ref;
    berthing += ref_berth;
    ASSERT_FALSE(ref && ref_berth);  // a contact is one or the other
    if (lane != ref || lane_berth != ref_berth) {
      // Only a float rounding from an edge of the body or of a berthing condition.
      bool near = false;
      for (double dx : {-1e-5, 1e-5})
        for (double dy : {-1e-5, 1e-5})
          near |= task::collision(t, task::errors(t, x + dx, y + dy, psi), psi, u, v) != ref ||
                  task::berthing(t, task::errors(t, x + dx, y + dy, psi), psi, u, v) != ref_berth;
      near |= std::abs(std::sqrt(double(u) * u + double(v) * v) - 0.2) < 1e-6;
      EXPECT_TRUE(near) << "x " << x << " y " << y << " psi " << psi << " u " << u << " v " << v;
    }
  }
  EXPECT_GT(touching, 2000);  // the sample covers both sides of every edge
  EXPECT_GT(colliding, 1000);
  EXPECT_GT(berthing, 1000);
}

TEST(DockCollision, DrivenIntoTheDockAtSpeedIsACollision) {
  // Full ahead from 4 m on the centreline, heading south: it reaches the dock at over 1 m/s.
  DockingEnv env = one_env(with_collision(CollisionMode::report), 4.0, 0.0, kPi, 1.0);
  const Ending e = run_until_end(env, 1.f, 1.f);
  ASSERT_GE(e.record.count, 1);
  EXPECT_GT(e.record.speed, 1.0f);
  EXPECT_NEAR(e.record.x, 1.0f, 0.1f);  // the bow at the face
  EXPECT_NEAR(e.record.y, 0.0f, 0.05f);
  // "report" does not end the episode: it goes on through the body and out of the area.
  EXPECT_EQ(e.outcome, Outcome::out_of_bounds);
  EXPECT_GT(e.steps, e.record.step);

  // "fail": the same run ends at the first collision, a failure with the failure penalty.
  TaskConfig fc = with_collision(CollisionMode::fail);
  DockingEnv fenv = one_env(fc, 4.0, 0.0, kPi, 1.0);
  const Ending f = run_until_end(fenv, 1.f, 1.f);
  EXPECT_EQ(f.outcome, Outcome::collision);
  EXPECT_TRUE(f.terminated);
  EXPECT_EQ(f.terminal, static_cast<float>(fc.reward.fail_penalty));
  EXPECT_EQ(f.steps, e.record.step);
  EXPECT_EQ(f.record.count, 1);
  EXPECT_EQ(f.record.step, e.record.step);
  ASSERT_EQ(fenv.finished().size(), 1u);
  EXPECT_FALSE(fenv.finished()[0].success);
  EXPECT_EQ(outcome_of(fenv.finished()[0]), Outcome::collision);
  // The next episode starts clean.
  EXPECT_EQ(fenv.collisions(0).count, 0);
}

TEST(DockCollision, SlowAlignedApproachDocksWithoutCollision) {
  for (CollisionMode m : {CollisionMode::report, CollisionMode::fail}) {
    // 1.1 m out at 0.18 m/s, coasting: the bow reaches the face at about the docking speed.
    DockingEnv env = one_env(with_collision(m), 1.1, 0.0, kPi, 0.18);
    const Ending e = run_until_end(env, 0.f, 0.f, 400);
    EXPECT_EQ(e.outcome, Outcome::docked) << to_string(m);
    EXPECT_EQ(e.record.count, 0) << to_string(m);
  }
  // Slow but 60 deg off the dock's heading: a collision (and no docking with "fail").
  DockingEnv env = one_env(with_collision(CollisionMode::fail), 1.0, 0.0, kPi + kPi / 3, 0.15);
  const Ending e = run_until_end(env, 0.f, 0.f, 400);
  EXPECT_EQ(e.outcome, Outcome::collision);
}

TEST(DockCollision, BerthDocksEndsAGentleContactAsDocked) {
  // 17 deg off the dock's heading, 0.6 m off the centreline, coasting in at 0.15 m/s: the hull
  // touches the face gently with its centre about 1.2 m from the dock (e_d > e_d_max).
  TaskConfig berth = with_collision(CollisionMode::fail);
  berth.dock.berth_docks = true;
  const double x0 = 1.5, y0 = 0.6, psi0 = kPi + 0.3, u0 = 0.15;
  DockingEnv env = one_env(berth, x0, y0, psi0, u0);
  const Ending e = run_until_end(env, 0.f, 0.f, 400);
  ASSERT_EQ(e.outcome, Outcome::docked);
  EXPECT_EQ(e.terminal, static_cast<float>(berth.reward.dock_bonus));
  EXPECT_EQ(e.record.count, 0);
  ASSERT_EQ(env.finished().size(), 1u);
  EXPECT_TRUE(env.finished()[0].success);
  const task::TaskConstants t = constants(berth);
  const VesselState& s = env.final_state(0);
  const task::Errors err = task::errors(t, s.eta[0], s.eta[1], s.eta[5]);
  EXPECT_TRUE(task::berthing(t, err, s.eta[5], s.nu[0], s.nu[1]));
  EXPECT_GT(err.e_d, t.dock_e_d_max);  // the thesis's conditions do not hold yet
  EXPECT_FALSE(task::docked(t, err, s.nu[0]));

  // The step before, the hull was clear of the body: the episode ends at the first touch. Without
  // berth_docks the same episode is still running at that step (the vessel must slide on into the
  // body until e_d <= e_d_max).
  TaskConfig plain = with_collision(CollisionMode::fail);
  DockingEnv penv = one_env(plain, x0, y0, psi0, u0);
  std::vector<float> a{0.f, 0.f};
  for (int k = 0; k < e.steps; ++k) {
    const VesselState before = penv.state().vessel(0);
    EXPECT_EQ(task::hull_touches_dock(t, before.eta[0], before.eta[1], before.eta[5]), false) << "step " << k;
    penv.step(a.data(), a.size());
  }
  EXPECT_EQ(penv.outcome()[0], 0);
  EXPECT_TRUE(task::hull_touches_dock(t, penv.state().vessel(0).eta[0], penv.state().vessel(0).eta[1],
                                      penv.state().vessel(0).eta[5]));

  // Collisions stay collisions: 60 deg off the dock's heading, and full ahead from 4 m.
  DockingEnv side = one_env(berth, 1.0, 0.0, kPi + kPi / 3, 0.15);
  EXPECT_EQ(run_until_end(side, 0.f, 0.f, 400).outcome, Outcome::collision);
  DockingEnv fast = one_env(berth, 4.0, 0.0, kPi, 1.0);
  EXPECT_EQ(run_until_end(fast, 1.f, 1.f).outcome, Outcome::collision);
}

TEST(DockCollision, OffChangesNothingAndReportChangesNothingButTheRecords) {
  // The same random-action batch with "off" and "report": every output bit equal, and "report"
  // records collisions that "off" does not look for.
  const int n = 256, steps = 600;
  TaskConfig off;  // case 3 defaults (current and noise on), started 2-4 m from the dock
  off.init.x0_min = 2.0;
  off.init.x0_max = 4.0;
  off.init.y0_min = -2.0;
  off.init.y0_max = 2.0;
  TaskConfig rep = off;
  rep.dock.collision = CollisionMode::report;
  DockingEnv a(off, n, 9, 1), b(rep, n, 9, 1);
  std::vector<float> act(2 * n);
  int collisions = 0;
  for (int k = 0; k < steps; ++k) {
    for (int i = 0; i < n; ++i) {
      act[2 * i] = rng::random_action(4, i, k, 0);
      act[2 * i + 1] = rng::random_action(4, i, k, 1);
    }
    a.step(act.data(), act.size());
    b.step(act.data(), act.size());
    ASSERT_EQ(std::memcmp(a.obs(), b.obs(), sizeof(float) * n * a.obs_dim()), 0) << "step " << k;
    ASSERT_EQ(std::memcmp(a.reward(), b.reward(), sizeof(float) * n), 0) << "step " << k;
    ASSERT_EQ(std::memcmp(a.outcome(), b.outcome(), n), 0) << "step " << k;
    for (int i = 0; i < n; ++i) {
      EXPECT_EQ(a.collisions(i).count, 0);
      if (b.outcome()[i]) collisions += b.final_collisions(i).count;
    }
  }
  EXPECT_GT(collisions, 10);
}

TEST(DockCollision, SameForAnyThreadCount) {
  // Aimed at the dock so that many collide: full ahead from x0 in [2, 4], heading roughly south.
  TaskConfig c = with_collision(CollisionMode::fail);
  c.current.enabled = true;
  c.sensors.enabled = true;
  c.init.x0_min = 2.0;
  c.init.x0_max = 4.0;
  c.init.y0_min = -2.5;
  c.init.y0_max = 2.5;
  const int n = 512, steps = 300;
  auto run = [&](int threads) {
    DockingEnv env(c, n, 11, threads);
    std::vector<float> act(2 * n);
    std::vector<float> obs;
    std::vector<int> rec;
    int ended_by_collision = 0;
    for (int k = 0; k < steps; ++k) {
      for (int i = 0; i < n; ++i) {
        act[2 * i] = 0.5f + 0.5f * rng::random_action(2, i, k, 0);
        act[2 * i + 1] = 0.5f + 0.5f * rng::random_action(2, i, k, 1);
      }
      env.step(act.data(), act.size());
      obs.insert(obs.end(), env.obs(), env.obs() + n * env.obs_dim());
      for (int i = 0; i < n; ++i)
        if (env.outcome()[i]) {
          const CollisionRecord& r = env.final_collisions(i);
          rec.insert(rec.end(), {i, k, env.outcome()[i], r.count, r.step});
          ended_by_collision += env.outcome()[i] == static_cast<std::uint8_t>(Outcome::collision);
        }
    }
    return std::make_tuple(obs, rec, ended_by_collision);
  };
  const auto one = run(1), two = run(2), five = run(5);
  EXPECT_GT(std::get<2>(one), 50);
  EXPECT_TRUE(std::get<0>(one) == std::get<0>(two));
  EXPECT_TRUE(std::get<0>(one) == std::get<0>(five));
  EXPECT_EQ(std::get<1>(one), std::get<1>(two));
  EXPECT_EQ(std::get<1>(one), std::get<1>(five));
}

TEST(DockCollision, ConfigKeysAreValidated) {
  RunConfig c;
  apply_override(c, "dock.collision=\"fail\"");
  EXPECT_EQ(c.task.dock.collision, CollisionMode::fail);
  EXPECT_NE(to_toml(c.task).find("collision = \"fail\""), std::string::npos);
  EXPECT_EQ(parse_task_config(to_toml(c.task)), c.task);
  const auto error_of = [](const std::string& set) { return test_util::override_error(set); };
  EXPECT_NE(error_of("dock.collision=\"crash\"").find("dock.collision"), std::string::npos);
  EXPECT_NE(error_of("dock.collision=\"crash\"").find("\"off\", \"report\" or \"fail\""), std::string::npos);
  EXPECT_NE(error_of("dock.collision=true").find("dock.collision"), std::string::npos);
  EXPECT_NE(error_of("dock.body_half_width=0").find("dock.body_half_width: must be > 0"), std::string::npos);
  EXPECT_NE(error_of("dock.body_depth=-1.0").find("dock.body_depth: must be > 0"), std::string::npos);
  EXPECT_NE(error_of("dock.body_depth=nan").find("dock.body_depth: must be finite"), std::string::npos);
  EXPECT_NE(error_of("dock.body_width=2.0").find("unknown key 'dock.body_width'"), std::string::npos);
  // berth_docks ends episodes at a contact: only with "fail" ("report" leaves every outcome as "off").
  const std::string berth_off = error_of("dock.berth_docks=true");
  EXPECT_NE(berth_off.find("dock.berth_docks"), std::string::npos) << berth_off;
  EXPECT_NE(berth_off.find("dock.collision = \"fail\""), std::string::npos) << berth_off;
  RunConfig b;
  apply_override(b, "dock.collision=\"fail\"");
  apply_override(b, "dock.berth_docks=true");
  EXPECT_TRUE(b.task.dock.berth_docks);
  EXPECT_EQ(parse_task_config(to_toml(b.task)), b.task);
  EXPECT_NE(error_of("dock.berth_docks=1").find("dock.berth_docks"), std::string::npos);
  // --set applies its overrides together: the relation holds whatever their order.
  RunConfig both;
  apply_overrides(both, {"dock.berth_docks=true", "dock.collision=\"fail\""});
  EXPECT_TRUE(both.task.dock.berth_docks);
  EXPECT_EQ(both.task.dock.collision, CollisionMode::fail);
  RunConfig untouched;
  EXPECT_THROW(apply_overrides(untouched, {"dock.berth_docks=true", "dock.collision=\"report\""}), ConfigError);
  EXPECT_FALSE(untouched.task.dock.berth_docks);  // all or nothing
  EXPECT_EQ(untouched.task.dock.collision, CollisionMode::off);
  try {
    parse_task_config("[dock]\ncollision = \"sometimes\"\n", "t.toml");
    FAIL() << "no error";
  } catch (const ConfigError& e) {
    EXPECT_NE(std::string(e.what()).find("t.toml:2: dock.collision"), std::string::npos) << e.what();
  }
}
