// Evaluation suites (docs/docking-task.md §10): the built-in suites, scenario CSV files, and the
// check of a suite against a task config. Angles in files are degrees, in EpisodeInit radians.
#pragma once

#include <cstdint>
#include <optional>
#include <stdexcept>
#include <string>
#include <vector>

#include "otter/config.hpp"
#include "otter/docking_env.hpp"

namespace otter::eval {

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
  // The condition the suite runs its episodes under, applied to the task config by
  // suite_task_config(): varying-current switches current.model to "gauss-markov",
  // randomized-model switches randomize.enabled on.
  bool varying_current = false;
  bool randomized_model = false;
  // faults switches [faults].enabled on, at the config's [faults] strengths.
  bool faults = false;
};

// The task config `suite` runs under: `cfg` with the suite's condition applied (validated; the
// strengths of the condition are cfg's keys, so --set changes them).
TaskConfig suite_task_config(const Suite& suite, const TaskConfig& cfg);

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
// current-grid ignores them; varying-current is current-grid's 270 episodes under the
// Gauss-Markov current of cfg's [current] keys, randomized-model the same under the model
// uncertainty of cfg's [randomize] keys (each episode its own drawn Otter), faults the same under
// the sensor faults of cfg's [faults] keys (switched on). Throws EvalError for an unknown name or a
// half-given current.
Suite make_suite(const std::string& name, const SuiteOptions& opt, const TaskConfig& cfg);

// Scenario CSV: a header naming the columns x0,y0,psi0_deg,u0,current_speed,current_dir_deg (any
// order) and optionally seed; one episode per row; blank lines and lines starting with '#' are
// skipped. Errors: "SOURCE:LINE:COL: message" (COL = 1-based field number, column name given).
Suite parse_scenarios_csv(const std::string& text, const std::string& source = "<string>");
Suite load_scenarios_csv(const std::string& path);
// Throws EvalError if a start is outside the operating area of cfg (names the episode and line).
void check_suite(const Suite& suite, const TaskConfig& cfg);

}  // namespace otter::eval
