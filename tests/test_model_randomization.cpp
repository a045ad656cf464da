// Model uncertainty ([randomize], docs/docking-task.md §12) and thruster lag in training (§6, §5
// obs.shaft_speeds): the drawn factors (ranges, determinism whatever the thread count, batch size
// and env offset), nominal factors = the nominal model bit for bit, the per-lane kernel's physics
// (a heavier payload accelerates slower, more damping gives a lower steady speed, a stronger right
// propeller turns to port), randomisation off = the step as before this feature, snapshots,
// config errors; the lag propeller in every case file, the observed shaft speeds and the
// action-rate penalty on the commands under lag.
#include <gtest/gtest.h>

#include <cmath>
#include <cstdint>
#include <cstring>
#include <string>
#include <vector>

#include "otter/docking_env.hpp"
#include "otter/dynamics.hpp"
#include "otter/model.hpp"
#include "otter/rng.hpp"
#include "otter_paths.hpp"
#include "test_util.hpp"

using namespace otter;

namespace {

constexpr double kPi = 3.14159265358979323846;

std::string config_path(const std::string& file) { return std::string(OTTER_SOURCE_DIR) + "/configs/" + file; }

TaskConfig randomized() {
  TaskConfig c;
  c.randomize.enabled = true;
  return c;
}

template <class V>
bool same_bits(const V& a, const V& b) {
  return a.size() == b.size() && std::memcmp(a.data(), b.data(), a.size() * sizeof(a[0])) == 0;
}

template <class M>
bool same_matrix(const M& a, const M& b) {
  return std::memcmp(a.data(), b.data(), sizeof(double) * a.size()) == 0;
}

// Observations, rewards and true states of `steps` steps of random actions (stream `aseed`).
std::vector<float> trajectory(DockingEnv& env, int steps, std::uint64_t aseed, int report = -1) {
  const int n = env.num_envs(), m = report < 0 ? n : report;
  std::vector<float> a(2 * n), out;
  for (int k = 0; k < steps; ++k) {
    for (int i = 0; i < n; ++i) {
      a[2 * i] = rng::random_action(aseed, i, k, 0);
      a[2 * i + 1] = rng::random_action(aseed, i, k, 1);
    }
    env.step(a.data(), a.size());
    out.insert(out.end(), env.obs(), env.obs() + m * env.obs_dim());
    out.insert(out.end(), env.reward(), env.reward() + m);
    for (int i = 0; i < m; ++i) {
      const VesselState s = env.true_state(i);
      for (double x : s.eta) out.push_back(static_cast<float>(x));
      for (double x : s.nu) out.push_back(static_cast<float>(x));
      for (double x : s.n_act) out.push_back(static_cast<float>(x));
    }
  }
  return out;
}

// FNV-1a over the bytes of a float vector.
std::uint64_t fnv(const std::vector<float>& v) {
  std::uint64_t h = 1469598103934665603ULL;
  const auto* p = reinterpret_cast<const unsigned char*>(v.data());
  for (std::size_t i = 0; i < v.size() * sizeof(float); ++i) h = (h ^ p[i]) * 1099511628211ULL;
  return h;
}

}  // namespace

TEST(ModelRandomization, NominalFactorsGiveTheNominalModelBitForBit) {
  const OtterParams p;
  const OtterModel a = make_model(p), b = perturbed_model(p, ModelFactors{});
  EXPECT_EQ(a.m_tot, b.m_tot);
  EXPECT_TRUE(same_matrix(a.rg, b.rg));
  EXPECT_TRUE(same_matrix(a.Ig, b.Ig));
  EXPECT_TRUE(same_matrix(a.M, b.M));
  EXPECT_TRUE(same_matrix(a.Minv, b.Minv));
  EXPECT_TRUE(same_matrix(a.G, b.G));
  EXPECT_TRUE(same_matrix(a.D_diag, b.D_diag));
  EXPECT_TRUE(same_matrix(a.added_mass, b.added_mass));
  EXPECT_EQ(a.cf_const, b.cf_const);
  EXPECT_EQ(a.n_max, b.n_max);
  EXPECT_EQ(a.n_min, b.n_min);
  // The nominal payload on the centreline: M^-1's lon/lat cross blocks are exact zeros.
  const KernelConstants<float> k = make_kernel_constants<float>(a);
  for (int i = 0; i < 3; ++i)
    for (int j = 0; j < 3; ++j) {
      EXPECT_EQ(k.Minv_lon_lat[i][j], 0.f);
      EXPECT_EQ(k.Minv_lat_lon[i][j], 0.f);
    }
}

