// Closed-form batched Otter step (model spec §4, §5) and its dense reference (tests only).
#include "otter/dynamics.hpp"

#include <omp.h>

#include <algorithm>
#include <cmath>
#include <stdexcept>

#include "otter/simd_math.hpp"

namespace otter {

template <class T>
KernelConstants<T> make_kernel_constants(const OtterModel& md) {
  KernelConstants<T> k{};
  auto c = [](double v) { return static_cast<T>(v); };
  k.m_tot = c(md.m_tot);
  for (int i = 0; i < 3; ++i) {
    k.rg[i] = c(md.rg(i));
    k.rp[i] = c(md.p.rp(i));
    for (int j = 0; j < 3; ++j) k.Ig[i][j] = c(md.Ig(i, j));
  }
  for (int i = 0; i < 6; ++i) {
    k.A[i] = c(md.added_mass(i));
    k.D[i] = c(md.D_diag(i));
  }
  // M^-1 splits into (u, w, q) and (v, p, r) blocks (§3); the cross terms are zero for a payload
  // on the centreline (the nominal model), kept for the per-vessel models of ModelLanes.
  const int lon[3] = {0, 2, 4}, lat[3] = {1, 3, 5};
  for (int i = 0; i < 3; ++i) {
    for (int j = 0; j < 3; ++j) {
      k.Minv_lon[i][j] = c(md.Minv(lon[i], lon[j]));
      k.Minv_lat[i][j] = c(md.Minv(lat[i], lat[j]));
      k.Minv_lon_lat[i][j] = c(md.Minv(lon[i], lat[j]));
      k.Minv_lat_lon[i][j] = c(md.Minv(lat[i], lon[j]));
    }
  }
  k.G22 = c(md.G(2, 2));
  k.G24 = c(md.G(2, 4));
  k.G33 = c(md.G(3, 3));
  k.G42 = c(md.G(4, 2));
  k.G44 = c(md.G(4, 4));
  k.yaw_nl_D66 = c(md.p.yaw_nl * md.D_diag(5));
  k.mp_g = c(md.p.mp * md.p.g);
  k.k_pos = c(md.p.k_pos);
  k.k_neg = c(md.p.k_neg);
  k.l1 = c(md.p.l1);
  k.l2 = c(md.p.l2);
  k.n_max = c(md.n_max);
  k.n_min = c(md.n_min);
  k.inv_T_n = c(1.0 / md.p.T_n);
  k.cf_const = c(md.cf_const);
  k.cf_n = md.cf_n;
  for (int i = 0; i < md.cf_n; ++i) k.cf_x[i] = c(md.cf_x[i]);
  return k;
}

template <class T>
void ModelLanes<T>::set_lane(int i, const KernelConstants<T>& k, T k_pos1, T k_neg1, T k_pos2, T k_neg2) {
  auto put = [&](int f, T x) { v[index(f, i)] = x; };
  put(kMtot, k.m_tot);
  for (int a = 0; a < 3; ++a) {
    put(kRg + a, k.rg[a]);
    put(kA3 + a, k.A[3 + a]);
    for (int b = a; b < 3; ++b) put(kIg + sym3(a, b), k.Ig[a][b]);
  }
  put(kRp, k.rp[0]);
  put(kRp + 1, k.rp[1]);
  // M^-1's upper triangle from the kernel's blocks (lon = u, w, q; lat = v, p, r).
  const int lon[3] = {0, 2, 4}, lat[3] = {1, 3, 5};
  for (int a = 0; a < 3; ++a) {
    for (int b = 0; b < 3; ++b) {
      if (lon[a] <= lon[b]) put(kMinv + sym6(lon[a], lon[b]), k.Minv_lon[a][b]);
      if (lat[a] <= lat[b]) put(kMinv + sym6(lat[a], lat[b]), k.Minv_lat[a][b]);
      if (lon[a] <= lat[b]) put(kMinv + sym6(lon[a], lat[b]), k.Minv_lon_lat[a][b]);
      if (lat[a] <= lon[b]) put(kMinv + sym6(lat[a], lon[b]), k.Minv_lat_lon[a][b]);
    }
  }
  put(kG33, k.G33);
  put(kG44, k.G44);
  for (int a = 0; a < 6; ++a) put(kD + a, k.D[a]);
  put(kYawNl, k.yaw_nl_D66);
  put(kMpG, k.mp_g);
  put(kKpos1, k_pos1);
  put(kKneg1, k_neg1);
  put(kKpos2, k_pos2);
  put(kKneg2, k_neg2);
  put(kCf, k.cf_const);
}

namespace {

template <class T>
inline T thrust(T k_pos, T k_neg, T n_s) {
  // §4.5: separate coefficients for n > 0 and n <= 0.
  const T kk = n_s > T(0) ? k_pos : k_neg;
  return kk * n_s * std::abs(n_s);
}

// One step of h for kBlock vessels starting at `base`. Every lane runs the same instructions.
// The propeller model and (when CF > 0) the number of cross-flow strips are template parameters:
// GCC vectorises the lane loop only when it has no runtime inner loop and no select on a runtime
// bool; the non-finite flag goes through a T array because a uint8_t store in the lane loop would
// limit the vectors to 16 bytes. Rand: the model constants that a drawn model changes come per lane
// from ModelLanes (lk = its block's run, S = kBlock) instead of from k; the expressions
// are the same, so a lane holding k's values gives k's results, and the lon/lat cross blocks of M^-1
// are added last (exactly nothing when they are zero).
template <class T, bool instant, int CF, bool Rand>
void step_block(const KernelConstants<T>& k, BatchState<T>& st, int base, T h, const T* __restrict lk) {
  using ML = ModelLanes<T>;
  constexpr int S = kBlock;
  T* __restrict px = st.eta[0].data() + base;
  T* __restrict py = st.eta[1].data() + base;
  T* __restrict pz = st.eta[2].data() + base;
  T* __restrict pphi = st.eta[3].data() + base;
  T* __restrict ptheta = st.eta[4].data() + base;
  T* __restrict ppsi = st.eta[5].data() + base;
  T* __restrict pu = st.nu[0].data() + base;
  T* __restrict pv = st.nu[1].data() + base;
  T* __restrict pw = st.nu[2].data() + base;
  T* __restrict pp = st.nu[3].data() + base;
  T* __restrict pq = st.nu[4].data() + base;
  T* __restrict pr = st.nu[5].data() + base;
  T* __restrict pn1 = st.n_act[0].data() + base;
  T* __restrict pn2 = st.n_act[1].data() + base;
  const T* __restrict pc1 = st.n_cmd[0].data() + base;
  const T* __restrict pc2 = st.n_cmd[1].data() + base;
  const T* __restrict pcn = st.cur_n.data() + base;
  const T* __restrict pce = st.cur_e.data() + base;
  std::uint8_t* __restrict bad = st.nonfinite.data() + base;

  const int cf_n = CF > 0 ? CF : k.cf_n;
  alignas(64) T ok[kBlock];

#pragma omp simd
  for (int l = 0; l < kBlock; ++l) {
    // The model constants: shared (k) or this lane's (lk).
#define OTTER_K(field, f) (Rand ? lk[(f) * S + l] : (field))
    const T m_tot = OTTER_K(k.m_tot, ML::kMtot);
    const T rg0 = OTTER_K(k.rg[0], ML::kRg), rg1 = OTTER_K(k.rg[1], ML::kRg + 1), rg2 = OTTER_K(k.rg[2], ML::kRg + 2);
    const T Ig00 = OTTER_K(k.Ig[0][0], ML::kIg + ML::sym3(0, 0)), Ig01 = OTTER_K(k.Ig[0][1], ML::kIg + ML::sym3(0, 1));
    const T Ig02 = OTTER_K(k.Ig[0][2], ML::kIg + ML::sym3(0, 2)), Ig10 = OTTER_K(k.Ig[1][0], ML::kIg + ML::sym3(1, 0));
    const T Ig11 = OTTER_K(k.Ig[1][1], ML::kIg + ML::sym3(1, 1)), Ig12 = OTTER_K(k.Ig[1][2], ML::kIg + ML::sym3(1, 2));
    const T Ig20 = OTTER_K(k.Ig[2][0], ML::kIg + ML::sym3(2, 0)), Ig21 = OTTER_K(k.Ig[2][1], ML::kIg + ML::sym3(2, 1));
    const T Ig22 = OTTER_K(k.Ig[2][2], ML::kIg + ML::sym3(2, 2));
    const T A3 = OTTER_K(k.A[3], ML::kA3), A4 = OTTER_K(k.A[4], ML::kA3 + 1), A5 = OTTER_K(k.A[5], ML::kA3 + 2);
    const T G33 = OTTER_K(k.G33, ML::kG33), G44 = OTTER_K(k.G44, ML::kG44);
    const T D0 = OTTER_K(k.D[0], ML::kD), D1 = OTTER_K(k.D[1], ML::kD + 1), D2 = OTTER_K(k.D[2], ML::kD + 2);
    const T D3 = OTTER_K(k.D[3], ML::kD + 3), D4 = OTTER_K(k.D[4], ML::kD + 4), D5 = OTTER_K(k.D[5], ML::kD + 5);
    const T yaw_nl_D66 = OTTER_K(k.yaw_nl_D66, ML::kYawNl);
    const T mp_g = OTTER_K(k.mp_g, ML::kMpG);
    const T rp0 = OTTER_K(k.rp[0], ML::kRp), rp1 = OTTER_K(k.rp[1], ML::kRp + 1), rp2 = k.rp[2];
    const T kp1 = OTTER_K(k.k_pos, ML::kKpos1), kn1 = OTTER_K(k.k_neg, ML::kKneg1);
    const T kp2 = OTTER_K(k.k_pos, ML::kKpos2), kn2 = OTTER_K(k.k_neg, ML::kKneg2);
    const T cf_const = OTTER_K(k.cf_const, ML::kCf);

    const T x = px[l], y = py[l], z = pz[l], phi = pphi[l], theta = ptheta[l], psi = ppsi[l];
    const T u = pu[l], v = pv[l], w = pw[l], p = pp[l], q = pq[l], r = pr[l];
    const T c1 = pc1[l], c2 = pc2[l];

    T sphi, cphi, sth, cth, spsi, cpsi;
    simd::sincos(phi, sphi, cphi);
    simd::sincos(theta, sth, cth);
    simd::sincos(psi, spsi, cpsi);

    // §4.1 current in BODY: u_c = V_c cos(beta_c - psi), v_c = V_c sin(beta_c - psi).
    const T u_c = pcn[l] * cpsi + pce[l] * spsi;
    const T v_c = pce[l] * cpsi - pcn[l] * spsi;
    const T ur = u - u_c, vr = v - v_c;

    // §4.5 thrust from the clamped propeller state (instant: from the clamped command).
    const T n1 = instant ? c1 : pn1[l], n2 = instant ? c2 : pn2[l];
    const T n1s = std::min(std::max(n1, k.n_min), k.n_max);
    const T n2s = std::min(std::max(n2, k.n_min), k.n_max);
    const T T1 = thrust(kp1, kn1, n1s), T2 = thrust(kp2, kn2, n2s);
    const T tau_X = T1 + T2;
    // Equal thrusts give exactly zero yaw moment (a straight run must stay straight, §7): with FMA
    // contraction -l1 T1 - l2 T2 would leave the rounding error of one product. (Per-lane models:
    // equal shaft speeds and equal coefficients.)
    const bool same_T = Rand ? ((n1s == n2s) & (kp1 == kp2) & (kn1 == kn2)) : n1s == n2s;
    const T tau_N = same_T ? -(k.l1 + k.l2) * T1 : -k.l1 * T1 - k.l2 * T2;

    // §4.2 C_RB nu_r = [f ; rg x f + w x (Ig w)], f = m_tot (w x v_r + w x (w x rg)).
    const T wxrg0 = q * rg2 - r * rg1, wxrg1 = r * rg0 - p * rg2, wxrg2 = p * rg1 - q * rg0;
    const T f0 = m_tot * ((q * w - r * vr) + (q * wxrg2 - r * wxrg1));
    const T f1 = m_tot * ((r * ur - p * w) + (r * wxrg0 - p * wxrg2));
    const T f2 = m_tot * ((p * vr - q * ur) + (p * wxrg1 - q * wxrg0));
    const T Iw0 = Ig00 * p + Ig01 * q + Ig02 * r;
    const T Iw1 = Ig10 * p + Ig11 * q + Ig12 * r;
    const T Iw2 = Ig20 * p + Ig21 * q + Ig22 * r;
    const T mrb0 = (rg1 * f2 - rg2 * f1) + (q * Iw2 - r * Iw1);
    const T mrb1 = (rg2 * f0 - rg0 * f2) + (r * Iw0 - p * Iw2);
    const T mrb2 = (rg0 * f1 - rg1 * f0) + (p * Iw1 - q * Iw0);

    // §4.3 C_A nu_r = [w x a ; v_r x a + w x b], a = A[0:3] v_r, b = A[3:6] w (Munk terms kept).
    const T a0 = k.A[0] * ur, a1 = k.A[1] * vr, a2 = k.A[2] * w;
    const T b0 = A3 * p, b1 = A4 * q, b2 = A5 * r;
    const T caf0 = q * a2 - r * a1, caf1 = r * a0 - p * a2, caf2 = p * a1 - q * a0;
    const T cam0 = (vr * a2 - w * a1) + (q * b2 - r * b1);
    const T cam1 = (w * a0 - ur * a2) + (r * b0 - p * b2);
    const T cam2 = (ur * a1 - vr * a0) + (p * b1 - q * b0);

    // §4.6 linear damping on nu_r plus nonlinear yaw damping.
    const T d0 = -D0 * ur, d1 = -D1 * vr, d2 = -D2 * w;
    const T d3 = -D3 * p, d4 = -D4 * q;
    const T d5 = -D5 * r - yaw_nl_D66 * std::abs(r) * r;

    // §4.7 cross-flow drag, strip theory over cf_n points.
    T Ycf = T(0), Ncf = T(0);
    auto strip = [&](int i) {
      const T xi = k.cf_x[i];
      const T vi = vr + xi * r;
      const T U = cf_const * (vi * std::abs(vi));
      Ycf -= U;
      Ncf -= xi * U;
    };
    if constexpr (CF > 0) {
#pragma GCC unroll 64
      for (int i = 0; i < CF; ++i) strip(i);  // fully unrolled: no inner loop in the lane loop
    } else {
      for (int i = 0; i < cf_n; ++i) strip(i);
    }

    // §4.8 restoring, sparse G; §4.4 payload force g_0 = [f_p ; rp x f_p].
    const T gz = k.G22 * z + k.G24 * theta;
    const T gphi = G33 * phi;
    const T gth = k.G42 * z + G44 * theta;
    const T fp0 = -mp_g * sth, fp1 = mp_g * cth * sphi, fp2 = mp_g * cth * cphi;
    const T mp0 = rp1 * fp2 - rp2 * fp1;
    const T mp1 = rp2 * fp0 - rp0 * fp2;
    const T mp2 = rp0 * fp1 - rp1 * fp0;

    // §4.9 sum = tau + tau_damp + tau_cf - C nu_r - G eta + g_0.
    const T s0 = tau_X + d0 - (f0 + caf0) + fp0;
    const T s1 = d1 + Ycf - (f1 + caf1) + fp1;
    const T s2 = d2 - (f2 + caf2) - gz + fp2;
    const T s3 = d3 - (mrb0 + cam0) - gphi + mp0;
    const T s4 = d4 - (mrb1 + cam1) - gth + mp1;
    const T s5 = tau_N + d5 + Ncf - (mrb2 + cam2) + mp2;

    // nu_dot = nu_c_dot + M^-1 sum, with M^-1 in its (u,w,q) and (v,p,r) blocks.
    // M^-1 entry (i, j) of the full 6x6 (u, v, w, p, q, r order): shared or this lane's.
#define OTTER_MI(blk, a, b, i, j) OTTER_K(k.blk[a][b], ML::kMinv + ML::sym6(i, j))
    const T udot_l = OTTER_MI(Minv_lon, 0, 0, 0, 0) * s0 + OTTER_MI(Minv_lon, 0, 1, 0, 2) * s2 + OTTER_MI(Minv_lon, 0, 2, 0, 4) * s4;
    const T wdot_l = OTTER_MI(Minv_lon, 1, 0, 2, 0) * s0 + OTTER_MI(Minv_lon, 1, 1, 2, 2) * s2 + OTTER_MI(Minv_lon, 1, 2, 2, 4) * s4;
    const T qdot_l = OTTER_MI(Minv_lon, 2, 0, 4, 0) * s0 + OTTER_MI(Minv_lon, 2, 1, 4, 2) * s2 + OTTER_MI(Minv_lon, 2, 2, 4, 4) * s4;
    const T vdot_l = OTTER_MI(Minv_lat, 0, 0, 1, 1) * s1 + OTTER_MI(Minv_lat, 0, 1, 1, 3) * s3 + OTTER_MI(Minv_lat, 0, 2, 1, 5) * s5;
    const T pdot_l = OTTER_MI(Minv_lat, 1, 0, 3, 1) * s1 + OTTER_MI(Minv_lat, 1, 1, 3, 3) * s3 + OTTER_MI(Minv_lat, 1, 2, 3, 5) * s5;
    const T rdot_l = OTTER_MI(Minv_lat, 2, 0, 5, 1) * s1 + OTTER_MI(Minv_lat, 2, 1, 5, 3) * s3 + OTTER_MI(Minv_lat, 2, 2, 5, 5) * s5;
    T udot, wdot, qdot, vdot, pdot, rdot;
    if constexpr (Rand) {
      // The cross blocks (a payload off the centreline couples surge/heave/pitch with sway/roll/yaw).
#define OTTER_X(i, j) lk[(ML::kMinv + ML::sym6(i, j)) * S + l]
      const T udot_x = OTTER_X(0, 1) * s1 + OTTER_X(0, 3) * s3 + OTTER_X(0, 5) * s5;
      const T wdot_x = OTTER_X(2, 1) * s1 + OTTER_X(2, 3) * s3 + OTTER_X(2, 5) * s5;
      const T qdot_x = OTTER_X(4, 1) * s1 + OTTER_X(4, 3) * s3 + OTTER_X(4, 5) * s5;
      const T vdot_x = OTTER_X(1, 0) * s0 + OTTER_X(1, 2) * s2 + OTTER_X(1, 4) * s4;
      const T pdot_x = OTTER_X(3, 0) * s0 + OTTER_X(3, 2) * s2 + OTTER_X(3, 4) * s4;
      const T rdot_x = OTTER_X(5, 0) * s0 + OTTER_X(5, 2) * s2 + OTTER_X(5, 4) * s4;
#undef OTTER_X
      udot = r * v_c + (udot_l + udot_x);
      wdot = wdot_l + wdot_x;
      qdot = qdot_l + qdot_x;
      vdot = -r * u_c + (vdot_l + vdot_x);
      pdot = pdot_l + pdot_x;
      rdot = rdot_l + rdot_x;
    } else {
      udot = r * v_c + udot_l;
      wdot = wdot_l;
      qdot = qdot_l;
      vdot = -r * u_c + vdot_l;
      pdot = pdot_l;
      rdot = rdot_l;
    }
#undef OTTER_MI
#undef OTTER_K

    // §5.1 velocity first.
    const T un = u + h * udot, vn = v + h * vdot, wn = w + h * wdot;
    const T pn = p + h * pdot, qn = q + h * qdot, rn = r + h * rdot;

    // §4.10 propeller lag, forward Euler from the clamped value (instant: hold the command).
    const T n1n = instant ? c1 : n1s + h * ((c1 - n1s) * k.inv_T_n);
    const T n2n = instant ? c2 : n2s + h * ((c2 - n2s) * k.inv_T_n);

    // §5.2 kinematics with the new velocity and the old attitude: p += h R v, Theta += h T w.
    const T R00 = cpsi * cth, R01 = -spsi * cphi + cpsi * sth * sphi, R02 = spsi * sphi + cpsi * cphi * sth;
    const T R10 = spsi * cth, R11 = cpsi * cphi + sphi * sth * spsi, R12 = -cpsi * sphi + sth * spsi * cphi;
    const T R20 = -sth, R21 = cth * sphi, R22 = cth * cphi;
    const T inv_cth = T(1) / cth;
    const T xn = x + h * (R00 * un + R01 * vn + R02 * wn);
    const T yn = y + h * (R10 * un + R11 * vn + R12 * wn);
    const T zn = z + h * (R20 * un + R21 * vn + R22 * wn);
    const T phin = phi + h * (pn + sphi * sth * inv_cth * qn + cphi * sth * inv_cth * rn);
    const T thetan = theta + h * (cphi * qn - sphi * rn);
    const T psin = psi + h * (sphi * inv_cth * qn + cphi * inv_cth * rn);

    px[l] = xn; py[l] = yn; pz[l] = zn; pphi[l] = phin; ptheta[l] = thetan; ppsi[l] = psin;
    pu[l] = un; pv[l] = vn; pw[l] = wn; pp[l] = pn; pq[l] = qn; pr[l] = rn;
    pn1[l] = n1n; pn2[l] = n2n;

    // Non-finite (or absurdly large) state: NaN fails every comparison. The bound is 1e15, not
    // near FLT_MAX: the task squares positions and speeds (1e15^2 = 1e30 is still a float), and
    // no conversion or reduction downstream may see a magnitude where it stops being defined.
    const T mag = std::abs(xn) + std::abs(yn) + std::abs(zn) + std::abs(phin) + std::abs(thetan) +
                  std::abs(psin) + std::abs(un) + std::abs(vn) + std::abs(wn) + std::abs(pn) +
                  std::abs(qn) + std::abs(rn) + std::abs(n1n) + std::abs(n2n);
    ok[l] = mag < T(1e15) ? T(1) : T(0);
  }
  for (int l = 0; l < kBlock; ++l) bad[l] = static_cast<std::uint8_t>(bad[l] | (ok[l] == T(0)));
}

}  // namespace

constexpr int kDefaultStrips = 21;  // OtterParams::cf_strips; other counts take the generic path

template <class T, bool Rand>
void step_blocks_impl(const KernelConstants<T>& k, BatchState<T>& st, const StepOptions& opts, int b0, int b1,
                      const ModelLanes<T>* lanes) {
  const int sub = std::max(1, opts.substeps);
  const T h = static_cast<T>(opts.h / sub);
  const bool instant = opts.propeller == PropellerModel::instant;
  for (int b = b0; b < b1; ++b) {
    std::fill_n(st.nonfinite.data() + b * kBlock, kBlock, std::uint8_t(0));
    const int base = b * kBlock;
    const T* lk = Rand ? lanes->v.data() + static_cast<std::size_t>(b) * (ModelLanes<T>::kNumFields * kBlock) : nullptr;
    for (int s = 0; s < sub; ++s) {
      if (k.cf_n == kDefaultStrips) {
        if (instant) step_block<T, true, kDefaultStrips, Rand>(k, st, base, h, lk);
        else step_block<T, false, kDefaultStrips, Rand>(k, st, base, h, lk);
      } else {
        if (instant) step_block<T, true, 0, Rand>(k, st, base, h, lk);
        else step_block<T, false, 0, Rand>(k, st, base, h, lk);
      }
    }
  }
}

template <class T>
void step_blocks(const KernelConstants<T>& k, BatchState<T>& st, const StepOptions& opts, int b0, int b1,
                 const ModelLanes<T>* lanes) {
  if (lanes) {
    if (lanes->padded < st.padded() || lanes->v.size() != static_cast<std::size_t>(ModelLanes<T>::kNumFields) * lanes->padded)
      throw std::invalid_argument("step_blocks: ModelLanes not sized for this batch");
    step_blocks_impl<T, true>(k, st, opts, b0, b1, lanes);
  } else {
    step_blocks_impl<T, false>(k, st, opts, b0, b1, nullptr);
  }
}

template <class T>
int step(const KernelConstants<T>& k, BatchState<T>& st, const StepOptions& opts, int threads) {
  if (!(opts.h > 0)) throw std::invalid_argument("step: h must be > 0");
  const int nb = st.blocks();
  const int nt = threads > 0 ? threads : omp_get_max_threads();
  int flagged = 0;
#pragma omp parallel num_threads(nt) reduction(+ : flagged)
  {
    // Static, contiguous partition of whole blocks: each vessel's arithmetic is independent of it.
    const int t = omp_get_thread_num(), T_ = omp_get_num_threads();
    const int b0 = static_cast<int>(static_cast<long long>(nb) * t / T_);
    const int b1 = static_cast<int>(static_cast<long long>(nb) * (t + 1) / T_);
    step_blocks(k, st, opts, b0, b1);
    const int i1 = std::min(b1 * kBlock, st.size());
    for (int i = b0 * kBlock; i < i1; ++i) flagged += st.nonfinite[i];
  }
  return flagged;
}

template KernelConstants<float> make_kernel_constants<float>(const OtterModel&);
template KernelConstants<double> make_kernel_constants<double>(const OtterModel&);
template void step_blocks<float>(const KernelConstants<float>&, BatchState<float>&, const StepOptions&, int, int,
                                 const ModelLanes<float>*);
template void step_blocks<double>(const KernelConstants<double>&, BatchState<double>&, const StepOptions&, int, int,
                                  const ModelLanes<double>*);
template struct ModelLanes<float>;
template struct ModelLanes<double>;
template int step<float>(const KernelConstants<float>&, BatchState<float>&, const StepOptions&, int);
template int step<double>(const KernelConstants<double>&, BatchState<double>&, const StepOptions&, int);

// ---------------------------------------------------------------------------------------------
// Dense reference (tests only): the spec's matrix form, one vessel, double.

namespace {
Mat3 Rzyx(double phi, double theta, double psi) {
  const double cphi = std::cos(phi), sphi = std::sin(phi), cth = std::cos(theta), sth = std::sin(theta),
               cpsi = std::cos(psi), spsi = std::sin(psi);
  Mat3 R;
  R << cpsi * cth, -spsi * cphi + cpsi * sth * sphi, spsi * sphi + cpsi * cphi * sth,  //
      spsi * cth, cpsi * cphi + sphi * sth * spsi, -cpsi * sphi + sth * spsi * cphi,   //
      -sth, cth * sphi, cth * cphi;
  return R;
}

// g_0 of §4.4 for attitude (phi, theta, psi).
Vec6 payload_g0(const OtterModel& md, double phi, double theta, double psi) {
  const Vec3 f = Rzyx(phi, theta, psi).transpose() * Vec3(0, 0, md.p.mp * md.p.g);
  Vec6 g0;
  g0 << f, md.p.rp.cross(f);
  return g0;
}
}  // namespace

double propeller_thrust(const OtterModel& md, double n) {
  const double ns = std::min(std::max(n, md.n_min), md.n_max);
  return (ns > 0 ? md.p.k_pos : md.p.k_neg) * ns * std::abs(ns);
}

Derivatives derivatives_reference(const OtterModel& md, const VesselState& s, const double n_cmd[2],
                                  double V_c, double beta_c, PropellerModel prop) {
  Vec6 eta, nu;
  for (int i = 0; i < 6; ++i) {
    eta(i) = s.eta[i];
    nu(i) = s.nu[i];
  }
  const double psi = eta(5);
  const double u_c = V_c * std::cos(beta_c - psi), v_c = V_c * std::sin(beta_c - psi);
  Vec6 nu_c = Vec6::Zero();
  nu_c << u_c, v_c, 0, 0, 0, 0;
  const Vec6 nu_r = nu - nu_c;
  const Vec3 w = nu.segment<3>(3);
  Vec6 nu_c_dot = Vec6::Zero();
  nu_c_dot(0) = w(2) * v_c;
  nu_c_dot(1) = -w(2) * u_c;

  // C_RB = H(rg)^T blockdiag(m S(w), -S(Ig w)) H(rg), times nu_r.
  Mat6 CRB_CG = Mat6::Zero();
  CRB_CG.block<3, 3>(0, 0) = md.m_tot * skew(w);
  CRB_CG.block<3, 3>(3, 3) = -skew(md.Ig * w);
  const Mat6 H = transform_H(md.rg);
  const Mat6 C_RB = H.transpose() * CRB_CG * H;
  // C_A = m2c(M_A, nu_r).
  const Vec3 a = md.M_A.block<3, 3>(0, 0) * nu_r.head<3>() + md.M_A.block<3, 3>(0, 3) * nu_r.tail<3>();
  const Vec3 b = md.M_A.block<3, 3>(3, 0) * nu_r.head<3>() + md.M_A.block<3, 3>(3, 3) * nu_r.tail<3>();
  Mat6 C_A = Mat6::Zero();
  C_A.block<3, 3>(0, 3) = -skew(a);
  C_A.block<3, 3>(3, 0) = -skew(a);
  C_A.block<3, 3>(3, 3) = -skew(b);
  const Mat6 C = C_RB + C_A;

  const double n1 = prop == PropellerModel::instant ? n_cmd[0] : s.n_act[0];
  const double n2 = prop == PropellerModel::instant ? n_cmd[1] : s.n_act[1];
  const double T1 = propeller_thrust(md, n1), T2 = propeller_thrust(md, n2);
  Vec6 tau = Vec6::Zero();
  tau(0) = T1 + T2;
  tau(5) = T1 == T2 ? -(md.p.l1 + md.p.l2) * T1 : -md.p.l1 * T1 - md.p.l2 * T2;

  Vec6 tau_damp = -(md.D_diag.asDiagonal() * nu_r);
  tau_damp(5) -= md.p.yaw_nl * md.D_diag(5) * std::abs(nu_r(5)) * nu_r(5);

  double Yh = 0, Nh = 0, xL = -md.p.L / 2;
  const double dx = md.p.L / (md.cf_n - 1);
  for (int i = 0; i < md.cf_n; ++i) {
    const double Ucf = std::abs(nu_r(1) + xL * nu_r(5)) * (nu_r(1) + xL * nu_r(5));
    Yh -= 0.5 * md.p.rho_cf * md.T * md.Cd_2D * Ucf * dx;
    Nh -= 0.5 * md.p.rho_cf * md.T * md.Cd_2D * xL * Ucf * dx;
    xL += dx;
  }
  Vec6 tau_cf = Vec6::Zero();
  tau_cf(1) = Yh;
  tau_cf(5) = Nh;

  const Vec6 sum = tau + tau_damp + tau_cf - C * nu_r - md.G * eta + payload_g0(md, eta(3), eta(4), eta(5));
  Derivatives d;
  d.nu_dot = nu_c_dot + md.Minv * sum;
  for (int i = 0; i < 2; ++i) {
    const double ns = std::min(std::max(s.n_act[i], md.n_min), md.n_max);
    d.n_dot[i] = prop == PropellerModel::instant ? 0.0 : (n_cmd[i] - ns) / md.p.T_n;
  }
  return d;
}

namespace {
// Solve F(z, phi, theta) = rows (z, phi, theta) of [g_0(eta) - G eta] = 0 by Newton's method with a
// finite-difference Jacobian from e0.
Equilibrium solve_equilibrium(const OtterModel& md, const Vec3& e0) {
  auto F = [&](const Vec3& e) {
    Vec6 eta = Vec6::Zero();
    eta(2) = e(0);
    eta(3) = e(1);
    eta(4) = e(2);
    const Vec6 r = payload_g0(md, e(1), e(2), 0.0) - md.G * eta;
    return Vec3(r(2), r(3), r(4));
  };
  auto jacobian = [&](const Vec3& e) {
    Mat3 J;
    for (int j = 0; j < 3; ++j) {
      Vec3 de = Vec3::Zero();
      de(j) = 1e-7;
      J.col(j) = (F(e + de) - F(e - de)) / 2e-7;
    }
    return J;
  };
  Vec3 e = e0;
  for (int it = 0; it < 50; ++it) {
    const Vec3 f = F(e);
    if (f.norm() < 1e-12) return {e(0), e(1), e(2)};
    e -= jacobian(e).fullPivLu().solve(f);
    if (!e.allFinite()) break;
  }
  if (F(e).norm() < 1e-9) return {e(0), e(1), e(2)};
  throw std::runtime_error("hydrostatic_equilibrium: Newton did not converge");
}
}  // namespace

Equilibrium hydrostatic_equilibrium(const OtterModel& md) { return solve_equilibrium(md, Vec3::Zero()); }

Equilibrium hydrostatic_equilibrium(const OtterModel& md, const Equilibrium& start) {
  // Newton's method with the analytic Jacobian (one evaluation of F and J per step; this runs at
  // every episode start of a randomised env): F(z, phi, theta) = rows (z, phi, theta) of
  // g_0 - G eta, with f_p = W [-s_theta, c_theta s_phi, c_theta c_phi], W = m_p g, and
  // g_0 = [f_p ; rp x f_p] (§4.4).
  const double W = md.p.mp * md.p.g, rp0 = md.p.rp(0), rp1 = md.p.rp(1), rp2 = md.p.rp(2);
  const Mat3 Gs = md.G.block<3, 3>(2, 2);
  Vec3 e(start.z, start.phi, start.theta);
  for (int it = 0; it < 50; ++it) {
    const double sf = std::sin(e(1)), cf = std::cos(e(1)), st = std::sin(e(2)), ct = std::cos(e(2));
    const double f0 = -W * st, f1 = W * ct * sf, f2 = W * ct * cf;
    const Vec3 F = Vec3(f2, rp1 * f2 - rp2 * f1, rp2 * f0 - rp0 * f2) - Gs * e;
    if (F.norm() < 1e-12) return {e(0), e(1), e(2)};
    // d f / d phi and d f / d theta (f0 does not depend on phi).
    const double f1_p = W * ct * cf, f1_t = -W * st * sf, f2_p = -W * ct * sf, f2_t = -W * st * cf, f0_t = -W * ct;
    Mat3 J;
    J << 0, f2_p, f2_t,                                  //
        0, rp1 * f2_p - rp2 * f1_p, rp1 * f2_t - rp2 * f1_t,  //
        0, -rp0 * f2_p, rp2 * f0_t - rp0 * f2_t;
    J -= Gs;
    e -= J.partialPivLu().solve(F);
    if (!e.allFinite()) break;
  }
  // Not converged from this start: the general solver from level attitude.
  return hydrostatic_equilibrium(md);
}

}  // namespace otter
