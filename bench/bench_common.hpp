// Shared set-up for the benchmarks: a case-3 fleet at its initial-state distribution and pools of
// counter-based random actions (rng.hpp, purpose kPolicy), so every run steps the same work.
#pragma once

#include <cstdint>
#include <vector>

#include "otter/batch_state.hpp"
#include "otter/config.hpp"
#include "otter/docking_task.hpp"
#include "otter/dynamics.hpp"
#include "otter/rng.hpp"

namespace otter::bench {

// Realistic case 3 (measured current, DVL): the TaskConfig defaults.
inline TaskConfig case3_config() { return TaskConfig{}; }

inline StepOptions step_options(const TaskConfig& c) { return otter::step_options(c.sim); }

// Vessel i's initial state drawn as the env does (task::draw_init, §2, §3, episode 0), at the
// hydrostatic equilibrium.
inline VesselState initial_state(const task::TaskConstants& tc, const Equilibrium& eq, std::uint64_t seed, int i,
                                 double& V_c, double& beta_c) {
  const EpisodeInit in = task::draw_init(tc, rng::Stream::make(seed, static_cast<std::uint64_t>(i), 0, rng::kInit));
  VesselState v;
  v.eta[0] = in.x0;
  v.eta[1] = in.y0;
  v.eta[2] = eq.z;
  v.eta[3] = eq.phi;
  v.eta[4] = eq.theta;
  v.eta[5] = in.psi0;
  v.nu[0] = in.u0;
  V_c = in.V_c;
  beta_c = in.beta_c;
  return v;
}

template <class T>
void init_fleet(BatchState<T>& st, const TaskConfig& c, const OtterModel& md, std::uint64_t seed) {
  const Equilibrium eq = hydrostatic_equilibrium(md);
  const task::TaskConstants tc = task::TaskConstants::from(c);  // derived once for the fleet
  for (int i = 0; i < st.size(); ++i) {
    double V_c, beta_c;
    st.set_vessel(i, initial_state(tc, eq, seed, i, V_c, beta_c));
    st.set_current(i, V_c, beta_c);
  }
}

// A normalised action in [-1, 1] for env i, step k, propeller j.
inline float random_action(std::uint64_t seed, int i, int k, int j) {
  return rng::random_action(seed, static_cast<std::uint64_t>(i), static_cast<std::uint64_t>(k), j);
}

// `steps` rows of N x 2 interleaved normalised actions (what VecEnv::step takes).
inline std::vector<std::vector<float>> action_pool(int n, int steps, std::uint64_t seed) {
  std::vector<std::vector<float>> pool(steps, std::vector<float>(2 * static_cast<std::size_t>(n)));
  for (int k = 0; k < steps; ++k)
    for (int i = 0; i < n; ++i)
      for (int j = 0; j < 2; ++j) pool[k][2 * i + j] = random_action(seed, i, k, j);
  return pool;
}

// Normalised action -> shaft speed (§6), as DockingEnv::action_to_n.
inline double action_to_n(const OtterModel& md, double a) { return a >= 0 ? a * md.n_max : -a * md.n_min; }

}  // namespace otter::bench
