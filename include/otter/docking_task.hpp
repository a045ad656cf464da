// The docking task of docs/docking-task.md as pure functions of one vessel's (true or measured)
// state: errors, reward terms (§7), success and failure (§8), observation scaling (§5). No RNG,
// no episodes, no physics.
//
// Two forms. The double functions (errors, docked, out_of_bounds, shaping, observation) are the
// reference, written straight from the spec; tests call them directly, and the batched env uses
// errors/docked/out_of_bounds to decide success exactly whenever float rounding could matter.
// The float lane forms at the end (TaskConstantsF, ssa_f, shaping_f, ...) are what the batched env
// runs per vessel inside `#pragma omp simd` loops: branch-free, with the vectorisable math of
// simd_math.hpp.
#pragma once

#include <cmath>
#include <algorithm>
#include <cstdint>
#include <limits>
#include <string>
#include <vector>

#include "otter/config.hpp"
#include "otter/rng.hpp"
#include "otter/simd_math.hpp"

namespace otter {

// Initial conditions of one episode (§2, §3), drawn by draw_init() or given by the caller.
struct EpisodeInit {
  double x0 = 9.0, y0 = 0.0;   // [m]
  double psi0 = 3.14159265358979323846;  // [rad]
  double u0 = 1.0;             // [m/s]
  double V_c = 0.0;            // current speed [m/s]
  double beta_c = 0.0;         // direction the current flows towards [rad]
};

// How an episode ended (§8); DockingEnv reports it as EpisodeStats::outcome and outcome().
// collision: the hull hit the dock's body (only with dock.collision = "fail"; §8).
enum class Outcome : std::uint8_t { running = 0, docked = 1, out_of_bounds = 2, step_limit = 3, diverged = 4, collision = 5 };
inline constexpr Outcome kLastOutcome = Outcome::collision;
// "running", "docked", "out_of_bounds", "step_limit", "diverged", "collision"
const char* to_string(Outcome o);

}  // namespace otter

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
  double u_d_far, u_d_near, e_d_near, C_over, u_over, dock_bonus, fail_penalty;
  bool u_only_approaching;
  // r_epsi's target (reward.epsi_to_current): on/off, the largest cross current [m/s], the
  // largest target heading error [rad]
  bool epsi_to_current;
  double epsi_cross_max, epsi_target_max;
  // success
  double dock_e_d_max, dock_x_min, dock_u_min, dock_u_max, dock_e_psi_max;
  // the dock's body and the hull's footprint (§8): collision mode, body half width and depth
  // behind the face x = x_d [m], half length and half beam of the hull [m] (the Otter's L = 2 m,
  // B = 1.08 m, otter-model.md §2; DockingEnv sets them from its model)
  CollisionMode collision;
  bool berth_docks;  // dock.berth_docks: a berthing contact ends the episode as docked
  double body_half_width, body_depth, hull_half_L, hull_half_B;
  // observation
  bool measured_current, valid_flags;
  bool shaft_speeds;  // obs.shaft_speeds: n_act / n_max of both propellers appended
  double inv_pos, inv_u, inv_v, inv_r, inv_e_d, inv_Vc, beta_center, inv_beta;
  double pos_scale, u_scale, v_scale, r_scale, Vc_scale, beta_scale;  // [m], [m/s], [rad/s], [rad]
  // start draws (§2, §3): positions [m], psi0_span [rad], speeds [m/s]; the current's direction
  // range stays in degrees, as it is drawn, and beta_none [rad] is observed when there is none
  double x0_min, x0_max, y0_min, y0_max, psi0_span, u0_min, u0_max;
  bool psi0_by_side, current_enabled;
  double Vc_min, Vc_max, beta_min_deg, beta_max_deg, beta_none;

  static TaskConstants from(const TaskConfig& c);
  // x1 (8) or x2 (10), then 2 more with obs.valid_flags ([position valid, DVL valid]), then 2 more
  // with obs.shaft_speeds (n_act / n_max, left and right).
  int obs_dim() const { return (measured_current ? 10 : 8) + (valid_flags ? 2 : 0) + (shaft_speeds ? 2 : 0); }
  int valid_flag_row() const { return measured_current ? 10 : 8; }  // first validity flag
  int shaft_speed_row() const { return valid_flag_row() + (valid_flags ? 2 : 0); }  // first shaft speed
  // The observation's blocks in that order: "x1", then "current" (x2), "valid_flags", "shaft_speeds".
  std::vector<std::string> obs_blocks() const {
    std::vector<std::string> b{"x1"};
    if (measured_current) b.push_back("current");
    if (valid_flags) b.push_back("valid_flags");
    if (shaft_speeds) b.push_back("shaft_speeds");
    return b;
  }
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
  // Every shaping term is linear in its amplitude, so the time base of reward.time_base_s is
  // folded into the amplitudes (k = 1 exactly for the thesis's per-step shaping).
  const double k = r.time_base_s > 0 ? c.sim.h / r.time_base_s : 1.0;
  t.C_ed = k * r.C_ed; t.C_edd = k * r.C_edd; t.K = r.K; t.C_epsi = k * r.C_epsi; t.C_u = k * r.C_u;
  t.C_n = k * r.C_n; t.C_adot = k * r.C_adot; t.s_ed = r.s_ed; t.s_epsi = r.s_epsi; t.s_u = r.s_u;
  t.alpha = k * r.alpha;
  t.C_over = k * r.C_over;
  t.u_over = r.u_over;
  t.u_only_approaching = r.u_only_approaching;
  t.epsi_to_current = r.epsi_to_current;
  t.epsi_cross_max = r.epsi_cross_max;
  t.epsi_target_max = deg2rad(r.epsi_target_max_deg);
  t.beta = r.beta; t.u_d_far = r.u_d_far; t.u_d_near = r.u_d_near; t.e_d_near = r.e_d_near;
  t.dock_bonus = r.dock_bonus; t.fail_penalty = r.fail_penalty;
  t.dock_e_d_max = c.dock.e_d_max;
  t.dock_x_min = c.dock.x_min;
  t.dock_u_min = c.dock.u_min;
  t.dock_u_max = c.dock.u_max;
  t.dock_e_psi_max = deg2rad(c.dock.e_psi_max_deg);
  t.collision = c.dock.collision;
  t.berth_docks = c.dock.berth_docks;
  t.body_half_width = c.dock.body_half_width;
  t.body_depth = c.dock.body_depth;
  t.hull_half_L = 1.0;
  t.hull_half_B = 0.54;
  const ObsConfig& o = c.obs;
  t.measured_current = o.measured_current;
  t.shaft_speeds = o.shaft_speeds;
  t.valid_flags = o.valid_flags;
  t.inv_pos = 1.0 / o.pos_scale;
  t.inv_u = 1.0 / o.u_scale;
  t.inv_v = 1.0 / o.v_scale;
  t.inv_r = 1.0 / o.r_scale;
  t.inv_e_d = 1.0 / o.e_d_scale;
  t.inv_Vc = 1.0 / o.current_speed_scale;
  t.beta_center = deg2rad(o.current_dir_center_deg);
  t.inv_beta = 1.0 / deg2rad(o.current_dir_scale_deg);
  t.pos_scale = o.pos_scale;
  t.u_scale = o.u_scale;
  t.v_scale = o.v_scale;
  t.r_scale = o.r_scale;
  t.Vc_scale = o.current_speed_scale;
  t.beta_scale = deg2rad(o.current_dir_scale_deg);
  const InitConfig& in = c.init;
  t.x0_min = in.x0_min; t.x0_max = in.x0_max; t.y0_min = in.y0_min; t.y0_max = in.y0_max;
  t.psi0_span = deg2rad(in.psi0_span_deg);
  t.u0_min = in.u0_min; t.u0_max = in.u0_max;
  t.psi0_by_side = in.psi0_by_side;
  t.current_enabled = c.current.enabled;
  t.Vc_min = c.current.speed_min; t.Vc_max = c.current.speed_max;
  t.beta_min_deg = c.current.dir_min_deg; t.beta_max_deg = c.current.dir_max_deg;
  t.beta_none = deg2rad(o.current_dir_center_deg);
  return t;
}

