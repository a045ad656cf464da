// The scripted line-of-sight reference controller.
#include "otter/eval/policy.hpp"

#include <algorithm>
#include <cmath>

#include "otter/model.hpp"
#include "util.hpp"

namespace otter::eval {

using namespace detail;

ScriptedPolicy::ScriptedPolicy(const TaskConfig& cfg)
    : tc_(task::TaskConstants::from(cfg)), obs_dim_(tc_.obs_dim()) {
  const OtterModel model = make_model();
  D11_ = model.D_diag(0);
  k_pos_ = model.p.k_pos;
  k_neg_ = model.p.k_neg;
  n_max_ = model.n_max;
  n_min_ = model.n_min;
}

void ScriptedPolicy::act(const float* obs, int n, float* actions, const std::uint64_t* /*keys*/) {
  constexpr double kLookahead = 1.5;              // LOS lookahead [m]
  constexpr double kApproach = 3.5;               // approach point up the final line [m]
  constexpr double kMargin = 0.8;                 // approach point inside the area by [m]
  constexpr double kUFar = 1.0, kUNear = 0.12;    // desired surge [m/s]
  constexpr double kRampHi = 4.5, kRampLo = 2.5;  // ramp of the desired speed over e_d [m]
  constexpr double kNear = 3.5;                   // [m] inside: heading kept within kMaxOff of psi_d
  const double kMaxOff = rad(40.0);
  constexpr double kKpPsi = 1.2, kKdPsi = 0.8;    // yaw feedback [1/rad], [s/rad]
  constexpr double kKu = 5.0;                     // surge feedback [1/(m/s)]
  const double psi_d = tc_.psi_d;
  const double hd_n = std::cos(psi_d), hd_e = std::sin(psi_d);
  for (int k = 0; k < n; ++k) {
    const task::Measured m = task::decode_observation(tc_, obs + static_cast<std::size_t>(k) * obs_dim_);
    const double px = m.x_t, py = m.y_t, e_psi = m.e_psi, u = m.u, r = m.r, e_d = m.e_d;
    const double psi = psi_d - e_psi;
    double cn = 0, ce = 0;  // measured current (NED) [m/s]; 0 unless observed (x2)
    if (tc_.measured_current) {
      cn = m.V_c * std::cos(m.beta_c);
      ce = m.V_c * std::sin(m.beta_c);
    }
    // Final approach: heading psi_d at surge kUNear over ground; the current's cross component
    // is then uncontrolled, so the ground track into the dock is g = c + (kUNear - c.h_d) h_d.
    const double c_along = cn * hd_n + ce * hd_e;
    const double gn = cn + (kUNear - c_along) * hd_n, ge = ce + (kUNear - c_along) * hd_e;
    const double g = std::hypot(gn, ge);
    const double chi_p = g > 0.05 ? std::atan2(ge, gn) : psi_d;
    // Two legs: to the approach point P, kApproach m up the line through the dock along chi_p
    // (pulled in to stay kMargin inside the area), then LOS along that line into the dock.
    const double tn = std::cos(chi_p), te = std::sin(chi_p);
    double D = kApproach;
    for (int it = 0; it < 40; ++it) {
      const double Px = tc_.x_d - D * tn, Py = tc_.y_d - D * te;
      if (Px >= tc_.x_min + kMargin && Px <= tc_.x_max - kMargin && Py >= tc_.y_min + kMargin &&
          Py <= tc_.y_max - kMargin)
        break;
      D *= 0.93;
    }
    const double Px = tc_.x_d - D * tn, Py = tc_.y_d - D * te;
    const double s_along = px * tn + py * te;               // 0 at the dock, -D at P
    const double e = -px * te + py * tn;                     // cross-track error
    const bool on_line = s_along >= -D - 0.5 && std::abs(e) < 1.0;
    double chi_d, U_g;
    const double g_near = std::max(g, kUNear);
    if (on_line) {
      chi_d = chi_p - std::atan(e / kLookahead);
      const double ramp = std::clamp((e_d - kRampLo) / (kRampHi - kRampLo), 0.0, 1.0);
      U_g = g_near + (kUFar - g_near) * ramp;
    } else {
      const double dxp = Px - (px + tc_.x_d), dyp = Py - (py + tc_.y_d);
      const double dist = std::hypot(dxp, dyp);
      chi_d = std::atan2(dyp, dxp);
      U_g = std::clamp(0.45 * dist, std::max(g_near, 0.3), kUFar);
    }
    // Water-relative velocity that gives U_g along chi_d; head along it (or astern of it).
    const double wn = U_g * std::cos(chi_d) - cn, we = U_g * std::sin(chi_d) - ce;
    double psi_cmd = std::atan2(we, wn);
    if (std::abs(task::ssa(psi_cmd - chi_d)) > kPi / 2) psi_cmd += kPi;  // reverse through the water
    if (on_line && e_d < kNear) psi_cmd = psi_d + std::clamp(task::ssa(psi_cmd - psi_d), -kMaxOff, kMaxOff);
    const double e_h = task::ssa(psi_cmd - psi);
    const double hn = std::cos(psi), he = std::sin(psi);
    const double U_w = wn * hn + we * he;              // water speed along the bow
    const double u_ref = U_w + cn * hn + ce * he;      // the surge over ground that gives
    const double thrust = D11_ * U_w / 2.0;            // per propeller [N]
    const double n_ff = thrust >= 0 ? std::sqrt(thrust / k_pos_) : -std::sqrt(-thrust / k_neg_);
    double a_c = (n_ff >= 0 ? n_ff / n_max_ : -n_ff / n_min_) + kKu * (u_ref - u);
    a_c *= std::max(0.0, std::cos(e_h));  // turn first when far off heading
    const double a_d = kKpPsi * e_h - kKdPsi * r;
    actions[2 * k] = static_cast<float>(std::clamp(a_c + a_d, -1.0, 1.0));
    actions[2 * k + 1] = static_cast<float>(std::clamp(a_c - a_d, -1.0, 1.0));
  }
}

}  // namespace otter::eval