TEST(ModelRandomization, PerturbedModelRecomputesTheDerivedConstants) {
  const OtterParams p;
  ModelFactors f;
  f.payload_mass = 1.2;
  f.payload_dx = 0.1;
  f.payload_dy = 0.05;
  f.damping = 0.8;
  const OtterModel n = make_model(p), m = perturbed_model(p, f);
  EXPECT_DOUBLE_EQ(m.m_tot, 55.0 + 30.0);
  EXPECT_DOUBLE_EQ(m.p.mp, 30.0);
  EXPECT_DOUBLE_EQ(m.rg(1), 30.0 * 0.05 / 85.0);  // the hull's CG is on the centreline
  EXPECT_GT(m.T, n.T);                            // deeper draft
  EXPECT_NE(m.cf_const, n.cf_const);
  EXPECT_NE(m.G(3, 3), n.G(3, 3));
  // The drawn damping is the drawn payload's, times the factor.
  const OtterModel m1 = perturbed_model(p, ModelFactors{1.2, 0.1, 0.05, 1.0, 1.0, 1.0});
  for (int i = 0; i < 6; ++i) EXPECT_DOUBLE_EQ(m.D_diag(i), 0.8 * m1.D_diag(i)) << i;
  // Off the centreline, surge/heave/pitch couple with sway/roll/yaw.
  EXPECT_NE(m.Minv(0, 1), 0.0);
  // The shaft-speed limits stay.
  EXPECT_EQ(m.n_max, n.n_max);
  EXPECT_EQ(m.n_min, n.n_min);
}

// The episode start's equilibrium of a drawn model (analytic Newton from the nominal one) is the
// general solver's, and the nominal start is returned as it is.
TEST(ModelRandomization, DrawnEquilibriumFromTheNominalOne) {
  const OtterParams p;
  const OtterModel nominal = make_model(p);
  const Equilibrium e0 = hydrostatic_equilibrium(nominal);
  const Equilibrium same = hydrostatic_equilibrium(nominal, e0);
  EXPECT_EQ(same.z, e0.z);
  EXPECT_EQ(same.theta, e0.theta);
  for (const ModelFactors& f : {ModelFactors{1.2, 0.1, 0.05, 1, 1, 1}, ModelFactors{0.8, -0.1, -0.05, 1, 1, 1},
                                ModelFactors{1.0, 0.0, 0.5, 1, 1, 1}}) {
    const OtterModel md = perturbed_model(p, f);
    const Equilibrium a = hydrostatic_equilibrium(md), b = hydrostatic_equilibrium(md, e0);
    EXPECT_NEAR(a.z, b.z, 1e-10);
    EXPECT_NEAR(a.phi, b.phi, 1e-10);
    EXPECT_NEAR(a.theta, b.theta, 1e-10);
  }
  // A payload to starboard heels her to starboard (phi > 0).
  EXPECT_GT(hydrostatic_equilibrium(perturbed_model(p, ModelFactors{1, 0, 0.05, 1, 1, 1}), e0).phi, 0.0);
}

