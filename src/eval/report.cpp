// Writers of summary.json, episodes.csv and the trajectories, and the plot launcher.
#include "otter/eval/report.hpp"

#include <sys/stat.h>
#include <sys/wait.h>
#include <unistd.h>

#include <cerrno>
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <string>

#include <nlohmann/json.hpp>

#include "util.hpp"

namespace otter::eval {

using namespace detail;

namespace {

std::string num(double v, const char* f = "%.10g") {
  if (!std::isfinite(v)) return "";
  return fmt(f, v);
}

using Json = nlohmann::ordered_json;  // keys in the order written

// Non-finite numbers become null.
Json jnum(double v) { return std::isfinite(v) ? Json(v) : Json(nullptr); }
Json jstat(const Stat& s) { return Json{{"mean", jnum(s.mean)}, {"median", jnum(s.median)}, {"n", s.n}}; }
Json jinterval(const Interval& i) { return Json::array({jnum(i.lo), jnum(i.hi)}); }

double psi_deg_0_360(double psi) {
  double d = std::fmod(deg(psi), 360.0);
  if (d < 0) d += 360.0;
  return d;
}

}  // namespace

std::string trajectory_filename(int episode) {
  char b[32];
  std::snprintf(b, sizeof b, "ep_%04d.csv", episode);
  return b;
}

std::string episodes_csv(const Suite& suite, const std::vector<EpisodeMetrics>& m) {
  std::string o =
      "episode,group,start,x0,y0,psi0_deg,u0,current_speed,current_dir_deg,seed,outcome,steps,seconds,return,"
      "final_e_d,final_x,final_y,final_u,final_abs_e_psi_deg,time_to_dock,mean_abs_dn_dt,saturated_fraction,max_abs_u,"
      "collisions,collision_t,collision_speed,collision_x,collision_y\n";
  for (std::size_t i = 0; i < m.size(); ++i) {
    const Scenario& s = suite.episodes[i];
    const EpisodeMetrics& e = m[i];
    o += std::to_string(i) + "," + s.group + "," + std::to_string(s.start) + "," + num(s.init.x0) + "," +
         num(s.init.y0) + "," + num(deg(s.init.psi0)) + "," + num(s.init.u0) + "," + num(s.init.V_c) + "," +
         num(deg(s.init.beta_c)) + "," + std::to_string(e.seed) + "," + to_string(e.outcome) + "," +
         std::to_string(e.steps) + "," + num(e.seconds) + "," + num(e.ret, "%.8g") + "," +
         num(e.final_e_d, "%.6g") + "," + num(e.final_x, "%.6g") + "," + num(e.final_y, "%.6g") + "," +
         num(e.final_u, "%.6g") + "," + num(e.final_abs_e_psi_deg, "%.6g") + "," + num(e.time_to_dock) + "," +
         num(e.mean_abs_dn_dt, "%.6g") + "," + num(e.saturated_fraction, "%.6g") + "," + num(e.max_abs_u, "%.6g") + "," +
         std::to_string(e.collisions) + "," + num(e.collision_t) + "," + num(e.collision_speed, "%.6g") + "," +
         num(e.collision_x, "%.6g") + "," + num(e.collision_y, "%.6g") + "\n";
  }
  return o;
}

std::string trajectory_csv(const Trajectory& traj) {
  std::string o = "step,t,x,y,psi_deg,u,v,r_deg_s,e_d,e_psi_deg,n_left,n_right,a_left,a_right\n";
  char b[512];
  for (std::size_t k = 0; k < traj.size(); ++k) {
    const TrajRow& r = traj[k];
    std::snprintf(b, sizeof b, "%zu,%.10g,%.7g,%.7g,%.7g,%.7g,%.7g,%.7g,%.7g,%.7g,%.7g,%.7g,%.7g,%.7g\n", k, r.t, r.x,
                  r.y, psi_deg_0_360(r.psi), r.u, r.v, deg(r.r), r.e_d, deg(r.e_psi), r.n_left, r.n_right, r.a_left,
                  r.a_right);
    o += b;
  }
  return o;
}

std::string summary_json(const RunInfo& info, const Summary& s, const RunResult& r) {
  Json j;
  j["suite"] = info.suite;
  j["policy"] = info.policy;
  j["policy_kind"] = info.policy_kind;
  j["policy_global_step"] = info.policy_global_step >= 0 ? Json(info.policy_global_step) : Json(nullptr);
  j["deterministic"] = info.deterministic;
  j["seed"] = info.seed;
  j["threads"] = info.threads;
  j["command"] = info.command_line;
  j["config_name"] = info.config_name;
  j["episodes"] = s.episodes;
  j["success_rate"] = jnum(s.success_rate);
  j["success_wilson95"] = jinterval(s.wilson);
  j["outcomes"] = Json{{"docked", s.docked}, {"out_of_bounds", s.out_of_bounds}, {"step_limit", s.step_limit},
                       {"diverged", s.diverged}, {"collision", s.collision}};
  // Collisions with the dock's body (§8), whether they ended the episode or not.
  j["collisions"] = Json{{"episodes", s.collided}, {"events", s.collision_events},
                         {"speed_at_contact", jstat(s.collision_speed)}, {"max_speed_at_contact", jnum(s.max_collision_speed)}};
  j["final_e_d"] = jstat(s.final_e_d);
  j["final_x"] = jstat(s.final_x);
  j["final_u"] = jstat(s.final_u);
  j["final_abs_e_psi_deg"] = jstat(s.final_abs_e_psi_deg);
  j["time_to_dock_s"] = jstat(s.time_to_dock);
  j["mean_abs_dn_dt"] = jstat(s.mean_abs_dn_dt);
  j["saturated_fraction"] = jstat(s.saturated_fraction);
  j["max_abs_u"] = jstat(s.max_abs_u);
  j["steps"] = jstat(s.steps);
  Json groups = Json::array();
  for (const GroupSummary& g : s.groups)
    groups.push_back(Json{{"name", g.name}, {"current_speed", jnum(g.V_c)}, {"current_dir_deg", jnum(g.beta_c_deg)},
                          {"episodes", g.episodes}, {"docked", g.docked}, {"success_rate", jnum(g.success_rate)},
                          {"success_wilson95", jinterval(g.wilson)}, {"collided", g.collided}});
  j["groups"] = std::move(groups);
  j["input_counters"] = Json{{"nonfinite_actions", r.counters.nonfinite_actions},
                             {"clipped_actions", r.counters.clipped_actions}, {"diverged", r.counters.diverged}};
  j["env_steps"] = r.env_steps;
  j["wall_s"] = jnum(r.wall_s);
  j["config_toml"] = info.config_toml;
  // Bytes that are not UTF-8 (a command line, a path) are replaced rather than failing the run.
  return j.dump(2, ' ', false, Json::error_handler_t::replace) + "\n";
}

void write_text_file(const std::string& path, const std::string& text) {
  std::ofstream f(path, std::ios::binary | std::ios::trunc);
  if (!f) throw EvalError("cannot write '" + path + "'");
  f << text;
  f.close();
  if (!f) throw EvalError("error writing '" + path + "'");
}

void write_outputs(const std::string& dir, const RunInfo& info, const Suite& suite, const RunResult& r) {
  namespace fs = std::filesystem;
  std::error_code ec;
  fs::create_directories(dir, ec);
  if (ec) throw EvalError("cannot create output directory '" + dir + "': " + ec.message());
  const Summary s = summarize(suite, r.episodes);
  write_text_file((fs::path(dir) / "episodes.csv").string(), episodes_csv(suite, r.episodes));
  if (!r.trajectories.empty()) {
    const fs::path td = fs::path(dir) / "trajectories";
    fs::create_directories(td, ec);
    if (ec) throw EvalError("cannot create '" + td.string() + "': " + ec.message());
    for (std::size_t i = 0; i < r.trajectories.size(); ++i)
      write_text_file((td / trajectory_filename(static_cast<int>(i))).string(), trajectory_csv(r.trajectories[i]));
  }
  write_text_file((fs::path(dir) / "summary.json").string(), summary_json(info, s, r));
}

std::string default_plot_script() {
  if (const char* e = std::getenv("OTTER_PLOT_SCRIPT")) return e;
#ifdef OTTER_SOURCE_DIR
  return std::string(OTTER_SOURCE_DIR) + "/tools/plot_eval.py";
#else
  return "tools/plot_eval.py";
#endif
}

bool make_plots(const std::string& dir, const std::string& script_in, bool quiet) {
  const std::string script = script_in.empty() ? default_plot_script() : script_in;
  const char* py_env = std::getenv("OTTER_PYTHON");
  const std::string python = py_env ? py_env : "/usr/bin/python3";
  if (access(python.c_str(), X_OK) != 0) {
    std::fprintf(stderr, "otter_eval: warning: %s not found; no plots (install python3-matplotlib)\n", python.c_str());
    return false;
  }
  if (access(script.c_str(), R_OK) != 0) {
    std::fprintf(stderr, "otter_eval: warning: plot script %s not found; no plots\n", script.c_str());
    return false;
  }
  std::fflush(stdout);
  std::fflush(stderr);
  const pid_t pid = fork();
  if (pid < 0) {
    std::fprintf(stderr, "otter_eval: warning: cannot start %s; no plots\n", python.c_str());
    return false;
  }
  if (pid == 0) {
    if (quiet) {
      FILE* f = std::freopen("/dev/null", "w", stdout);
      (void)f;
    }
    // Run with the system's site packages only (no pyenv/virtualenv leaking in).
    unsetenv("PYTHONPATH");
    unsetenv("PYTHONHOME");
    setenv("MPLBACKEND", "Agg", 1);
    execl(python.c_str(), python.c_str(), "-s", script.c_str(), dir.c_str(), static_cast<char*>(nullptr));
    _exit(127);
  }
  int status = 0;
  while (waitpid(pid, &status, 0) < 0) {
    if (errno != EINTR) return false;
  }
  if (WIFEXITED(status) && WEXITSTATUS(status) == 0) return true;
  if (WIFEXITED(status) && WEXITSTATUS(status) == 3) {
    std::fprintf(stderr, "otter_eval: warning: matplotlib is missing for %s (apt-get install python3-matplotlib); "
                         "no plots\n", python.c_str());
  } else {
    std::fprintf(stderr, "otter_eval: warning: the plot script failed (status %d); CSVs and summary are written\n",
                 WIFEXITED(status) ? WEXITSTATUS(status) : -1);
  }
  return false;
}

}  // namespace otter::eval