// The range of the initial heading psi0 for a start at y0 (§2), in the unit of psi_d and span:
// eq. 6.3 (by_side: [psi_d - span, psi_d] if y0 < 0 else [psi_d, psi_d + span]), or the whole
// [psi_d - span, psi_d + span] whatever the side.
struct Range {
  double lo, hi;
};
inline Range psi0_range(double psi_d, double span, bool by_side, double y0) {
  if (!by_side) return {psi_d - span, psi_d + span};
  return y0 < 0 ? Range{psi_d - span, psi_d} : Range{psi_d, psi_d + span};
}

// The draws of one episode's start from its init stream `s` (§2, §3): uniform x0, y0, psi0 (range by
// psi0_range), u0 and, with a current, V_c and beta_c (drawn in degrees). Without a current, V_c = 0
// and beta_c is the centre of the observed direction range, so the observation reads 0 there.
enum InitDraw : std::uint64_t { kDrawX0 = 0, kDrawY0, kDrawPsi0, kDrawU0, kDrawVc, kDrawBeta };
inline EpisodeInit draw_init(const TaskConstants& t, const rng::Stream& s) {
  EpisodeInit in;
  in.x0 = s.uniform(kDrawX0, t.x0_min, t.x0_max);
  in.y0 = s.uniform(kDrawY0, t.y0_min, t.y0_max);
  const Range psi0 = psi0_range(t.psi_d, t.psi0_span, t.psi0_by_side, in.y0);
  in.psi0 = s.uniform(kDrawPsi0, psi0.lo, psi0.hi);
  in.u0 = s.uniform(kDrawU0, t.u0_min, t.u0_max);
  if (t.current_enabled) {
    in.V_c = s.uniform(kDrawVc, t.Vc_min, t.Vc_max);
    in.beta_c = deg2rad(s.uniform(kDrawBeta, t.beta_min_deg, t.beta_max_deg));
  } else {
    in.V_c = 0.0;
    in.beta_c = t.beta_none;
  }
  return in;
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

// §8 the dock as a solid body. The body is the rectangle x_d - body_depth <= x <= x_d,
// abs(y - y_d) <= body_half_width (its face is x = x_d); the hull's footprint is the rectangle of
// 2 hull_half_L x 2 hull_half_B about (x, y), long side along psi. Contact: the two overlap (by
// the separating-axis test on the four edge directions; touching edges do not count).
inline bool hull_touches_dock(const TaskConstants& t, double x, double y, double psi) {
  const double c = std::cos(psi), s = std::sin(psi), ac = std::abs(c), as = std::abs(s);
  const double a = t.hull_half_L, b = t.hull_half_B, hd = 0.5 * t.body_depth, w = t.body_half_width;
  const double dx = x - (t.x_d - hd), dy = y - t.y_d;  // hull centre - body centre
  return std::abs(dx) < hd + a * ac + b * as && std::abs(dy) < w + a * as + b * ac &&
         std::abs(dx * c + dy * s) < a + hd * ac + w * as && std::abs(dy * c - dx * s) < b + hd * as + w * ac;
}
// A contact is a berthing, not a collision, when it meets the acceptance conditions of §8 that
// can hold at the moment of contact: docking speed (speed over ground sqrt(u^2 + v^2) <= u_max
// and u >= u_min), heading (abs(e_psi) <= e_psi_max), the centre in front of the face
// (x~ >= x_min) and within the acceptance region's width (abs(y~) <= e_d_max). (e_d <= e_d_max
// itself is not required: a hull 1 m from its centre to its bow touches the face before e_d
// reaches 1 m unless it comes in straight.) Contact otherwise is a collision.
inline bool berth_conditions(const TaskConstants& t, const Errors& e, double u, double v) {
  return std::sqrt(u * u + v * v) <= t.dock_u_max && u >= t.dock_u_min && std::abs(e.e_psi) <= t.dock_e_psi_max &&
         e.x_t >= t.dock_x_min && std::abs(e.y_t) <= t.dock_e_d_max;
}
inline bool collision(const TaskConstants& t, const Errors& e, double psi, double u, double v) {
  return hull_touches_dock(t, e.x_t + t.x_d, e.y_t + t.y_d, psi) && !berth_conditions(t, e, u, v);
}
// A berthing contact: the hull touches the body and meets those conditions. With dock.berth_docks
// (and dock.collision = "fail") it ends the episode as docked.
inline bool berthing(const TaskConstants& t, const Errors& e, double psi, double u, double v) {
  return hull_touches_dock(t, e.x_t + t.x_d, e.y_t + t.y_d, psi) && berth_conditions(t, e, u, v);
}

// r_epsi's target heading error [rad] in a current of speed V_c [m/s] flowing towards beta_c [rad]
// (§7, reward.epsi_to_current; 0 when that is off). At heading error e (psi = psi_d - e) the
// current's component across the hull is V_c sin(e - d), with d = ssa(psi_d - beta_c) the heading
// error that points down-current. The target is the e closest to 0 with abs(V_c sin(e - d)) <=
// epsi_cross_max (0 if e = 0 already qualifies, else d minus the half width
// w = asin(epsi_cross_max / V_c) of that band on the side of 0), limited to abs(e) <=
// epsi_target_max. Beyond abs(d) > 90 deg (a current from the dock, never drawn by the cases) the
// band about the up-current heading d -/+ pi is the nearer one and is used instead.
inline double heading_target(const TaskConstants& t, double V_c, double beta_c) {
  if (!t.epsi_to_current || !(V_c > t.epsi_cross_max)) return 0.0;
  double d = ssa(t.psi_d - beta_c);
  if (d > kPi / 2) d -= kPi;
  if (d < -kPi / 2) d += kPi;
  const double w = std::asin(t.epsi_cross_max / V_c);
  const double e = std::abs(d) <= w ? 0.0 : (d > 0 ? d - w : d + w);
  return std::clamp(e, -t.epsi_target_max, t.epsi_target_max);
}

// Reward terms of §7 and the project's speed limit r_over, each as it enters the sum:
// total = ed + ed_dot + epsi + u - n - adot - over + terminal.
struct Reward {
  double ed, ed_dot, epsi, u, n, adot, over, terminal;
  double total() const { return ed + ed_dot + epsi + u - n - adot - over + terminal; }
};

// e_d_prev: e_d of the previous step; step: the step number n after this step (1-based);
// da_sum: |da_left| + |da_right| of the normalised action since the last step; e_psi_target:
// r_epsi's target, heading_target() of the current that acted during the step.
inline Reward shaping(const TaskConstants& t, const Errors& e, double e_d_prev, double u, int step,
                      double da_sum, double e_psi_target = 0.0) {
  Reward rw{};
  const double e_d_dot = (e.e_d - e_d_prev) / t.h;
  const bool approaching = e_d_dot < 0.0;
  rw.ed = (std::abs(e.e_psi) <= kPi / 2 && approaching)
              ? t.C_ed * std::exp(-e.e_d * e.e_d / (2.0 * t.s_ed * t.s_ed))
              : 0.0;
  rw.ed_dot = -(t.C_edd / 2.0) * (std::tanh(t.K * e_d_dot) + 1.0);
  rw.epsi = (e.e_d <= t.e_d_near && approaching)
                ? t.C_epsi * std::exp(-(e.e_psi - e_psi_target) * (e.e_psi - e_psi_target) /
                                      (2.0 * t.s_epsi * t.s_epsi))
                : 0.0;
  const double u_d = e.e_d >= t.e_d_near ? t.u_d_far : t.u_d_near;
  const double du = u - u_d;
  const bool pay_u = approaching || !t.u_only_approaching;
  rw.u = (pay_u ? (t.C_u + t.alpha) * std::exp(-du * du / (2.0 * t.s_u * t.s_u)) : 0.0) - t.alpha;
  rw.n = t.C_n * std::pow(static_cast<double>(step) / t.max_steps, t.beta);
  rw.adot = t.C_adot * da_sum / t.h;
  rw.over = t.C_over * std::max(0.0, std::abs(u) - t.u_over);
  rw.terminal = 0.0;
  return rw;
}

// Observation x1 (8) or x2 (10) (+ 2 validity flags, 1 here) from measured quantities, scaled (§5). step: n.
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
  if (t.valid_flags) {  // fault-free measurements are valid
    const int k = t.measured_current ? 10 : 8;
    out[k] = out[k + 1] = static_cast<F>(1);
  }
}

