// The docking task of docs/docking-task.md as pure functions of one vessel's (true or measured)
// state: errors, reward terms (§7), success and failure (§8), observation scaling (§5). No RNG,
// no episodes, no physics; the batched env calls these in its loops, and tests call them directly.
#pragma once

#include <cmath>

#include "otter/config.hpp"

namespace otter::task {

inline constexpr double kPi = 3.14159265358979323846;
inline double deg2rad(double d) { return d * (kPi / 180.0); }

// Smallest signed angle: ssa(a) = mod(a + pi, 2 pi) - pi, in [-pi, pi).
inline double ssa(double a) {
  double m = std::fmod(a + kPi, 2.0 * kPi);
  if (m < 0) m += 2.0 * kPi;
  return m - kPi;
}

// Task constants in the units used by the loops (radians), derived once from a TaskConfig.
struct TaskConstants {
  double h;                          // control period [s]
  int max_steps;                     // n_max
  double x_d, y_d, psi_d;            // dock [m], desired heading [rad]
  double x_min, x_max, y_min, y_max; // operating area [m]
  // reward
  double C_ed, C_edd, K, C_epsi, C_u, C_n, C_adot, s_ed, s_epsi, s_u, alpha, beta;
  double u_d_far, u_d_near, e_d_near, dock_bonus, fail_penalty;
  // success
  double dock_e_d_max, dock_x_min, dock_u_min, dock_u_max, dock_e_psi_max;
  // observation
  bool measured_current;
  double inv_pos, inv_u, inv_v, inv_r, inv_e_d, inv_Vc, beta_center, inv_beta;

