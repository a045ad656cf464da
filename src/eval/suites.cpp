// The built-in evaluation suites (docs/docking-task.md §10) and the check of a suite's starts.
#include "otter/eval/suite.hpp"

#include <cmath>
#include <cstdint>
#include <string>
#include <vector>

#include "otter/docking_task.hpp"
#include "otter/rng.hpp"
#include "util.hpp"

namespace otter::eval {

using namespace detail;

namespace {

// Stream purposes of the suites' draws (disjoint from the env's).
constexpr std::uint64_t kCase2Draw = rng::kUser + 10;
constexpr std::uint64_t kStartU0Draw = rng::kUser + 11;
constexpr std::uint64_t kRandomDraw = rng::kUser + 12;

std::string current_group(double V, double beta_deg) {
  return "Vc" + fmt("%.2f", V) + "_b" + fmt("%g", beta_deg);
}

// The nine starts of table 7.2: x0 = 9, y0 = -4..4, psi0 as listed.
constexpr double kT72Psi[9] = {150, 160, 170, 175, 180, 185, 190, 200, 210};

// u0 of table-7.2 start `start` (1-based): uniform [0.8, 1.2], the same for every current.
double start_u0(std::uint64_t seed, int start) {
  return rng::Stream::make(seed, static_cast<std::uint64_t>(start), 0, kStartU0Draw).uniform(0, 0.8, 1.2);
}

Scenario t72_start(std::uint64_t seed, int start, double V, double beta_deg, const std::string& group) {
  Scenario s;
  s.init.x0 = 9.0;
  s.init.y0 = -5.0 + start;
  s.init.psi0 = rad(kT72Psi[start - 1]);
  s.init.u0 = start_u0(seed, start);
  s.init.V_c = V;
  s.init.beta_c = rad(beta_deg);
  s.group = group;
  s.start = start;
  return s;
}

}  // namespace

// ---- Suites ----------------------------------------------------------------------------------

std::vector<std::string> suite_names() {
  return {"thesis-7.1", "thesis-case2", "thesis-7.2", "current-grid", "varying-current", "randomized-model", "faults", "random"};
}

TaskConfig suite_task_config(const Suite& suite, const TaskConfig& cfg) {
  TaskConfig c = cfg;
  if (suite.varying_current) {
    c.current.enabled = true;
    c.current.model = CurrentModel::gauss_markov;
  }
  if (suite.randomized_model) c.randomize.enabled = true;
  if (suite.faults) c.faults.enabled = true;
  try {
    validate(c);
  } catch (const ConfigError& e) {
    throw EvalError("suite '" + suite.name + "': " + e.what());
  }
  return c;
}

Suite make_suite(const std::string& name, const SuiteOptions& opt, const TaskConfig& cfg) {
  if (opt.current_speed.has_value() != opt.current_dir_deg.has_value())
    throw EvalError("give both --current-speed and --current-dir-deg, or neither");
  const bool given = opt.current_speed.has_value();
  if (given && (!std::isfinite(*opt.current_speed) || *opt.current_speed < 0 || !std::isfinite(*opt.current_dir_deg)))
    throw EvalError("the current must be finite, with speed >= 0");
  const double V = given ? *opt.current_speed : 0.0;
  // Without a current its direction is meaningless; use the centre of the observation's scale so
  // that a measured-current policy sees an in-distribution observation.
  const double B = given ? *opt.current_dir_deg : cfg.obs.current_dir_center_deg;
  Suite s;
  s.name = name;
  if (name == "thesis-7.1") {
    s.description = "Table 7.1 (case 1): five starts at x0 = 9 m, u0 = 1.0 m/s";
    const double starts[5][3] = {{9, -3, 150}, {9, -2, 160}, {9, 0, 180}, {9, 2, 200}, {9, 3, 210}};
    for (int k = 0; k < 5; ++k) {
      Scenario e;
      e.init = EpisodeInit{starts[k][0], starts[k][1], rad(starts[k][2]), 1.0, V, rad(B)};
      e.group = given ? current_group(V, B) : name;
      e.start = k + 1;
      s.episodes.push_back(e);
    }
  } else if (name == "thesis-case2") {
    s.description = "Case 2: 50 episodes, x0 = 9, y0 ~ U[-4,4], psi0 ~ U[150,210], u0 ~ U[0.8,1.2]";
    for (int k = 0; k < 50; ++k) {
      const rng::Stream r = rng::Stream::make(opt.seed, static_cast<std::uint64_t>(k), 0, kCase2Draw);
      Scenario e;
      e.init = EpisodeInit{9.0, r.uniform(0, -4, 4), rad(r.uniform(1, 150, 210)), r.uniform(2, 0.8, 1.2), V, rad(B)};
      e.group = given ? current_group(V, B) : name;
      e.start = k + 1;
      s.episodes.push_back(e);
    }
  } else if (name == "thesis-7.2") {
    s.description = "Table 7.2 (case 3): nine starts at x0 = 9 m";
    struct Setting {
      double V, B;
      bool odd_only;
    };
    std::vector<Setting> settings;
    if (given) {
      settings.push_back({V, B, false});
    } else {
      s.description += "; the thesis's currents: unknown-current model (0.4, 180), (0.2, 140) and (0.2, 220) "
                       "on starts 1,3,5,7,9; measured-current model (0.4, 120), (0.4, 240), (0.5, 180)";
      settings = {{0.4, 180, false}, {0.2, 140, true}, {0.2, 220, true},
                  {0.4, 120, false}, {0.4, 240, false}, {0.5, 180, false}};
    }
    for (const Setting& st : settings)
      for (int k = 1; k <= 9; ++k)
        if (!st.odd_only || k % 2 == 1) s.episodes.push_back(t72_start(opt.seed, k, st.V, st.B, current_group(st.V, st.B)));
  } else if (name == "current-grid" || name == "varying-current" || name == "randomized-model" || name == "faults") {
    if (given) throw EvalError(name + " sets its own currents; drop --current-speed/--current-dir-deg");
    s.description = "Current grid: V_c in {0, 0.1, ..., 0.5} x beta_c in {120, 150, 180, 210, 240} x the nine "
                    "starts of table 7.2";
    if (name == "varying-current") {
      const CurrentConfig& c = cfg.current;
      s.varying_current = true;
      s.description += ", each current varying from there as a Gauss-Markov process (speed sigma " +
                       fmt("%g", c.speed_sigma) + " m/s, tau " + fmt("%g", c.speed_tau_s) + " s, limit " +
                       fmt("%g", c.speed_limit) + " m/s; direction sigma " + fmt("%g", c.dir_sigma_deg) +
                       " deg, tau " + fmt("%g", c.dir_tau_s) + " s)";
    }
    if (name == "randomized-model") {
      const RandomizeConfig& r = cfg.randomize;
      s.randomized_model = true;
      s.description += ", each episode with its own drawn Otter (payload mass x(1 +- " + fmt("%g", r.payload_mass_frac) +
                       "), payload position +-" + fmt("%g", r.payload_x_m) + " m in x and +-" +
                       fmt("%g", r.payload_y_m) + " m in y, damping x(1 +- " + fmt("%g", r.damping_frac) +
                       "), each propeller's thrust x(1 +- " + fmt("%g", r.thrust_frac) + "))";
    } else if (name == "faults") {
      const FaultConfig& f = cfg.faults;
      s.faults = true;
      s.description += ", under sensor faults (GNSS dropouts " + fmt("%g", f.pos_dropout_rate) + "/s of mean " +
                       fmt("%g", f.pos_dropout_mean_s) + " s, outliers p " + fmt("%g", f.pos_outlier_prob) + " of " +
                       fmt("%g", f.pos_outlier_size) + " m, bias walk " + fmt("%g", f.pos_bias_sigma) +
                       " m/sqrt(s), delay " + std::to_string(f.pos_delay_steps) + " steps; frozen heading " +
                       fmt("%g", f.psi_freeze_rate) + "/s of " + fmt("%g", f.psi_freeze_mean_s) + " s; DVL dropouts " +
                       fmt("%g", f.dvl_dropout_rate) + "/s of " + fmt("%g", f.dvl_dropout_mean_s) + " s, " +
                       to_string(f.dvl_dropout) + ")";
    }
    for (int iv = 0; iv <= 5; ++iv)
      for (int ib = 0; ib < 5; ++ib) {
        const double Vg = iv / 10.0, Bg = 120.0 + 30.0 * ib;
        for (int k = 1; k <= 9; ++k) s.episodes.push_back(t72_start(opt.seed, k, Vg, Bg, current_group(Vg, Bg)));
      }
  } else if (name == "random") {
    if (opt.episodes < 1) throw EvalError("--episodes must be >= 1");
    s.description = std::to_string(opt.episodes) + " episodes from the training distribution of config '" +
                    cfg.name + "'" + (given ? " at a fixed current" : "");
    const InitConfig& c = cfg.init;
    const double psi_d = cfg.world.psi_d_deg, span = c.psi0_span_deg;
    for (int k = 0; k < opt.episodes; ++k) {
      const rng::Stream r = rng::Stream::make(opt.seed, static_cast<std::uint64_t>(k), 0, kRandomDraw);
      Scenario e;
      e.init.x0 = r.uniform(0, c.x0_min, c.x0_max);
      e.init.y0 = r.uniform(1, c.y0_min, c.y0_max);
      const task::Range psi0 = task::psi0_range(psi_d, span, c.psi0_by_side, e.init.y0);
      e.init.psi0 = rad(r.uniform(2, psi0.lo, psi0.hi));
      e.init.u0 = r.uniform(3, c.u0_min, c.u0_max);
      if (given) {
        e.init.V_c = V;
        e.init.beta_c = rad(B);
      } else if (cfg.current.enabled) {
        e.init.V_c = r.uniform(4, cfg.current.speed_min, cfg.current.speed_max);
        e.init.beta_c = rad(r.uniform(5, cfg.current.dir_min_deg, cfg.current.dir_max_deg));
      } else {
        e.init.V_c = 0;
        e.init.beta_c = rad(cfg.obs.current_dir_center_deg);
      }
      e.group = name;
      s.episodes.push_back(e);
    }
  } else {
    std::string all;
    for (const auto& n : suite_names()) all += (all.empty() ? "" : ", ") + n;
    throw EvalError("unknown suite '" + name + "' (known: " + all + ")");
  }
  return s;
}

void check_suite(const Suite& suite, const TaskConfig& cfg) {
  if (suite.episodes.empty()) throw EvalError("suite '" + suite.name + "' has no episodes");
  const WorldConfig& w = cfg.world;
  for (std::size_t i = 0; i < suite.episodes.size(); ++i) {
    const Scenario& s = suite.episodes[i];
    const std::string where = "episode " + std::to_string(i) + (s.line ? " (line " + std::to_string(s.line) + ")" : "");
    const EpisodeInit& in = s.init;
    if (!(std::isfinite(in.x0) && std::isfinite(in.y0) && std::isfinite(in.psi0) && std::isfinite(in.u0) &&
          std::isfinite(in.V_c) && std::isfinite(in.beta_c) && in.V_c >= 0))
      throw EvalError(where + ": non-finite initial state or current");
    if (in.x0 < w.x_min || in.x0 > w.x_max || in.y0 < w.y_min || in.y0 > w.y_max)
      throw EvalError(where + ": start (" + fmt("%g", in.x0) + ", " + fmt("%g", in.y0) +
                      ") is outside the operating area x in [" + fmt("%g", w.x_min) + ", " + fmt("%g", w.x_max) +
                      "], y in [" + fmt("%g", w.y_min) + ", " + fmt("%g", w.y_max) + "]");
  }
}

}  // namespace otter::eval