// What an observation row says, unscaled (the inverse of observation() up to rounding): the
// measured position relative to the dock x~, y~ [m] and its distance e_d, e_psi [rad], u, v [m/s],
// r [rad/s], and with x2 the measured current V_c [m/s], beta_c [rad] (else 0).
struct Measured {
  double x_t, y_t, e_d, e_psi, u, v, r, V_c, beta_c;
};
template <class F>
inline Measured decode_observation(const TaskConstants& t, const F* o) {
  Measured m;
  m.x_t = o[0] * t.pos_scale;
  m.y_t = o[1] * t.pos_scale;
  m.e_d = std::sqrt(m.x_t * m.x_t + m.y_t * m.y_t);
  m.e_psi = o[2] * kPi;
  m.u = o[3] * t.u_scale;
  m.v = o[4] * t.v_scale;
  m.r = o[5] * t.r_scale;
  m.V_c = t.measured_current ? o[8] * t.Vc_scale : 0.0;
  m.beta_c = t.measured_current ? o[9] * t.beta_scale + t.beta_center : 0.0;
  return m;
}

// ---- Float lane forms (batched env) --------------------------------------------------------

// ssa in float without fmod: a minus the nearest multiple of 2 pi (two-part constant), so the result
// is in [-pi, pi] up to rounding for |a| < 1e5. Returns `a` itself, bit for bit, when |a| <= pi, so
// an angle that needs no wrapping is never perturbed (comparisons against 45 deg stay exact).
inline float ssa_f(float a) {
  const float k = (a * 0.159154943091895335769f + 12582912.0f) - 12582912.0f;
  const float r = (a - k * 6.28125f) - k * 1.9353071795864769253e-3f;
  const float abs_a = simd::lt(a, 0.0f) ? -a : a;
  return simd::le(abs_a, 3.14159265358979323846f) ? a : r;
}

