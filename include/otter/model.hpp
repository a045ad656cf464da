// The read-only Otter USV model: every parameter of the reference (docs/otter-model.md §2) and the
// constants derived from them once (§3). Physics state lives elsewhere (batch_state.hpp); free
// functions in dynamics.hpp take both.
//
// Units: SI throughout (m, kg, s, rad, N, N·m). 6-vectors are ordered [x/u, y/v, z/w, phi/p,
// theta/q, psi/r]; 6x6 matrices are about the body origin CO unless said otherwise.
#pragma once

#include <Eigen/Dense>
#include <array>

namespace otter {

using Vec3 = Eigen::Vector3d;
using Mat3 = Eigen::Matrix3d;
using Vec6 = Eigen::Matrix<double, 6, 1>;
using Mat6 = Eigen::Matrix<double, 6, 6>;

// Parameters exactly as coded in Fossen's otter.py (model spec §2).
struct OtterParams {
  double g = 9.81;           // gravity [m/s^2]
  double rho = 1025.0;       // water density [kg/m^3]
  double rho_cf = 1026.0;    // density used inside the cross-flow routine (§2, §4.7)
  double L = 2.0;            // length [m]
  double B = 1.08;           // beam [m] (only for R44)
  double m = 55.0;           // hull mass [kg]
  double mp = 25.0;          // payload mass [kg]
  Vec3 rp{0.05, 0.0, -0.35};     // payload position w.r.t. CO [m]
  Vec3 rg_hull{0.2, 0.0, -0.2};  // hull CG w.r.t. CO [m]
  double R44_factor = 0.4;   // R44 = 0.4 B
  double R55_factor = 0.25;  // R55 = 0.25 L
  double R66_factor = 0.25;  // R66 = 0.25 L
  double T_sway = 1.0;       // sway time constant [s] (sets Y_v)
  double T_yaw = 1.0;        // yaw time constant [s] (sets N_r)
  double Umax = 6.0 * 0.5144;  // top speed [m/s] (sets X_u)
  double B_pont = 0.25;      // beam of one pontoon [m]
  double y_pont = 0.395;     // centreline to pontoon waterline centroid [m]
  double Cw_pont = 0.75;     // waterline-area coefficient of a pontoon
  double Cb_pont = 0.4;      // block coefficient of a pontoon
  double LCF = -0.2;         // x of the centre of flotation [m]
  double zeta3 = 0.3, zeta4 = 0.2, zeta5 = 0.4;  // relative damping heave, roll, pitch
  double k_pos = 0.02216 / 2.0;  // thrust coefficient n > 0 [N/(rad/s)^2]
  double k_neg = 0.01289 / 2.0;  // thrust coefficient n <= 0 [N/(rad/s)^2]
  double l1 = -0.395, l2 = 0.395;  // lateral lever arms of left/right propellers [m]
  double T_n = 0.1;          // propeller time constant [s] (§4.10)
  double yaw_nl = 10.0;      // nonlinear yaw damping factor: N = -D66 (1 + yaw_nl |r|) r
  int cf_strips = 21;        // cross-flow evaluation points, dx = L / (cf_strips - 1)
  double bollard_pull_kgf = 24.4;     // sets X_u and n_max
  double reverse_pull_kgf = 13.6;     // sets n_min
};

// Derived constants (§3), computed once by make_model(). Read-only afterwards.
struct OtterModel {
  OtterParams p;

  double m_tot = 0;      // total mass [kg]
  Vec3 rg;               // total CG w.r.t. CO [m]
  double nabla = 0;      // displaced volume [m^3]
  double T = 0;          // draft [m]
  Mat3 Ig;               // inertia as coded (§3) [kg m^2]
  Mat6 M_RB, M_A, M, Minv;
  Vec6 added_mass;       // diagonal of M_A
  // Hydrostatics.
  double Aw = 0, I_T = 0, I_L = 0, KB = 0, BM_T = 0, BM_L = 0, KG = 0, GM_T = 0, GM_L = 0;
  double G33 = 0, G44 = 0, G55 = 0;   // at the centre of flotation
  Mat6 G;                // restoring matrix at the CO
  double w3 = 0, w4 = 0, w5 = 0;      // natural frequencies [rad/s]
  // Damping.
  double X_u = 0, Y_v = 0, Z_w = 0, K_p = 0, M_q = 0, N_r = 0;
  Vec6 D_diag;           // D = diag(-X_u, ..., -N_r)
  // Propellers.
  double n_max = 0, n_min = 0;  // rad/s
  // Cross-flow drag.
  double Cd_2D = 0;      // Hoerner coefficient at B_pont / (2 T)
  double cf_const = 0;   // 0.5 rho_cf T Cd_2D dx, per strip
  std::array<double, 64> cf_x{};  // strip positions x_i, built by repeated addition as the reference
  int cf_n = 0;
};

// Builds every derived constant of §3 from the parameters. Throws std::invalid_argument when a
// parameter makes the model meaningless (non-positive mass, length, time constant, ...).
OtterModel make_model(const OtterParams& params = OtterParams{});

// One draw of model uncertainty ([randomize], docs/docking-task.md §12), as factors on and offsets
// to the nominal parameters. The defaults are the nominal model.
struct ModelFactors {
  double payload_mass = 1.0;    // m_p = payload_mass * p.mp
  double payload_dx = 0.0;      // r_p = p.rp + [payload_dx, payload_dy, 0] [m]
  double payload_dy = 0.0;
  double damping = 1.0;         // D (all six linear terms, and so the nonlinear yaw term) times this
  double thrust_left = 1.0;     // k_pos, k_neg of the left (port) propeller times this
  double thrust_right = 1.0;    // ... of the right (starboard) propeller
};

// The model of p with f's payload (every derived constant of §3 recomputed for it: mass, CG,
// inertia, M, M^-1, draft, restoring, natural frequencies, damping, cross-flow) and its linear
// damping D_diag (with X_u, ..., N_r) times f.damping. The propeller limits n_max, n_min stay those
// of p (they are shaft-speed limits); the per-propeller thrust factors are not part of an
// OtterModel, which has one k_pos and k_neg: the kernel takes them per vessel (ModelLanes).
// Nominal factors give make_model(p) bit for bit.
OtterModel perturbed_model(const OtterParams& p, const ModelFactors& f);

// The 2-D Hoerner cross-flow drag coefficient for a section with beam B and draft T (§3):
// linear interpolation in the reference's 20-point table of (B / 2T, C_D), clamped at both ends.
double hoerner(double B, double T);

// Skew-symmetric matrix S(a) with S(a) b = a x b.
Mat3 skew(const Vec3& a);
// System transformation H(r) = [[I, S(r)^T], [0, I]].
Mat6 transform_H(const Vec3& r);

}  // namespace otter
