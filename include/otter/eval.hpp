// Evaluation of docking policies (docs/docking-task.md §10): the suites, a scenario-file
// parser, a batched runner over DockingEnv that records per-step trajectories, per-episode
// metrics, a summary with a Wilson interval, and the writers of summary.json, episodes.csv and
// trajectories/ep_XXXX.csv. No LibTorch here: a policy is anything implementing `Policy`
// (train/include/otter_rl/eval_policy.hpp adapts checkpoints; ScriptedPolicy is a baseline).
//
// Conventions (documented choices):
// * Angles in files and reports are degrees; EpisodeInit and the runner use radians.
// * A trajectory of an episode of T control steps has T + 1 rows: row 0 is the initial state,
//   row k the true state after step k together with the action of step k (the policy's raw
//   output) and the propeller commands it was mapped to (after the env's sanitising: non-finite
//   -> 0, clipped to [-1, 1]). Row 0 holds the initial propeller state and no action (0).
// * Thrust smoothness: mean over k = 2..T and both propellers of |n_cmd,k - n_cmd,k-1| / h
//   [rad/s^2] (the first command is not differenced against the initial state). NaN if T < 2.
// * Saturated step: a step k in 1..T where either propeller command is at n_max or n_min.
// * Finals are the true state at the end of the episode (row T); abs(e_psi) in degrees.
// * Noise: the episodes that share a seed run in one DockingEnv seeded with it, one env per
//   episode in input order, so an episode's sensor noise depends on (seed, its position among the
//   episodes with that seed). Without a `seed` column every episode uses the run's seed.
#pragma once

#include <cstdint>
#include <functional>
#include <optional>
#include <stdexcept>
#include <string>
#include <vector>

#include "otter/config.hpp"
#include "otter/docking_env.hpp"

namespace otter::eval {

// ---- Suites ----------------------------------------------------------------------------------

struct Scenario {
  EpisodeInit init;                    // radians
  std::optional<std::uint64_t> seed;   // the `seed` column of a scenario file, if any
  std::string group;                   // episodes plotted/summarised together (e.g. "Vc0.4_b180")
  int start = 0;                       // number of the start in the thesis's table (1-based), 0 = none
  int line = 0;                        // line in the scenario file (0 = built-in suite)
};

struct Suite {
  std::string name;                    // "thesis-7.1", ..., or "scenarios"
  std::string description;
  std::vector<Scenario> episodes;
};

struct SuiteOptions {
  std::optional<double> current_speed;    // [m/s]; thesis-7.2: run only this current setting
  std::optional<double> current_dir_deg;  // [deg]
  int episodes = 1000;                    // random suite
  std::uint64_t seed = 1;                 // draws of u0, case-2 starts, random suite
};

// Any problem with a suite request or a scenario file; what() names the file, line and column.
struct EvalError : std::runtime_error {
  using std::runtime_error::runtime_error;
};

std::vector<std::string> suite_names();
// The suites of docking-task.md §10. `cfg` supplies the training distribution of `random`.
// thesis-7.1 and thesis-case2 have no current unless one is given; thesis-7.2 runs every current
// setting of the thesis (46 episodes, groups per setting) unless both --current options are given;
// current-grid ignores them. Throws EvalError for an unknown name or a half-given current.
Suite make_suite(const std::string& name, const SuiteOptions& opt, const TaskConfig& cfg);

// Scenario CSV: a header naming the columns x0,y0,psi0_deg,u0,current_speed,current_dir_deg (any
// order) and optionally seed; one episode per row; blank lines and lines starting with '#' are
// skipped. Errors: "SOURCE:LINE:COL: message" (COL = 1-based field number, column name given).
Suite parse_scenarios_csv(const std::string& text, const std::string& source = "<string>");
Suite load_scenarios_csv(const std::string& path);
// Throws EvalError if a start is outside the operating area of cfg (names the episode and line).
void check_suite(const Suite& suite, const TaskConfig& cfg);

// ---- Trajectories and metrics ------------------------------------------------------------------

struct TrajRow {
  double t;                       // [s]
  double x, y, psi;               // [m], [m], [rad]
  double u, v, r;                 // [m/s], [m/s], [rad/s]
  double e_d, e_psi;              // [m], [rad]
  double n_left, n_right;         // commanded propeller speeds [rad/s]
  double a_left, a_right;         // the policy's raw actions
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
  double success_rate = 0;
  Interval wilson{0, 1};
};

struct Summary {
  int episodes = 0;
  int docked = 0, out_of_bounds = 0, step_limit = 0, diverged = 0;
  double success_rate = 0;
  Interval wilson{0, 1};
  Stat final_e_d, final_x, final_u, final_abs_e_psi_deg;  // over all episodes
  Stat time_to_dock;                                      // over docked episodes
  Stat mean_abs_dn_dt, saturated_fraction, max_abs_u, steps;
  std::vector<GroupSummary> groups;                       // in order of first appearance
};
Summary summarize(const Suite& suite, const std::vector<EpisodeMetrics>& m);

// ---- Policies ----------------------------------------------------------------------------------

// A batch policy: raw observations (as the env gives them) -> actions in [-1, 1].
class Policy {
 public:
  virtual ~Policy() = default;
  virtual std::string name() const = 0;
  // obs: n x obs_dim (row-major), actions: n x 2. keys[k] (may be ignored) is a counter-based key
  // unique to row k's (episode, step), for policies that draw noise: use rng::Stream{keys[k]}.
  virtual void act(const float* obs, int n, float* actions, const std::uint64_t* keys) = 0;
  // Expected observation size (-1: any).
  virtual int obs_dim() const { return -1; }
};

// A scripted reference controller: two legs of line-of-sight guidance, first to an approach point
// 3.5 m up the line into the dock (the ground track of a 0.12 m/s final approach in the measured
// current, x2 observations only; pulled inside the area), then along that line (lookahead 1.5 m),
// heading kept within 40 deg of psi_d inside 3.5 m of the dock; surge/yaw feedback with a
// steady-thrust feed-forward.
// Desired surge 1.0 m/s far out, ramping to 0.12 m/s between e_d = 4.5 and 2.5 m. Decodes the
// scaled observation with the task's constants; deterministic.
class ScriptedPolicy final : public Policy {
 public:
  explicit ScriptedPolicy(const TaskConfig& cfg);
  std::string name() const override { return "scripted"; }
  void act(const float* obs, int n, float* actions, const std::uint64_t* keys) override;
  int obs_dim() const override { return obs_dim_; }