// Smallest float f with double(f) >= b, and largest float f with double(f) <= b: for a float v,
// (double(v) >= b) == (v >= float_at_least(b)) and (double(v) <= b) == (v <= float_at_most(b)).
inline float float_at_least(double b) {
  float f = static_cast<float>(b);
  if (static_cast<double>(f) < b) f = std::nextafter(f, std::numeric_limits<float>::infinity());
  return f;
}
inline float float_at_most(double b) {
  float f = static_cast<float>(b);
  if (static_cast<double>(f) > b) f = std::nextafter(f, -std::numeric_limits<float>::infinity());
  return f;
}

// The task constants in float, prepared for the lane forms (products and reciprocals folded).
struct TaskConstantsF {
  int max_steps;
  float inv_h;
  float x_d, y_d, psi_d;
  // Operating area as float thresholds that decide exactly like the double comparisons.
  float x_lo, x_hi, y_lo, y_hi;
  // Reward.
  float C_ed, C_edd, C_epsi, C_u_plus_alpha, alpha, C_adot_inv_h, two_K;
  float inv_2s_ed2, inv_2s_epsi2, inv_2s_u2, u_d_far, u_d_near, e_d_near, half_pi, C_over, u_over;
  std::int32_t u_always;  // 1 unless r_u's reward is paid only while approaching
  float dock_bonus, fail_penalty;
  // Success: u as exact thresholds; e_d, x~ and e_psi in float with a safety margin (near_boundary).
  float dock_e_d_max, dock_x_min, dock_u_lo, dock_u_hi, dock_e_psi_max;
  // Observation.
  float inv_pos, inv_u, inv_v, inv_r, inv_e_d, inv_Vc, beta_center, inv_beta, inv_pi;
  // The dock's body and the hull (collision_f): body centre x, half depth, half width; hull half
  // length and beam; the berthing speed limit squared.
  float body_cx, body_hd, body_w, hull_a, hull_b, dock_U2_max;