  static TaskConstants from(const TaskConfig& c);
  int obs_dim() const { return measured_current ? 10 : 8; }
};

inline TaskConstants TaskConstants::from(const TaskConfig& c) {
  TaskConstants t{};
  t.h = c.sim.h;
  t.max_steps = c.sim.max_steps;
  t.x_d = c.world.x_d;
  t.y_d = c.world.y_d;
  t.psi_d = deg2rad(c.world.psi_d_deg);
  t.x_min = c.world.x_min;
  t.x_max = c.world.x_max;
  t.y_min = c.world.y_min;
  t.y_max = c.world.y_max;
  const RewardConfig& r = c.reward;
  t.C_ed = r.C_ed; t.C_edd = r.C_edd; t.K = r.K; t.C_epsi = r.C_epsi; t.C_u = r.C_u; t.C_n = r.C_n;
  t.C_adot = r.C_adot; t.s_ed = r.s_ed; t.s_epsi = r.s_epsi; t.s_u = r.s_u; t.alpha = r.alpha;
  t.beta = r.beta; t.u_d_far = r.u_d_far; t.u_d_near = r.u_d_near; t.e_d_near = r.e_d_near;
  t.dock_bonus = r.dock_bonus; t.fail_penalty = r.fail_penalty;
  t.dock_e_d_max = c.dock.e_d_max;
  t.dock_x_min = c.dock.x_min;
  t.dock_u_min = c.dock.u_min;
  t.dock_u_max = c.dock.u_max;
  t.dock_e_psi_max = deg2rad(c.dock.e_psi_max_deg);
  const ObsConfig& o = c.obs;
  t.measured_current = o.measured_current;
  t.inv_pos = 1.0 / o.pos_scale;
  t.inv_u = 1.0 / o.u_scale;
  t.inv_v = 1.0 / o.v_scale;
  t.inv_r = 1.0 / o.r_scale;
  t.inv_e_d = 1.0 / o.e_d_scale;
  t.inv_Vc = 1.0 / o.current_speed_scale;
  t.beta_center = deg2rad(o.current_dir_center_deg);
  t.inv_beta = 1.0 / deg2rad(o.current_dir_scale_deg);
  return t;
}

// Distance and heading errors of a pose: x~ = x - x_d, e_d = |(x~, y~)|, e_psi = ssa(psi_d - psi).
struct Errors {
  double x_t, y_t, e_d, e_psi;
};
inline Errors errors(const TaskConstants& t, double x, double y, double psi) {
  Errors e;
  e.x_t = x - t.x_d;
  e.y_t = y - t.y_d;
  e.e_d = std::sqrt(e.x_t * e.x_t + e.y_t * e.y_t);
  e.e_psi = ssa(t.psi_d - psi);
  return e;
}

// §8: all success conditions at once (inclusive boundaries).
inline bool docked(const TaskConstants& t, const Errors& e, double u) {
  return e.e_d <= t.dock_e_d_max && e.x_t >= t.dock_x_min && u >= t.dock_u_min && u <= t.dock_u_max &&
         std::abs(e.e_psi) <= t.dock_e_psi_max;
}

inline bool out_of_bounds(const TaskConstants& t, double x, double y) {
  return !(x >= t.x_min && x <= t.x_max && y >= t.y_min && y <= t.y_max);
}

// Reward terms of §7, each as it enters the sum: total = ed + ed_dot + epsi + u - n - adot + terminal.
struct Reward {
  double ed, ed_dot, epsi, u, n, adot, terminal;
  double total() const { return ed + ed_dot + epsi + u - n - adot + terminal; }
};

// e_d_prev: e_d of the previous step; step: the step number n after this step (1-based);
// da_sum: |da_left| + |da_right| of the normalised action since the last step.
inline Reward shaping(const TaskConstants& t, const Errors& e, double e_d_prev, double u, int step,
                      double da_sum) {
  Reward rw{};
  const double e_d_dot = (e.e_d - e_d_prev) / t.h;
  const bool approaching = e_d_dot < 0.0;
  rw.ed = (std::abs(e.e_psi) <= kPi / 2 && approaching)
              ? t.C_ed * std::exp(-e.e_d * e.e_d / (2.0 * t.s_ed * t.s_ed))
              : 0.0;
  rw.ed_dot = -(t.C_edd / 2.0) * (std::tanh(t.K * e_d_dot) + 1.0);
  rw.epsi = (e.e_d <= t.e_d_near && approaching)
                ? t.C_epsi * std::exp(-e.e_psi * e.e_psi / (2.0 * t.s_epsi * t.s_epsi))
                : 0.0;
  const double u_d = e.e_d >= t.e_d_near ? t.u_d_far : t.u_d_near;
  const double du = u - u_d;
  rw.u = (t.C_u + t.alpha) * std::exp(-du * du / (2.0 * t.s_u * t.s_u)) - t.alpha;
  rw.n = t.C_n * std::pow(static_cast<double>(step) / t.max_steps, t.beta);
  rw.adot = t.C_adot * da_sum / t.h;
  rw.terminal = 0.0;
  return rw;
}

// Observation x1 (8) or x2 (10) from measured quantities, scaled (§5). step: n.
template <class F>
inline void observation(const TaskConstants& t, double x_m, double y_m, double psi_m, double u_m,
                        double v_m, double r_m, double Vc_m, double beta_m, int step, F* out) {
  const Errors e = errors(t, x_m, y_m, psi_m);
  out[0] = static_cast<F>(e.x_t * t.inv_pos);
  out[1] = static_cast<F>(e.y_t * t.inv_pos);
  out[2] = static_cast<F>(e.e_psi / kPi);
  out[3] = static_cast<F>(u_m * t.inv_u);
  out[4] = static_cast<F>(v_m * t.inv_v);
  out[5] = static_cast<F>(r_m * t.inv_r);
  out[6] = static_cast<F>(e.e_d * t.inv_e_d);
  out[7] = static_cast<F>(2.0 * step / t.max_steps - 1.0);
  if (t.measured_current) {
    out[8] = static_cast<F>(Vc_m * t.inv_Vc);
    out[9] = static_cast<F>((beta_m - t.beta_center) * t.inv_beta);
  }
}

}  // namespace otter::task