// The per-lane kernel against the dense reference of the drawn model (one vessel, a general
// state): the closed form with per-lane constants is the spec's matrix form.
TEST(ModelRandomization, PerLaneKernelMatchesTheDenseReferenceOfTheDrawnModel) {
  const OtterParams p;
  const ModelFactors f{1.15, -0.08, 0.04, 1.1, 1.0, 1.0};
  const OtterModel md = perturbed_model(p, f);
  const OtterModel nominal = make_model(p);
  const KernelConstants<double> kn = make_kernel_constants<double>(nominal);
  const KernelConstants<double> kd = make_kernel_constants<double>(md);
  BatchState<double> st(1);
  ModelLanes<double> lanes;
  lanes.resize(st.padded());
  for (int i = 0; i < st.padded(); ++i) lanes.set_lane(i, kn, kn.k_pos, kn.k_neg, kn.k_pos, kn.k_neg);
  lanes.set_lane(0, kd, kd.k_pos, kd.k_neg, kd.k_pos, kd.k_neg);
  VesselState s;
  const double eta[6] = {1.0, -2.0, 0.05, 0.04, -0.03, 0.7};
  const double nu[6] = {0.9, 0.2, 0.02, 0.05, -0.04, 0.15};
  for (int i = 0; i < 6; ++i) {
    s.eta[i] = eta[i];
    s.nu[i] = nu[i];
  }
  s.n_act[0] = 60.0;
  s.n_act[1] = -30.0;
  st.set_vessel(0, s);
  st.set_current(0, 0.3, 2.0);
  st.n_cmd[0][0] = 60.0;
  st.n_cmd[1][0] = -30.0;
  StepOptions o;
  o.h = 1e-4;
  o.propeller = PropellerModel::lag;
  step_blocks(kn, st, o, 0, 1, &lanes);
  const VesselState s1 = st.vessel(0);
  const double cmd[2] = {60.0, -30.0};
  const Derivatives d = derivatives_reference(md, s, cmd, 0.3, 2.0, PropellerModel::lag);
  for (int i = 0; i < 6; ++i) EXPECT_NEAR((s1.nu[i] - s.nu[i]) / o.h, d.nu_dot(i), 1e-9 * (1 + std::fabs(d.nu_dot(i)))) << i;
  // And it is not the nominal model's derivative.
  const Derivatives dn = derivatives_reference(nominal, s, cmd, 0.3, 2.0, PropellerModel::lag);
  EXPECT_GT(std::fabs(d.nu_dot(0) - dn.nu_dot(0)) + std::fabs(d.nu_dot(1) - dn.nu_dot(1)), 1e-3);
}

TEST(ModelRandomization, ZeroStrengthsAreBitwiseTheSharedModel) {
  // randomize on with every strength 0: each env draws the nominal model and the per-lane kernel
  // must step exactly as the shared one, for both propeller models.
  for (PropellerModel prop : {PropellerModel::instant, PropellerModel::lag}) {
    TaskConfig off;
    off.sim.propeller = prop;
    TaskConfig on = off;
    on.randomize = RandomizeConfig{true, 0.0, 0.0, 0.0, 0.0, 0.0};
    DockingEnv a(off, 100, 7, 1), b(on, 100, 7, 1);
    const std::vector<float> ta = trajectory(a, 700, 3), tb = trajectory(b, 700, 3);
    EXPECT_TRUE(same_bits(ta, tb)) << to_string(prop);
  }
}

// The default step with randomize off, bit for bit as before model uncertainty existed: the hash
// was recorded with the tree at f20b8e8 (before this feature), the same env and actions.
TEST(ModelRandomization, OffIsBitwiseTheStepBeforeTheFeature) {
#ifdef OTTER_SANITIZED_BUILD
  // The hashes are of the Release build's float code (-O3, -ffp-contract=fast): -O1 with the
  // sanitizers generates other code (which multiply-adds become FMAs, what is vectorised), so its
  // bits differ from the first step, feature or not. The other bitwise tests compare two runs of
  // one build and hold here too.
  GTEST_SKIP() << "recorded with the Release build's floating-point code; not this build's (-O1, sanitizers)";
#endif
  for (PropellerModel prop : {PropellerModel::instant, PropellerModel::lag}) {
    TaskConfig c;
    c.sim.propeller = prop;
    DockingEnv env(c, 100, 7, 1);
    const std::uint64_t h = fnv(trajectory(env, 700, 3));
    if (prop == PropellerModel::instant) EXPECT_EQ(h, 0x8ffbd48d3affe62aULL) << std::hex << h;
    else EXPECT_EQ(h, 0x19e503f193545766ULL) << std::hex << h;
  }
}

