// Evaluation suites, runner, metrics and writers (see eval.hpp for the conventions).
#include "otter/eval.hpp"

#include <sys/stat.h>
#include <sys/wait.h>
#include <unistd.h>

#include <algorithm>
#include <cerrno>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <limits>
#include <map>
#include <sstream>

#include "otter/dynamics.hpp"
#include "otter/rng.hpp"

namespace otter::eval {

namespace {

constexpr double kNaN = std::numeric_limits<double>::quiet_NaN();
constexpr double kPi = task::kPi;

double deg(double rad) { return rad * (180.0 / kPi); }
double rad(double d) { return task::deg2rad(d); }

// Stream purposes of the suites' draws (disjoint from the env's).
constexpr std::uint64_t kCase2Draw = rng::kUser + 10;
constexpr std::uint64_t kStartU0Draw = rng::kUser + 11;
constexpr std::uint64_t kRandomDraw = rng::kUser + 12;

std::string fmt(const char* f, double v) {
  char buf[64];
  std::snprintf(buf, sizeof buf, f, v);
  return buf;
}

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

std::string trim(const std::string& s) {
  std::size_t a = 0, b = s.size();
  while (a < b && std::isspace(static_cast<unsigned char>(s[a]))) ++a;
  while (b > a && std::isspace(static_cast<unsigned char>(s[b - 1]))) --b;
  return s.substr(a, b - a);
}

std::vector<std::string> split_commas(const std::string& line) {
  std::vector<std::string> out;
  std::string cur;
  for (char c : line) {
    if (c == ',') {
      out.push_back(cur);
      cur.clear();
    } else {
      cur += c;
    }
  }
  out.push_back(cur);
  return out;
}

}  // namespace

// ---- Suites ----------------------------------------------------------------------------------

std::vector<std::string> suite_names() {
  return {"thesis-7.1", "thesis-case2", "thesis-7.2", "current-grid", "random"};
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
  } else if (name == "current-grid") {
    if (given) throw EvalError("current-grid sets its own currents; drop --current-speed/--current-dir-deg");
    s.description = "Current grid: V_c in {0, 0.1, ..., 0.5} x beta_c in {120, 150, 180, 210, 240} x the nine "
                    "starts of table 7.2";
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

Suite parse_scenarios_csv(const std::string& text, const std::string& source) {
  static const char* kRequired[6] = {"x0", "y0", "psi0_deg", "u0", "current_speed", "current_dir_deg"};
  Suite suite;
  suite.name = "scenarios";
  suite.description = "scenarios from " + source;
  auto fail = [&](int line, int col, const std::string& msg) -> EvalError {
    return EvalError(source + ":" + std::to_string(line) + ":" + std::to_string(col) + ": " + msg);
  };
  std::istringstream in(text);
  std::string raw;
  int line_no = 0;
  std::vector<int> field_of;  // field index -> 0..5 required, 6 = seed
  std::vector<std::string> header;
  bool have_header = false;
  while (std::getline(in, raw)) {
    ++line_no;
    if (!raw.empty() && raw.back() == '\r') raw.pop_back();
    const std::string t = trim(raw);
    if (t.empty() || t[0] == '#') continue;
    std::vector<std::string> f = split_commas(raw);
    for (auto& x : f) x = trim(x);
    if (!have_header) {
      have_header = true;
      header = f;
      int pos[7] = {-1, -1, -1, -1, -1, -1, -1};
      for (std::size_t c = 0; c < f.size(); ++c) {
        int id = -1;
        for (int r = 0; r < 6; ++r)
          if (f[c] == kRequired[r]) id = r;
        if (f[c] == "seed") id = 6;
        if (id < 0)
          throw fail(line_no, static_cast<int>(c) + 1,
                     "unknown column '" + f[c] +
                         "' (expected x0,y0,psi0_deg,u0,current_speed,current_dir_deg and optionally seed)");
        if (pos[id] >= 0) throw fail(line_no, static_cast<int>(c) + 1, "duplicate column '" + f[c] + "'");
        pos[id] = static_cast<int>(c);
        field_of.push_back(id);
      }
      for (int r = 0; r < 6; ++r)
        if (pos[r] < 0)
          throw fail(line_no, static_cast<int>(f.size()) + 1, std::string("missing column '") + kRequired[r] + "'");
      continue;
    }
    if (f.size() != header.size()) {
      const int col = static_cast<int>(std::min(f.size(), header.size())) + 1;
      throw fail(line_no, col,
                 "expected " + std::to_string(header.size()) + " fields, got " + std::to_string(f.size()));
    }
    Scenario s;
    s.line = line_no;
    s.group = suite.name;
    s.start = static_cast<int>(suite.episodes.size()) + 1;
    double v[6] = {0, 0, 0, 0, 0, 0};
    for (std::size_t c = 0; c < f.size(); ++c) {
      const int id = field_of[c];
      const int col = static_cast<int>(c) + 1;
      const std::string& cell = f[c];
      const std::string where = "column '" + header[c] + "': ";
      if (cell.empty()) throw fail(line_no, col, where + "empty value");
      if (id == 6) {
        std::size_t used = 0;
        unsigned long long sv = 0;
        bool ok = cell[0] != '-' && cell[0] != '+';
        try {
          sv = std::stoull(cell, &used, 10);
        } catch (...) {
          ok = false;
        }
        if (!ok || used != cell.size()) throw fail(line_no, col, where + "'" + cell + "' is not a non-negative integer");
        s.seed = static_cast<std::uint64_t>(sv);
        continue;
      }
      std::size_t used = 0;
      double d = 0;
      bool ok = true;
      try {
        d = std::stod(cell, &used);
      } catch (...) {
        ok = false;
      }
      if (!ok || used != cell.size()) throw fail(line_no, col, where + "'" + cell + "' is not a number");
      if (!std::isfinite(d)) throw fail(line_no, col, where + "'" + cell + "' is not finite");
      if (id == 4 && d < 0) throw fail(line_no, col, where + "current speed must be >= 0");
      v[id] = d;
    }
    s.init = EpisodeInit{v[0], v[1], rad(v[2]), v[3], v[4], rad(v[5])};
    suite.episodes.push_back(s);
  }
  if (!have_header) throw fail(std::max(line_no, 1), 1, "no header line (expected x0,y0,psi0_deg,u0,current_speed,current_dir_deg)");
  if (suite.episodes.empty()) throw fail(line_no + 1, 1, "no episodes after the header");
  return suite;
}

Suite load_scenarios_csv(const std::string& path) {
  std::ifstream f(path, std::ios::binary);
  if (!f) throw EvalError(path + ": cannot open scenario file");
  std::ostringstream ss;
  ss << f.rdbuf();
  return parse_scenarios_csv(ss.str(), path);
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

// ---- Metrics ---------------------------------------------------------------------------------

EpisodeMetrics compute_metrics(const Trajectory& traj, Outcome outcome, double h, double n_max, double n_min) {
  if (traj.empty()) throw std::invalid_argument("compute_metrics: empty trajectory");
  EpisodeMetrics m;
  m.outcome = outcome;
  m.steps = static_cast<int>(traj.size()) - 1;
  m.seconds = m.steps * h;
  const TrajRow& f = traj.back();
  m.final_e_d = f.e_d;
  m.final_x = f.x;
  m.final_y = f.y;
  m.final_u = f.u;
  m.final_abs_e_psi_deg = std::abs(deg(f.e_psi));
  m.time_to_dock = outcome == Outcome::docked ? m.seconds : kNaN;
  constexpr double kSatTol = 1e-3;  // rad/s
  int sat = 0;
  double sum = 0;
  for (int k = 1; k <= m.steps; ++k) {
    const TrajRow& r = traj[k];
    if (r.n_left >= n_max - kSatTol || r.n_left <= n_min + kSatTol || r.n_right >= n_max - kSatTol ||
        r.n_right <= n_min + kSatTol)
      ++sat;
    if (k >= 2) sum += std::abs(r.n_left - traj[k - 1].n_left) + std::abs(r.n_right - traj[k - 1].n_right);
  }
  m.saturated_fraction = m.steps > 0 ? static_cast<double>(sat) / m.steps : 0.0;
  m.mean_abs_dn_dt = m.steps >= 2 ? sum / (2.0 * (m.steps - 1) * h) : kNaN;
  for (const TrajRow& r : traj) m.max_abs_u = std::max(m.max_abs_u, std::abs(r.u));
  return m;
}

Interval wilson_interval(int k, int n, double z) {
  if (n <= 0) return {0.0, 1.0};
  if (k < 0 || k > n) throw std::invalid_argument("wilson_interval: need 0 <= k <= n");
  const double p = static_cast<double>(k) / n, z2 = z * z;
  const double denom = 1.0 + z2 / n;
  const double centre = (p + z2 / (2.0 * n)) / denom;
  const double half = z / denom * std::sqrt(p * (1.0 - p) / n + z2 / (4.0 * n * n));
  // Exact ends at k = 0 and k = n (avoid -1e-17 from rounding).
  return {k == 0 ? 0.0 : std::max(0.0, centre - half), k == n ? 1.0 : std::min(1.0, centre + half)};
}

Stat stat_of(std::vector<double> v) {
  v.erase(std::remove_if(v.begin(), v.end(), [](double x) { return !std::isfinite(x); }), v.end());
  Stat s{kNaN, kNaN, static_cast<int>(v.size())};
  if (v.empty()) return s;
  double sum = 0;
  for (double x : v) sum += x;
  s.mean = sum / v.size();
  std::sort(v.begin(), v.end());
  const std::size_t n = v.size();
  s.median = n % 2 ? v[n / 2] : 0.5 * (v[n / 2 - 1] + v[n / 2]);
  return s;
}

Summary summarize(const Suite& suite, const std::vector<EpisodeMetrics>& m) {
  if (m.size() != suite.episodes.size()) throw std::invalid_argument("summarize: metrics and suite differ in size");
  Summary s;
  s.episodes = static_cast<int>(m.size());
  std::vector<double> ed, x, u, epsi, ttd, dn, sat, umax, steps;
  for (const EpisodeMetrics& e : m) {
    switch (e.outcome) {
      case Outcome::docked: ++s.docked; break;
      case Outcome::out_of_bounds: ++s.out_of_bounds; break;
      case Outcome::step_limit: ++s.step_limit; break;
      case Outcome::diverged: ++s.diverged; break;
      default: break;
    }
    ed.push_back(e.final_e_d);
    x.push_back(e.final_x);
    u.push_back(e.final_u);
    epsi.push_back(e.final_abs_e_psi_deg);
    ttd.push_back(e.time_to_dock);
    dn.push_back(e.mean_abs_dn_dt);
    sat.push_back(e.saturated_fraction);
    umax.push_back(e.max_abs_u);
    steps.push_back(e.steps);
  }
  s.success_rate = s.episodes ? static_cast<double>(s.docked) / s.episodes : 0.0;
  s.wilson = wilson_interval(s.docked, s.episodes);
  s.final_e_d = stat_of(ed);
  s.final_x = stat_of(x);
  s.final_u = stat_of(u);
  s.final_abs_e_psi_deg = stat_of(epsi);
  s.time_to_dock = stat_of(ttd);
  s.mean_abs_dn_dt = stat_of(dn);
  s.saturated_fraction = stat_of(sat);
  s.max_abs_u = stat_of(umax);
  s.steps = stat_of(steps);

  std::map<std::string, std::size_t> index;
  for (std::size_t i = 0; i < m.size(); ++i) {
    const Scenario& sc = suite.episodes[i];
    auto it = index.find(sc.group);
    if (it == index.end()) {
      it = index.emplace(sc.group, s.groups.size()).first;
      GroupSummary g;
      g.name = sc.group;
      g.V_c = sc.init.V_c;
      g.beta_c_deg = deg(sc.init.beta_c);
      s.groups.push_back(g);
    }
    GroupSummary& g = s.groups[it->second];
    if (g.V_c != sc.init.V_c) g.V_c = kNaN;
    if (std::isfinite(g.beta_c_deg) && std::abs(g.beta_c_deg - deg(sc.init.beta_c)) > 1e-9) g.beta_c_deg = kNaN;
    ++g.episodes;
    if (m[i].outcome == Outcome::docked) ++g.docked;
  }
  for (GroupSummary& g : s.groups) {
    g.success_rate = static_cast<double>(g.docked) / g.episodes;
    g.wilson = wilson_interval(g.docked, g.episodes);
  }
  return s;
}

// ---- Scripted policy ---------------------------------------------------------------------------

ScriptedPolicy::ScriptedPolicy(const TaskConfig& cfg)
    : tc_(task::TaskConstants::from(cfg)), oc_(cfg.obs), obs_dim_(tc_.obs_dim()) {
  const OtterModel model = make_model();
  D11_ = model.D_diag(0);
  k_pos_ = model.p.k_pos;
  k_neg_ = model.p.k_neg;
  n_max_ = model.n_max;
  n_min_ = model.n_min;
}

void ScriptedPolicy::act(const float* obs, int n, float* actions, const std::uint64_t* /*keys*/) {
  constexpr double kLookahead = 1.5;              // LOS lookahead [m]
  constexpr double kApproach = 3.5;               // approach point up the final line [m]
  constexpr double kMargin = 0.8;                 // approach point inside the area by [m]
  constexpr double kUFar = 1.0, kUNear = 0.12;    // desired surge [m/s]
  constexpr double kRampHi = 4.5, kRampLo = 2.5;  // ramp of the desired speed over e_d [m]
  constexpr double kNear = 3.5;                   // [m] inside: heading kept within kMaxOff of psi_d
  const double kMaxOff = rad(40.0);
  constexpr double kKpPsi = 1.2, kKdPsi = 0.8;    // yaw feedback [1/rad], [s/rad]
  constexpr double kKu = 5.0;                     // surge feedback [1/(m/s)]
  const double psi_d = tc_.psi_d;
  const double hd_n = std::cos(psi_d), hd_e = std::sin(psi_d);
  for (int k = 0; k < n; ++k) {
    const float* o = obs + static_cast<std::size_t>(k) * obs_dim_;
    const double px = o[0] * oc_.pos_scale, py = o[1] * oc_.pos_scale;
    const double e_psi = o[2] * kPi;
    const double u = o[3] * oc_.u_scale;
    const double r = o[5] * oc_.r_scale;
    const double e_d = std::sqrt(px * px + py * py);
    const double psi = psi_d - e_psi;
    double cn = 0, ce = 0;  // measured current (NED) [m/s]
    if (tc_.measured_current) {
      const double Vc = o[8] * oc_.current_speed_scale;
      const double beta = o[9] * rad(oc_.current_dir_scale_deg) + tc_.beta_center;
      cn = Vc * std::cos(beta);
      ce = Vc * std::sin(beta);
    }
    // Final approach: heading psi_d at surge kUNear over ground; the current's cross component
    // is then uncontrolled, so the ground track into the dock is g = c + (kUNear - c.h_d) h_d.
    const double c_along = cn * hd_n + ce * hd_e;
    const double gn = cn + (kUNear - c_along) * hd_n, ge = ce + (kUNear - c_along) * hd_e;
    const double g = std::hypot(gn, ge);
    const double chi_p = g > 0.05 ? std::atan2(ge, gn) : psi_d;
    // Two legs: to the approach point P, kApproach m up the line through the dock along chi_p
    // (pulled in to stay kMargin inside the area), then LOS along that line into the dock.
    const double tn = std::cos(chi_p), te = std::sin(chi_p);
    double D = kApproach;
    for (int it = 0; it < 40; ++it) {
      const double Px = tc_.x_d - D * tn, Py = tc_.y_d - D * te;
      if (Px >= tc_.x_min + kMargin && Px <= tc_.x_max - kMargin && Py >= tc_.y_min + kMargin &&
          Py <= tc_.y_max - kMargin)
        break;
      D *= 0.93;
    }
    const double Px = tc_.x_d - D * tn, Py = tc_.y_d - D * te;
    const double s_along = px * tn + py * te;               // 0 at the dock, -D at P
    const double e = -px * te + py * tn;                     // cross-track error
    const bool on_line = s_along >= -D - 0.5 && std::abs(e) < 1.0;
    double chi_d, U_g;
    const double g_near = std::max(g, kUNear);
    if (on_line) {
      chi_d = chi_p - std::atan(e / kLookahead);
      const double ramp = std::clamp((e_d - kRampLo) / (kRampHi - kRampLo), 0.0, 1.0);
      U_g = g_near + (kUFar - g_near) * ramp;
    } else {
      const double dxp = Px - (px + tc_.x_d), dyp = Py - (py + tc_.y_d);
      const double dist = std::hypot(dxp, dyp);
      chi_d = std::atan2(dyp, dxp);
      U_g = std::clamp(0.45 * dist, std::max(g_near, 0.3), kUFar);
    }
    // Water-relative velocity that gives U_g along chi_d; head along it (or astern of it).
    const double wn = U_g * std::cos(chi_d) - cn, we = U_g * std::sin(chi_d) - ce;
    double psi_cmd = std::atan2(we, wn);
    if (std::abs(task::ssa(psi_cmd - chi_d)) > kPi / 2) psi_cmd += kPi;  // reverse through the water
    if (on_line && e_d < kNear) psi_cmd = psi_d + std::clamp(task::ssa(psi_cmd - psi_d), -kMaxOff, kMaxOff);
    const double e_h = task::ssa(psi_cmd - psi);
    const double hn = std::cos(psi), he = std::sin(psi);
    const double U_w = wn * hn + we * he;              // water speed along the bow
    const double u_ref = U_w + cn * hn + ce * he;      // the surge over ground that gives
    const double thrust = D11_ * U_w / 2.0;            // per propeller [N]
    const double n_ff = thrust >= 0 ? std::sqrt(thrust / k_pos_) : -std::sqrt(-thrust / k_neg_);
    double a_c = (n_ff >= 0 ? n_ff / n_max_ : -n_ff / n_min_) + kKu * (u_ref - u);
    a_c *= std::max(0.0, std::cos(e_h));  // turn first when far off heading
    const double a_d = kKpPsi * e_h - kKdPsi * r;
    actions[2 * k] = static_cast<float>(std::clamp(a_c + a_d, -1.0, 1.0));
    actions[2 * k + 1] = static_cast<float>(std::clamp(a_c - a_d, -1.0, 1.0));
  }
}

// ---- Runner ------------------------------------------------------------------------------------

namespace {

TrajRow make_row(const task::TaskConstants& tc, const VesselState& s, double t, double nl, double nr, double al,
                 double ar) {
  TrajRow r;
  r.t = t;
  r.x = s.eta[0];
  r.y = s.eta[1];
  r.psi = s.eta[5];
  r.u = s.nu[0];
  r.v = s.nu[1];
  r.r = s.nu[5];
  const task::Errors e = task::errors(tc, r.x, r.y, r.psi);
  r.e_d = e.e_d;
  r.e_psi = e.e_psi;
  r.n_left = nl;
  r.n_right = nr;
  r.a_left = al;
  r.a_right = ar;
  return r;
}

void run_group(const TaskConfig& cfg, const Suite& suite, const std::vector<int>& idx, std::uint64_t seed,
               Policy& policy, const RunOptions& opt, RunResult& res) {
  const int n = static_cast<int>(idx.size());
  DockingEnv env(cfg, n, seed, opt.threads);
  const int d = env.obs_dim();
  if (policy.obs_dim() >= 0 && policy.obs_dim() != d)
    throw EvalError("policy '" + policy.name() + "' expects " + std::to_string(policy.obs_dim()) +
                    " observations, the task config '" + cfg.name + "' gives " + std::to_string(d) +
                    " (obs.measured_current = " + (cfg.obs.measured_current ? "true" : "false") + ")");
  for (int k = 0; k < n; ++k) env.set_fixed_init(k, suite.episodes[idx[k]].init);
  env.reset(seed);
  const task::TaskConstants tc = task::TaskConstants::from(cfg);
  const KernelConstants<float> kc = make_kernel_constants<float>(env.model());  // propeller limits
  const double h = cfg.sim.h;

  std::vector<Trajectory> traj(n);
  std::vector<std::uint8_t> active(n, 1);
  for (int k = 0; k < n; ++k) {
    const double n0 = env.state().n_cmd[0][k], n1 = env.state().n_cmd[1][k];
    traj[k].reserve(512);
    traj[k].push_back(make_row(tc, env.true_state(k), 0.0, n0, n1, 0.0, 0.0));
  }
  std::vector<float> obs_buf(static_cast<std::size_t>(n) * d), act_buf(2 * static_cast<std::size_t>(n));
  std::vector<float> actions(2 * static_cast<std::size_t>(n), 0.f);
  std::vector<std::uint64_t> keys(n);
  std::vector<int> rows;
  std::vector<double> ret(n, 0.0);
  int remaining = n;
  for (int step = 1; remaining > 0; ++step) {
    rows.clear();
    for (int k = 0; k < n; ++k)
      if (active[k]) rows.push_back(k);
    const int m = static_cast<int>(rows.size());
    for (int j = 0; j < m; ++j) {
      const int k = rows[j];
      std::memcpy(&obs_buf[static_cast<std::size_t>(j) * d], env.obs() + static_cast<std::size_t>(k) * d,
                  sizeof(float) * d);
      keys[j] = rng::Stream::make(seed, static_cast<std::uint64_t>(k), static_cast<std::uint64_t>(step), rng::kPolicy).key;
    }
    policy.act(obs_buf.data(), m, act_buf.data(), keys.data());
    std::fill(actions.begin(), actions.end(), 0.f);
    for (int j = 0; j < m; ++j) {
      actions[2 * rows[j]] = act_buf[2 * j];
      actions[2 * rows[j] + 1] = act_buf[2 * j + 1];
    }
    env.step(actions.data(), actions.size());
    res.env_steps += n;
    const std::uint8_t* oc = env.outcome();
    for (const EpisodeStats& st : env.finished()) ret[st.env] = st.ret;
    // An ended episode's last row is its final state: the env has already reset that vessel.
    const BatchState<float>& now = env.state();
    for (int k : rows) {
      const bool ended = oc[k] != 0;
      const VesselState s = ended ? env.final_state(k) : env.true_state(k);
      const std::array<float, 2> nc = ended ? env.final_command(k) : std::array<float, 2>{now.n_cmd[0][k], now.n_cmd[1][k]};
      traj[k].push_back(make_row(tc, s, step * h, nc[0], nc[1], actions[2 * k], actions[2 * k + 1]));
      if (oc[k] == 0) continue;
      active[k] = 0;
      --remaining;
      const int ep = idx[k];
      EpisodeMetrics em = compute_metrics(traj[k], static_cast<Outcome>(oc[k]), h, kc.n_max, kc.n_min);
      em.ret = ret[k];
      em.seed = seed;
      res.episodes[ep] = em;
      if (opt.on_episode) opt.on_episode(ep, traj[k], em);
      if (opt.keep_trajectories) res.trajectories[ep] = std::move(traj[k]);
      Trajectory().swap(traj[k]);
    }
  }
  const InputCounters& c = env.counters();
  res.counters.nonfinite_actions += c.nonfinite_actions;
  res.counters.clipped_actions += c.clipped_actions;
  res.counters.diverged += c.diverged;
}

}  // namespace

RunResult run_suite(const TaskConfig& cfg, const Suite& suite, Policy& policy, const RunOptions& opt) {
  check_suite(suite, cfg);
  const auto t0 = std::chrono::steady_clock::now();
  RunResult res;
  const std::size_t N = suite.episodes.size();
  res.episodes.resize(N);
  if (opt.keep_trajectories) res.trajectories.resize(N);
  // Episodes grouped by seed, in order of first appearance; input order within a group.
  std::vector<std::uint64_t> seeds;
  std::map<std::uint64_t, std::vector<int>> groups;
  for (std::size_t i = 0; i < N; ++i) {
    const std::uint64_t s = suite.episodes[i].seed.value_or(opt.seed);
    auto& g = groups[s];
    if (g.empty()) seeds.push_back(s);
    g.push_back(static_cast<int>(i));
  }
  for (std::uint64_t s : seeds) run_group(cfg, suite, groups[s], s, policy, opt, res);
  res.wall_s = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
  return res;
}

// ---- Writers -----------------------------------------------------------------------------------

namespace {

std::string num(double v, const char* f = "%.10g") {
  if (!std::isfinite(v)) return "";
  return fmt(f, v);
}

std::string jnum(double v) {
  if (!std::isfinite(v)) return "null";
  return fmt("%.10g", v);
}

std::string jstr(const std::string& s) {
  std::string o = "\"";
  for (unsigned char c : s) {
    switch (c) {
      case '"': o += "\\\""; break;
      case '\\': o += "\\\\"; break;
      case '\n': o += "\\n"; break;
      case '\r': o += "\\r"; break;
      case '\t': o += "\\t"; break;
      default:
        if (c < 0x20) {
          char b[8];
          std::snprintf(b, sizeof b, "\\u%04x", c);
          o += b;
        } else {
          o += static_cast<char>(c);
        }
    }
  }
  return o + "\"";
}

std::string jstat(const Stat& s) {
  return "{\"mean\": " + jnum(s.mean) + ", \"median\": " + jnum(s.median) + ", \"n\": " + std::to_string(s.n) + "}";
}

std::string jinterval(const Interval& i) { return "[" + jnum(i.lo) + ", " + jnum(i.hi) + "]"; }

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
      "final_e_d,final_x,final_y,final_u,final_abs_e_psi_deg,time_to_dock,mean_abs_dn_dt,saturated_fraction,max_abs_u\n";
  for (std::size_t i = 0; i < m.size(); ++i) {
    const Scenario& s = suite.episodes[i];
    const EpisodeMetrics& e = m[i];
    o += std::to_string(i) + "," + s.group + "," + std::to_string(s.start) + "," + num(s.init.x0) + "," +
         num(s.init.y0) + "," + num(deg(s.init.psi0)) + "," + num(s.init.u0) + "," + num(s.init.V_c) + "," +
         num(deg(s.init.beta_c)) + "," + std::to_string(e.seed) + "," + to_string(e.outcome) + "," +
         std::to_string(e.steps) + "," + num(e.seconds) + "," + num(e.ret, "%.8g") + "," +
         num(e.final_e_d, "%.6g") + "," + num(e.final_x, "%.6g") + "," + num(e.final_y, "%.6g") + "," +
         num(e.final_u, "%.6g") + "," + num(e.final_abs_e_psi_deg, "%.6g") + "," + num(e.time_to_dock) + "," +
         num(e.mean_abs_dn_dt, "%.6g") + "," + num(e.saturated_fraction, "%.6g") + "," + num(e.max_abs_u, "%.6g") + "\n";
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
  std::string o = "{\n";
  o += "  \"suite\": " + jstr(info.suite) + ",\n";
  o += "  \"policy\": " + jstr(info.policy) + ",\n";
  o += "  \"policy_kind\": " + jstr(info.policy_kind) + ",\n";
  o += "  \"policy_global_step\": " + (info.policy_global_step >= 0 ? std::to_string(info.policy_global_step) : "null") + ",\n";
  o += std::string("  \"deterministic\": ") + (info.deterministic ? "true" : "false") + ",\n";
  o += "  \"seed\": " + std::to_string(info.seed) + ",\n";
  o += "  \"threads\": " + std::to_string(info.threads) + ",\n";
  o += "  \"command\": " + jstr(info.command_line) + ",\n";
  o += "  \"config_name\": " + jstr(info.config_name) + ",\n";
  o += "  \"episodes\": " + std::to_string(s.episodes) + ",\n";
  o += "  \"success_rate\": " + jnum(s.success_rate) + ",\n";
  o += "  \"success_wilson95\": " + jinterval(s.wilson) + ",\n";
  o += "  \"outcomes\": {\"docked\": " + std::to_string(s.docked) + ", \"out_of_bounds\": " +
       std::to_string(s.out_of_bounds) + ", \"step_limit\": " + std::to_string(s.step_limit) +
       ", \"diverged\": " + std::to_string(s.diverged) + "},\n";
  o += "  \"final_e_d\": " + jstat(s.final_e_d) + ",\n";
  o += "  \"final_x\": " + jstat(s.final_x) + ",\n";
  o += "  \"final_u\": " + jstat(s.final_u) + ",\n";
  o += "  \"final_abs_e_psi_deg\": " + jstat(s.final_abs_e_psi_deg) + ",\n";
  o += "  \"time_to_dock_s\": " + jstat(s.time_to_dock) + ",\n";
  o += "  \"mean_abs_dn_dt\": " + jstat(s.mean_abs_dn_dt) + ",\n";
  o += "  \"saturated_fraction\": " + jstat(s.saturated_fraction) + ",\n";
  o += "  \"max_abs_u\": " + jstat(s.max_abs_u) + ",\n";
  o += "  \"steps\": " + jstat(s.steps) + ",\n";
  o += "  \"groups\": [\n";
  for (std::size_t i = 0; i < s.groups.size(); ++i) {
    const GroupSummary& g = s.groups[i];
    o += "    {\"name\": " + jstr(g.name) + ", \"current_speed\": " + jnum(g.V_c) + ", \"current_dir_deg\": " +
         jnum(g.beta_c_deg) + ", \"episodes\": " + std::to_string(g.episodes) + ", \"docked\": " +
         std::to_string(g.docked) + ", \"success_rate\": " + jnum(g.success_rate) + ", \"success_wilson95\": " +
         jinterval(g.wilson) + "}" + (i + 1 < s.groups.size() ? "," : "") + "\n";
  }
  o += "  ],\n";
  o += "  \"input_counters\": {\"nonfinite_actions\": " + std::to_string(r.counters.nonfinite_actions) +
       ", \"clipped_actions\": " + std::to_string(r.counters.clipped_actions) + ", \"diverged\": " +
       std::to_string(r.counters.diverged) + "},\n";
  o += "  \"env_steps\": " + std::to_string(r.env_steps) + ",\n";
  o += "  \"wall_s\": " + jnum(r.wall_s) + ",\n";
  o += "  \"config_toml\": " + jstr(info.config_toml) + "\n";
  o += "}\n";
  return o;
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
