// otter_eval: evaluate a docking policy on the suites of docs/docking-task.md §10.
//
//   otter_eval --policy CKPT|scripted (--suite NAME | --scenarios FILE.csv)
//              [--current-speed V --current-dir-deg B] [--episodes N] [--seed S]
//              [--deterministic | --stochastic] [--config FILE]... [--set key=value]...
//              [--threads K] [--no-plots] [--no-trajectories] --out DIR
//
// Suites: thesis-7.1, thesis-case2, thesis-7.2 (all the thesis's currents unless one is given),
// current-grid (270 episodes), random (--episodes, default 1000, from the config's training
// distribution). The task config is the checkpoint's (the resolved TOML stored in it); --config
// replaces it (files merged in order onto the defaults) and --set overrides single keys. With
// --policy scripted (the line-of-sight baseline of otter/eval.hpp) the base config is the
// built-in default (case 3, measured current).
//
// Writes DIR/summary.json, DIR/episodes.csv, DIR/trajectories/ep_XXXX.csv and, with Debian's
// python3-matplotlib, DIR/plots/*.png (tools/plot_eval.py; a warning, not an error, if missing).
// Exit status: 0 success, 1 error (message on stderr), CLI11's code for usage errors.
#include <CLI/CLI.hpp>

#include <cmath>
#include <cstdio>
#include <exception>
#include <filesystem>
#include <memory>
#include <optional>
#include <string>
#include <vector>

#include "otter/config.hpp"
#include "otter/eval.hpp"
#include "otter_rl/eval_policy.hpp"
#include "otter_rl/threads.hpp"

namespace {

namespace fs = std::filesystem;
using namespace otter;

struct Args {
  std::string policy, suite, scenarios, out, plot_script;
  std::optional<double> current_speed, current_dir_deg;
  int episodes = 1000;
  std::uint64_t seed = 1;
  bool deterministic = false, stochastic = false;
  std::vector<std::string> configs, sets;
  int threads = 0;
  bool no_plots = false, no_trajectories = false;
  bool episodes_given = false;
};

std::string join_argv(int argc, char** argv) {
  std::string s;
  for (int i = 0; i < argc; ++i) {
    std::string a = argv[i];
    if (a.find_first_of(" \t\"'") != std::string::npos) a = "'" + a + "'";
    s += (i ? " " : "") + a;
  }
  return s;
}

// Remove our own outputs of an earlier run in DIR (so plots never mix two runs).
void clear_old_outputs(const fs::path& dir) {
  std::error_code ec;
  for (const char* sub : {"trajectories", "plots"}) {
    const fs::path d = dir / sub;
    if (!fs::is_directory(d, ec)) continue;
    for (const auto& e : fs::directory_iterator(d, ec)) {
      const std::string n = e.path().filename().string();
      const bool ours = (std::string(sub) == "trajectories" && n.rfind("ep_", 0) == 0 && e.path().extension() == ".csv") ||
                        (std::string(sub) == "plots" && e.path().extension() == ".png");
      if (ours) fs::remove(e.path(), ec);
    }
  }
}

int run(const Args& a, const std::string& command_line) {
  const int threads = rl::configure_threads(a.threads);
  const bool stochastic = a.stochastic;

  // Policy and config.
  if (a.policy == "scripted" && stochastic)
    std::fprintf(stderr, "otter_eval: warning: the scripted policy is deterministic; --stochastic ignored\n");
  rl::EvalSetup setup = rl::prepare_evaluation(a.policy, a.configs, a.sets, stochastic);
  eval::Policy* policy = setup.policy.get();
  eval::RunInfo& info = setup.info;
  const TaskConfig& task = setup.cfg.task;

  // Suite.
  eval::Suite suite;
  if (!a.scenarios.empty()) {
    if (a.current_speed || a.current_dir_deg)
      throw eval::EvalError("--current-speed/--current-dir-deg apply to suites, not to --scenarios files");
    suite = eval::load_scenarios_csv(a.scenarios);
  } else {
    eval::SuiteOptions so;
    so.current_speed = a.current_speed;
    so.current_dir_deg = a.current_dir_deg;
    so.episodes = a.episodes;
    so.seed = a.seed;
    suite = eval::make_suite(a.suite, so, task);
    if (a.episodes_given && a.suite != "random")
      std::fprintf(stderr, "otter_eval: warning: --episodes applies to the random suite only; ignored\n");
  }
  eval::check_suite(suite, task);
  info.config_toml = to_toml(eval::suite_task_config(suite, task));  // with the suite's condition
  info.faults = eval::suite_task_config(suite, task).faults.enabled;
  bool has_current = false;
  for (const auto& e : suite.episodes) has_current |= e.init.V_c > 0;
  if (has_current && !task.obs.measured_current)
    std::fprintf(stderr, "otter_eval: note: config '%s' does not observe the current (x1); the policy meets it "
                         "unmeasured\n", task.name.c_str());

  // Output directory; trajectories are written as episodes end.
  const fs::path dir(a.out);
  std::error_code ec;
  fs::create_directories(dir, ec);
  if (ec) throw eval::EvalError("cannot create output directory '" + a.out + "': " + ec.message());
  clear_old_outputs(dir);
  if (!a.no_trajectories) {
    fs::create_directories(dir / "trajectories", ec);
    if (ec) throw eval::EvalError("cannot create '" + (dir / "trajectories").string() + "': " + ec.message());
  }

  eval::RunOptions ro;
  ro.seed = a.seed;
  ro.threads = threads;
  ro.keep_trajectories = false;
  if (!a.no_trajectories) {
    ro.on_episode = [&](int ep, const eval::Trajectory& t, const eval::EpisodeMetrics&) {
      eval::write_text_file((dir / "trajectories" / eval::trajectory_filename(ep)).string(), eval::trajectory_csv(t));
    };
  }
  std::fprintf(stderr, "otter_eval: %s: %zu episodes, policy %s (%s), config '%s', seed %llu, %d thread(s)\n",
               suite.name.c_str(), suite.episodes.size(), a.policy.c_str(), stochastic ? "stochastic" : "deterministic",
               task.name.c_str(), static_cast<unsigned long long>(a.seed), threads);
  const eval::RunResult r = eval::run_suite(task, suite, *policy, ro);

  info.suite = suite.name;
  info.seed = a.seed;
  info.threads = threads;
  info.command_line = command_line;
  eval::write_outputs(a.out, info, suite, r);

  const eval::Summary s = eval::summarize(suite, r.episodes);
  std::printf("%s: %d/%d docked (%.1f %%, 95 %% CI %.1f-%.1f %%); out of bounds %d, step limit %d, diverged %d; "
              "%.1f s\n",
              suite.name.c_str(), s.docked, s.episodes, 100 * s.success_rate, 100 * s.wilson.lo, 100 * s.wilson.hi,
              s.out_of_bounds, s.step_limit, s.diverged, r.wall_s);
  std::printf("collisions with the dock: %d episode(s)%s", s.collided, s.collided ? "" : "\n");
  if (s.collided)
    std::printf(", %d in all, speed at contact median %.2f m/s, max %.2f m/s%s\n", s.collision_events,
                s.collision_speed.median, s.max_collision_speed, s.collision ? " (ended as failures)" : "");
  if (s.groups.size() > 1 && s.groups.size() <= 12)
    for (const auto& g : s.groups) std::printf("  %-14s %d/%d docked\n", g.name.c_str(), g.docked, g.episodes);
  std::printf("wrote %s/{summary.json,episodes.csv%s}\n", a.out.c_str(), a.no_trajectories ? "" : ",trajectories/");
  std::fflush(stdout);
  if (!a.no_plots) {
    if (a.no_trajectories) std::fprintf(stderr, "otter_eval: note: --no-trajectories: only summary plots\n");
    if (eval::make_plots(a.out, a.plot_script)) std::printf("plots in %s/plots/\n", a.out.c_str());
  }
  return 0;
}

}  // namespace