TEST(ModelRandomization, DrawsLieWithinTheirRangesAndFollowTheStream) {
  TaskConfig c = randomized();
  const RandomizeConfig& r = c.randomize;
  const int n = 400;
  DockingEnv env(c, n, 11, 1);
  double lo[6] = {9, 9, 9, 9, 9, 9}, hi[6] = {-9, -9, -9, -9, -9, -9};
  auto check = [&](int i) {
    const ModelFactors& f = env.model_factors(i);
    const rng::Stream s = rng::Stream::make(11, static_cast<std::uint64_t>(i), env.episode_index(i), rng::kModel);
    EXPECT_EQ(f.payload_mass, 1.0 + r.payload_mass_frac * s.uniform(0, -1.0, 1.0));
    EXPECT_EQ(f.payload_dx, r.payload_x_m * s.uniform(1, -1.0, 1.0));
    EXPECT_EQ(f.payload_dy, r.payload_y_m * s.uniform(2, -1.0, 1.0));
    EXPECT_EQ(f.damping, 1.0 + r.damping_frac * s.uniform(3, -1.0, 1.0));
    EXPECT_EQ(f.thrust_left, 1.0 + r.thrust_frac * s.uniform(4, -1.0, 1.0));
    EXPECT_EQ(f.thrust_right, 1.0 + r.thrust_frac * s.uniform(5, -1.0, 1.0));
    // Normalised to U[-1, 1].
    const double u[6] = {(f.payload_mass - 1) / r.payload_mass_frac, f.payload_dx / r.payload_x_m,
                         f.payload_dy / r.payload_y_m, (f.damping - 1) / r.damping_frac,
                         (f.thrust_left - 1) / r.thrust_frac, (f.thrust_right - 1) / r.thrust_frac};
    for (int k = 0; k < 6; ++k) {
      EXPECT_GE(u[k], -1.0 - 1e-12) << k;
      EXPECT_LE(u[k], 1.0 + 1e-12) << k;
      lo[k] = std::min(lo[k], u[k]);
      hi[k] = std::max(hi[k], u[k]);
    }
    const OtterModel md = env.episode_model(i);
    EXPECT_DOUBLE_EQ(md.p.mp, 25.0 * f.payload_mass);
  };
  for (int i = 0; i < n; ++i) check(i);
  // New episodes draw new models.
  std::vector<float> a(2 * n);
  std::vector<ModelFactors> first(n);
  for (int i = 0; i < n; ++i) first[i] = env.model_factors(i);
  int redrawn = 0;
  for (int k = 0; k < 1500; ++k) {
    for (int i = 0; i < n; ++i) {
      a[2 * i] = rng::random_action(5, i, k, 0);
      a[2 * i + 1] = rng::random_action(5, i, k, 1);
    }
    env.step(a.data(), a.size());
    for (const EpisodeStats& e : env.finished()) check(e.env);
  }
  for (int i = 0; i < n; ++i)
    if (env.episode_index(i) > 0) {
      ++redrawn;
      EXPECT_NE(env.model_factors(i).payload_mass, first[i].payload_mass);
    }
  EXPECT_GT(redrawn, n / 4);
  // The draws cover their ranges (400+ uniform draws each).
  for (int k = 0; k < 6; ++k) {
    EXPECT_LT(lo[k], -0.95) << k;
    EXPECT_GT(hi[k], 0.95) << k;
  }
  // Off: nominal factors.
  DockingEnv nom(TaskConfig{}, 4, 11, 1);
  EXPECT_EQ(nom.model_factors(2).payload_mass, 1.0);
  EXPECT_EQ(nom.model_factors(2).thrust_right, 1.0);
}

TEST(ModelRandomization, SameForAnyThreadCountBatchSizeAndEnvOffset) {
  const TaskConfig c = randomized();
  auto run = [&](int n, int threads, std::uint64_t offset, int first) {
    DockingEnv env(c, n, 13, threads);
    env.set_env_index_offset(offset);
    env.reset(13);
    std::vector<float> a(2 * n), out;
    for (int k = 0; k < 500; ++k) {
      for (int i = 0; i < n; ++i) {
        a[2 * i] = rng::random_action(6, offset + i, k, 0);
        a[2 * i + 1] = rng::random_action(6, offset + i, k, 1);
      }
      env.step(a.data(), a.size());
      for (int i = first; i < first + 100; ++i) {
        const VesselState s = env.true_state(i);
        for (double x : s.eta) out.push_back(static_cast<float>(x));
        for (double x : s.nu) out.push_back(static_cast<float>(x));
        out.push_back(static_cast<float>(env.model_factors(i).payload_mass));
        out.push_back(static_cast<float>(env.model_factors(i).thrust_left));
      }
      out.insert(out.end(), env.obs() + first * env.obs_dim(), env.obs() + (first + 100) * env.obs_dim());
    }
    return out;
  };
  const std::vector<float> one = run(300, 1, 0, 100);
  EXPECT_TRUE(same_bits(one, run(300, 2, 0, 100)));
  EXPECT_TRUE(same_bits(one, run(300, 5, 0, 100)));
  EXPECT_TRUE(same_bits(one, run(1000, 2, 0, 100)));
  // Envs 100..199 of the big env are envs 0..99 of one with offset 100.
  EXPECT_TRUE(same_bits(one, run(150, 1, 100, 0)));
}