 private:
  task::TaskConstants tc_;
  ObsConfig oc_;
  int obs_dim_;
  double D11_, k_pos_, k_neg_, n_max_, n_min_;
};

// ---- Running -----------------------------------------------------------------------------------

struct RunOptions {
  std::uint64_t seed = 1;        // env seed of episodes without their own
  int threads = 1;               // DockingEnv threads
  bool keep_trajectories = true; // keep every trajectory in RunResult
  // Called once per episode as it ends (in the order they end), e.g. to write its CSV.
  std::function<void(int episode, const Trajectory&, const EpisodeMetrics&)> on_episode;
};

struct RunResult {
  std::vector<EpisodeMetrics> episodes;      // input order
  std::vector<Trajectory> trajectories;      // input order (empty if !keep_trajectories)
  InputCounters counters;                    // summed over the envs used
  std::int64_t env_steps = 0;                // vessel-steps simulated (incl. finished envs)
  double wall_s = 0;
};

// Runs every episode of `suite` once with `policy` (batched, one DockingEnv per distinct seed).
RunResult run_suite(const TaskConfig& cfg, const Suite& suite, Policy& policy, const RunOptions& opt);

// ---- Writers -----------------------------------------------------------------------------------

struct RunInfo {
  std::string suite, policy, policy_kind;  // policy: path or "scripted"; kind: "checkpoint"/"scripted"
  std::int64_t policy_global_step = -1;    // of a checkpoint (-1 unknown)
  bool deterministic = true;
  std::uint64_t seed = 1;
  int threads = 1;
  std::string config_toml;                 // the resolved task config the episodes ran with
  std::string config_name;
  std::string command_line;
};

std::string episodes_csv(const Suite& suite, const std::vector<EpisodeMetrics>& m);
std::string trajectory_csv(const Trajectory& traj);
std::string summary_json(const RunInfo& info, const Summary& s, const RunResult& r);
// Writes DIR/summary.json, DIR/episodes.csv and (if r has them) DIR/trajectories/ep_XXXX.csv.
void write_outputs(const std::string& dir, const RunInfo& info, const Suite& suite, const RunResult& r);
std::string trajectory_filename(int episode);  // "ep_0007.csv"
void write_text_file(const std::string& path, const std::string& text);  // throws EvalError

// Runs the plot script (tools/plot_eval.py) on DIR with Debian's python3 (env OTTER_PYTHON overrides
// /usr/bin/python3, OTTER_PLOT_SCRIPT the script). Returns true if plots were made; otherwise
// prints a warning to stderr and returns false (missing python or matplotlib is not an error).
bool make_plots(const std::string& dir, const std::string& script = "", bool quiet = false);
std::string default_plot_script();

}  // namespace otter::eval