  static TaskConstantsF from(const TaskConstants& t) {
    TaskConstantsF f{};
    auto F = [](double v) { return static_cast<float>(v); };
    f.max_steps = t.max_steps;
    f.inv_h = F(1.0 / t.h);
    f.x_d = F(t.x_d);
    f.y_d = F(t.y_d);
    f.psi_d = F(t.psi_d);
    f.x_lo = float_at_least(t.x_min);
    f.x_hi = float_at_most(t.x_max);
    f.y_lo = float_at_least(t.y_min);
    f.y_hi = float_at_most(t.y_max);
    f.C_ed = F(t.C_ed);
    f.C_edd = F(t.C_edd);
    f.C_epsi = F(t.C_epsi);
    f.C_u_plus_alpha = F(t.C_u + t.alpha);
    f.alpha = F(t.alpha);
    f.C_adot_inv_h = F(t.C_adot / t.h);
    f.two_K = F(2.0 * t.K);
    f.inv_2s_ed2 = F(1.0 / (2.0 * t.s_ed * t.s_ed));
    f.inv_2s_epsi2 = F(1.0 / (2.0 * t.s_epsi * t.s_epsi));
    f.inv_2s_u2 = F(1.0 / (2.0 * t.s_u * t.s_u));
    f.u_d_far = F(t.u_d_far);
    f.u_d_near = F(t.u_d_near);
    f.e_d_near = F(t.e_d_near);
    f.half_pi = F(kPi / 2);
    f.C_over = F(t.C_over);
    f.u_over = F(t.u_over);
    f.u_always = t.u_only_approaching ? 0 : 1;
    f.dock_bonus = F(t.dock_bonus);
    f.fail_penalty = F(t.fail_penalty);
    f.dock_e_d_max = F(t.dock_e_d_max);
    f.dock_x_min = F(t.dock_x_min);
    f.dock_u_lo = float_at_least(t.dock_u_min);
    f.dock_u_hi = float_at_most(t.dock_u_max);
    f.dock_e_psi_max = F(t.dock_e_psi_max);
    f.inv_pos = F(t.inv_pos);
    f.inv_u = F(t.inv_u);
    f.inv_v = F(t.inv_v);
    f.inv_r = F(t.inv_r);
    f.inv_e_d = F(t.inv_e_d);
    f.inv_Vc = F(t.inv_Vc);
    f.beta_center = F(t.beta_center);
    f.inv_beta = F(t.inv_beta);
    f.inv_pi = F(1.0 / kPi);
    f.body_cx = F(t.x_d - 0.5 * t.body_depth);
    f.body_hd = F(0.5 * t.body_depth);
    f.body_w = F(t.body_half_width);
    f.hull_a = F(t.hull_half_L);
    f.hull_b = F(t.hull_half_B);
    f.dock_U2_max = F(t.dock_u_max * t.dock_u_max);
    return f;
  }
};

