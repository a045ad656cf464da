// The batched docking environment (docs/docking-task.md), see docking_env.hpp for the contract.
//
// Layout of one step. Each thread owns a contiguous range of whole blocks (kBlock envs) and runs,
// block by block (so a block's data stays in L1):
//   1. actions: sanitise (non-finite -> 0, clip; counted), map to propeller commands   [lanes]
//   2. physics: step_blocks() of the float dynamics kernel                              [lanes]
//   3. task: true-state errors, reward terms, provisional outcome, flags               [lanes]
//   4. rare scalar pass over flagged lanes only: outcomes within float rounding of a success
//      threshold are re-decided with the double reference functions (task::docked, ...), and
//      the final observation of diverged envs is kept
//   5. observations: counter-based sensor noise (Box–Muller in float), with [faults] on the
//      fault processes (delay line, dropouts, outliers, bias, frozen heading), scaling  [lanes]
//   6. rare scalar pass over ended envs: final_obs, episode stats, autoreset (begin_episode),
//      then the block's observations again for the new episodes                         [lanes]
// "[lanes]" parts are `#pragma omp simd` loops over the kBlock lanes of structure-of-arrays data
// with branch-free float math (simd_math.hpp, docking_task.hpp lane forms): every env runs the same
// instructions whatever N, the block it falls in and the thread count are, so results are bitwise
// reproducible. The partial last block is padded (zero actions, its padded lanes never reported).
#include "otter/docking_env.hpp"

#include <omp.h>

#include <algorithm>
#include <cmath>
#include <cstring>
#include <stdexcept>
#include <string>

#include "otter/rng.hpp"
#include "otter/simd_math.hpp"

