// Per-step trajectories of evaluated episodes, per-episode metrics, the Wilson interval and the
// suite summary (conventions: otter/eval.hpp).
#pragma once

#include <cstdint>
#include <limits>
#include <string>
#include <vector>

#include "otter/eval/suite.hpp"
#include "otter/docking_task.hpp"

namespace otter::eval {

struct TrajRow {
  double t;                       // [s]
  double x, y, psi;               // [m], [m], [rad]
  double u, v, r;                 // [m/s], [m/s], [rad/s]
  double e_d, e_psi;              // [m], [rad]
  double n_left, n_right;         // commanded propeller speeds [rad/s]
  double a_left, a_right;         // the policy's raw actions
  // Sensor faults active in the observation of this row ([faults]; DockingEnv::fault_flags(), bit k
  // FaultKind k: 1 position dropout, 2 outlier, 4 frozen heading, 8 DVL dropout), 0 without.
  unsigned faults = 0;
  // The true current that acted during the step into this row (DockingEnv::current_speed() and
  // current_dir() before step k; row 0: the episode's initial current, which acts during step 1):
  // speed [m/s] and the direction it flows towards [rad]. Constant over an episode unless
  // current.model = "gauss-markov".
  double current_speed = 0, current_dir = 0;
};
using Trajectory = std::vector<TrajRow>;

struct EpisodeMetrics {
  Outcome outcome = Outcome::running;
  int steps = 0;
  double seconds = 0;
  double ret = 0;                          // undiscounted return (from the env)
  double final_e_d = 0, final_x = 0, final_y = 0, final_u = 0, final_abs_e_psi_deg = 0;
  double time_to_dock = 0;                 // [s], NaN unless docked
  double mean_abs_dn_dt = 0;               // [rad/s^2], NaN if steps < 2
  double saturated_fraction = 0;           // of steps 1..T
  double max_abs_u = 0;                    // [m/s] peak abs(surge) over rows 0..T
  // Collisions with the dock's body (docs/docking-task.md §8; recorded in every evaluation, also
  // when dock.collision = "off"): how many began, and the time [s], speed over ground [m/s] and
  // position [m] of the first (NaN without one).
  int collisions = 0;
  double collision_t = std::numeric_limits<double>::quiet_NaN();
  double collision_speed = std::numeric_limits<double>::quiet_NaN();
  double collision_x = std::numeric_limits<double>::quiet_NaN();
  double collision_y = std::numeric_limits<double>::quiet_NaN();
  // Sensor faults ([faults].enabled): per FaultKind, events (outage onsets, outliers) and the
  // observations they were active in (DockingEnv::final_fault_record()); 0 without faults.
  int fault_events[4] = {0, 0, 0, 0};
  int fault_steps[4] = {0, 0, 0, 0};
  // [randomize].enabled (docs/docking-task.md §12): the Otter the episode drew, read from the env
  // at its start (DockingEnv::model_factors()): payload mass [kg], the payload's offset from its
  // nominal position in x and y [m], and the factors on the damping and on each propeller's thrust
  // coefficients [-] (1 = nominal). NaN when randomisation is off (model_drawn false).
  bool model_drawn = false;
  double payload_mass_kg = std::numeric_limits<double>::quiet_NaN();
  double payload_dx_m = std::numeric_limits<double>::quiet_NaN();
  double payload_dy_m = std::numeric_limits<double>::quiet_NaN();
  double damping_factor = std::numeric_limits<double>::quiet_NaN();
  double thrust_left_factor = std::numeric_limits<double>::quiet_NaN();
  double thrust_right_factor = std::numeric_limits<double>::quiet_NaN();
  std::uint64_t seed = 0;                  // env seed the episode ran with
};

// Metrics of one episode from its trajectory (T + 1 rows, see above). n_max, n_min: the
// propeller limits [rad/s] (a command within 1e-3 rad/s of one counts as saturated).
EpisodeMetrics compute_metrics(const Trajectory& traj, Outcome outcome, double h, double n_max,
                               double n_min);

// 95 % (z = 1.96) Wilson score interval of k successes in n trials. n == 0 gives [0, 1].
struct Interval {
  double lo, hi;
};
Interval wilson_interval(int k, int n, double z = 1.959963984540054);

// Mean and median of the finite values of a column (n = how many were finite; NaN if none).
struct Stat {
  double mean, median;
  int n;
};
Stat stat_of(std::vector<double> values);

struct GroupSummary {
  std::string name;
  double V_c = 0, beta_c_deg = 0;   // the group's current if all its episodes share one, else NaN
  int episodes = 0, docked = 0;
  int collided = 0;                 // episodes with a collision
  double success_rate = 0;
  Interval wilson{0, 1};
};

struct Summary {
  int episodes = 0;
  int docked = 0, out_of_bounds = 0, step_limit = 0, diverged = 0;
  int collision = 0;                // episodes ended by a collision (dock.collision = "fail")
  // Collisions with the dock's body, ended by one or not: episodes with at least one, how many
  // began in all, and the speed over ground at the first of each such episode.
  int collided = 0, collision_events = 0;
  Stat collision_speed;
  double max_collision_speed = 0;   // NaN without collisions
  // Sensor faults: per FaultKind, events over all episodes, and the episodes with at least one.
  int fault_events[4] = {0, 0, 0, 0};
  int fault_episodes[4] = {0, 0, 0, 0};
  double success_rate = 0;
  Interval wilson{0, 1};
  Stat final_e_d, final_x, final_u, final_abs_e_psi_deg;  // over all episodes
  Stat time_to_dock;                                      // over docked episodes
  Stat mean_abs_dn_dt, saturated_fraction, max_abs_u, steps;
  std::vector<GroupSummary> groups;                       // in order of first appearance
};
Summary summarize(const Suite& suite, const std::vector<EpisodeMetrics>& m);

}  // namespace otter::eval
