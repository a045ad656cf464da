// A plain array-of-structs baseline for the benchmarks: one vessel at a time, scalar code written
// straight from the model spec (§4 forces in closed form, §5 semi-implicit Euler) with std::sin /
// std::cos, in the precision T. It computes the same step as src/dynamics.cpp (the same constants,
// KernelConstants<T>), so the two can be compared for speed and checked against each other; it is
// not used by the simulator.
#pragma once

#include <algorithm>
#include <cmath>

#include "otter/dynamics.hpp"

namespace otter::bench {

template <class T>
struct VesselT {
  T eta[6] = {0, 0, 0, 0, 0, 0};  // x, y, z, phi, theta, psi
  T nu[6] = {0, 0, 0, 0, 0, 0};   // u, v, w, p, q, r
  T n[2] = {0, 0};                // propeller state
  T n_cmd[2] = {0, 0};            // command held over the step
  T cur_n = 0, cur_e = 0;         // current, NED components [m/s]
};
using Vessel = VesselT<double>;

// One step of h for one vessel.
template <class T>
inline void aos_step(const KernelConstants<T>& k, VesselT<T>& s, T h, bool instant) {
  const T phi = s.eta[3], theta = s.eta[4], psi = s.eta[5];
  const T cphi = std::cos(phi), sphi = std::sin(phi);
  const T cth = std::cos(theta), sth = std::sin(theta);
  const T cpsi = std::cos(psi), spsi = std::sin(psi);

  // §4.1 relative velocity.
  const T u_c = s.cur_n * cpsi + s.cur_e * spsi;
  const T v_c = s.cur_e * cpsi - s.cur_n * spsi;
  T nu_r[6];
  for (int i = 0; i < 6; ++i) nu_r[i] = s.nu[i];
  nu_r[0] -= u_c;
  nu_r[1] -= v_c;
  const T p = s.nu[3], q = s.nu[4], r = s.nu[5];
  const T w[3] = {p, q, r};

  // §4.5 thrust.
  T thr[2];
  for (int j = 0; j < 2; ++j) {
    T n = instant ? s.n_cmd[j] : s.n[j];
    n = std::min(std::max(n, k.n_min), k.n_max);
    s.n[j] = n;  // clamped state (updated below for the lag model)
    thr[j] = (n > 0 ? k.k_pos : k.k_neg) * n * std::abs(n);
  }
  T tau[6] = {thr[0] + thr[1], 0, 0, 0, 0, -k.l1 * thr[0] - k.l2 * thr[1]};

  auto cross = [](const T* a, const T* b, T* c) {
    c[0] = a[1] * b[2] - a[2] * b[1];
    c[1] = a[2] * b[0] - a[0] * b[2];
    c[2] = a[0] * b[1] - a[1] * b[0];
  };
  // §4.2 rigid-body Coriolis: f = m (w x v_r + w x (w x rg)), moment rg x f + w x (Ig w).
  T wv[3], wrg[3], wwrg[3], f[3], Iw[3], rgf[3], wIw[3];
  cross(w, nu_r, wv);
  cross(w, k.rg, wrg);
  cross(w, wrg, wwrg);
  for (int i = 0; i < 3; ++i) f[i] = k.m_tot * (wv[i] + wwrg[i]);
  for (int i = 0; i < 3; ++i) Iw[i] = k.Ig[i][0] * p + k.Ig[i][1] * q + k.Ig[i][2] * r;
  cross(k.rg, f, rgf);
  cross(w, Iw, wIw);
  // §4.3 added-mass Coriolis: [w x a ; v_r x a + w x b].
  T a[3], b[3], wa[3], va[3], wb[3];
  for (int i = 0; i < 3; ++i) {
    a[i] = k.A[i] * nu_r[i];
    b[i] = k.A[3 + i] * w[i];
  }
  cross(w, a, wa);
  cross(nu_r, a, va);
  cross(w, b, wb);
  T Cnu[6];
  for (int i = 0; i < 3; ++i) {
    Cnu[i] = f[i] + wa[i];
    Cnu[3 + i] = rgf[i] + wIw[i] + va[i] + wb[i];
  }

  // §4.6 damping.
  T damp[6];
  for (int i = 0; i < 6; ++i) damp[i] = -k.D[i] * nu_r[i];
  damp[5] -= k.yaw_nl_D66 * std::abs(nu_r[5]) * nu_r[5];

  // §4.7 cross-flow.
  T Ycf = 0, Ncf = 0;
  for (int i = 0; i < k.cf_n; ++i) {
    const T vi = nu_r[1] + k.cf_x[i] * nu_r[5];
    const T U = k.cf_const * vi * std::abs(vi);
    Ycf -= U;
    Ncf -= k.cf_x[i] * U;
  }

  // §4.8 restoring; §4.4 payload.
  T Geta[6] = {0, 0, k.G22 * s.eta[2] + k.G24 * theta, k.G33 * phi, k.G42 * s.eta[2] + k.G44 * theta, 0};
  const T fp[3] = {-k.mp_g * sth, k.mp_g * cth * sphi, k.mp_g * cth * cphi};
  T mp[3];
  cross(k.rp, fp, mp);

  T sum[6];
  for (int i = 0; i < 6; ++i) sum[i] = tau[i] + damp[i] - Cnu[i] - Geta[i];
  for (int i = 0; i < 3; ++i) {
    sum[i] += fp[i];
    sum[3 + i] += mp[i];
  }
  sum[1] += Ycf;
  sum[5] += Ncf;

  // nu_dot = nu_c_dot + M^-1 sum (two 3x3 blocks).
  const int lon[3] = {0, 2, 4}, lat[3] = {1, 3, 5};
  T nu_dot[6];
  for (int i = 0; i < 3; ++i) {
    nu_dot[lon[i]] = k.Minv_lon[i][0] * sum[0] + k.Minv_lon[i][1] * sum[2] + k.Minv_lon[i][2] * sum[4];
    nu_dot[lat[i]] = k.Minv_lat[i][0] * sum[1] + k.Minv_lat[i][1] * sum[3] + k.Minv_lat[i][2] * sum[5];
  }
  nu_dot[0] += r * v_c;
  nu_dot[1] -= r * u_c;

  // §5: velocity first, then position/attitude with the new velocity and the old attitude.
  for (int i = 0; i < 6; ++i) s.nu[i] += h * nu_dot[i];
  if (instant) {
    s.n[0] = s.n_cmd[0];
    s.n[1] = s.n_cmd[1];
  } else {
    for (int j = 0; j < 2; ++j) s.n[j] += h * ((s.n_cmd[j] - s.n[j]) * k.inv_T_n);
  }
  const T R[3][3] = {{cpsi * cth, -spsi * cphi + cpsi * sth * sphi, spsi * sphi + cpsi * cphi * sth},
                     {spsi * cth, cpsi * cphi + sphi * sth * spsi, -cpsi * sphi + sth * spsi * cphi},
                     {-sth, cth * sphi, cth * cphi}};
  for (int i = 0; i < 3; ++i) s.eta[i] += h * (R[i][0] * s.nu[0] + R[i][1] * s.nu[1] + R[i][2] * s.nu[2]);
  const T tth = sth / cth;
  const T pn = s.nu[3], qn = s.nu[4], rn = s.nu[5];
  s.eta[3] += h * (pn + sphi * tth * qn + cphi * tth * rn);
  s.eta[4] += h * (cphi * qn - sphi * rn);
  s.eta[5] += h * (sphi / cth * qn + cphi / cth * rn);
}

}  // namespace otter::bench