namespace {
// One vessel per lane from rest at the nominal equilibrium, heading north, no current, equal
// commands n on both propellers (instant), t seconds: the surge speeds and the yaw rates.
struct DriveResult {
  std::vector<double> u, r;
};
DriveResult drive(const std::vector<ModelFactors>& fs, double n, double t) {
  const OtterParams p;
  const OtterModel nominal = make_model(p);
  const KernelConstants<float> kn = make_kernel_constants<float>(nominal);
  const int N = static_cast<int>(fs.size());
  BatchState<float> st(N);
  ModelLanes<float> lanes;
  lanes.resize(st.padded());
  for (int i = 0; i < st.padded(); ++i) lanes.set_lane(i, kn, kn.k_pos, kn.k_neg, kn.k_pos, kn.k_neg);
  for (int i = 0; i < N; ++i) {
    const OtterModel md = perturbed_model(p, fs[i]);
    const KernelConstants<float> k = make_kernel_constants<float>(md);
    lanes.set_lane(i, k, static_cast<float>(p.k_pos * fs[i].thrust_left), static_cast<float>(p.k_neg * fs[i].thrust_left),
                   static_cast<float>(p.k_pos * fs[i].thrust_right), static_cast<float>(p.k_neg * fs[i].thrust_right));
    const Equilibrium eq = hydrostatic_equilibrium(md);
    VesselState v;
    v.eta[2] = eq.z;
    v.eta[3] = eq.phi;
    v.eta[4] = eq.theta;
    st.set_vessel(i, v);
    st.set_current(i, 0.0, 0.0);
    st.n_cmd[0][i] = st.n_cmd[1][i] = static_cast<float>(n);
  }
  StepOptions o;
  o.h = 0.02;
  o.propeller = PropellerModel::instant;
  const int steps = static_cast<int>(std::lround(t / o.h));
  for (int k = 0; k < steps; ++k) step_blocks(kn, st, o, 0, st.blocks(), &lanes);
  DriveResult out;
  for (int i = 0; i < N; ++i) {
    out.u.push_back(st.nu[0][i]);
    out.r.push_back(st.nu[5][i]);
  }
  return out;
}
}  // namespace

TEST(ModelRandomization, PhysicsOfTheDrawnModels) {
  ModelFactors nominal, light, heavy, damped, port_strong;
  light.payload_mass = 0.8;
  heavy.payload_mass = 1.2;
  damped.damping = 1.2;
  port_strong.thrust_left = 1.05;
  port_strong.thrust_right = 0.95;
  const double n = 80.0;
  // From rest, the heavier boat gathers way slower (more mass, same thrust).
  const DriveResult early = drive({nominal, light, heavy, damped, port_strong}, n, 1.0);
  EXPECT_GT(early.u[1], early.u[0]);
  EXPECT_LT(early.u[2], early.u[0]);
  // Steady surge (60 s): the thrust balances the surge damping D11 u, so 20 % more damping runs
  // about 1 / 1.2 as fast (the payload's small surge force, m_p g sin(theta), aside).
  const DriveResult steady = drive({nominal, light, heavy, damped, port_strong}, n, 60.0);
  EXPECT_LT(steady.u[3], steady.u[0]);
  EXPECT_NEAR(steady.u[0] / steady.u[3], 1.2, 0.03);
  // The steady speed does NOT fall with the payload in this model: X_u = 24.4 g / Umax does not
  // depend on the mass (otter-model.md §3), and the only mass-dependent surge force is the
  // payload's weight in BODY, -m_p g sin(theta), which pushes forward at the trim (the reference's
  // zero-thrust drift, otter-model.md §7). So a heavier payload runs a little faster, by about
  // what it drifts faster with the propellers stopped.
  const DriveResult drift = drive({nominal, light, heavy}, 0.0, 60.0);
  EXPECT_GT(drift.u[0], 0.05);
  EXPECT_GT(drift.u[2], drift.u[0]);
  EXPECT_LT(drift.u[1], drift.u[0]);
  EXPECT_GT(steady.u[2], steady.u[0]) << "nominal " << steady.u[0] << " heavy " << steady.u[2];
  EXPECT_LT(steady.u[1], steady.u[0]) << "nominal " << steady.u[0] << " light " << steady.u[1];
  EXPECT_NEAR(steady.u[2] - steady.u[0], drift.u[2] - drift.u[0], 0.5 * (drift.u[2] - drift.u[0]));
  // Equal commands, the port propeller stronger: tau_N = 0.395 (T1 - T2) > 0, she turns to
  // starboard (r > 0); the nominal boat runs straight (exactly zero yaw moment).
  EXPECT_GT(early.r[4], 0.0);
  EXPECT_EQ(early.r[0], 0.0);
}

