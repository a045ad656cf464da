// Writers of an evaluation's outputs (summary.json, episodes.csv, trajectories/ep_XXXX.csv) and
// the plot launcher (tools/plot_eval.py).
#pragma once

#include <cstdint>
#include <string>
#include <vector>

#include "otter/eval/metrics.hpp"
#include "otter/eval/runner.hpp"
#include "otter/eval/suite.hpp"

namespace otter::eval {

struct RunInfo {
  std::string suite, policy, policy_kind;  // policy: path or "scripted"; kind: "checkpoint"/"scripted"
  std::int64_t policy_global_step = -1;    // of a checkpoint (-1 unknown)
  bool deterministic = true;
  std::uint64_t seed = 1;
  int threads = 1;
  std::string config_toml;                 // the resolved task config the episodes ran with
  bool faults = false;                     // it had [faults].enabled (summary.json faults.enabled)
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
