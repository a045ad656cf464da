// Batched Otter dynamics: the reference's forces (model spec §4) in closed form and its
// semi-implicit Euler (§5), over structure-of-arrays state. Knows nothing of rewards, RNG or
// episodes.
#pragma once

#include "otter/batch_state.hpp"
#include "otter/config.hpp"
#include "otter/model.hpp"

namespace otter {

// The model's constants cast to the kernel's precision T, laid out for the closed-form step.
// Built once from an OtterModel; read-only.
template <class T>
struct KernelConstants {
  T m_tot, rg[3], Ig[3][3];        // mass [kg], CG [m], inertia as coded [kg m^2]
  T A[6];                          // diagonal of M_A
  T Minv_lon[3][3];                // M^-1 restricted to (u, w, q), §3
  T Minv_lat[3][3];                // M^-1 restricted to (v, p, r)
  T G22, G24, G33, G42, G44;       // non-zeros of G (zero-based indices 2 = z, 3 = phi, 4 = theta)
  T D[6];                          // diagonal of D
  T yaw_nl_D66;                    // yaw_nl * D66
  T mp_g, rp[3];                   // payload weight [N] and position [m]
  T k_pos, k_neg, l1, l2;          // thrust coefficients and lever arms
  T n_max, n_min;                  // propeller limits [rad/s]
  T inv_T_n;                       // 1 / T_n [1/s]
  T cf_const;                      // 0.5 rho_cf T Cd_2D dx
  T cf_x[64];                      // strip positions
  int cf_n;
};

template <class T>
KernelConstants<T> make_kernel_constants(const OtterModel& model);

struct StepOptions {
  double h = 0.02;                 // step [s]
  int substeps = 1;                // each of h / substeps, same command
  PropellerModel propeller = PropellerModel::lag;
};
// The step of a task's [sim] table.
inline StepOptions step_options(const SimConfig& sim) {
  StepOptions o;
  o.h = sim.h;
  o.substeps = sim.substeps;
  o.propeller = sim.propeller;
  return o;
}

// Advance blocks [block_begin, block_end) of the batch by one step of opts.h, using the commands in
// state.n_cmd. Thread-free: callers parallelise over blocks. Sets state.nonfinite per vessel.
template <class T>
void step_blocks(const KernelConstants<T>& k, BatchState<T>& state, const StepOptions& opts,
                 int block_begin, int block_end);

// Advance the whole batch, in parallel over blocks with `threads` OpenMP threads (0 = all).
// Results are bitwise identical for any thread count. Returns the number of vessels flagged
// non-finite in this step.
template <class T>
int step(const KernelConstants<T>& k, BatchState<T>& state, const StepOptions& opts, int threads = 0);

// Time derivative of nu (§4.9) and of the propeller state for one vessel, in double, written
// straight from the spec's matrix form (dense C_RB via H, m2c, dense M^-1). The reference path for
// tests of the closed-form kernel; not used for simulation.
struct Derivatives {
  Vec6 nu_dot;
  double n_dot[2];
};
Derivatives derivatives_reference(const OtterModel& model, const VesselState& s, const double n_cmd[2],
                                  double V_c, double beta_c, PropellerModel prop);

// Hydrostatic equilibrium (§7): z, phi, theta with zero velocity such that rows z, phi, theta of
// G eta equal g_0(eta). Newton's method; throws if it does not converge.
struct Equilibrium {
  double z, phi, theta;
};
Equilibrium hydrostatic_equilibrium(const OtterModel& model);

// Thrust of one propeller [N] for shaft speed n [rad/s], after clamping to [n_min, n_max] (§4.5).
double propeller_thrust(const OtterModel& model, double n);

}  // namespace otter