TEST(ModelRandomization, SnapshotCarriesTheDrawnModels) {
  const TaskConfig c = randomized();
  DockingEnv a(c, 64, 3, 1);
  trajectory(a, 400, 9);
  const std::string snap = a.save_state();
  const std::vector<float> rest = trajectory(a, 600, 10);
  DockingEnv b(c, 64, 99, 1);  // another seed: other models until the snapshot loads
  EXPECT_NE(b.model_factors(0).payload_mass, a.model_factors(0).payload_mass);
  b.load_state(snap);
  const std::vector<float> again = trajectory(b, 600, 10);
  EXPECT_TRUE(same_bits(rest, again));
  for (int i = 0; i < 64; ++i) EXPECT_EQ(a.model_factors(i).damping, b.model_factors(i).damping);
  // A snapshot of a non-randomised env is refused (another config).
  DockingEnv off(TaskConfig{}, 64, 3, 1);
  EXPECT_THROW(off.load_state(snap), std::invalid_argument);
}

TEST(ModelRandomization, ConfigKeysAreValidatedAndNamed) {
  RunConfig c;
  apply_override(c, "randomize.enabled=true");
  EXPECT_TRUE(c.task.randomize.enabled);
  EXPECT_EQ(parse_task_config(to_toml(c.task)), c.task);
  const auto error_of = [](const std::string& set) { return test_util::override_error(set); };
  auto has = [&](const std::string& set, const std::string& msg) {
    const std::string e = error_of(set);
    EXPECT_NE(e.find(msg), std::string::npos) << set << " -> " << e;
  };
  has("randomize.payload_mass_frac=1.5", "randomize.payload_mass_frac: must be in [0, 1]");
  has("randomize.payload_mass_frac=-0.1", "randomize.payload_mass_frac: must be in [0, 1]");
  has("randomize.damping_frac=1", "randomize.damping_frac: must be in [0, 1)");
  has("randomize.thrust_frac=1.0", "randomize.thrust_frac: must be in [0, 1)");
  has("randomize.thrust_frac=nan", "randomize.thrust_frac: must be finite");
  has("randomize.payload_x_m=0.6", "randomize.payload_x_m: must be in [0, 0.5]");
  has("randomize.payload_y_m=-0.01", "randomize.payload_y_m: must be in [0, 0.5]");
  has("randomize.enabled=1", "randomize.enabled");
  has("randomize.mass_frac=0.1", "unknown key 'randomize.mass_frac'");
  has("obs.shaft_speeds=\"yes\"", "obs.shaft_speeds");
  EXPECT_EQ(error_of("randomize.payload_mass_frac=1"), "no error");
  EXPECT_EQ(error_of("randomize.damping_frac=0.99"), "no error");
  // In a file, the error names the key and its line.
  try {
    parse_task_config("[randomize]\nenabled = true\ndamping_frac = 2.0\n", "f.toml");
    ADD_FAILURE() << "no error";
  } catch (const ConfigError& e) {
    EXPECT_NE(std::string(e.what()).find("f.toml:3: randomize.damping_frac: must be in [0, 1)"), std::string::npos)
        << e.what();
  }
}

// ---- Thruster lag in training (item 4) ------------------------------------------------------

