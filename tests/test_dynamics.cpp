// Physics tests of the batched kernel (src/dynamics.cpp) against the spec (docs/otter-model.md):
// closed form vs the dense matrix form, hydrostatic equilibrium, exact symmetry, bitwise
// reproducibility over threads and batch positions, NaN isolation, propeller lag and clamps,
// float vs double.
#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <cstdint>
#include <cstdio>
#include <cstring>
#include <limits>
#include <type_traits>
#include <vector>

#include "otter/batch_state.hpp"
#include "otter/dynamics.hpp"
#include "otter/model.hpp"
#include "otter/rng.hpp"

namespace {

using otter::BatchState;
using otter::PropellerModel;
using otter::StepOptions;
using otter::VesselState;

constexpr double kPi = 3.14159265358979323846;

const otter::OtterModel& model() {
  static const otter::OtterModel m = otter::make_model();
  return m;
}

// Counter-based uniform numbers in [lo, hi): the same for (seed, a, b) wherever a vessel sits.
using otter::rng::splitmix64;
double urand(std::uint64_t seed, std::uint64_t a, std::uint64_t b, double lo, double hi) {
  const std::uint64_t h = splitmix64(splitmix64(splitmix64(seed) ^ a) ^ (b * 0x632BE59BD9B4E019ull));
  return lo + (hi - lo) * (static_cast<double>(h >> 11) * 0x1.0p-53);
}

// A random but physically sensible state for vessel id (depends only on seed and id).
VesselState random_vessel(std::uint64_t seed, std::uint64_t id) {
  VesselState s;
  const double lo_eta[6] = {-10, -10, -0.1, -0.2, -0.2, -7}, hi_eta[6] = {10, 10, 0.15, 0.2, 0.2, 7};
  const double lo_nu[6] = {-1.5, -0.5, -0.3, -0.5, -0.5, -0.5}, hi_nu[6] = {2.5, 0.5, 0.3, 0.5, 0.5, 0.5};
  for (int k = 0; k < 6; ++k) {
    s.eta[k] = urand(seed, id, 100 + k, lo_eta[k], hi_eta[k]);
    s.nu[k] = urand(seed, id, 200 + k, lo_nu[k], hi_nu[k]);
  }
  s.n_act[0] = urand(seed, id, 300, -115, 115);
  s.n_act[1] = urand(seed, id, 301, -115, 115);
  return s;
}

// Command of vessel id in step `step` (slightly beyond the limits at times, to exercise clamps).
double random_cmd(std::uint64_t seed, std::uint64_t id, int step, int side) {
  return urand(seed, id, 1000000 + 2 * static_cast<std::uint64_t>(step) + side, -112, 112);
}

template <class T>
void set_random_vessel(BatchState<T>& st, int i, std::uint64_t seed, std::uint64_t id) {
  st.set_vessel(i, random_vessel(seed, id));
  st.set_current(i, urand(seed, id, 400, 0.0, 0.5), urand(seed, id, 401, 0.0, 2 * kPi));
}

template <class T>
void set_random_cmds(BatchState<T>& st, int i, std::uint64_t seed, std::uint64_t id, int step) {
  st.n_cmd[0][i] = static_cast<T>(random_cmd(seed, id, step, 0));
  st.n_cmd[1][i] = static_cast<T>(random_cmd(seed, id, step, 1));
}

// Every state array of vessel ia in a equals vessel ib in b, bit for bit.
template <class T>
::testing::AssertionResult same_bits(const BatchState<T>& a, int ia, const BatchState<T>& b, int ib) {
  auto eq = [](T x, T y) { return std::memcmp(&x, &y, sizeof(T)) == 0; };
  static const char* names[14] = {"x", "y", "z", "phi", "theta", "psi", "u", "v", "w", "p", "q", "r",
                                  "n_act_left", "n_act_right"};
  for (int k = 0; k < 14; ++k) {
    const T x = k < 6 ? a.eta[k][ia] : k < 12 ? a.nu[k - 6][ia] : a.n_act[k - 12][ia];
    const T y = k < 6 ? b.eta[k][ib] : k < 12 ? b.nu[k - 6][ib] : b.n_act[k - 12][ib];
    if (!eq(x, y)) {
      char buf[200];
      std::snprintf(buf, sizeof buf, "%s differs: %.17g (vessel %d) vs %.17g (vessel %d)", names[k],
                    static_cast<double>(x), ia, static_cast<double>(y), ib);
      return ::testing::AssertionFailure() << buf;
    }
  }
  if (a.nonfinite[ia] != b.nonfinite[ib]) return ::testing::AssertionFailure() << "nonfinite flag differs";
  return ::testing::AssertionSuccess();
}

template <class T>
class DynamicsT : public ::testing::Test {};
using Precisions = ::testing::Types<float, double>;
TYPED_TEST_SUITE(DynamicsT, Precisions);

// ---- constants ---------------------------------------------------------------------------------

TEST(Dynamics, KernelConstantsAreTheModelsCast) {
  const auto& md = model();
  const auto k = otter::make_kernel_constants<double>(md);
  EXPECT_EQ(k.m_tot, md.m_tot);
  for (int i = 0; i < 3; ++i) {
    EXPECT_EQ(k.rg[i], md.rg(i));
    EXPECT_EQ(k.rp[i], md.p.rp(i));
    for (int j = 0; j < 3; ++j) EXPECT_EQ(k.Ig[i][j], md.Ig(i, j));
  }
  for (int i = 0; i < 6; ++i) {
    EXPECT_EQ(k.A[i], md.M_A(i, i));
    EXPECT_EQ(k.D[i], md.D_diag(i));
  }
  const int lon[3] = {0, 2, 4}, lat[3] = {1, 3, 5};
  for (int i = 0; i < 3; ++i)
    for (int j = 0; j < 3; ++j) {
      EXPECT_EQ(k.Minv_lon[i][j], md.Minv(lon[i], lon[j]));
      EXPECT_EQ(k.Minv_lat[i][j], md.Minv(lat[i], lat[j]));
      // The blocks are the whole of M^-1: the cross terms vanish.
      EXPECT_LE(std::abs(md.Minv(lon[i], lat[j])), 1e-15);
      EXPECT_LE(std::abs(md.Minv(lat[i], lon[j])), 1e-15);
    }
  EXPECT_EQ(k.G22, md.G(2, 2));
  EXPECT_EQ(k.G24, md.G(2, 4));
  EXPECT_EQ(k.G33, md.G(3, 3));
  EXPECT_EQ(k.G42, md.G(4, 2));
  EXPECT_EQ(k.G44, md.G(4, 4));
  EXPECT_EQ(k.yaw_nl_D66, 10.0 * md.D_diag(5));
  EXPECT_EQ(k.mp_g, 25.0 * 9.81);
  EXPECT_EQ(k.k_pos, 0.01108);
  EXPECT_EQ(k.k_neg, 0.006445);
  EXPECT_EQ(k.l1, -0.395);
  EXPECT_EQ(k.l2, 0.395);
  EXPECT_EQ(k.n_max, md.n_max);
  EXPECT_EQ(k.n_min, md.n_min);
  EXPECT_DOUBLE_EQ(k.inv_T_n, 10.0);
  EXPECT_EQ(k.cf_const, md.cf_const);
  ASSERT_EQ(k.cf_n, 21);
  for (int i = 0; i < 21; ++i) EXPECT_EQ(k.cf_x[i], md.cf_x[i]);

  const auto kf = otter::make_kernel_constants<float>(md);
  EXPECT_EQ(kf.m_tot, static_cast<float>(md.m_tot));
  EXPECT_EQ(kf.Minv_lat[2][2], static_cast<float>(md.Minv(5, 5)));
  EXPECT_EQ(kf.n_max, static_cast<float>(md.n_max));
  EXPECT_EQ(kf.cf_const, static_cast<float>(md.cf_const));
}

// ---- closed form vs dense matrix form ----------------------------------------------------------

// nu_dot of the kernel, recovered from one semi-implicit step (nu_new = nu + h nu_dot(old state)),
// against derivatives_reference at random states, commands and currents, including propeller
// states and commands beyond the limits.
TEST(Dynamics, ClosedFormMatchesDenseReference) {
  const auto& md = model();
  const auto kc = otter::make_kernel_constants<double>(md);
  const int n = 1000;
  const double h = 1.0 / 64.0;  // a power of 2: (nu_new - nu) / h loses nothing to the division
  for (PropellerModel prop : {PropellerModel::lag, PropellerModel::instant}) {
    BatchState<double> st(n);
    std::vector<VesselState> s0(n);
    std::vector<double> Vc(n), beta(n);
    for (int i = 0; i < n; ++i) {
      s0[i] = random_vessel(7, i);
      s0[i].n_act[0] = urand(7, i, 500, -150, 150);
      s0[i].n_act[1] = urand(7, i, 501, -150, 150);
      Vc[i] = urand(7, i, 502, 0.0, 0.6);
      beta[i] = urand(7, i, 503, -kPi, 3 * kPi);
      st.set_vessel(i, s0[i]);
      st.set_current(i, Vc[i], beta[i]);
      st.n_cmd[0][i] = urand(7, i, 504, -150, 150);
      st.n_cmd[1][i] = urand(7, i, 505, -150, 150);
    }
    StepOptions opts{h, 1, prop};
    ASSERT_EQ(otter::step(kc, st, opts, 1), 0);
    double worst = 0.0;
    for (int i = 0; i < n; ++i) {
      const double cmd[2] = {st.n_cmd[0][i], st.n_cmd[1][i]};
      const otter::Derivatives d = otter::derivatives_reference(md, s0[i], cmd, Vc[i], beta[i], prop);
      for (int k = 0; k < 6; ++k) {
        const double kernel = (st.nu[k][i] - s0[i].nu[k]) / h;
        const double ref = d.nu_dot(k);
        const double err = std::abs(kernel - ref) / (1.0 + std::abs(ref));
        worst = std::max(worst, err);
        ASSERT_LE(err, 1e-10) << "vessel " << i << " nu_dot[" << k << "]: kernel " << kernel << " dense " << ref;
      }
      for (int j = 0; j < 2; ++j) {
        if (prop == PropellerModel::lag) {
          const double ns = std::min(std::max(s0[i].n_act[j], md.n_min), md.n_max);
          const double kernel = (st.n_act[j][i] - ns) / h;
          ASSERT_LE(std::abs(kernel - d.n_dot[j]), 1e-10 * (1.0 + std::abs(d.n_dot[j])))
              << "vessel " << i << " n_dot[" << j << "]";
        } else {
          // Instant model: the propeller state holds the command applied in the step.
          ASSERT_EQ(st.n_act[j][i], cmd[j]) << "vessel " << i;
        }
      }
    }
    std::printf("[ info ] closed form vs dense (%s): max |diff|/(1+|nu_dot|) = %.3g\n",
                prop == PropellerModel::lag ? "lag" : "instant", worst);
  }
}

// ---- hydrostatic equilibrium -------------------------------------------------------------------

// g_0 of §4.4 written out independently: f_p = mp g [-s(th), c(th) s(phi), c(th) c(phi)], m_p = rp x f_p.
void payload_force(double phi, double theta, double out[6]) {
  const double W = 25.0 * 9.81;
  const double f[3] = {-W * std::sin(theta), W * std::cos(theta) * std::sin(phi), W * std::cos(theta) * std::cos(phi)};
  const double rp[3] = {0.05, 0.0, -0.35};
  out[0] = f[0];
  out[1] = f[1];
  out[2] = f[2];
  out[3] = rp[1] * f[2] - rp[2] * f[1];
  out[4] = rp[2] * f[0] - rp[0] * f[2];
  out[5] = rp[0] * f[1] - rp[1] * f[0];
}

TEST(Dynamics, HydrostaticEquilibrium) {
  const auto& md = model();
  const otter::Equilibrium e = otter::hydrostatic_equilibrium(md);
  // Residual of rows z, phi, theta of G eta - g_0(eta), with the spec's G (§3) and g_0 above.
  double g0[6];
  payload_force(e.phi, e.theta, g0);
  const double G22 = 7541.4375, G24 = 1508.2875, G33 = 967.2661922692, G44 = 2743.3704878049;
  const double rz = G22 * e.z + G24 * e.theta - g0[2];
  const double rphi = G33 * e.phi - g0[3];
  const double rth = G24 * e.z + G44 * e.theta - g0[4];
  std::printf("[ info ] equilibrium z = %.12f phi = %.3g theta = %.12f; residual %.3g %.3g %.3g\n", e.z, e.phi,
              e.theta, rz, rphi, rth);
  // G44 is printed to 1e-10, so the spec matrix itself contributes ~1e-10 * 0.026 N m.
  EXPECT_LE(std::abs(rz), 1e-8);
  EXPECT_LE(std::abs(rphi), 1e-8);
  EXPECT_LE(std::abs(rth), 1e-8);
  // Symmetric craft: no heel.
  EXPECT_LE(std::abs(e.phi), 1e-12);
  // Near the linear solution of §7 (z = 0.037542, theta = -0.025110); the attitude-dependent
  // payload moment lowers the pitch stiffness, so slightly deeper and more bow-down.
  EXPECT_NEAR(e.z, 0.037542, 5e-4);
  EXPECT_NEAR(e.theta, -0.025110, 1.5e-3);
  EXPECT_GT(e.z, 0.037542);
  EXPECT_LT(e.theta, -0.025110);
  // Independent value (Newton on the two equations above, computed offline to 1e-15).
  EXPECT_NEAR(e.z, 0.03771260856775808, 1e-10);
  EXPECT_NEAR(e.theta, -0.026016442603738223, 1e-10);

  // Started there at rest with zero thrust, the restoring balance leaves only the unbalanced body-x
  // payload force -sin(theta) mp g (§7): sum = [F, 0, 0, 0, 0, 0] and nu_dot = M^-1 sum, so the
  // craft accelerates forward (and, through the (u, w, q) block of M^-1, in heave and pitch).
  const auto kc = otter::make_kernel_constants<double>(md);
  BatchState<double> st(1);
  VesselState s;
  s.eta[2] = e.z;
  s.eta[3] = e.phi;
  s.eta[4] = e.theta;
  st.set_vessel(0, s);
  const double h = 1.0 / 64.0;
  ASSERT_EQ(otter::step(kc, st, StepOptions{h, 1, PropellerModel::lag}, 1), 0);
  const double F = -std::sin(e.theta) * 25.0 * 9.81;
  EXPECT_NEAR(F, 6.38, 0.01);
  for (int k = 0; k < 6; ++k) EXPECT_NEAR(st.nu[k][0] / h, md.Minv(k, 0) * F, 1e-10) << k;
  EXPECT_GT(st.nu[0][0], 0.0);
}

// ---- exact symmetry ----------------------------------------------------------------------------

// Equal propeller speeds, no current, starting on the x axis heading north: every lateral term is
// exactly zero (§7), so y, v, r, psi, phi, p stay exactly 0 for the whole run.
TYPED_TEST(DynamicsT, SymmetricThrustStaysExactlyStraight) {
  using T = TypeParam;
  const auto kc = otter::make_kernel_constants<T>(model());
  const double cmds[] = {60.0, 100.0, -70.0, 130.0};
  for (PropellerModel prop : {PropellerModel::lag, PropellerModel::instant}) {
    for (double c : cmds) {
      for (double psi0 : {0.0, kPi}) {
        BatchState<T> st(1);
        VesselState s;
        s.eta[0] = 3.0;
        s.eta[5] = psi0;
        s.nu[0] = 0.5;
        st.set_vessel(0, s);
        st.n_cmd[0][0] = st.n_cmd[1][0] = static_cast<T>(c);
        const T psi_start = st.eta[5][0];
        for (int k = 0; k < 3000; ++k) {
          ASSERT_EQ(otter::step(kc, st, StepOptions{0.02, 1, prop}, 1), 0);
          const char* what = nullptr;
          if (st.nu[1][0] != T(0)) what = "v";
          if (st.nu[5][0] != T(0)) what = "r";
          if (st.nu[3][0] != T(0)) what = "p";
          if (st.eta[3][0] != T(0)) what = "phi";
          if (st.eta[5][0] != psi_start) what = "psi";
          // Heading north exactly, y stays 0. (sin(pi) != 0 in floating point, so not for psi0 = pi.)
          if (psi0 == 0.0 && st.eta[1][0] != T(0)) what = "y";
          ASSERT_EQ(what, nullptr) << what << " became non-zero in step " << k << " (cmd " << c << ", psi0 " << psi0
                                   << ", " << (prop == PropellerModel::lag ? "lag" : "instant")
                                   << "): v=" << st.nu[1][0] << " r=" << st.nu[5][0] << " p=" << st.nu[3][0]
                                   << " phi=" << st.eta[3][0] << " y=" << st.eta[1][0]
                                   << " psi-psi0=" << (st.eta[5][0] - psi_start);
        }
        // Not vacuous: it is really running.
        if (c > 0) EXPECT_GT(st.nu[0][0], T(1.0)) << c;
        else EXPECT_LT(st.nu[0][0], T(-0.5)) << c;
      }
    }
  }
}

// ---- bitwise reproducibility -------------------------------------------------------------------

TYPED_TEST(DynamicsT, BitwiseIdenticalForAnyThreadCount) {
  using T = TypeParam;
  const auto kc = otter::make_kernel_constants<T>(model());
  const int n = 1003;  // not a whole number of blocks
  for (PropellerModel prop : {PropellerModel::lag, PropellerModel::instant}) {
    std::vector<BatchState<T>> runs;
    for (int threads : {1, 2, 7}) {
      BatchState<T> st(n);
      for (int i = 0; i < n; ++i) set_random_vessel(st, i, 11, i);
      for (int k = 0; k < 300; ++k) {
        for (int i = 0; i < n; ++i) set_random_cmds(st, i, 11, i, k);
        ASSERT_EQ(otter::step(kc, st, StepOptions{0.05, 1, prop}, threads), 0) << "step " << k;
      }
      runs.push_back(std::move(st));
    }
    for (std::size_t r = 1; r < runs.size(); ++r)
      for (int i = 0; i < n; ++i) ASSERT_TRUE(same_bits(runs[0], i, runs[r], i)) << "run " << r << " vessel " << i;
  }
}

TYPED_TEST(DynamicsT, VesselAloneEqualsSameVesselInBigBatch) {
  using T = TypeParam;
  const auto kc = otter::make_kernel_constants<T>(model());
  const int n = 4096, id = 1234;
  BatchState<T> big(n), alone(1);
  for (int i = 0; i < n; ++i) set_random_vessel(big, i, 23, i);
  set_random_vessel(alone, 0, 23, id);
  for (int k = 0; k < 300; ++k) {
    for (int i = 0; i < n; ++i) set_random_cmds(big, i, 23, i, k);
    set_random_cmds(alone, 0, 23, id, k);
    ASSERT_EQ(otter::step(kc, big, StepOptions{0.05, 1, PropellerModel::lag}, 0), 0);
    ASSERT_EQ(otter::step(kc, alone, StepOptions{0.05, 1, PropellerModel::lag}, 1), 0);
    ASSERT_TRUE(same_bits(big, id, alone, 0)) << "step " << k;
  }
}

// Substeps are steps of h / substeps with the same command.
TYPED_TEST(DynamicsT, SubstepsEqualShorterSteps) {
  using T = TypeParam;
  const auto kc = otter::make_kernel_constants<T>(model());
  const int n = 40;
  BatchState<T> a(n), b(n);
  for (int i = 0; i < n; ++i) {
    set_random_vessel(a, i, 5, i);
    set_random_vessel(b, i, 5, i);
  }
  for (int k = 0; k < 50; ++k) {
    for (int i = 0; i < n; ++i) {
      set_random_cmds(a, i, 5, i, k);
      set_random_cmds(b, i, 5, i, k);
    }
    ASSERT_EQ(otter::step(kc, a, StepOptions{0.05, 4, PropellerModel::lag}, 1), 0);
    for (int s = 0; s < 4; ++s) ASSERT_EQ(otter::step(kc, b, StepOptions{0.0125, 1, PropellerModel::lag}, 1), 0);
  }
  for (int i = 0; i < n; ++i) ASSERT_TRUE(same_bits(a, i, b, i)) << "vessel " << i;
}

TEST(Dynamics, RejectsBadStep) {
  const auto kc = otter::make_kernel_constants<double>(model());
  BatchState<double> st(3);
  EXPECT_THROW(otter::step(kc, st, StepOptions{0.0, 1, PropellerModel::lag}), std::invalid_argument);
  EXPECT_THROW(otter::step(kc, st, StepOptions{-0.02, 1, PropellerModel::lag}), std::invalid_argument);
  EXPECT_THROW(otter::step(kc, st, StepOptions{std::nan(""), 1, PropellerModel::lag}), std::invalid_argument);
}

// ---- non-finite isolation ----------------------------------------------------------------------

TYPED_TEST(DynamicsT, NonFiniteVesselIsFlaggedAndIsolated) {
  using T = TypeParam;
  const auto kc = otter::make_kernel_constants<T>(model());
  const int n = 64;
  const T nan = std::numeric_limits<T>::quiet_NaN(), inf = std::numeric_limits<T>::infinity();
  for (PropellerModel prop : {PropellerModel::lag, PropellerModel::instant}) {
    BatchState<T> clean(n), dirty(n);
    for (int i = 0; i < n; ++i) {
      set_random_vessel(clean, i, 31, i);
      set_random_vessel(dirty, i, 31, i);
    }
    // Vessels 5 and 6 share a block with clean ones; 20 and 41 are in other blocks.
    const int bad[4] = {5, 6, 20, 41};
    for (int k = 0; k < 20; ++k) {
      for (int i = 0; i < n; ++i) {
        set_random_cmds(clean, i, 31, i, k);
        set_random_cmds(dirty, i, 31, i, k);
      }
      if (k == 0) {
        dirty.n_cmd[0][5] = nan;  // NaN command
        dirty.nu[2][6] = nan;     // NaN state (w)
        dirty.eta[5][20] = inf;   // infinite heading
        dirty.n_cmd[1][41] = -inf;
      }
      const int nclean = otter::step(kc, clean, StepOptions{0.05, 1, prop}, 2);
      const int ndirty = otter::step(kc, dirty, StepOptions{0.05, 1, prop}, 2);
      ASSERT_EQ(nclean, 0);
      if (k == 0) {
        EXPECT_EQ(ndirty, 4) << (prop == PropellerModel::lag ? "lag" : "instant");
        for (int b : bad) EXPECT_EQ(dirty.nonfinite[b], 1) << "vessel " << b;
      }
      for (int i = 0; i < n; ++i) {
        if (i == bad[0] || i == bad[1] || i == bad[2] || i == bad[3]) continue;
        ASSERT_EQ(dirty.nonfinite[i], 0) << "vessel " << i << " step " << k;
        ASSERT_TRUE(same_bits(clean, i, dirty, i)) << "vessel " << i << " step " << k;
      }
    }
  }
}

// ---- propeller ---------------------------------------------------------------------------------

TEST(Dynamics, PropellerThrust) {
  const auto& md = model();
  EXPECT_NEAR(otter::propeller_thrust(md, md.n_max), 119.682, 1e-9);
  EXPECT_NEAR(otter::propeller_thrust(md, md.n_min), -66.708, 1e-9);
  EXPECT_EQ(otter::propeller_thrust(md, 1e3), otter::propeller_thrust(md, md.n_max));
  EXPECT_EQ(otter::propeller_thrust(md, -1e3), otter::propeller_thrust(md, md.n_min));
  EXPECT_EQ(otter::propeller_thrust(md, 0.0), 0.0);
  EXPECT_NEAR(otter::propeller_thrust(md, 50.0), 0.01108 * 2500.0, 1e-12);
  EXPECT_NEAR(otter::propeller_thrust(md, -50.0), -0.006445 * 2500.0, 1e-12);
}

// §4.10: n_act[k+1] = n_s + h (n_cmd - n_s) / T_n from the clamped state n_s; the command is not
// clamped, so the state can leave the limits, and thrust uses its clamp.
TYPED_TEST(DynamicsT, PropellerLagFromClampedState) {
  using T = TypeParam;
  const auto& md = model();
  const auto kc = otter::make_kernel_constants<T>(md);
  const double tol = std::is_same<T, double>::value ? 1e-12 : 2e-5;
  const double h = 0.02;
  const StepOptions lag{h, 1, PropellerModel::lag};

  // One step from outside the limits.
  {
    BatchState<T> st(4);
    const double n0[4][2] = {{150, -150}, {20, -20}, {md.n_max, md.n_min}, {-300, 300}};
    const double c[4][2] = {{50, 50}, {200, -200}, {0, 0}, {-10, 10}};
    for (int i = 0; i < 4; ++i) {
      VesselState s;
      s.n_act[0] = n0[i][0];
      s.n_act[1] = n0[i][1];
      st.set_vessel(i, s);
      st.n_cmd[0][i] = static_cast<T>(c[i][0]);
      st.n_cmd[1][i] = static_cast<T>(c[i][1]);
    }
    ASSERT_EQ(otter::step(kc, st, lag, 1), 0);
    for (int i = 0; i < 4; ++i)
      for (int j = 0; j < 2; ++j) {
        const double ns = std::min(std::max(n0[i][j], md.n_min), md.n_max);
        EXPECT_NEAR(st.n_act[j][i], ns + h * (c[i][j] - ns) / 0.1, tol * 100) << i << "," << j;
      }
  }
  // Inside the limits it is the exact first-order discrete law n_k = c + (n_0 - c) (1 - h/T_n)^k.
  {
    BatchState<T> st(1);
    VesselState s;
    s.n_act[0] = -30;
    s.n_act[1] = 10;
    st.set_vessel(0, s);
    st.n_cmd[0][0] = T(90);
    st.n_cmd[1][0] = T(-80);
    for (int k = 1; k <= 25; ++k) {
      ASSERT_EQ(otter::step(kc, st, lag, 1), 0);
      const double f = std::pow(1.0 - h / 0.1, k);
      EXPECT_NEAR(st.n_act[0][0], 90 + (-30 - 90) * f, tol * 100) << k;
      EXPECT_NEAR(st.n_act[1][0], -80 + (10 + 80) * f, tol * 100) << k;
    }
  }
  // A command beyond the limit drives the state beyond it, to the fixed point
  // n* = n_max + (h/T_n)(c - n_max) > n_max.
  {
    BatchState<T> st(1);
    st.set_vessel(0, VesselState{});
    st.n_cmd[0][0] = T(200);
    st.n_cmd[1][0] = T(-200);
    for (int k = 0; k < 60; ++k) ASSERT_EQ(otter::step(kc, st, lag, 1), 0);
    const double up = md.n_max + 0.2 * (200 - md.n_max), down = md.n_min + 0.2 * (-200 - md.n_min);
    EXPECT_GT(st.n_act[0][0], kc.n_max);
    EXPECT_LT(st.n_act[1][0], kc.n_min);
    EXPECT_NEAR(st.n_act[0][0], up, tol * 1000);
    EXPECT_NEAR(st.n_act[1][0], down, tol * 1000);
  }
  // Thrust uses the clamp: a state beyond the limit steps exactly like the state at the limit.
  {
    BatchState<T> st(2);
    VesselState a = random_vessel(3, 0);
    a.n_act[0] = 150;
    a.n_act[1] = -150;
    st.set_vessel(0, a);
    st.set_vessel(1, a);
    for (int i = 0; i < 2; ++i) {
      st.n_cmd[0][i] = T(40);
      st.n_cmd[1][i] = T(-40);
    }
    // Vessel 1 sits exactly at the kernel's own clamp bounds.
    st.n_act[0][1] = kc.n_max;
    st.n_act[1][1] = kc.n_min;
    ASSERT_EQ(otter::step(kc, st, lag, 1), 0);
    EXPECT_TRUE(same_bits(st, 0, st, 1));
  }
  // Instant model: thrust from the clamped command.
  {
    BatchState<T> st(2);
    const VesselState a = random_vessel(4, 0);
    st.set_vessel(0, a);
    st.set_vessel(1, a);
    st.n_cmd[0][0] = T(250);
    st.n_cmd[1][0] = T(-250);
    st.n_cmd[0][1] = kc.n_max;
    st.n_cmd[1][1] = kc.n_min;
    ASSERT_EQ(otter::step(kc, st, StepOptions{h, 1, PropellerModel::instant}, 1), 0);
    for (int k = 0; k < 6; ++k) {
      EXPECT_EQ(st.eta[k][0], st.eta[k][1]) << k;
      EXPECT_EQ(st.nu[k][0], st.nu[k][1]) << k;
    }
    EXPECT_EQ(st.n_act[0][0], T(250));  // holds the (unclamped) command
  }
}

// ---- float vs double ---------------------------------------------------------------------------

TEST(Dynamics, FloatTracksDouble) {
  const auto& md = model();
  const auto kd = otter::make_kernel_constants<double>(md);
  const auto kf = otter::make_kernel_constants<float>(md);
  const int n = 256, steps = 400;  // 20 s at h = 0.05
  BatchState<double> d(n);
  BatchState<float> f(n);
  for (int i = 0; i < n; ++i) {
    VesselState s = random_vessel(41, i);
    for (int k = 3; k < 6; ++k) s.nu[k] *= 0.2;
    // The double run starts from the float-rounded state and current, so only the stepping differs.
    f.set_vessel(i, s);
    d.set_vessel(i, f.vessel(i));
    f.set_current(i, urand(41, i, 400, 0.0, 0.5), urand(41, i, 401, 0.0, 2 * kPi));
    d.cur_n[i] = f.cur_n[i];
    d.cur_e[i] = f.cur_e[i];
  }
  // Commands change every 2 s and stay below 55 rad/s (u < 1 m/s, course-stable regime, §7).
  double err_pos = 0, err_ang = 0, err_vel = 0;
  for (int k = 0; k < steps; ++k) {
    for (int i = 0; i < n; ++i) {
      const float c0 = static_cast<float>(urand(41, i, 5000 + k / 40, -55, 55));
      const float c1 = static_cast<float>(urand(41, i, 9000 + k / 40, -55, 55));
      f.n_cmd[0][i] = c0;
      f.n_cmd[1][i] = c1;
      d.n_cmd[0][i] = c0;
      d.n_cmd[1][i] = c1;
    }
    ASSERT_EQ(otter::step(kd, d, StepOptions{0.05, 1, PropellerModel::lag}, 1), 0);
    ASSERT_EQ(otter::step(kf, f, StepOptions{0.05, 1, PropellerModel::lag}, 1), 0);
    for (int i = 0; i < n; ++i) {
      for (int j = 0; j < 3; ++j) {
        err_pos = std::max(err_pos, std::abs(double(f.eta[j][i]) - d.eta[j][i]));
        err_ang = std::max(err_ang, std::abs(double(f.eta[j + 3][i]) - d.eta[j + 3][i]));
      }
      for (int j = 0; j < 6; ++j) err_vel = std::max(err_vel, std::abs(double(f.nu[j][i]) - d.nu[j][i]));
    }
  }
  std::printf("[ info ] float vs double, %d vessels x 20 s: max |diff| pos %.3g m, angles %.3g rad, nu %.3g\n", n,
              err_pos, err_ang, err_vel);
  // Measured 2.1e-5 m, 8.5e-6 rad, 3.0e-6: about 10x margin.
  EXPECT_LE(err_pos, 2e-4);
  EXPECT_LE(err_ang, 1e-4);
  EXPECT_LE(err_vel, 3e-5);
}

}  // namespace