// Distance and heading errors in float (e_d2 = e_d^2 before the square root).
struct ErrorsF {
  float x_t, y_t, e_d2, e_d, e_psi;
};
inline ErrorsF errors_f(const TaskConstantsF& t, float x, float y, float psi) {
  ErrorsF e;
  e.x_t = x - t.x_d;
  e.y_t = y - t.y_d;
  e.e_d2 = e.x_t * e.x_t + e.y_t * e.y_t;
  e.e_d = simd::sqrt(e.e_d2);
  e.e_psi = ssa_f(t.psi_d - psi);
  return e;
}

// The lane forms below take plain floats, not ErrorsF: a struct passed into a function inside an
// `omp simd` loop is privatised to memory before inlining, which stops GCC vectorising the loop.
// Float comparisons are the quiet simd::lt/le/ge/gt, combined with & and |: an ordered comparison
// may trap on NaN, so GCC (without -fno-trapping-math) will not evaluate one speculatively, and one
// that ends up under a condition stops the vectorisation of the whole loop.

// §8 in float. Exact for u and the area (float thresholds); e_d, x~ and e_psi carry float rounding,
// so near_boundary() says when the decision must be taken by the double docked() instead.
inline bool docked_f(const TaskConstantsF& t, float e_d, float x_t, float e_psi, float u) {
  using namespace simd;
  const float ae = lt(e_psi, 0.0f) ? -e_psi : e_psi;
  return le(e_d, t.dock_e_d_max) & ge(x_t, t.dock_x_min) & ge(u, t.dock_u_lo) & le(u, t.dock_u_hi) &
         le(ae, t.dock_e_psi_max);
}
inline bool in_bounds_f(const TaskConstantsF& t, float x, float y) {
  using namespace simd;
  return ge(x, t.x_lo) & le(x, t.x_hi) & ge(y, t.y_lo) & le(y, t.y_hi);
}
// 1 when e_d, x~ or |e_psi| lies within a few float roundings (relative 4e-6 of the magnitudes
// that enter it, about 60 ulp) of its success threshold, else 0. (An int: GCC 12 fails to vectorise
// some uses of a bool made of OR-ed comparisons.)
inline std::int32_t near_boundary(const TaskConstantsF& t, float e_d, float x_t, float e_psi, float x, float y,
                          float psi) {
  using simd::le;
  constexpr float m = 4e-6f;
  auto fabs_ = [](float v) { return simd::lt(v, 0.0f) ? -v : v; };
  const float ae = fabs_(e_psi);
  const std::int32_t ed = le(fabs_(e_d - t.dock_e_d_max), m * (e_d + fabs_(x) + fabs_(y) + fabs_(t.x_d) + fabs_(t.y_d))) ? 1 : 0;
  const std::int32_t xt = le(fabs_(x_t - t.dock_x_min), m * (fabs_(x) + fabs_(t.x_d))) ? 1 : 0;
  const std::int32_t ps = le(fabs_(ae - t.dock_e_psi_max), m * (fabs_(psi) + fabs_(t.psi_d) + 1.0f)) ? 1 : 0;
  return ed | xt | ps;
}