TEST(ThrusterLag, EveryCaseRunsWithTheLagAndStartsHoldingU0) {
  for (const char* f : {"case1.toml", "case2.toml", "case3_dvl.toml", "case3_unknown.toml"}) {
    SCOPED_TRACE(f);
    TaskConfig c = load_task_config(config_path(f));
    c.sim.propeller = PropellerModel::lag;
    c.obs.shaft_speeds = true;
    const int n = 64;
    DockingEnv env(c, n, 4, 1);
    EXPECT_EQ(env.obs_dim(), (c.obs.measured_current ? 10 : 8) + 2);
    // Holding the start's shaft speeds holds u0 (the propellers start at the speed that does, in
    // still water: the start ignores the current, so the case-3 starts are rerun without one).
    for (int i = 0; i < n; ++i) {
      EpisodeInit in = env.episode_init(i);
      in.V_c = 0.0;
      env.set_fixed_init(i, in);
    }
    env.reset(4);
    std::vector<float> a(2 * n);
    std::vector<double> u0(n);
    for (int i = 0; i < n; ++i) {
      u0[i] = env.episode_init(i).u0;
      a[2 * i] = a[2 * i + 1] = static_cast<float>(env.true_state(i).n_act[0] / env.model().n_max);
    }
    const int one_s = static_cast<int>(std::lround(1.0 / c.sim.h));
    for (int k = 0; k < one_s; ++k) env.step(a.data(), a.size());
    for (int i = 0; i < n; ++i)
      if (env.episode_index(i) == 0) {
        EXPECT_NEAR(env.true_state(i).nu[0], u0[i], 0.01) << i;
      }
    for (int i = 0; i < n; ++i) env.clear_fixed_init(i);
    // Random commands for a while: finite observations, episodes end and restart.
    std::int64_t ended = 0;
    for (int k = 0; k < 3000; ++k) {
      for (int i = 0; i < n; ++i) {
        a[2 * i] = rng::random_action(8, i, k, 0);
        a[2 * i + 1] = rng::random_action(8, i, k, 1);
      }
      env.step(a.data(), a.size());
      ended += static_cast<std::int64_t>(env.finished().size());
      for (int j = 0; j < n * env.obs_dim(); ++j) ASSERT_TRUE(std::isfinite(env.obs()[j])) << j;
    }
    EXPECT_GT(ended, 0);
    EXPECT_EQ(env.counters().diverged, 0);
  }
}

TEST(ThrusterLag, ShaftSpeedsInTheObservationAreTheStateOverNmax) {
  for (bool measured : {true, false}) {
    TaskConfig c;
    c.sim.propeller = PropellerModel::lag;
    c.obs.measured_current = measured;
    TaskConfig with = c;
    with.obs.shaft_speeds = true;
    const int n = 40;
    DockingEnv a(c, n, 5, 1), b(with, n, 5, 1);
    const int D = a.obs_dim();
    ASSERT_EQ(b.obs_dim(), D + 2);
    const float inv = 1.0f / static_cast<float>(b.model().n_max);
    std::vector<float> act(2 * n);
    bool moved = false;
    for (int k = 0; k < 800; ++k) {
      for (int i = 0; i < n; ++i) {
        act[2 * i] = rng::random_action(2, i, k, 0);
        act[2 * i + 1] = rng::random_action(2, i, k, 1);
      }
      a.step(act.data(), act.size());
      b.step(act.data(), act.size());
      for (int i = 0; i < n; ++i) {
        const float* oa = a.obs() + i * D;
        const float* ob = b.obs() + i * (D + 2);
        ASSERT_EQ(std::memcmp(oa, ob, D * sizeof(float)), 0) << "step " << k << " env " << i;
        ASSERT_EQ(ob[D], b.state().n_act[0][i] * inv);
        ASSERT_EQ(ob[D + 1], b.state().n_act[1][i] * inv);
        ASSERT_LE(std::fabs(ob[D]), 1.0f);
        // Under lag the shaft speed trails the command.
        moved |= b.state().n_act[0][i] != b.state().n_cmd[0][i];
      }
    }
    EXPECT_TRUE(moved);
  }
}