int main(int argc, char** argv) {
  CLI::App app{"Evaluate a docking policy on the suites of docs/docking-task.md §10"};
  Args a;
  app.add_option("--policy", a.policy, "Checkpoint file (.pt), or 'scripted' for the baseline controller")->required();
  std::string suites;
  for (const auto& n : eval::suite_names()) suites += (suites.empty() ? "" : ", ") + n;
  auto* suite = app.add_option("--suite", a.suite, "Suite: " + suites);
  auto* scen = app.add_option("--scenarios", a.scenarios,
                              "Scenario CSV (x0,y0,psi0_deg,u0,current_speed,current_dir_deg[,seed])");
  suite->excludes(scen);
  scen->excludes(suite);
  app.add_option("--current-speed", a.current_speed, "Current speed V_c [m/s] (with --current-dir-deg)");
  app.add_option("--current-dir-deg", a.current_dir_deg,
                 "Direction the current flows towards, beta_c [deg from north, clockwise]");
  app.add_option("--episodes", a.episodes, "Episodes of the random suite (default 1000)")->check(CLI::PositiveNumber);
  app.add_option("--seed", a.seed, "Seed of the suite's draws, sensor noise and stochastic actions (default 1)");
  auto* det = app.add_flag("--deterministic", a.deterministic, "Mean actions (default)");
  auto* sto = app.add_flag("--stochastic", a.stochastic, "Sample actions from the policy's Gaussian");
  det->excludes(sto);
  sto->excludes(det);
  app.add_option("--config", a.configs, "Task/run config TOML replacing the checkpoint's (repeat to merge)");
  app.add_option("--set", a.sets, "Override one key, e.g. --set sensors.enabled=false (repeatable)");
  app.add_option("--threads", a.threads, "Threads for the env and LibTorch (0 = all cores)")->check(CLI::NonNegativeNumber);
  app.add_option("--out", a.out, "Output directory")->required();
  app.add_flag("--no-plots", a.no_plots, "Do not run tools/plot_eval.py");
  app.add_flag("--no-trajectories", a.no_trajectories, "Do not write trajectories/ep_XXXX.csv");
  app.add_option("--plot-script", a.plot_script, "Plot script (default: the source tree's tools/plot_eval.py)");
  try {
    app.parse(argc, argv);
    if (a.suite.empty() && a.scenarios.empty()) throw CLI::RequiredError("--suite or --scenarios");
    a.episodes_given = app.count("--episodes") > 0;
  } catch (const CLI::ParseError& e) {
    return app.exit(e);
  }
  try {
    return run(a, join_argv(argc, argv));
  } catch (const std::exception& e) {
    std::fprintf(stderr, "otter_eval: error: %s\n", e.what());
    return 1;
  }
}
