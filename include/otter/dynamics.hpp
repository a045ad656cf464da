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
// KernelConstants that a drawn model changes, structure of arrays within each block of kBlock
// vessels: value f of vessel i at v[(i / kBlock) kNumFields kBlock + f kBlock + i % kBlock], so a
// block's constants are one contiguous run of kNumFields x kBlock values (the kernel reads one
// stream, not one per constant). The kernel reads these per lane instead of the shared KernelConstants, and then also
// applies the lon/lat cross blocks of M^-1 (a payload off the centreline couples them). Mutable
// per-episode data (the model stays read-only); set a lane with set_lane().
template <class T>
struct ModelLanes {
  enum Field : int {
    kMtot = 0,              // m_tot [kg]
    kRg = 1,                // rg[3] [m]
    kIg = 4,                // Ig, symmetric: upper triangle row by row (sym3) [kg m^2]
    kA3 = 10,               // A[3..5]: inertia-based added mass (A[0..2] use the hull mass only)
    kMinv = 13,             // M^-1, symmetric 6x6 in (u, v, w, p, q, r) order: upper triangle (sym6)
    kG33 = 34, kG44 = 35,   // G(3,3), G(4,4) (roll, pitch restoring; the heave terms stay)
    kD = 36,                // D[6]
    kYawNl = 42,            // yaw_nl * D66
    kMpG = 43,              // m_p g [N]
    kRp = 44,               // rp[0], rp[1] [m] (the payload's height rp[2] is not drawn)
    kKpos1 = 46, kKneg1 = 47, kKpos2 = 48, kKneg2 = 49,  // thrust coefficients, left and right
    kCf = 50,               // cross-flow constant 0.5 rho_cf T Cd_2D dx (the draft follows m_tot)
    kNumFields = 51
  };
  // Index of entry (i, j) of a symmetric 3x3 or 6x6 matrix in its upper triangle.
  static constexpr int sym3(int i, int j) { return i <= j ? i * 3 - i * (i - 1) / 2 + (j - i) : sym3(j, i); }
  static constexpr int sym6(int i, int j) { return i <= j ? i * 6 - i * (i - 1) / 2 + (j - i) : sym6(j, i); }
  int padded = 0;  // vessels (a multiple of kBlock)
  AlignedVector<T> v;
  void resize(int padded_vessels) {
    padded = padded_vessels;
    v.assign(static_cast<std::size_t>(kNumFields) * padded_vessels, T(0));
  }
  static std::size_t index(int f, int i) {
    return static_cast<std::size_t>(i / kBlock) * (kNumFields * kBlock) + static_cast<std::size_t>(f) * kBlock + i % kBlock;
  }
  T get(int f, int i) const { return v[index(f, i)]; }
  // Vessel i gets k's model constants with per-propeller thrust coefficients (k_pos1, k_neg1) for
  // the left and (k_pos2, k_neg2) for the right propeller. Ig and M^-1 are stored once per pair
  // (i, j), i <= j (M = M^T, so M^-1 is symmetric; its float entries are, bit for bit, for the
  // nominal model) and k.rp[2] must be the shared model's (it is: the payload height is not drawn).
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
// The same from the guess `start` (the nominal model's equilibrium for a drawn model), by Newton's
// method with the analytic Jacobian (cheap: it runs at every episode start with [randomize]); a
// start that already solves it to 1e-12 is returned as it is. Falls back to the overload above.
Equilibrium hydrostatic_equilibrium(const OtterModel& model, const Equilibrium& start);

// Thrust of one propeller [N] for shaft speed n [rad/s], after clamping to [n_min, n_max] (§4.5).
double propeller_thrust(const OtterModel& model, double n);

}  // namespace otter