// The shaping terms of §7 and r_over, except r_n (a table of the step, see DockingEnv) in float, each as it
// enters the sum. r_ed_dot = -(C_edd / 2)(tanh(K e_d_dot) + 1) is computed as the equal
// -C_edd * logistic(2 K e_d_dot), which has no cancellation.
struct RewardF {
  float ed, ed_dot, epsi, u, adot, over;
};
// de_psi: e_psi minus r_epsi's target (e_psi itself when reward.epsi_to_current is off).
inline RewardF shaping_f(const TaskConstantsF& t, float e_d2, float e_d, float e_psi, float de_psi, float e_d_prev,
                         float u, float da_sum) {
  RewardF rw;
  const float e_d_dot = (e_d - e_d_prev) * t.inv_h;
  using namespace simd;
  const bool approaching = lt(e_d, e_d_prev);  // the sign of e_d_dot, exactly
  const float ae = lt(e_psi, 0.0f) ? -e_psi : e_psi;
  const float g_ed = t.C_ed * simd::exp(-e_d2 * t.inv_2s_ed2);
  rw.ed = (le(ae, t.half_pi) & approaching) ? g_ed : 0.0f;
  rw.ed_dot = -t.C_edd * simd::logistic(t.two_K * e_d_dot);
  const float g_epsi = t.C_epsi * simd::exp(-(de_psi * de_psi) * t.inv_2s_epsi2);
  rw.epsi = (le(e_d, t.e_d_near) & approaching) ? g_epsi : 0.0f;
  const float u_d = ge(e_d, t.e_d_near) ? t.u_d_far : t.u_d_near;
  const float du = u - u_d;
  const float g_u = t.C_u_plus_alpha * simd::exp(-(du * du) * t.inv_2s_u2);
  rw.u = ((approaching | (t.u_always != 0)) ? g_u : 0.0f) - t.alpha;
  rw.adot = t.C_adot_inv_h * da_sum;
  const float excess = (lt(u, 0.0f) ? -u : u) - t.u_over;
  rw.over = gt(excess, 0.0f) ? t.C_over * excess : 0.0f;
  return rw;
}