namespace otter {

const char* to_string(Outcome o) {
  switch (o) {
    case Outcome::running: return "running";
    case Outcome::docked: return "docked";
    case Outcome::out_of_bounds: return "out_of_bounds";
    case Outcome::step_limit: return "step_limit";
    case Outcome::diverged: return "diverged";
    case Outcome::collision: return "collision";
  }
  return "unknown";
}

const char* reward_term_name(int term) {
  static const char* names[kNumRewardTerms] = {"r_ed", "r_ed_dot", "r_epsi", "r_u", "r_n", "r_adot", "r_over", "terminal"};
  return term >= 0 && term < kNumRewardTerms ? names[term] : "unknown";
}

const char* fault_kind_name(int kind) {
  static const char* names[kNumFaultKinds] = {"pos_dropout", "pos_outlier", "psi_frozen", "dvl_dropout"};
  return kind >= 0 && kind < kNumFaultKinds ? names[kind] : "unknown";
}

const FaultRecord DockingEnv::kNoFaults{};

namespace detail {
// Measured and scaled observations of one block, SoA rows out[j * kBlock + l].
struct ObsArgs {
  const float *x, *y, *psi, *u, *v, *r, *Vc, *beta;
  const std::int32_t* steps;
  const std::uint64_t* key;
  const float* step_obs;  // 2 n / n_max - 1 by n
  const float* sigma;     // 8 sensor sigmas
};

// The navigation filter's state of one block (obs.nav_filter_tau_s), advanced for the lanes with upd[l].
struct NavArgs {
  float *x, *y;                   // the position estimate [m]
  std::int32_t* rej;              // fixes rejected in a row
  const std::int32_t* upd;        // 1: advance this lane
  float h, k, gate2;              // step [s], gain, gate squared [m^2] (0: none)
  float latency;                  // the fix's latency it compensates [control steps] (obs.nav_latency_comp)
  std::int32_t rej_max;           // rejections before the fix is taken as it is
};
}  // namespace detail
using detail::ObsArgs;
using detail::NavArgs;

namespace {
// Sensor noise: 4 draws per observation, each giving two normals (x, y), (psi, u), (v, r),
// (V_c, beta_c); draw counter = kDrawsPerObs * n + k for the observation at step n.
constexpr std::uint64_t kDrawsPerObs = 4;
constexpr int kMaxObs = 14;  // x2 (10) + 2 validity flags + the shaft speeds (2)
// Sensor faults: 4 draws per observation from the episode's kFaults stream, draw counter
// kFaultDrawsPerObs * n + k: (dropout, freeze) and (DVL, outlier) uniforms, the outlier's
// direction, two normals for the bias's random walk.
constexpr std::uint64_t kFaultDrawsPerObs = 4;

// Lane flags of the task pass.
constexpr std::int32_t kFlagNear = 1;   // success decision within float rounding of a threshold
constexpr std::int32_t kFlagEnded = 2;  // the episode ended in this step

constexpr std::int32_t kOutRunning = static_cast<std::int32_t>(Outcome::running);
constexpr std::int32_t kOutDocked = static_cast<std::int32_t>(Outcome::docked);
constexpr std::int32_t kOutOob = static_cast<std::int32_t>(Outcome::out_of_bounds);
constexpr std::int32_t kOutLimit = static_cast<std::int32_t>(Outcome::step_limit);
constexpr std::int32_t kOutDiverged = static_cast<std::int32_t>(Outcome::diverged);
constexpr std::int32_t kOutCollision = static_cast<std::int32_t>(Outcome::collision);



// The fault processes of one block ([faults]): state advanced in place for the lanes with upd[l].
struct FaultArgs {
  std::int32_t* flags;
  float *hx, *hy, *hpsi, *hu, *hv, *hVc, *hbeta, *bx, *by;
  const float *xd, *yd;           // the delayed true position of each lane
  const std::int32_t* upd;        // 1: advance this lane
  const std::uint64_t* key;
  const float* p;                 // DockingEnv::f_p_
  bool dvl_zero;
  float dr_h;                     // sim.h [s]: with obs.dead_reckoning the hold moves by dr_h R(psi) [u, v]
  float gv_sigma;                 // obs.gnss_velocity_sigma [m/s]
};

constexpr std::int32_t kBitPosDropout = 1 << kFaultPosDropout;
constexpr std::int32_t kBitPosOutlier = 1 << kFaultPosOutlier;
constexpr std::int32_t kBitPsiFrozen = 1 << kFaultPsiFrozen;
constexpr std::int32_t kBitDvlDropout = 1 << kFaultDvlDropout;

// DR / GV: obs.dead_reckoning / obs.gnss_velocity (only with Faults), as template flags so that
// the lane loop draws and computes nothing for them when they are off (the default).
// Nav: obs.nav_filter_tau_s > 0 (na non-null).
template <bool Noise, bool Current, bool Faults, bool DR = false, bool GV = false, bool Nav = false>
void observe_lanes(const task::TaskConstantsF& t, const ObsArgs& a, const FaultArgs* fa, const NavArgs* na,
                   float* __restrict out) {
  const float* __restrict px = a.x;
  const float* __restrict py = a.y;
  const float* __restrict ppsi = a.psi;
  const float* __restrict pu = a.u;
  const float* __restrict pv = a.v;
  const float* __restrict pr = a.r;
  const float* __restrict pVc = a.Vc;
  const float* __restrict pbeta = a.beta;
  const std::int32_t* __restrict psteps = a.steps;
  const std::uint64_t* __restrict pkey = a.key;
  const float* __restrict step_obs = a.step_obs;
  const float s_pos = a.sigma[0], s_psi = a.sigma[2], s_u = a.sigma[3], s_v = a.sigma[4], s_r = a.sigma[5],
              s_Vc = a.sigma[6], s_beta = a.sigma[7];
  // The fault state, as restrict pointers so that the lane loop vectorises (null without faults).
  std::int32_t* __restrict f_flags = Faults ? fa->flags : nullptr;
  float* __restrict f_hx = Faults ? fa->hx : nullptr;
  float* __restrict f_hy = Faults ? fa->hy : nullptr;
  float* __restrict f_hpsi = Faults ? fa->hpsi : nullptr;
  float* __restrict f_hu = Faults ? fa->hu : nullptr;
  float* __restrict f_hv = Faults ? fa->hv : nullptr;
  float* __restrict f_hVc = Faults ? fa->hVc : nullptr;
  float* __restrict f_hbeta = Faults ? fa->hbeta : nullptr;
  float* __restrict f_bx = Faults ? fa->bx : nullptr;
  float* __restrict f_by = Faults ? fa->by : nullptr;
  const float* __restrict f_xd = Faults ? fa->xd : nullptr;
  const float* __restrict f_yd = Faults ? fa->yd : nullptr;
  const std::int32_t* __restrict f_upd = Faults ? fa->upd : nullptr;
  const std::uint64_t* __restrict f_key = Faults ? fa->key : nullptr;
  float P[10] = {};
  if (Faults) std::copy_n(fa->p, 10, P);
  // dvl_dropout = "zero" as a bit mask (0: zero the held values, all ones: keep them): a select on
  // a loop-invariant bool also kept GCC 12 from vectorising the loop. Same bits as the select.
  [[maybe_unused]] const std::int32_t keep = Faults && fa->dvl_zero ? 0 : -1;
  [[maybe_unused]] const std::int32_t zero_beta = simd::detail::as_int(P[9]) & ~keep;
  static_assert(Faults || (!DR && !GV), "dead reckoning and GNSS velocity act only in dropouts");
  [[maybe_unused]] const float dr_h = DR ? fa->dr_h : 0.f;
  [[maybe_unused]] const float gv_sigma = GV ? fa->gv_sigma : 0.f;
  [[maybe_unused]] constexpr std::int32_t gv_on = GV ? 1 : 0;
  float* __restrict n_x = Nav ? na->x : nullptr;
  float* __restrict n_y = Nav ? na->y : nullptr;
  std::int32_t* __restrict n_rej = Nav ? na->rej : nullptr;
  const std::int32_t* __restrict n_upd = Nav ? na->upd : nullptr;
  [[maybe_unused]] const float nav_h = Nav ? na->h : 0.f, nav_k = Nav ? na->k : 0.f, nav_gate2 = Nav ? na->gate2 : 0.f;
  [[maybe_unused]] const std::int32_t nav_rej_max = Nav ? na->rej_max : 0;
  [[maybe_unused]] const float nav_lat = Nav ? na->latency : 0.f;
#pragma omp simd
  for (int l = 0; l < kBlock; ++l) {
    float x = px[l], y = py[l], psi = ppsi[l], u = pu[l], v = pv[l], r = pr[l];
    float Vc = pVc[l], beta = pbeta[l];
    const std::int32_t n = psteps[l];
    if (Faults) {  // latency: the position of pos_delay_steps steps ago, measured now
      x = f_xd[l];
      y = f_yd[l];
    }
    if (Noise) {
      // §4 white Gaussian noise keyed by (seed, env, episode, step n).
      const rng::Stream st{pkey[l]};
      const std::uint64_t c = kDrawsPerObs * static_cast<std::uint64_t>(static_cast<std::uint32_t>(n));
      float z0, z1, z2, z3, z4, z5;
      st.normal2f(c + 0, z0, z1);
      st.normal2f(c + 1, z2, z3);
      st.normal2f(c + 2, z4, z5);
      x += s_pos * z0;
      y += s_pos * z1;
      psi += s_psi * z2;
      u += s_u * z3;
      v += s_v * z4;
      r += s_r * z5;
      if (Current) {
        float z6, z7;
        st.normal2f(c + 3, z6, z7);
        Vc += s_Vc * z6;
        beta += s_beta * z7;
      }
    }
    [[maybe_unused]] float valid_pos = 1.f, valid_dvl = 1.f;
    [[maybe_unused]] std::int32_t fix = 1;  // a GNSS fix this observation (0 in a [faults] dropout)
    if (Faults) {
      // §4a. Each outage is a two-state Markov chain over observations: onset with probability p_on
      // while valid, recovery with p_off while faulty; none begins at step 0, which starts the
      // holds. The holds keep the last valid measurement (outliers excluded).
      const std::int32_t up = f_upd[l];
      const std::int32_t prev = f_flags[l];
            const rng::Stream st{f_key[l]};
      const std::uint64_t c = kFaultDrawsPerObs * static_cast<std::uint64_t>(static_cast<std::uint32_t>(n));
      float u_pd, u_pf, u_dd, u_out, u_dir, u_spare, z0, z1;
      st.uniform2f(c + 0, u_pd, u_pf);
      st.uniform2f(c + 1, u_dd, u_out);
      st.uniform2f(c + 2, u_dir, u_spare);
      st.normal2f(c + 3, z0, z1);
      // The chain states as 0/1 in int32 lanes, not bool: GCC 12 does not vectorise arithmetic on
      // bools (1-bit precision), which left this loop scalar (8x the step's time).
      const std::int32_t started = n > 0 ? 1 : 0;
      const std::int32_t pd0 = (prev & kBitPosDropout) != 0 ? 1 : 0, pf0 = (prev & kBitPsiFrozen) != 0 ? 1 : 0,
                         dd0 = (prev & kBitDvlDropout) != 0 ? 1 : 0;
      const std::int32_t pd = started & (pd0 ? (simd::ge(u_pd, P[1]) ? 1 : 0) : (simd::lt(u_pd, P[0]) ? 1 : 0));
      const std::int32_t pf = started & (pf0 ? (simd::ge(u_pf, P[4]) ? 1 : 0) : (simd::lt(u_pf, P[3]) ? 1 : 0));
      const std::int32_t dd = started & (dd0 ? (simd::ge(u_dd, P[6]) ? 1 : 0) : (simd::lt(u_dd, P[5]) ? 1 : 0));
      const std::int32_t ol = started & (1 - pd) & (simd::lt(u_out, P[2]) ? 1 : 0);
      // Bias: a random walk with steps of sigma sqrt(h), 0 at step 0.
      const float bx = started ? f_bx[l] + P[8] * z0 : 0.f;
      const float by = started ? f_by[l] + P[8] * z1 : 0.f;
      float so, co;
      simd::sincos(6.28318530717958647692f * u_dir, so, co);
      const float xv = x + bx, yv = y + by;
      const float hx = f_hx[l], hy = f_hy[l], hpsi = f_hpsi[l];
      const float hu = f_hu[l], hv = f_hv[l], hVc = f_hVc[l], hbeta = f_hbeta[l];
      const float osz = ol ? P[7] : 0.f;
      psi = pf ? hpsi : psi;
      using simd::detail::as_float;
      using simd::detail::as_int;
      // obs.gnss_velocity: during a DVL dropout with a fix, u and v are the GNSS receiver's
      // (Doppler) velocity over ground, the true one plus white noise (draws 2^40 + n of the
      // stream); without a fix either, the last velocity is held (or zeroed) as dvl_dropout says.
      const float hdu = as_float(as_int(hu) & keep), hdv = as_float(as_int(hv) & keep);
      float du = hdu, dv = hdv;
      if constexpr (GV) {
        float zg0, zg1;
        st.normal2f((std::uint64_t{1} << 40) + static_cast<std::uint64_t>(static_cast<std::uint32_t>(n)), zg0, zg1);
        const float gu = pu[l] + gv_sigma * zg0, gw = pv[l] + gv_sigma * zg1;
        du = pd ? hdu : gu;
        dv = pd ? hdv : gw;
      }
      const float dVc = as_float(as_int(hVc) & keep);
      const float dbeta = as_float((as_int(hbeta) & keep) | zero_beta);
      u = dd ? du : u;
      v = dd ? dv : v;
      Vc = dd ? dVc : Vc;
      beta = dd ? dbeta : beta;
      // obs.dead_reckoning: the hold moves with the measured velocity over ground (off: held).
      float ex = hx, ey = hy;
      if constexpr (DR) {
        float sp, cp;
        simd::sincos(psi, sp, cp);
        ex = hx + dr_h * (u * cp - v * sp);
        ey = hy + dr_h * (u * sp + v * cp);
      }
      x = pd ? ex : xv + osz * co;
      y = pd ? ey : yv + osz * so;
      const std::int32_t flags = (pd ? kBitPosDropout : 0) | (ol ? kBitPosOutlier : 0) | (pf ? kBitPsiFrozen : 0) |
                                 (dd ? kBitDvlDropout : 0);
      const bool w = up != 0;
      f_flags[l] = w ? flags : prev;
      f_bx[l] = w ? bx : f_bx[l];
      f_by[l] = w ? by : f_by[l];
      f_hx[l] = w ? (pd ? ex : xv) : hx;
      f_hy[l] = w ? (pd ? ey : yv) : hy;
      f_hpsi[l] = w ? psi : hpsi;
      const bool wd = (up & (1 - dd)) != 0;  // a new DVL measurement to hold
      const bool wv = (up & ((1 - dd) | (gv_on & (1 - pd)))) != 0;  // or a GNSS velocity to hold
      f_hu[l] = wv ? u : hu;
      f_hv[l] = wv ? v : hv;
      f_hVc[l] = wd ? Vc : hVc;
      f_hbeta[l] = wd ? beta : hbeta;
      valid_pos = pd ? 0.f : 1.f;
      valid_dvl = dd ? 0.f : 1.f;
      fix = 1 - pd;
    }
    if constexpr (Nav) {
      // §4a navigation filter: the estimate propagated with the measured velocity and heading,
      // then pulled towards the fix by k; a fix beyond the gate is rejected (the prediction kept)
      // unless rej_max were rejected in a row (then taken as it is); step 0 takes the first fix.
      // The fix is first moved forward over its latency, min(n, L) steps of the measured velocity.
      float sp, cp;
      simd::sincos(psi, sp, cp);
      const float mx = nav_h * (u * cp - v * sp), my = nav_h * (u * sp + v * cp);
      const float fn = static_cast<float>(n), lat = simd::lt(fn, nav_lat) ? fn : nav_lat;
      x += lat * mx;
      y += lat * my;
      const float qx = n_x[l] + mx, qy = n_y[l] + my;
      const float dx = x - qx, dy = y - qy;
      const std::int32_t rej0 = n_rej[l];
      const std::int32_t far = (nav_gate2 > 0.f) & simd::gt(dx * dx + dy * dy, nav_gate2) ? 1 : 0;
      const std::int32_t reject = fix & far & (rej0 < nav_rej_max ? 1 : 0);
      const std::int32_t raw = (n > 0 ? 0 : 1) | (fix & far & (1 - reject));
      const float fx = qx + nav_k * dx, fy = qy + nav_k * dy;
      const float ex = raw ? x : (fix & (1 - reject)) ? fx : qx;
      const float ey = raw ? y : (fix & (1 - reject)) ? fy : qy;
      const std::int32_t rej = n > 0 ? (fix ? (reject ? rej0 + 1 : 0) : rej0) : 0;
      x = ex;
      y = ey;
      const bool w = n_upd[l] != 0;
      n_x[l] = w ? ex : n_x[l];
      n_y[l] = w ? ey : n_y[l];
      n_rej[l] = w ? rej : rej0;
    }
    const task::ErrorsF e = task::errors_f(t, x, y, psi);
    out[0 * kBlock + l] = e.x_t * t.inv_pos;
    out[1 * kBlock + l] = e.y_t * t.inv_pos;
    out[2 * kBlock + l] = e.e_psi * t.inv_pi;
    out[3 * kBlock + l] = u * t.inv_u;
    out[4 * kBlock + l] = v * t.inv_v;
    out[5 * kBlock + l] = r * t.inv_r;
    out[6 * kBlock + l] = e.e_d * t.inv_e_d;
    out[7 * kBlock + l] = step_obs[n < t.max_steps ? n : t.max_steps];
    if (Current) {
      out[8 * kBlock + l] = Vc * t.inv_Vc;
      out[9 * kBlock + l] = (beta - t.beta_center) * t.inv_beta;
    }
    if (Faults) {  // obs.valid_flags: the rows after x1 / x2 (store_rows copies them if asked)
      constexpr int k = Current ? 10 : 8;  // TaskConstants::valid_flag_row()
      out[k * kBlock + l] = valid_pos;
      out[(k + 1) * kBlock + l] = valid_dvl;
    }
  }
}

// observe_lanes with faults, its navigation flags chosen at run time.
// (The filter dead-reckons through a dropout itself: with it, obs.dead_reckoning changes nothing.)
template <bool Noise, bool Current>
void observe_fault_lanes(const task::TaskConstantsF& t, const ObsArgs& a, const FaultArgs& fa, const NavArgs* na,
                         bool dr, bool gv, float* __restrict out) {
  if (na != nullptr) {
    if (gv) observe_lanes<Noise, Current, true, false, true, true>(t, a, &fa, na, out);
    else observe_lanes<Noise, Current, true, false, false, true>(t, a, &fa, na, out);
  } else if (dr) {
    if (gv) observe_lanes<Noise, Current, true, true, true>(t, a, &fa, nullptr, out);
    else observe_lanes<Noise, Current, true, true, false>(t, a, &fa, nullptr, out);
  } else {
    if (gv) observe_lanes<Noise, Current, true, false, true>(t, a, &fa, nullptr, out);
    else observe_lanes<Noise, Current, true, false, false>(t, a, &fa, nullptr, out);
  }
}

// observe_lanes without faults, with the navigation filter if na is non-null.
template <bool Noise, bool Current>
void observe_clean_lanes(const task::TaskConstantsF& t, const ObsArgs& a, const NavArgs* na, float* __restrict out) {
  if (na != nullptr) observe_lanes<Noise, Current, false, false, false, true>(t, a, nullptr, na, out);
  else observe_lanes<Noise, Current, false>(t, a, nullptr, nullptr, out);
}

// SoA block rows -> row-major rows base.. of dst (obs_dim D), for the lanes in `mask`.
template <int D>
void store_rows(const float* __restrict soa, float* __restrict dst, std::uint32_t mask) {
  if (mask == (1u << kBlock) - 1) {
    for (int l = 0; l < kBlock; ++l)
      for (int j = 0; j < D; ++j) dst[l * D + j] = soa[j * kBlock + l];
  } else {
    for (int l = 0; l < kBlock; ++l)
      if (mask >> l & 1u)
        for (int j = 0; j < D; ++j) dst[l * D + j] = soa[j * kBlock + l];
  }
}
}  // namespace

struct DockingEnv::Scratch {
  alignas(64) float obs[kMaxObs * kBlock];
  alignas(64) float act[2 * kBlock];
  alignas(64) std::int32_t bad[kBlock];
  alignas(64) std::int32_t out[kBlock];
  alignas(64) std::int32_t flag[kBlock];
  alignas(64) std::int32_t coll[kBlock];   // 1: in collision with the dock's body (collide_block)
  alignas(64) std::int32_t berth[kBlock];  // 1: a berthing contact (collide_block)
  alignas(64) float epsi_tgt[kBlock];     // r_epsi's target heading error (task::heading_target())
  alignas(64) double ret0[kBlock];  // returns before this step
  std::int64_t nonfinite = 0, clipped = 0, diverged = 0;
  std::vector<int>* ended = nullptr;
};

DockingEnv::DockingEnv(const TaskConfig& cfg, int num_envs, std::uint64_t seed, int threads)
    : cfg_(cfg), model_(make_model()) {
  validate(cfg_);
  if (num_envs < 1) throw std::invalid_argument("DockingEnv: num_envs must be >= 1");
  tc_ = task::TaskConstants::from(cfg_);
  tc_.hull_half_L = 0.5 * model_.p.L;  // the hull's footprint for the dock's body (§8)
  tc_.hull_half_B = 0.5 * model_.p.B;
  tf_ = task::TaskConstantsF::from(tc_);
  kc_ = make_kernel_constants<float>(model_);
  opts_ = step_options(cfg_.sim);
  eq_ = hydrostatic_equilibrium(model_);
  n_ = num_envs;
  padded_ = padded_size(n_);
  obs_dim_ = tc_.obs_dim();
  set_threads(threads);

  const SensorConfig& s = cfg_.sensors;
  noise_ = s.enabled;
  sigma_[0] = static_cast<float>(s.sigma_pos);
  sigma_[1] = static_cast<float>(s.sigma_pos);
  sigma_[2] = static_cast<float>(task::deg2rad(s.sigma_psi_deg));
  sigma_[3] = static_cast<float>(s.sigma_u);
  sigma_[4] = static_cast<float>(s.sigma_v);
  sigma_[5] = static_cast<float>(task::deg2rad(s.sigma_r_deg_s));
  sigma_[6] = static_cast<float>(s.sigma_current_speed);
  sigma_[7] = static_cast<float>(task::deg2rad(s.sigma_current_dir_deg));

  // r_n = C_n (n / n_max)^beta and the observed 2 n / n_max - 1, tabulated in double as the
  // reference computes them (n = 0 .. n_max).
  const int ms = tc_.max_steps;
  rn_table_.assign(ms + 1, 0.f);
  step_obs_table_.assign(ms + 1, 0.f);
  for (int k = 0; k <= ms; ++k) {
    rn_table_[k] = static_cast<float>(tc_.C_n * std::pow(static_cast<double>(k) / ms, tc_.beta));
    step_obs_table_[k] = static_cast<float>(2.0 * k / ms - 1.0);
  }

  collision_ = cfg_.dock.collision;
  randomize_ = cfg_.randomize.enabled;
  factors_.assign(n_, ModelFactors{});
  // §3 Gauss-Markov current, x - x0 -> phi (x - x0) + sigma sqrt(1 - phi^2) z per step of h with
  // phi = exp(-h / tau): the exact discretisation of dx/dt = -(x - x0) / tau + w, whose noise scales
  // as sqrt(h) (sigma sqrt(2 h / tau) for h << tau), so the statistics do not depend on h.
  const CurrentConfig& cc = cfg_.current;
  varying_current_ = cc.enabled && cc.model == CurrentModel::gauss_markov;
  {
    const double h = cfg_.sim.h;
    const double phi_V = std::exp(-h / cc.speed_tau_s), phi_b = std::exp(-h / cc.dir_tau_s);
    gm_[0] = static_cast<float>(phi_V);
    gm_[1] = static_cast<float>(cc.speed_sigma * std::sqrt(1.0 - phi_V * phi_V));
    gm_[2] = static_cast<float>(phi_b);
    gm_[3] = static_cast<float>(task::deg2rad(cc.dir_sigma_deg) * std::sqrt(1.0 - phi_b * phi_b));
    gm_[4] = static_cast<float>(cc.speed_limit);
  }

  // §4a sensor faults: per-observation probabilities of the Markov chains from the rates.
  const FaultConfig& fc = cfg_.faults;
  faults_ = fc.enabled;
  dvl_zero_ = fc.dvl_dropout == DvlDropoutMode::zero;
  f_delay_ = faults_ ? fc.pos_delay_steps : 0;
  {
    const double h = cfg_.sim.h;
    auto p_rate = [h](double rate) { return static_cast<float>(-std::expm1(-rate * h)); };  // 1 - exp(-rate h)
    f_p_[0] = p_rate(fc.pos_dropout_rate);
    f_p_[1] = p_rate(1.0 / fc.pos_dropout_mean_s);
    f_p_[2] = static_cast<float>(fc.pos_outlier_prob);
    f_p_[3] = p_rate(fc.psi_freeze_rate);
    f_p_[4] = p_rate(1.0 / fc.psi_freeze_mean_s);
    f_p_[5] = p_rate(fc.dvl_dropout_rate);
    f_p_[6] = p_rate(1.0 / fc.dvl_dropout_mean_s);
    f_p_[7] = static_cast<float>(fc.pos_outlier_size);
    f_p_[8] = static_cast<float>(fc.pos_bias_sigma * std::sqrt(h));
    f_p_[9] = static_cast<float>(tc_.beta_center);
  }
  // §4a navigation filter (obs.nav_filter_tau_s).
  nav_ = cfg_.obs.nav_filter_tau_s > 0;
  if (nav_) {
    const double h = cfg_.sim.h;
    nav_k_ = static_cast<float>(-std::expm1(-h / cfg_.obs.nav_filter_tau_s));
    nav_gate2_ = static_cast<float>(cfg_.obs.nav_gate_m * cfg_.obs.nav_gate_m);
    nav_rej_max_ = static_cast<std::int32_t>(std::ceil(1.0 / h - 1e-9));  // a second of fixes
  }

  const std::size_t P = static_cast<std::size_t>(padded_);
  state_.resize(n_);
  obs_.assign(P * obs_dim_, 0.f);
  final_obs_.assign(P * obs_dim_, 0.f);
  reward_.assign(P, 0.f);
  for (auto& t : terms_) t.assign(P, 0.f);
  terminated_.assign(P, 0);
  truncated_.assign(P, 0);
  outcome_.assign(P, 0);
  steps_.assign(P, 0);
  episode_.assign(n_, 0);
  ret_.assign(P, 0.0);
  e_d_prev_.assign(P, 0.f);
  for (int j = 0; j < 2; ++j) {
    a_cur_[j].assign(P, 0.f);
    a_prev_[j].assign(P, 0.f);
  }
  noise_key_.assign(P, 0);
  Vc_.assign(P, 0.f);
  beta_.assign(P, 0.f);
  in_collision_.assign(P, 0);
  coll_.assign(n_, CollisionRecord{});
  final_coll_.assign(n_, CollisionRecord{});
  Vc0_.assign(P, 0.f);
  beta0_.assign(P, 0.f);
  current_key_.assign(P, 0);
  if (randomize_) {
    // Every lane starts nominal (padded lanes stay so); begin_episode draws the envs' models.
    lanes_.resize(padded_);
    for (int i = 0; i < padded_; ++i) lanes_.set_lane(i, kc_, kc_.k_pos, kc_.k_neg, kc_.k_pos, kc_.k_neg);
  }
  if (nav_) {
    for (auto& v : nav_pos_) v.assign(P, 0.f);
    nav_rej_.assign(P, 0);
  }
  if (faults_) {
    f_key_.assign(P, 0);
    f_flags_.assign(P, 0);
    for (auto& v : f_hold_) v.assign(P, 0.f);
    for (auto& v : f_bias_) v.assign(P, 0.f);
    f_ring_.assign(2 * static_cast<std::size_t>(f_delay_ + 1) * P, 0.f);
    f_rec_.assign(n_, FaultRecord{});
    final_f_rec_.assign(n_, FaultRecord{});
    final_f_flags_.assign(n_, 0);
  }
  init_.assign(n_, EpisodeInit{});
  has_fixed_init_.assign(n_, 0);
  fixed_init_.assign(n_, EpisodeInit{});
  ended_.assign(n_, EpisodeStats{});
  final_state_.assign(n_, VesselState{});
  final_command_.assign(n_, {0.f, 0.f});
  finished_.reserve(n_);
  reset(seed);
}

DockingEnv::~DockingEnv() = default;

void DockingEnv::set_threads(int threads) {
  threads_ = threads > 0 ? threads : omp_get_max_threads();
  if (static_cast<int>(ended_by_thread_.size()) < threads_) ended_by_thread_.resize(threads_);
}

double DockingEnv::action_to_n(double a) const { return a >= 0 ? a * model_.n_max : -a * model_.n_min; }

// The reflection about the dock's axis (the world's x axis through the dock): y -> -y,
// psi -> -psi, beta_c -> -beta_c, the left and right propellers swapped. It maps the task onto
// itself when everything the env draws or checks is symmetric about that axis: the dock, the area,
// the starts (psi0_by_side splits at y0 = 0), the current's directions and their observation. The
// Otter model (l1 = -l2, no lateral offsets), the sensor noise, the faults (a bias per axis,
// outliers in a uniform direction) and the model draws (payload y offset and each propeller's gain
// within symmetric ranges) are symmetric in distribution for every config.
std::optional<Mirror> DockingEnv::mirror(std::string* why_not) const {
  auto refuse = [&](const std::string& why) -> std::optional<Mirror> {
    if (why_not) *why_not = "the task is not symmetric about the dock's axis: " + why;
    return std::nullopt;
  };
  const double psi_d = std::fmod(std::fabs(cfg_.world.psi_d_deg), 360.0);
  if (psi_d != 0.0 && psi_d != 180.0) return refuse("world.psi_d_deg is not 0 or 180");
  if (cfg_.world.y_d != 0.0) return refuse("world.y_d is not 0");
  if (cfg_.world.y_min != -cfg_.world.y_max) return refuse("world.y_min is not -world.y_max");
  if (cfg_.init.y0_min != -cfg_.init.y0_max) return refuse("init.y0_min is not -init.y0_max");
  if (cfg_.current.enabled) {
    if (cfg_.current.dir_min_deg + cfg_.current.dir_max_deg != 360.0)
      return refuse("current.dir_min_deg + current.dir_max_deg is not 360");
  }
  if (cfg_.obs.measured_current && cfg_.obs.current_dir_center_deg != 180.0)
    return refuse("obs.current_dir_center_deg is not 180");
  Mirror m;
  auto add = [&](int index, float sign) {
    m.obs_index.push_back(index);
    m.obs_sign.push_back(sign);
  };
  // x~, y~, e_psi, u, v, r, e_d, n
  const float s1[] = {1, -1, -1, 1, -1, -1, 1, 1};
  for (int i = 0; i < 8; ++i) add(i, s1[i]);
  if (cfg_.obs.measured_current) {
    add(8, 1);    // V_c
    add(9, -1);   // beta_c about 180 deg
  }
  if (cfg_.obs.valid_flags) {
    const int r = tc_.valid_flag_row();
    add(r, 1);
    add(r + 1, 1);
  }
  if (cfg_.obs.shaft_speeds) {
    const int r = tc_.shaft_speed_row();
    add(r + 1, 1);  // left <- right
    add(r, 1);
  }
  m.act_index = {1, 0};
  m.act_sign = {1, 1};
  return m;
}

void DockingEnv::set_fixed_init(int env, const EpisodeInit& init) {
  if (env < 0 || env >= n_)
    throw std::out_of_range("DockingEnv::set_fixed_init: env " + std::to_string(env) + " out of range [0, " +
                            std::to_string(n_) + ")");
  const double v[] = {init.x0, init.y0, init.psi0, init.u0, init.V_c, init.beta_c};
  const char* names[] = {"x0", "y0", "psi0", "u0", "V_c", "beta_c"};
  for (int k = 0; k < 6; ++k)
    if (!std::isfinite(v[k]))
      throw std::invalid_argument(std::string("DockingEnv::set_fixed_init: ") + names[k] + " is not finite");
  if (init.V_c < 0) throw std::invalid_argument("DockingEnv::set_fixed_init: V_c must be >= 0");
  if (std::fabs(init.psi0) > 1e5) throw std::invalid_argument("DockingEnv::set_fixed_init: |psi0| must be <= 1e5 rad");
  has_fixed_init_[env] = 1;
  fixed_init_[env] = init;
}

void DockingEnv::clear_fixed_init(int env) {
  if (env < 0 || env >= n_) throw std::out_of_range("DockingEnv::clear_fixed_init: env out of range");
  has_fixed_init_[env] = 0;
}

void DockingEnv::set_true_state(int env, const VesselState& s) {
  if (env < 0 || env >= n_) throw std::out_of_range("DockingEnv::set_true_state: env out of range");
  state_.set_vessel(env, s);
}

void DockingEnv::reset(std::uint64_t seed) {
  seed_ = seed;
  counters_ = InputCounters{};
  finished_.clear();
  std::fill(episode_.begin(), episode_.end(), 0);
  std::fill(terminated_.begin(), terminated_.end(), 0);
  std::fill(truncated_.begin(), truncated_.end(), 0);
  std::fill(outcome_.begin(), outcome_.end(), 0);
  std::fill(reward_.begin(), reward_.end(), 0.f);
  for (auto& t : terms_) std::fill(t.begin(), t.end(), 0.f);
  for (int i = 0; i < n_; ++i) begin_episode(i);
  alignas(64) float soa[kMaxObs * kBlock];
  for (int b = 0; b < state_.blocks(); ++b) {
    observe_block(b, soa, (1u << kBlock) - 1);
    write_rows(soa, b, (1u << kBlock) - 1, obs_.data());
  }
  observe_true_all();
}

void DockingEnv::enable_true_obs(bool on) {
  true_obs_on_ = on;
  const std::size_t size = on ? static_cast<std::size_t>(padded_) * obs_dim_ : 0;
  true_obs_.assign(size, 0.f);
  final_true_obs_.assign(size, 0.f);
  observe_true_all();
}

void DockingEnv::observe_true_all() {
  if (!true_obs_on_) return;
  alignas(64) float soa[kMaxObs * kBlock];
  for (int b = 0; b < state_.blocks(); ++b) observe_true_rows(b, soa, (1u << kBlock) - 1);
}

void DockingEnv::observe_true_rows(int b, float* soa, std::uint32_t lanes) {
  if (!true_obs_on_) return;
  observe_true_block(b, soa);
  write_rows(soa, b, lanes, true_obs_.data());
}

void DockingEnv::begin_episode(int i) {
  EpisodeInit& in = init_[i];
  if (has_fixed_init_[i]) {
    in = fixed_init_[i];
  } else {
    // §2 initial state, §3 current: from env i's init stream for this episode.
    in = task::draw_init(tc_, rng::Stream::make(seed_, env_offset_ + static_cast<std::uint64_t>(i), episode_[i], rng::kInit));
  }
  // The episode's model: nominal, or drawn (§11) from env i's model stream for this episode.
  const OtterModel* md = &model_;
  OtterModel drawn;
  Equilibrium eq = eq_;
  double k_pos[2] = {model_.p.k_pos, model_.p.k_pos};
  if (randomize_) {
    const RandomizeConfig& rc = cfg_.randomize;
    const rng::Stream r = rng::Stream::make(seed_, env_offset_ + static_cast<std::uint64_t>(i), episode_[i], rng::kModel);
    ModelFactors f;
    f.payload_mass = 1.0 + rc.payload_mass_frac * r.uniform(0, -1.0, 1.0);
    f.payload_dx = rc.payload_x_m * r.uniform(1, -1.0, 1.0);
    f.payload_dy = rc.payload_y_m * r.uniform(2, -1.0, 1.0);
    f.damping = 1.0 + rc.damping_frac * r.uniform(3, -1.0, 1.0);
    f.thrust_left = 1.0 + rc.thrust_frac * r.uniform(4, -1.0, 1.0);
    f.thrust_right = 1.0 + rc.thrust_frac * r.uniform(5, -1.0, 1.0);
    factors_[i] = f;
    drawn = perturbed_model(model_.p, f);
    md = &drawn;
    eq = hydrostatic_equilibrium(drawn, eq_);  // from the nominal one: fewer Newton steps
    k_pos[0] = model_.p.k_pos * f.thrust_left;
    k_pos[1] = model_.p.k_pos * f.thrust_right;
    const KernelConstants<float> kc = make_kernel_constants<float>(drawn);
    lanes_.set_lane(i, kc, static_cast<float>(k_pos[0]), static_cast<float>(model_.p.k_neg * f.thrust_left),
                    static_cast<float>(k_pos[1]), static_cast<float>(model_.p.k_neg * f.thrust_right));
  }
  // Start at the (episode model's) hydrostatic equilibrium in heave, roll and pitch (§1), at u0.
  VesselState v;
  v.eta[0] = in.x0;
  v.eta[1] = in.y0;
  v.eta[2] = eq.z;
  v.eta[3] = eq.phi;
  v.eta[4] = eq.theta;
  v.eta[5] = in.psi0;
  v.nu[0] = in.u0;
  double a0[2] = {0.0, 0.0};
  if (cfg_.sim.propeller == PropellerModel::lag) {
    // Propellers at the speed that holds u0 in steady surge: 2 T(n) = D11 u0 + m_p g sin(theta),
    // each propeller half the thrust with its own coefficient.
    const double thrust = md->D_diag(0) * in.u0 + md->p.mp * md->p.g * std::sin(eq.theta);
    for (int j = 0; j < 2; ++j) {
      const double n = thrust > 0 ? std::sqrt(thrust / (2.0 * k_pos[j])) : 0.0;
      v.n_act[j] = n;
      a0[j] = n / model_.n_max;
    }
  }
  state_.set_vessel(i, v);
  state_.set_current(i, in.V_c, in.beta_c);
  state_.n_cmd[0][i] = static_cast<float>(v.n_act[0]);
  state_.n_cmd[1][i] = static_cast<float>(v.n_act[1]);
  steps_[i] = 0;
  ret_[i] = 0.0;
  a_prev_[0][i] = static_cast<float>(a0[0]);
  a_prev_[1][i] = static_cast<float>(a0[1]);
  Vc_[i] = static_cast<float>(in.V_c);
  beta_[i] = static_cast<float>(in.beta_c);
  noise_key_[i] = rng::Stream::make(seed_, env_offset_ + static_cast<std::uint64_t>(i), episode_[i], rng::kSensor).key;
  if (collision_ != CollisionMode::off) {
    coll_[i] = CollisionRecord{};
    in_collision_[i] = 0;
  }
  if (varying_current_) {
    Vc0_[i] = Vc_[i];
    beta0_[i] = beta_[i];
    current_key_[i] = rng::Stream::make(seed_, env_offset_ + static_cast<std::uint64_t>(i), episode_[i], rng::kCurrent).key;
  }
  if (faults_) {
    f_key_[i] = rng::Stream::make(seed_, env_offset_ + static_cast<std::uint64_t>(i), episode_[i], rng::kFaults).key;
    f_flags_[i] = 0;
    f_bias_[0][i] = f_bias_[1][i] = 0.f;
    f_rec_[i] = FaultRecord{};
  }
  // e_d as the task pass computes it, from the state as stored (float).
  e_d_prev_[i] = task::errors_f(tf_, state_.eta[0][i], state_.eta[1][i], state_.eta[5][i]).e_d;
}

ObsArgs DockingEnv::obs_args(int b) const {
  const int base = b * kBlock;
  ObsArgs a;
  a.x = state_.eta[0].data() + base;
  a.y = state_.eta[1].data() + base;
  a.psi = state_.eta[5].data() + base;
  a.u = state_.nu[0].data() + base;
  a.v = state_.nu[1].data() + base;
  a.r = state_.nu[5].data() + base;
  a.Vc = Vc_.data() + base;
  a.beta = beta_.data() + base;
  a.steps = steps_.data() + base;
  a.key = noise_key_.data() + base;
  a.step_obs = step_obs_table_.data();
  a.sigma = sigma_;
  return a;
}

void DockingEnv::observe_block(int b, float* out, std::uint32_t update) {
  const ObsArgs a = obs_args(b);
  if (!faults_) {
    alignas(64) std::int32_t upd[kBlock];
    NavArgs na;
    if (nav_) {
      for (int l = 0; l < kBlock; ++l) upd[l] = static_cast<std::int32_t>(update >> l & 1u);
      na = nav_args(b, upd);
    }
    const NavArgs* pna = nav_ ? &na : nullptr;
    if (noise_) {
      if (tc_.measured_current) observe_clean_lanes<true, true>(tf_, a, pna, out);
      else observe_clean_lanes<true, false>(tf_, a, pna, out);
    } else {
      if (tc_.measured_current) observe_clean_lanes<false, true>(tf_, a, pna, out);
      else observe_clean_lanes<false, false>(tf_, a, pna, out);
    }
    if (tc_.valid_flags) {  // no faults: every measurement is valid
      const int k = tc_.valid_flag_row();
      std::fill(out + k * kBlock, out + (k + 2) * kBlock, 1.f);
    }
  } else {
    observe_faults_block(b, a, out, update);
  }
  shaft_speed_rows(b, out);
}

void DockingEnv::observe_true_block(int b, float* out) const {
  const ObsArgs a = obs_args(b);
  if (tc_.measured_current) observe_clean_lanes<false, true>(tf_, a, nullptr, out);
  else observe_clean_lanes<false, false>(tf_, a, nullptr, out);
  if (tc_.valid_flags) {
    const int k = tc_.valid_flag_row();
    std::fill(out + k * kBlock, out + (k + 2) * kBlock, 1.f);
  }
  shaft_speed_rows(b, out);
}

void DockingEnv::shaft_speed_rows(int b, float* out) const {
  const int base = b * kBlock;
  if (tc_.shaft_speeds) {
    // §5 obs.shaft_speeds: the propeller state over n_max, exact (no sensor noise).
    const float inv_n_max = 1.0f / kc_.n_max;
    const float* __restrict n1 = state_.n_act[0].data() + base;
    const float* __restrict n2 = state_.n_act[1].data() + base;
    float* __restrict o1 = out + tc_.shaft_speed_row() * kBlock;
    float* __restrict o2 = o1 + kBlock;
#pragma omp simd
    for (int l = 0; l < kBlock; ++l) {
      o1[l] = n1[l] * inv_n_max;
      o2[l] = n2[l] * inv_n_max;
    }
  }
}

detail::NavArgs DockingEnv::nav_args(int b, const std::int32_t* upd) {
  const std::size_t base = static_cast<std::size_t>(b) * kBlock;
  NavArgs na;
  na.x = nav_pos_[0].data() + base;
  na.y = nav_pos_[1].data() + base;
  na.rej = nav_rej_.data() + base;
  na.upd = upd;
  na.h = static_cast<float>(cfg_.sim.h);
  na.k = nav_k_;
  na.gate2 = nav_gate2_;
  na.rej_max = nav_rej_max_;
  na.latency = cfg_.obs.nav_latency_comp ? static_cast<float>(f_delay_) : 0.f;  // f_delay_: 0 without faults
  return na;
}

void DockingEnv::observe_faults_block(int b, const ObsArgs& a, float* out, std::uint32_t update) {
  const int base = b * kBlock;
  const std::size_t P = static_cast<std::size_t>(padded_);
  alignas(64) float xd[kBlock], yd[kBlock];
  alignas(64) std::int32_t upd[kBlock], prev[kBlock];
  for (int l = 0; l < kBlock; ++l) upd[l] = static_cast<std::int32_t>(update >> l & 1u);
  if (f_delay_ == 0) {
    std::copy_n(a.x, kBlock, xd);
    std::copy_n(a.y, kBlock, yd);
  } else {
    // The delay line: observation n writes the true position into slot n mod (k + 1) and reads the
    // slot of observation max(n - k, 0), written earlier in this episode (or just now at n = 0).
    const std::int64_t slots = f_delay_ + 1;
    float* rx = f_ring_.data();
    float* ry = f_ring_.data() + slots * P;
    for (int l = 0; l < kBlock; ++l) {
      const std::int64_t n = steps_[base + l];
      const std::size_t i = static_cast<std::size_t>(base + l);
      const std::size_t ws = static_cast<std::size_t>(n % slots) * P + i;
      const std::size_t rs = static_cast<std::size_t>((n >= f_delay_ ? n - f_delay_ : 0) % slots) * P + i;
      xd[l] = rs == ws ? a.x[l] : rx[rs];
      yd[l] = rs == ws ? a.y[l] : ry[rs];
      if (upd[l]) {
        rx[ws] = a.x[l];
        ry[ws] = a.y[l];
      }
    }
  }
  std::copy_n(f_flags_.data() + base, kBlock, prev);
  FaultArgs fa;
  fa.flags = f_flags_.data() + base;
  fa.hx = f_hold_[0].data() + base;
  fa.hy = f_hold_[1].data() + base;
  fa.hpsi = f_hold_[2].data() + base;
  fa.hu = f_hold_[3].data() + base;
  fa.hv = f_hold_[4].data() + base;
  fa.hVc = f_hold_[5].data() + base;
  fa.hbeta = f_hold_[6].data() + base;
  fa.bx = f_bias_[0].data() + base;
  fa.by = f_bias_[1].data() + base;
  fa.xd = xd;
  fa.yd = yd;
  fa.upd = upd;
  fa.key = f_key_.data() + base;
  fa.p = f_p_;
  fa.dvl_zero = dvl_zero_;
  fa.dr_h = static_cast<float>(cfg_.sim.h);
  fa.gv_sigma = static_cast<float>(cfg_.obs.gnss_velocity_sigma);
  const bool dr = cfg_.obs.dead_reckoning, gv = cfg_.obs.gnss_velocity;
  NavArgs na;
  if (nav_) na = nav_args(b, upd);
  const NavArgs* pna = nav_ ? &na : nullptr;
  if (noise_) {
    if (tc_.measured_current) observe_fault_lanes<true, true>(tf_, a, fa, pna, dr, gv, out);
    else observe_fault_lanes<true, false>(tf_, a, fa, pna, dr, gv, out);
  } else {
    if (tc_.measured_current) observe_fault_lanes<false, true>(tf_, a, fa, pna, dr, gv, out);
    else observe_fault_lanes<false, false>(tf_, a, fa, pna, dr, gv, out);
  }
  // The episodes' records (scalar; cheap next to the lanes): onsets and active observations.
  const int valid = std::min(kBlock, n_ - base);
  for (int l = 0; l < valid; ++l) {
    if (!upd[l]) continue;
    const std::int32_t now = f_flags_[base + l], began = now & ~prev[l];
    FaultRecord& r = f_rec_[base + l];
    for (int k = 0; k < kNumFaultKinds; ++k) {
      const std::int32_t bit = 1 << k;
      // An outlier lasts one observation: each counts, also back to back.
      r.events[k] += (k == kFaultPosOutlier ? (now & bit) : (began & bit)) ? 1 : 0;
      r.steps[k] += (now & bit) ? 1 : 0;
    }
  }
}

void DockingEnv::write_rows(const float* soa, int b, std::uint32_t lanes, float* dst) const {
  float* rows = dst + static_cast<std::size_t>(b) * kBlock * obs_dim_;
  // obs_dim 8, 10, 12 or 14: x1 or x2, then the validity flags and the shaft speeds, each if on
  switch (obs_dim_) {
    case 14: store_rows<14>(soa, rows, lanes); break;
    case 12: store_rows<12>(soa, rows, lanes); break;
    case 10: store_rows<10>(soa, rows, lanes); break;
    default: store_rows<8>(soa, rows, lanes); break;
  }
}

void DockingEnv::sanitize_actions_block(int b, const float* actions, Scratch& s) {
  const int base = b * kBlock;
  const int valid = std::min(kBlock, n_ - base);
  const float n_max = kc_.n_max, n_min = kc_.n_min;
  const float* src = actions + 2 * static_cast<std::size_t>(base);
  if (valid < kBlock) {
    std::fill(s.act, s.act + 2 * kBlock, 0.f);
    std::copy(src, src + 2 * valid, s.act);
    src = s.act;
  }
  {
    const float* __restrict in = src;
    float* __restrict ac0 = a_cur_[0].data() + base;
    float* __restrict ac1 = a_cur_[1].data() + base;
    float* __restrict nc0 = state_.n_cmd[0].data() + base;
    float* __restrict nc1 = state_.n_cmd[1].data() + base;
    std::int32_t nf = 0, cl = 0;
#pragma omp simd reduction(+ : nf, cl)
    for (int l = 0; l < kBlock; ++l) {
      float a0 = in[2 * l], a1 = in[2 * l + 1];
      const float m0 = std::abs(a0), m1 = std::abs(a1);
      const bool f0 = simd::le(m0, 3.40282347e38f), f1 = simd::le(m1, 3.40282347e38f);  // finite
      const bool c0 = f0 & simd::gt(m0, 1.f), c1 = f1 & simd::gt(m1, 1.f);
      nf += static_cast<std::int32_t>(!f0) + static_cast<std::int32_t>(!f1);
      cl += static_cast<std::int32_t>(c0) + static_cast<std::int32_t>(c1);
      const float s0 = simd::gt(a0, 0.f) ? 1.f : -1.f, s1 = simd::gt(a1, 0.f) ? 1.f : -1.f;
      a0 = c0 ? s0 : a0;
      a1 = c1 ? s1 : a1;
      a0 = f0 ? a0 : 0.f;
      a1 = f1 ? a1 : 0.f;
      ac0[l] = a0;
      ac1[l] = a1;
      nc0[l] = simd::ge(a0, 0.f) ? a0 * n_max : -a0 * n_min;
      nc1[l] = simd::ge(a1, 0.f) ? a1 * n_max : -a1 * n_min;
    }
    s.nonfinite += nf;
    s.clipped += cl;
  }
}

void DockingEnv::collide_block(int b, Scratch& s) {
  const int base = b * kBlock;
  const int valid = std::min(kBlock, n_ - base);
  const task::TaskConstantsF t = tf_;
  {
    const float* __restrict px = state_.eta[0].data() + base;
    const float* __restrict py = state_.eta[1].data() + base;
    const float* __restrict ppsi = state_.eta[5].data() + base;
    const float* __restrict pu = state_.nu[0].data() + base;
    const float* __restrict pv = state_.nu[1].data() + base;
    std::int32_t* __restrict pc = s.coll;
    std::int32_t* __restrict pb = s.berth;
#pragma omp simd
    for (int l = 0; l < kBlock; ++l) {
      const float x = px[l], y = py[l], psi = ppsi[l];
      float sp, cp;
      simd::sincos(psi, sp, cp);
      const task::ErrorsF e = task::errors_f(t, x, y, psi);
      const std::int32_t k = task::contact_f(t, x, y, sp, cp, pu[l], pv[l], e.x_t, e.y_t, e.e_psi);
      // padded lanes (a vessel at rest at the origin) never touch
      pc[l] = ((l < valid) & (k == task::kContactCollision)) ? 1 : 0;
      pb[l] = ((l < valid) & (k == task::kContactBerthing)) ? 1 : 0;
    }
  }
  // The records: a collision begins where the previous step was not in collision.
  for (int l = 0; l < valid; ++l) {
    const int i = base + l;
    const std::uint8_t c = static_cast<std::uint8_t>(s.coll[l]);
    if (c && !in_collision_[i]) {
      CollisionRecord& r = coll_[i];
      if (r.count == 0) {
        const float u = state_.nu[0][i], v = state_.nu[1][i];
        r.step = steps_[i] + 1;
        r.speed = std::sqrt(u * u + v * v);
        r.x = state_.eta[0][i];
        r.y = state_.eta[1][i];
      }
      ++r.count;
    }
    in_collision_[i] = c;
  }
}

void DockingEnv::current_block(int b) {
  const int base = b * kBlock;
  const float phi_V = gm_[0], s_V = gm_[1], phi_b = gm_[2], s_b = gm_[3], V_max = gm_[4];
  float* __restrict pV = Vc_.data() + base;
  float* __restrict pB = beta_.data() + base;
  const float* __restrict pV0 = Vc0_.data() + base;
  const float* __restrict pB0 = beta0_.data() + base;
  const std::uint64_t* __restrict pkey = current_key_.data() + base;
  const std::int32_t* __restrict psteps = steps_.data() + base;
  float* __restrict pcn = state_.cur_n.data() + base;
  float* __restrict pce = state_.cur_e.data() + base;
#pragma omp simd
  for (int l = 0; l < kBlock; ++l) {
    // The current of step n + 1 from that of step n: draw n (steps already counted this step) of
    // the episode's kCurrent stream, two normals for speed and direction.
    const rng::Stream st{pkey[l]};
    float z0, z1;
    st.normal2f(static_cast<std::uint64_t>(static_cast<std::uint32_t>(psteps[l])), z0, z1);
    float V = pV0[l] + phi_V * (pV[l] - pV0[l]) + s_V * z0;
    V = simd::lt(V, 0.f) ? 0.f : V;
    V = simd::gt(V, V_max) ? V_max : V;
    const float B = pB0[l] + phi_b * (pB[l] - pB0[l]) + s_b * z1;
    float sb, cb;
    simd::sincos(B, sb, cb);
    pV[l] = V;
    pB[l] = B;
    pcn[l] = V * cb;
    pce[l] = V * sb;
  }
}

template <bool Fail>
std::int32_t DockingEnv::task_block(int b, Scratch& s) {
  const int base = b * kBlock;
  const int valid = std::min(kBlock, n_ - base);
  const task::TaskConstantsF t = tf_;
  const float* __restrict rn_table = rn_table_.data();
  for (int l = 0; l < kBlock; ++l) s.bad[l] = state_.nonfinite[base + l];
  std::copy_n(ret_.data() + base, kBlock, s.ret0);
  // r_epsi's target from the current that acted during the step (before current_block moves it on).
  // Zero when off, so that e_psi - 0 is e_psi bit for bit.
  if (tc_.epsi_to_current) {
    for (int l = 0; l < valid; ++l)
      s.epsi_tgt[l] = static_cast<float>(task::heading_target(tc_, Vc_[base + l], beta_[base + l]));
    std::fill(s.epsi_tgt + valid, s.epsi_tgt + kBlock, 0.0f);
  } else {
    std::fill_n(s.epsi_tgt, kBlock, 0.0f);
  }
  std::int32_t any = 0;
  {
    const float* __restrict px = state_.eta[0].data() + base;
    const float* __restrict py = state_.eta[1].data() + base;
    const float* __restrict ppsi = state_.eta[5].data() + base;
    const float* __restrict pu = state_.nu[0].data() + base;
    const std::int32_t* __restrict pbad = s.bad;
    const float* __restrict ptgt = s.epsi_tgt;
    [[maybe_unused]] const std::int32_t* __restrict pcoll = s.coll;
    [[maybe_unused]] const std::int32_t* __restrict pberth = s.berth;
    [[maybe_unused]] const std::int32_t berth_docks = tc_.berth_docks ? 1 : 0;
    const float* __restrict ac0 = a_cur_[0].data() + base;
    const float* __restrict ac1 = a_cur_[1].data() + base;
    float* __restrict ap0 = a_prev_[0].data() + base;
    float* __restrict ap1 = a_prev_[1].data() + base;
    float* __restrict edp = e_d_prev_.data() + base;
    std::int32_t* __restrict psteps = steps_.data() + base;
    double* __restrict pret = ret_.data() + base;
    float* __restrict t_ed = terms_[kRewDistance].data() + base;
    float* __restrict t_edd = terms_[kRewApproachRate].data() + base;
    float* __restrict t_epsi = terms_[kRewHeading].data() + base;
    float* __restrict t_u = terms_[kRewSurge].data() + base;
    float* __restrict t_n = terms_[kRewTime].data() + base;
    float* __restrict t_adot = terms_[kRewThrustRate].data() + base;
    float* __restrict t_over = terms_[kRewOverspeed].data() + base;
    float* __restrict t_term = terms_[kRewTerminal].data() + base;
    float* __restrict prew = reward_.data() + base;
    std::int32_t* __restrict pout = s.out;
    std::int32_t* __restrict pflag = s.flag;
    const int max_steps = t.max_steps;
#pragma omp simd reduction(| : any)
    for (int l = 0; l < kBlock; ++l) {
      const float x = px[l], y = py[l], psi = ppsi[l], u = pu[l];
      const bool div = pbad[l] != 0;
      const std::int32_t n = psteps[l] + 1;
      const task::ErrorsF e = task::errors_f(t, x, y, psi);
      const float x_t = e.x_t, e_d2 = e.e_d2, e_d = e.e_d, e_psi = e.e_psi;
      const float da = std::abs(ac0[l] - ap0[l]) + std::abs(ac1[l] - ap1[l]);
      const task::RewardF rw = task::shaping_f(t, e_d2, e_d, e_psi, e_psi - ptgt[l], edp[l], u, da);
      const float r_n = rn_table[n < max_steps ? n : max_steps];
      const bool dock = task::docked_f(t, e_d, x_t, e_psi, u);
      const bool inb = task::in_bounds_f(t, x, y);
      // Priority diverged > docked > out of bounds > step limit, as unconditional selects (a nested
      // ?: lets GCC sink the float comparisons into branches, which it then cannot vectorise).
      std::int32_t out = n >= max_steps ? kOutLimit : kOutRunning;
      out = inb ? out : kOutOob;
      out = dock ? kOutDocked : out;
      if constexpr (Fail) {
        out = (pberth[l] & berth_docks) ? kOutDocked : out;  // dock.berth_docks: stopped at the face
        out = pcoll[l] ? kOutCollision : out;                // a crash is no docking
      }
      out = div ? kOutDiverged : out;
      const std::int32_t near = div ? 0 : task::near_boundary(t, e_d, x_t, e_psi, x, y, psi);
      const float terminal = out == kOutRunning ? 0.f : (out == kOutDocked ? t.dock_bonus : t.fail_penalty);
      // A diverged vessel gets no shaping from its broken state, the failure penalty only.
      const float ed = div ? 0.f : rw.ed, edd = div ? 0.f : rw.ed_dot, epsi = div ? 0.f : rw.epsi;
      const float ru = div ? 0.f : rw.u, rn = div ? 0.f : r_n, radot = div ? 0.f : rw.adot;
      const float rover = div ? 0.f : rw.over;
      const float total = ed + edd + epsi + ru - rn - radot - rover + terminal;
      t_ed[l] = ed;
      t_edd[l] = edd;
      t_epsi[l] = epsi;
      t_u[l] = ru;
      t_n[l] = rn;
      t_adot[l] = radot;
      t_over[l] = rover;
      t_term[l] = terminal;
      prew[l] = total;
      // Near-boundary lanes may get another outcome (terminal, total, return) in the scalar pass.
      pret[l] += static_cast<double>(total);  // near-boundary lanes: redone from s.ret0 if needed
      edp[l] = div ? edp[l] : e_d;
      ap0[l] = ac0[l];
      ap1[l] = ac1[l];
      psteps[l] = l < valid ? n : 0;  // padded lanes never end; keep their count at 0
      pout[l] = out;
      const std::int32_t flag = near * kFlagNear | (out != kOutRunning ? kFlagEnded : 0);
      pflag[l] = l < valid ? flag : 0;
      any |= pflag[l];
    }
  }
  for (int l = 0; l < valid; ++l) s.diverged += s.bad[l];
  return any;
}

void DockingEnv::publish_block(int b, const Scratch& s) {
  const int base = b * kBlock;
  for (int l = 0; l < kBlock; ++l) {
    const std::int32_t o = s.out[l];
    outcome_[base + l] = static_cast<std::uint8_t>(o);
    terminated_[base + l] = o == kOutDocked || o == kOutOob || o == kOutDiverged || o == kOutCollision;
    truncated_[base + l] = o == kOutLimit;
  }
}

// The order of a step, per block: sanitise actions -> physics -> task -> rare scalar pass (episode
// ends, near-boundary decisions, autoreset) or the vectorised observation -> outcome flags.
void DockingEnv::step_blocks_range(int b0, int b1, const float* actions, Scratch& s) {
  for (int b = b0; b < b1; ++b) {
    sanitize_actions_block(b, actions, s);
    step_blocks(kc_, state_, opts_, b, b + 1, randomize_ ? &lanes_ : nullptr);
    std::int32_t flagged;
    if (collision_ == CollisionMode::off) {
      flagged = task_block<false>(b, s);
    } else {
      collide_block(b, s);
      flagged = collision_ == CollisionMode::fail ? task_block<true>(b, s) : task_block<false>(b, s);
    }
    if (varying_current_) current_block(b);
    if (flagged) {
      finish_block_scalar(b, s);
    } else {
      observe_block(b, s.obs, (1u << kBlock) - 1);
      write_rows(s.obs, b, (1u << kBlock) - 1, obs_.data());
      observe_true_rows(b, s.obs, (1u << kBlock) - 1);
    }
    publish_block(b, s);
  }
}

void DockingEnv::finish_block_scalar(int b, Scratch& s) {
  const int base = b * kBlock;
  const std::size_t D = static_cast<std::size_t>(obs_dim_);
  std::uint32_t ended = 0;
  for (int l = 0; l < kBlock; ++l) {
    const int i = base + l;
    if (s.flag[l] & kFlagNear) {
      // §8 decided exactly as the double reference does, from the float state.
      const double x = state_.eta[0][i], y = state_.eta[1][i], psi = state_.eta[5][i], u = state_.nu[0][i];
      const task::Errors e = task::errors(tc_, x, y, psi);
      std::int32_t o = kOutRunning;
      const bool fail = collision_ == CollisionMode::fail;
      if (fail && s.coll[l]) o = kOutCollision;
      else if ((fail && tc_.berth_docks && s.berth[l]) || task::docked(tc_, e, u)) o = kOutDocked;
      else if (task::out_of_bounds(tc_, x, y)) o = kOutOob;
      else if (steps_[i] >= tc_.max_steps) o = kOutLimit;
      const float terminal = o == kOutRunning ? 0.f : (o == kOutDocked ? tf_.dock_bonus : tf_.fail_penalty);
      const float total = terms_[kRewDistance][i] + terms_[kRewApproachRate][i] + terms_[kRewHeading][i] + terms_[kRewSurge][i] -
                          terms_[kRewTime][i] - terms_[kRewThrustRate][i] - terms_[kRewOverspeed][i] + terminal;
      terms_[kRewTerminal][i] = terminal;
      reward_[i] = total;
      ret_[i] = s.ret0[l] + static_cast<double>(total);
      s.out[l] = o;
      s.flag[l] = o != kOutRunning ? kFlagEnded : 0;
    }
    if (s.flag[l] & kFlagEnded) {
      ended |= 1u << l;
      // A diverged env's final observation is its last finite one, still in obs row i.
      if (s.out[l] == kOutDiverged) {
        std::copy_n(obs_.data() + i * D, D, final_obs_.data() + i * D);
        if (true_obs_on_) std::copy_n(true_obs_.data() + i * D, D, final_true_obs_.data() + i * D);
      }
    }
  }
  observe_block(b, s.obs, (1u << kBlock) - 1);
  write_rows(s.obs, b, (1u << kBlock) - 1, obs_.data());
  observe_true_rows(b, s.obs, (1u << kBlock) - 1);
  if (!ended) return;
  for (int l = 0; l < kBlock; ++l) {
    if (!(ended >> l & 1u)) continue;
    const int i = base + l;
    if (s.out[l] != kOutDiverged) {
      std::copy_n(obs_.data() + i * D, D, final_obs_.data() + i * D);
      if (true_obs_on_) std::copy_n(true_obs_.data() + i * D, D, final_true_obs_.data() + i * D);
    }
    ended_[i] = EpisodeStats{i, episode_[i], ret_[i], steps_[i], s.out[l] == kOutDocked, static_cast<std::uint8_t>(s.out[l])};
    final_state_[i] = state_.vessel(i);
    final_command_[i] = {state_.n_cmd[0][i], state_.n_cmd[1][i]};
    if (collision_ != CollisionMode::off) final_coll_[i] = coll_[i];
    if (faults_) {
      final_f_flags_[i] = static_cast<std::uint32_t>(f_flags_[i]);
      final_f_rec_[i] = f_rec_[i];
    }
    s.ended->push_back(i);
    ++episode_[i];
    begin_episode(i);
  }
  // First observations of the new episodes, from the same lane code (their fault processes start;
  // the other lanes' advanced above).
  observe_block(b, s.obs, ended);
  write_rows(s.obs, b, ended, obs_.data());
  observe_true_rows(b, s.obs, ended);
}

void DockingEnv::step(const float* actions, std::size_t count) {
  if (count != static_cast<std::size_t>(n_) * 2) {
    throw std::invalid_argument("DockingEnv::step: expected " + std::to_string(n_) + " x 2 actions, got " +
                                std::to_string(count) + " values");
  }
  if (actions == nullptr) throw std::invalid_argument("DockingEnv::step: null action buffer");
  const int nb = state_.blocks();
  std::int64_t nonfinite = 0, clipped = 0, diverged = 0;
  if (static_cast<int>(ended_by_thread_.size()) < threads_) ended_by_thread_.resize(threads_);
  for (auto& v : ended_by_thread_) v.clear();

  // Small batches do not pay for a parallel region: at least kMinBlocksPerThread blocks a thread.
  // (Which thread steps a block never changes its results.)
  constexpr int kMinBlocksPerThread = 8;
  const int use = std::max(1, std::min(threads_, nb / kMinBlocksPerThread));
  auto run = [this, nb, actions](int t, int nt, std::int64_t& nf, std::int64_t& cl, std::int64_t& dv) {
    // A contiguous range of whole blocks per thread; each env's arithmetic is independent of it.
    const int b0 = static_cast<int>(static_cast<long long>(nb) * t / nt);
    const int b1 = static_cast<int>(static_cast<long long>(nb) * (t + 1) / nt);
    Scratch s;
    s.ended = &ended_by_thread_[t];
    step_blocks_range(b0, b1, actions, s);
    nf += s.nonfinite;
    cl += s.clipped;
    dv += s.diverged;
  };
  if (use == 1) {
    run(0, 1, nonfinite, clipped, diverged);
  } else {
#pragma omp parallel num_threads(use) reduction(+ : nonfinite, clipped, diverged)
    run(omp_get_thread_num(), omp_get_num_threads(), nonfinite, clipped, diverged);
  }
  counters_.nonfinite_actions += nonfinite;
  counters_.clipped_actions += clipped;
  counters_.diverged += diverged;
  // Threads own increasing env ranges, so concatenating their lists keeps env order.
  finished_.clear();
  for (const auto& v : ended_by_thread_)
    for (int i : v) finished_.push_back(ended_[i]);
}

}  // namespace otter
