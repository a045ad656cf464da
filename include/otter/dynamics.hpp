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
  T Minv_lon_lat[3][3];            // rows (u, w, q), columns (v, p, r): zero for the nominal
  T Minv_lat_lon[3][3];            // model, non-zero when the payload sits off the centreline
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

// Per-vessel model constants for model uncertainty ([randomize], docs/docking-task.md §12): the
// KernelConstants that a drawn model changes, one array per constant over the padded batch,
// field-major: value f of vessel i at v[f * stride + i] (stride = padded batch size, a multiple of
// kBlock). The kernel reads these per lane instead of the shared KernelConstants, and then also
// applies the lon/lat cross blocks of M^-1 (a payload off the centreline couples them). Mutable
// per-episode data (the model stays read-only); set a lane with set_lane().
template <class T>
struct ModelLanes {
  enum Field : int {
    kMtot = 0,              // m_tot [kg]
    kRg = 1,                // rg[3] [m]
    kIg = 4,                // Ig[3][3] row-major [kg m^2]
    kA3 = 13,               // A[3..5]: inertia-based added mass (A[0..2] use the hull mass only)
    kMinv = 16,             // M^-1, full 6x6 row-major, (u, v, w, p, q, r) order
    kG33 = 52, kG44 = 53,   // G(3,3), G(4,4) (roll, pitch restoring; the heave terms stay)
    kD = 54,                // D[6]
    kYawNl = 60,            // yaw_nl * D66
    kMpG = 61,              // m_p g [N]
    kRp = 62,               // rp[3] [m]
    kKpos1 = 65, kKneg1 = 66, kKpos2 = 67, kKneg2 = 68,  // thrust coefficients, left and right
    kCf = 69,               // cross-flow constant 0.5 rho_cf T Cd_2D dx (the draft follows m_tot)
    kNumFields = 70
  };
  int stride = 0;
  AlignedVector<T> v;
  void resize(int padded) {
    stride = padded;
    v.assign(static_cast<std::size_t>(kNumFields) * padded, T(0));
  }
  T get(int f, int i) const { return v[static_cast<std::size_t>(f) * stride + i]; }
  // Vessel i gets k's model constants with per-propeller thrust coefficients (k_pos1, k_neg1) for
  // the left and (k_pos2, k_neg2) for the right propeller.
  void set_lane(int i, const KernelConstants<T>& k, T k_pos1, T k_neg1, T k_pos2, T k_neg2);
};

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
//
// lanes (null: the shared model): per-vessel model constants (ModelLanes) that replace k's, each
// lane its own model; k then supplies only what no drawn model changes (strip positions, limits,
// T_n, lever arms, the hull's added mass). A lane holding k's own values steps bit for bit as
// without lanes when the cross blocks of M^-1 are zero.
template <class T>
void step_blocks(const KernelConstants<T>& k, BatchState<T>& state, const StepOptions& opts,
                 int block_begin, int block_end, const ModelLanes<T>* lanes = nullptr);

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