// The contact of task::collision() and task::berthing() in float lanes: kContactNone, kContactCollision
// or kContactBerthing, from the state components and sin/cos of psi.
// Decided in float on the float state (no double fall-back: a contact a float rounding away from
// the edge of the body has no threshold the task pays differently on either side of, as docking
// does).
inline constexpr std::int32_t kContactNone = 0, kContactCollision = 1, kContactBerthing = 2;
inline std::int32_t contact_f(const TaskConstantsF& t, float x, float y, float sp, float cp, float u, float v,
                                float x_t, float y_t, float e_psi) {
  using namespace simd;
  auto fabs_ = [](float q) { return lt(q, 0.0f) ? -q : q; };
  const float ac = fabs_(cp), as = fabs_(sp);
  const float dx = x - t.body_cx, dy = y - t.y_d;
  const bool touch = lt(fabs_(dx), t.body_hd + t.hull_a * ac + t.hull_b * as) &
                     lt(fabs_(dy), t.body_w + t.hull_a * as + t.hull_b * ac) &
                     lt(fabs_(dx * cp + dy * sp), t.hull_a + t.body_hd * ac + t.body_w * as) &
                     lt(fabs_(dy * cp - dx * sp), t.hull_b + t.body_hd * as + t.body_w * ac);
  const bool berth = le(u * u + v * v, t.dock_U2_max) & ge(u, t.dock_u_lo) & le(fabs_(e_psi), t.dock_e_psi_max) &
                     ge(x_t, t.dock_x_min) & le(fabs_(y_t), t.dock_e_d_max);
  return touch ? (berth ? kContactBerthing : kContactCollision) : kContactNone;
}
// task::collision() in float lanes (1 = collision).
inline std::int32_t collision_f(const TaskConstantsF& t, float x, float y, float sp, float cp, float u, float v,
                                float x_t, float y_t, float e_psi) {
  return contact_f(t, x, y, sp, cp, u, v, x_t, y_t, e_psi) == kContactCollision ? 1 : 0;
}

// Reward::total() in float, same order.
inline float total_f(const RewardF& r, float r_n, float terminal) {
  return r.ed + r.ed_dot + r.epsi + r.u - r_n - r.adot - r.over + terminal;
}

}  // namespace otter::task