TEST(ThrusterLag, ActionRatePenaltyIsOnTheCommands) {
  // r_adot = C_adot / h (|a_l - a_l'| + |a_r - a_r'|) on the normalised commands, whatever the
  // shaft speeds do: the same under lag as with instant thrust, given the same commands.
  TaskConfig lag;
  lag.sim.propeller = PropellerModel::lag;
  TaskConfig inst = lag;
  inst.sim.propeller = PropellerModel::instant;
  const int n = 32;
  DockingEnv a(lag, n, 6, 1), b(inst, n, 6, 1);
  const task::TaskConstants tc = task::TaskConstants::from(lag);
  const float C = static_cast<float>(tc.C_adot / tc.h);
  std::vector<float> act(2 * n), prev(2 * n);
  for (int i = 0; i < n; ++i) prev[2 * i] = prev[2 * i + 1] = static_cast<float>(a.true_state(i).n_act[0] / a.model().n_max);
  double total = 0;
  for (int k = 0; k < 300; ++k) {
    for (int i = 0; i < n; ++i) {
      act[2 * i] = rng::random_action(1, i, k, 0);
      act[2 * i + 1] = rng::random_action(1, i, k, 1);
    }
    a.step(act.data(), act.size());
    b.step(act.data(), act.size());
    for (int i = 0; i < n; ++i) {
      if (a.episode_index(i) > 0 || b.episode_index(i) > 0) continue;  // only first episodes
      const float want = C * (std::abs(act[2 * i] - prev[2 * i]) + std::abs(act[2 * i + 1] - prev[2 * i + 1]));
      ASSERT_FLOAT_EQ(a.reward_term(kRewThrustRate)[i], want) << "step " << k << " env " << i;
      if (k > 0) {
        ASSERT_EQ(a.reward_term(kRewThrustRate)[i], b.reward_term(kRewThrustRate)[i]);
      }
      total += a.reward_term(kRewThrustRate)[i];
    }
    prev = act;
  }
  EXPECT_GT(total, 0.0);
  // A held command costs nothing under lag, while the shaft is still spinning up.
  DockingEnv c(lag, 1, 6, 1);
  const float held[2] = {1.0f, 1.0f};
  c.step(held, 2);
  c.step(held, 2);
  EXPECT_EQ(c.reward_term(kRewThrustRate)[0], 0.f);
  EXPECT_LT(c.true_state(0).n_act[0], c.model().n_max * 0.999);
}

// Everything on at once: the shaft speeds come last, after the validity flags, whether or not the
// faults run (their observation path is another one), and the entries before them are those of
// the env without shaft speeds, bit for bit, with sensor faults and drawn models too.
TEST(ShaftSpeeds, LastAfterTheValidityFlagsWithFaultsAndDrawnModels) {
  for (bool faults : {false, true})
    for (bool flags : {false, true}) {
      TaskConfig c;
      c.sim.propeller = PropellerModel::lag;
      c.faults.enabled = faults;
      c.faults.pos_dropout_rate = 0.5;  // often, so that flags of 0 are seen
      c.obs.valid_flags = flags;
      c.randomize.enabled = true;
      TaskConfig with = c;
      with.obs.shaft_speeds = true;
      const int n = 24;
      DockingEnv a(c, n, 9, 1), b(with, n, 9, 1);
      const int D = a.obs_dim();
      ASSERT_EQ(D, 10 + (flags ? 2 : 0));
      ASSERT_EQ(b.obs_dim(), D + 2);
      ASSERT_EQ(task::TaskConstants::from(with).shaft_speed_row(), D);
      const float inv = 1.0f / static_cast<float>(b.model().n_max);
      std::vector<float> act(2 * n);
      int dropped = 0;
      for (int k = 0; k < 400; ++k) {
        for (int i = 0; i < 2 * n; ++i) act[i] = rng::random_action(3, i / 2, k, i % 2);
        a.step(act.data(), act.size());
        b.step(act.data(), act.size());
        for (int i = 0; i < n; ++i) {
          const float* oa = a.obs() + i * D;
          const float* ob = b.obs() + i * (D + 2);
          ASSERT_EQ(std::memcmp(oa, ob, D * sizeof(float)), 0) << "step " << k << " env " << i;
          ASSERT_EQ(ob[D], b.state().n_act[0][i] * inv) << "step " << k << " env " << i;
          ASSERT_EQ(ob[D + 1], b.state().n_act[1][i] * inv) << "step " << k << " env " << i;
          if (flags) dropped += ob[10] == 0.f;
        }
      }
      if (faults && flags) {
        EXPECT_GT(dropped, 0);
      } else {
        EXPECT_EQ(dropped, 0);
      }
    }
}
