// Evaluation: metrics on hand-made trajectories with known answers, the Wilson interval
// against textbook values, the scenario parser's errors, the suites' episodes, and end-to-end runs
// of small suites with the scripted baseline that check the output files and their contents.
#include <gtest/gtest.h>
#include <unistd.h>

#include <algorithm>
#include <cmath>
#include <cstdlib>
#include <filesystem>
#include <functional>
#include <fstream>
#include <limits>
#include <map>
#include <set>
#include <sstream>

#include <nlohmann/json.hpp>

#include "otter/docking_env.hpp"
#include "otter/eval.hpp"
#include "test_util.hpp"

using namespace otter;
using namespace otter::eval;
namespace fs = std::filesystem;

namespace {

constexpr double kPi = 3.14159265358979323846;
constexpr double kNaN = std::numeric_limits<double>::quiet_NaN();
const double kNMax = make_model().n_max, kNMin = make_model().n_min;

TrajRow row(double t, double x, double y, double psi_deg, double u, double nl, double nr) {
  TrajRow r{};
  r.t = t;
  r.x = x;
  r.y = y;
  r.psi = psi_deg * kPi / 180.0;
  r.u = u;
  r.e_d = std::hypot(x, y);
  r.e_psi = task::ssa(kPi - r.psi);
  r.n_left = nl;
  r.n_right = nr;
  return r;
}

std::string error_of(const std::function<void()>& f) {
  try {
    f();
  } catch (const std::exception& e) {
    return e.what();
  }
  return "";
}

fs::path temp_dir(const std::string& name) { return otter::test_util::fresh_temp_dir("otter_eval", name); }
using otter::test_util::slurp;

std::vector<std::vector<std::string>> read_csv(const fs::path& p) {
  std::vector<std::vector<std::string>> rows;
  std::ifstream f(p);
  std::string line;
  while (std::getline(f, line)) {
    std::vector<std::string> r;
    std::stringstream ss(line);
    std::string cell;
    while (std::getline(ss, cell, ',')) r.push_back(cell);
    if (!line.empty() && line.back() == ',') r.push_back("");
    rows.push_back(r);
  }
  return rows;
}

TaskConfig case1() {
  TaskConfig c;
  c.name = "case1";
  c.sim.h = 0.02;
  c.current.enabled = false;
  c.sensors.enabled = false;
  c.obs.measured_current = false;
  c.reward.C_n = 2.0;
  c.reward.C_adot = 0.0;
  c.reward.alpha = 0.5;
  return c;
}

}  // namespace

// ---- Metrics ------------------------------------------------------------------------------------

TEST(EvalMetrics, DockingAtExactlyTheLimits) {
  // Ends at e_d = 1 m, x = 0, u = 0.2 m/s, e_psi = 45 deg: every condition at its boundary.
  const double h = 0.05;
  Trajectory t = {row(0, 9, 0, 180, 1.0, 0, 0), row(h, 5, 0.5, 170, 0.8, 50, 50), row(2 * h, 2, 0.8, 150, 0.4, 50, 50),
                  row(3 * h, 0.0, 1.0, 135, 0.2, 50, 50)};
  const EpisodeMetrics m = compute_metrics(t, Outcome::docked, h, kNMax, kNMin);
  EXPECT_EQ(m.outcome, Outcome::docked);
  EXPECT_EQ(m.steps, 3);
  EXPECT_DOUBLE_EQ(m.seconds, 0.15);
  EXPECT_DOUBLE_EQ(m.time_to_dock, 0.15);
  EXPECT_DOUBLE_EQ(m.final_e_d, 1.0);
  EXPECT_DOUBLE_EQ(m.final_x, 0.0);
  EXPECT_DOUBLE_EQ(m.final_y, 1.0);
  EXPECT_DOUBLE_EQ(m.final_u, 0.2);
  EXPECT_NEAR(m.final_abs_e_psi_deg, 45.0, 1e-12);
  EXPECT_DOUBLE_EQ(m.mean_abs_dn_dt, 0.0);     // constant commands
  EXPECT_DOUBLE_EQ(m.saturated_fraction, 0.0);
  EXPECT_DOUBLE_EQ(m.max_abs_u, 1.0);  // the start's surge is the peak
  // The env's success test accepts exactly these limits (inclusive), and not one ulp beyond.
  const task::TaskConstants tc = task::TaskConstants::from(TaskConfig{});
  const auto e = task::errors(tc, 0.0, 1.0, task::deg2rad(135.0));
  EXPECT_TRUE(task::docked(tc, task::Errors{e.x_t, e.y_t, 1.0, task::deg2rad(45.0)}, 0.2));
  EXPECT_FALSE(task::docked(tc, task::Errors{e.x_t, e.y_t, std::nextafter(1.0, 2.0), e.e_psi}, 0.2));
  EXPECT_FALSE(task::docked(tc, task::Errors{e.x_t, e.y_t, 1.0, task::deg2rad(45.0)}, std::nextafter(0.2, 1.0)));
  EXPECT_FALSE(task::docked(tc, task::Errors{-1e-12, e.y_t, 1.0, task::deg2rad(45.0)}, 0.2));
  // A failed episode has no time to dock.
  EXPECT_TRUE(std::isnan(compute_metrics(t, Outcome::out_of_bounds, h, kNMax, kNMin).time_to_dock));
}

TEST(EvalMetrics, SaturatingThrust) {
  // Left propeller bangs between the limits every step, right one holds 30 rad/s.
  const double h = 0.05;
  Trajectory t = {row(0, 9, 0, 180, 1, 0, 0)};
  for (int k = 1; k <= 4; ++k) t.push_back(row(k * h, 9, 0, 180, 1, k % 2 ? kNMax : kNMin, 30));
  EpisodeMetrics m = compute_metrics(t, Outcome::step_limit, h, kNMax, kNMin);
  EXPECT_DOUBLE_EQ(m.saturated_fraction, 1.0);
  // Three differences of (n_max - n_min) on one propeller, none on the other, over 2 x 3 terms.
  EXPECT_NEAR(m.mean_abs_dn_dt, 3 * (kNMax - kNMin) / (2 * 3 * h), 1e-9);
  EXPECT_NEAR(m.mean_abs_dn_dt, 2056.68, 0.01);  // (103.931 + 101.737) / 0.1
  // Half of the steps at a limit; the first command is not differenced against row 0.
  t = {row(0, 9, 0, 180, 1, 0, 0), row(h, 9, 0, 180, 1, 50, 50), row(2 * h, 9, 0, 180, 1, 50, kNMin),
       row(3 * h, 9, 0, 180, 1, 50, 60), row(4 * h, 9, 0, 180, 1, kNMax - 1e-4, 60)};
  m = compute_metrics(t, Outcome::step_limit, h, kNMax, kNMin);
  EXPECT_DOUBLE_EQ(m.saturated_fraction, 0.5);
  const double expect = (std::abs(kNMin - 50) + std::abs(60 - kNMin) + std::abs(kNMax - 1e-4 - 50)) / (2 * 3 * h);
  EXPECT_NEAR(m.mean_abs_dn_dt, expect, 1e-9);
  // One step: no rate.
  t.resize(2);
  EXPECT_TRUE(std::isnan(compute_metrics(t, Outcome::docked, h, kNMax, kNMin).mean_abs_dn_dt));
}

TEST(EvalMetrics, DivergenceIsCountedAndItsNaNsSkipped) {
  const double h = 0.05;
  Trajectory good = {row(0, 9, 0, 180, 1, 0, 0), row(h, 0.5, 0.0, 180, 0.1, 20, 20)};
  Trajectory bad = {row(0, 9, 0, 180, 1, 0, 0), row(h, 8.9, 0, 180, 1, 20, 20)};
  bad.push_back(row(2 * h, kNaN, kNaN, kNaN, kNaN, 20, 20));
  const EpisodeMetrics mg = compute_metrics(good, Outcome::docked, h, kNMax, kNMin);
  const EpisodeMetrics mb = compute_metrics(bad, Outcome::diverged, h, kNMax, kNMin);
  EXPECT_EQ(mb.outcome, Outcome::diverged);
  EXPECT_EQ(mb.steps, 2);
  EXPECT_TRUE(std::isnan(mb.final_e_d));
  EXPECT_TRUE(std::isnan(mb.final_abs_e_psi_deg));
  EXPECT_TRUE(std::isnan(mb.time_to_dock));
  Suite s;
  s.episodes.resize(2);
  s.episodes[0].group = s.episodes[1].group = "g";
  const Summary sum = summarize(s, {mg, mb});
  EXPECT_EQ(sum.episodes, 2);
  EXPECT_EQ(sum.docked, 1);
  EXPECT_EQ(sum.diverged, 1);
  EXPECT_EQ(sum.out_of_bounds + sum.step_limit, 0);
  EXPECT_DOUBLE_EQ(sum.success_rate, 0.5);
  EXPECT_EQ(sum.final_e_d.n, 1);  // the NaN is skipped, not averaged
  EXPECT_DOUBLE_EQ(sum.final_e_d.mean, 0.5);
  EXPECT_EQ(sum.time_to_dock.n, 1);
  EXPECT_DOUBLE_EQ(sum.time_to_dock.mean, 0.05);
  ASSERT_EQ(sum.groups.size(), 1u);
  EXPECT_EQ(sum.groups[0].docked, 1);
}

TEST(EvalMetrics, WilsonIntervalKnownValues) {
  // 95 % Wilson score intervals (z = 1.95996), as tabulated by e.g. Newcombe (1998) and online
  // calculators: 0/10 -> [0, 0.2775], 5/10 -> [0.2366, 0.7634], 10/10 -> [0.7225, 1],
  // 81/100 -> [0.7222, 0.8749].
  struct Case {
    int k, n;
    double lo, hi;
  } cases[] = {{0, 10, 0.0, 0.2775}, {5, 10, 0.2366, 0.7634}, {10, 10, 0.7225, 1.0}, {81, 100, 0.7222, 0.8749}};
  for (const Case& c : cases) {
    const Interval i = wilson_interval(c.k, c.n);
    EXPECT_NEAR(i.lo, c.lo, 5e-5) << c.k << "/" << c.n;
    EXPECT_NEAR(i.hi, c.hi, 5e-5) << c.k << "/" << c.n;
  }
  EXPECT_EQ(wilson_interval(0, 10).lo, 0.0);
  EXPECT_EQ(wilson_interval(10, 10).hi, 1.0);
  const Interval none = wilson_interval(0, 0);
  EXPECT_EQ(none.lo, 0.0);
  EXPECT_EQ(none.hi, 1.0);
  EXPECT_THROW(wilson_interval(11, 10), std::invalid_argument);
}

TEST(EvalMetrics, MeanAndMedian) {
  Stat s = stat_of({3, 1, 2});
  EXPECT_DOUBLE_EQ(s.mean, 2.0);
  EXPECT_DOUBLE_EQ(s.median, 2.0);
  s = stat_of({4, 1, kNaN, 2, 10});
  EXPECT_EQ(s.n, 4);
  EXPECT_DOUBLE_EQ(s.mean, 4.25);
  EXPECT_DOUBLE_EQ(s.median, 3.0);
  s = stat_of({kNaN});
  EXPECT_EQ(s.n, 0);
  EXPECT_TRUE(std::isnan(s.mean));
}

// ---- Scenario files -----------------------------------------------------------------------------

TEST(EvalScenarios, ParsesColumnsInAnyOrderWithCommentsAndSeeds) {
  const std::string text =
      "# my starts\r\n"
      "u0, x0,y0,psi0_deg,current_dir_deg,current_speed,seed\r\n"
      "\r\n"
      "1.0,9,-3,150,180,0.4,7\r\n"
      "# a comment between rows\n"
      "0.9,8,2.5,200,120,0,0\n";
  const Suite s = parse_scenarios_csv(text, "s.csv");
  ASSERT_EQ(s.episodes.size(), 2u);
  const Scenario& a = s.episodes[0];
  EXPECT_DOUBLE_EQ(a.init.x0, 9);
  EXPECT_DOUBLE_EQ(a.init.y0, -3);
  EXPECT_NEAR(a.init.psi0, 150 * kPi / 180, 1e-15);
  EXPECT_DOUBLE_EQ(a.init.u0, 1.0);
  EXPECT_DOUBLE_EQ(a.init.V_c, 0.4);
  EXPECT_NEAR(a.init.beta_c, kPi, 1e-15);
  EXPECT_EQ(a.seed.value(), 7u);
  EXPECT_EQ(a.line, 4);
  EXPECT_EQ(s.episodes[1].seed.value(), 0u);
  EXPECT_EQ(s.episodes[1].line, 6);
  // Without a seed column there is none.
  const Suite t = parse_scenarios_csv("x0,y0,psi0_deg,u0,current_speed,current_dir_deg\n9,0,180,1,0,0\n");
  EXPECT_FALSE(t.episodes[0].seed.has_value());
}

TEST(EvalScenarios, ErrorsNameLineAndColumn) {
  const std::string H = "x0,y0,psi0_deg,u0,current_speed,current_dir_deg\n";
  auto err = [](const std::string& text) { return error_of([&] { parse_scenarios_csv(text, "f.csv"); }); };
  std::string e = err(H + "9,0,180,1,0,0\n9,abc,180,1,0,0\n");
  EXPECT_NE(e.find("f.csv:3:2:"), std::string::npos) << e;
  EXPECT_NE(e.find("y0"), std::string::npos) << e;
  EXPECT_NE(e.find("'abc' is not a number"), std::string::npos) << e;
  e = err(H + "9,0,180,1,0\n");
  EXPECT_NE(e.find("f.csv:2:6:"), std::string::npos) << e;
  EXPECT_NE(e.find("expected 6 fields, got 5"), std::string::npos) << e;
  e = err(H + "9,0,180,1,0,0,5\n");
  EXPECT_NE(e.find("f.csv:2:7:"), std::string::npos) << e;
  e = err("x0,y0,heading,u0,current_speed,current_dir_deg\n");
  EXPECT_NE(e.find("f.csv:1:3:"), std::string::npos) << e;
  EXPECT_NE(e.find("unknown column 'heading'"), std::string::npos) << e;
  e = err("x0,y0,psi0_deg,u0,current_speed\n");
  EXPECT_NE(e.find("missing column 'current_dir_deg'"), std::string::npos) << e;
  EXPECT_NE(e.find("f.csv:1:"), std::string::npos) << e;
  e = err("x0,y0,x0,psi0_deg,u0,current_speed,current_dir_deg\n");
  EXPECT_NE(e.find("f.csv:1:3: duplicate column 'x0'"), std::string::npos) << e;
  e = err(H + "9,0,180,1,-0.1,0\n");
  EXPECT_NE(e.find("f.csv:2:5:"), std::string::npos) << e;
  EXPECT_NE(e.find(">= 0"), std::string::npos) << e;
  e = err(H + "9,0,180,1,0,inf\n");
  EXPECT_NE(e.find("f.csv:2:6:"), std::string::npos) << e;
  e = err(H + "9,,180,1,0,0\n");
  EXPECT_NE(e.find("f.csv:2:2:"), std::string::npos) << e;
  EXPECT_NE(e.find("empty"), std::string::npos) << e;
  e = err(H + "9,1.5x,180,1,0,0\n");
  EXPECT_NE(e.find("f.csv:2:2:"), std::string::npos) << e;
  e = err("x0,y0,psi0_deg,u0,current_speed,current_dir_deg,seed\n9,0,180,1,0,0,-3\n");
  EXPECT_NE(e.find("f.csv:2:7:"), std::string::npos) << e;
  EXPECT_NE(e.find("non-negative integer"), std::string::npos) << e;
  e = err(H);
  EXPECT_NE(e.find("no episodes"), std::string::npos) << e;
  e = err("# only a comment\n");
  EXPECT_NE(e.find("no header"), std::string::npos) << e;
  e = error_of([] { load_scenarios_csv("/nonexistent/dir/s.csv"); });
  EXPECT_NE(e.find("/nonexistent/dir/s.csv"), std::string::npos) << e;
  // A start outside the operating area is an error naming the episode and its line.
  const Suite out = parse_scenarios_csv(H + "9,0,180,1,0,0\n11,0,180,1,0,0\n", "f.csv");
  e = error_of([&] { check_suite(out, TaskConfig{}); });
  EXPECT_NE(e.find("episode 1 (line 3)"), std::string::npos) << e;
  EXPECT_NE(e.find("outside the operating area"), std::string::npos) << e;
}

// ---- Suites -------------------------------------------------------------------------------------

TEST(EvalSuites, Thesis71) {
  const Suite s = make_suite("thesis-7.1", SuiteOptions{}, TaskConfig{});
  ASSERT_EQ(s.episodes.size(), 5u);
  const double want[5][3] = {{9, -3, 150}, {9, -2, 160}, {9, 0, 180}, {9, 2, 200}, {9, 3, 210}};
  for (int k = 0; k < 5; ++k) {
    const EpisodeInit& in = s.episodes[k].init;
    EXPECT_EQ(in.x0, want[k][0]);
    EXPECT_EQ(in.y0, want[k][1]);
    EXPECT_NEAR(in.psi0 * 180 / kPi, want[k][2], 1e-12);
    EXPECT_EQ(in.u0, 1.0);
    EXPECT_EQ(in.V_c, 0.0);
    EXPECT_EQ(s.episodes[k].start, k + 1);
  }
}

TEST(EvalSuites, ThesisCase2IsSeededAndInRange) {
  SuiteOptions o;
  o.seed = 3;
  const Suite a = make_suite("thesis-case2", o, TaskConfig{});
  const Suite b = make_suite("thesis-case2", o, TaskConfig{});
  o.seed = 4;
  const Suite c = make_suite("thesis-case2", o, TaskConfig{});
  ASSERT_EQ(a.episodes.size(), 50u);
  int differ = 0;
  double ymin = 1e9, ymax = -1e9;
  for (int k = 0; k < 50; ++k) {
    const EpisodeInit& in = a.episodes[k].init;
    EXPECT_EQ(in.x0, 9.0);
    EXPECT_GE(in.y0, -4.0);
    EXPECT_LE(in.y0, 4.0);
    EXPECT_GE(in.psi0 * 180 / kPi, 150.0 - 1e-9);
    EXPECT_LE(in.psi0 * 180 / kPi, 210.0 + 1e-9);
    EXPECT_GE(in.u0, 0.8);
    EXPECT_LE(in.u0, 1.2);
    EXPECT_EQ(in.V_c, 0.0);
    EXPECT_EQ(in.y0, b.episodes[k].init.y0);
    EXPECT_EQ(in.u0, b.episodes[k].init.u0);
    differ += in.y0 != c.episodes[k].init.y0;
    ymin = std::min(ymin, in.y0);
    ymax = std::max(ymax, in.y0);
  }
  EXPECT_EQ(differ, 50);
  EXPECT_LT(ymin, -2.0);  // spread over the range
  EXPECT_GT(ymax, 2.0);
}

TEST(EvalSuites, Thesis72AllCurrentsOrAGivenOne) {
  const Suite s = make_suite("thesis-7.2", SuiteOptions{}, TaskConfig{});
  ASSERT_EQ(s.episodes.size(), 46u);  // 9 + 5 + 5 + 9 + 9 + 9
  std::map<std::string, std::vector<int>> starts;
  for (const Scenario& e : s.episodes) {
    starts[e.group].push_back(e.start);
    EXPECT_EQ(e.init.x0, 9.0);
    EXPECT_EQ(e.init.y0, -5.0 + e.start);
    const double psi[9] = {150, 160, 170, 175, 180, 185, 190, 200, 210};
    EXPECT_NEAR(e.init.psi0 * 180 / kPi, psi[e.start - 1], 1e-12);
    EXPECT_GE(e.init.u0, 0.8);
    EXPECT_LE(e.init.u0, 1.2);
  }
  const std::vector<int> all{1, 2, 3, 4, 5, 6, 7, 8, 9}, odd{1, 3, 5, 7, 9};
  EXPECT_EQ(starts.size(), 6u);
  EXPECT_EQ(starts["Vc0.40_b180"], all);
  EXPECT_EQ(starts["Vc0.20_b140"], odd);
  EXPECT_EQ(starts["Vc0.20_b220"], odd);
  EXPECT_EQ(starts["Vc0.40_b120"], all);
  EXPECT_EQ(starts["Vc0.40_b240"], all);
  EXPECT_EQ(starts["Vc0.50_b180"], all);
  for (const Scenario& e : s.episodes)
    if (e.group == "Vc0.20_b140") {
      EXPECT_DOUBLE_EQ(e.init.V_c, 0.2);
      EXPECT_NEAR(e.init.beta_c * 180 / kPi, 140.0, 1e-12);
    }
  SuiteOptions o;
  o.current_speed = 0.3;
  o.current_dir_deg = 200;
  const Suite g = make_suite("thesis-7.2", o, TaskConfig{});
  ASSERT_EQ(g.episodes.size(), 9u);
  for (const Scenario& e : g.episodes) {
    EXPECT_EQ(e.init.V_c, 0.3);
    EXPECT_NEAR(e.init.beta_c * 180 / kPi, 200.0, 1e-12);
    EXPECT_EQ(e.group, "Vc0.30_b200");
  }
  o.current_dir_deg.reset();
  EXPECT_NE(error_of([&] { make_suite("thesis-7.2", o, TaskConfig{}); }).find("both"), std::string::npos);
}

TEST(EvalSuites, CurrentGridHas270Episodes) {
  const Suite s = make_suite("current-grid", SuiteOptions{}, TaskConfig{});
  ASSERT_EQ(s.episodes.size(), 270u);
  std::map<std::pair<int, int>, int> cells;
  std::map<int, double> u0_of_start;
  for (const Scenario& e : s.episodes) {
    const int v = static_cast<int>(std::lround(e.init.V_c * 10));
    const int b = static_cast<int>(std::lround(e.init.beta_c * 180 / kPi));
    EXPECT_NEAR(e.init.V_c, v / 10.0, 1e-15);
    EXPECT_TRUE(b == 120 || b == 150 || b == 180 || b == 210 || b == 240) << b;
    ++cells[{v, b}];
    // The same start has the same u0 in every cell.
    auto [it, fresh] = u0_of_start.emplace(e.start, e.init.u0);
    if (!fresh) {
      EXPECT_EQ(it->second, e.init.u0);
    }
  }
  EXPECT_EQ(cells.size(), 30u);
  for (const auto& [k, n] : cells) EXPECT_EQ(n, 9);
  EXPECT_EQ(cells.begin()->first.first, 0);
  EXPECT_EQ(cells.rbegin()->first.first, 5);
  SuiteOptions o;
  o.current_speed = 0.1;
  o.current_dir_deg = 180;
  EXPECT_THROW(make_suite("current-grid", o, TaskConfig{}), EvalError);
}

// varying-current: the grid's 270 episodes, run under the Gauss-Markov current of the config's
// [current] keys (their documented defaults unless changed).
TEST(EvalSuites, VaryingCurrentIsTheGridUnderAVaryingCurrent) {
  const TaskConfig cfg;  // case 3 defaults: constant current
  const Suite grid = make_suite("current-grid", SuiteOptions{}, cfg);
  const Suite vary = make_suite("varying-current", SuiteOptions{}, cfg);
  ASSERT_EQ(vary.episodes.size(), 270u);
  for (std::size_t i = 0; i < grid.episodes.size(); ++i) {
    EXPECT_EQ(vary.episodes[i].init.x0, grid.episodes[i].init.x0);
    EXPECT_EQ(vary.episodes[i].init.u0, grid.episodes[i].init.u0);
    EXPECT_EQ(vary.episodes[i].init.V_c, grid.episodes[i].init.V_c);
    EXPECT_EQ(vary.episodes[i].group, grid.episodes[i].group);
  }
  EXPECT_FALSE(grid.varying_current);
  EXPECT_TRUE(vary.varying_current);
  EXPECT_EQ(suite_task_config(grid, cfg), cfg);
  const TaskConfig vc = suite_task_config(vary, cfg);
  EXPECT_EQ(vc.current.model, CurrentModel::gauss_markov);
  EXPECT_EQ(vc.current.speed_sigma, 0.1);
  EXPECT_EQ(vc.current.dir_sigma_deg, 15.0);
  EXPECT_NE(vary.description.find("speed sigma 0.1 m/s, tau 20 s"), std::string::npos) << vary.description;
  // The strengths are the config's: a --set changes them.
  RunConfig rc;
  apply_override(rc, "current.speed_sigma=0.2");
  EXPECT_EQ(suite_task_config(vary, rc.task).current.speed_sigma, 0.2);
  // A config without a current (case 1) still gets one (the grid's currents, varying).
  TaskConfig c1 = cfg;
  c1.current.enabled = false;
  EXPECT_TRUE(suite_task_config(vary, c1).current.enabled);
  SuiteOptions o;
  o.current_speed = 0.1;
  o.current_dir_deg = 180;
  EXPECT_THROW(make_suite("varying-current", o, cfg), EvalError);
  const std::vector<std::string> names = suite_names();
  EXPECT_NE(std::find(names.begin(), names.end(), "varying-current"), names.end());
}

TEST(EvalSuites, RandomFollowsTheTrainingDistribution) {
  SuiteOptions o;
  o.episodes = 400;
  o.seed = 9;
  TaskConfig cfg;
  // The default draws psi0 from [150, 210] on either side; eq. 6.3 is checked below.
  int crossed = 0;
  for (const Scenario& e : make_suite("random", o, cfg).episodes) {
    const double psi = e.init.psi0 * 180 / kPi;
    EXPECT_GE(psi, 150 - 1e-9);
    EXPECT_LE(psi, 210 + 1e-9);
    crossed += (e.init.y0 < 0) == (psi > 180);
  }
  EXPECT_GT(crossed, 400 / 4);  // about half
  cfg.init.psi0_by_side = true;
  const Suite s = make_suite("random", o, cfg);
  ASSERT_EQ(s.episodes.size(), 400u);
  double vmax = 0;
  for (const Scenario& e : s.episodes) {
    const EpisodeInit& in = e.init;
    EXPECT_GE(in.x0, 5.0);
    EXPECT_LE(in.x0, 9.5);
    EXPECT_GE(in.y0, -4.0);
    EXPECT_LE(in.y0, 4.0);
    const double psi = in.psi0 * 180 / kPi;
    if (in.y0 < 0) {
      EXPECT_GE(psi, 150 - 1e-9);
      EXPECT_LE(psi, 180 + 1e-9);
    } else {
      EXPECT_GE(psi, 180 - 1e-9);
      EXPECT_LE(psi, 210 + 1e-9);
    }
    EXPECT_GE(in.V_c, 0.0);
    EXPECT_LE(in.V_c, 0.5);
    EXPECT_GE(in.beta_c * 180 / kPi, 120 - 1e-9);
    EXPECT_LE(in.beta_c * 180 / kPi, 240 + 1e-9);
    vmax = std::max(vmax, in.V_c);
  }
  EXPECT_GT(vmax, 0.45);
  cfg.current.enabled = false;
  for (const Scenario& e : make_suite("random", o, cfg).episodes) EXPECT_EQ(e.init.V_c, 0.0);
  EXPECT_EQ(make_suite("random", SuiteOptions{}, cfg).episodes.size(), 1000u);  // the default
  EXPECT_NE(error_of([] { make_suite("nope", SuiteOptions{}, TaskConfig{}); }).find("unknown suite 'nope'"),
            std::string::npos);
}

// ---- Running ------------------------------------------------------------------------------------

TEST(EvalRun, ScriptedBaselineDocksThesis71AndWritesTheFiles) {
  const TaskConfig cfg = case1();
  const Suite suite = make_suite("thesis-7.1", SuiteOptions{}, cfg);
  ScriptedPolicy pol(cfg);
  RunOptions ro;
  int seen = 0;
  ro.on_episode = [&](int, const Trajectory&, const EpisodeMetrics&) { ++seen; };
  const RunResult r = run_suite(cfg, suite, pol, ro);
  EXPECT_EQ(seen, 5);
  ASSERT_EQ(r.episodes.size(), 5u);
  ASSERT_EQ(r.trajectories.size(), 5u);
  const task::TaskConstants tc = task::TaskConstants::from(cfg);
  for (int k = 0; k < 5; ++k) {
    const EpisodeMetrics& m = r.episodes[k];
    const Trajectory& t = r.trajectories[k];
    EXPECT_EQ(m.outcome, Outcome::docked) << k;
    ASSERT_EQ(static_cast<int>(t.size()), m.steps + 1);
    // Row 0 is the start; the last row is the true final state (recovered after the autoreset),
    // which satisfies every docking condition.
    EXPECT_NEAR(t[0].x, suite.episodes[k].init.x0, 1e-6);
    EXPECT_NEAR(t[0].y, suite.episodes[k].init.y0, 1e-6);
    EXPECT_NEAR(t[0].u, 1.0, 1e-6);
    const TrajRow& f = t.back();
    EXPECT_TRUE(task::docked(tc, task::errors(tc, f.x, f.y, f.psi), f.u)) << k;
    EXPECT_FALSE(task::docked(tc, task::errors(tc, t[t.size() - 2].x, t[t.size() - 2].y, t[t.size() - 2].psi),
                              t[t.size() - 2].u));
    EXPECT_DOUBLE_EQ(m.final_e_d, f.e_d);
    EXPECT_DOUBLE_EQ(m.time_to_dock, m.steps * 0.02);
    EXPECT_GT(m.ret, 0.0);  // docking bonus
    EXPECT_DOUBLE_EQ(f.t, m.steps * 0.02);
    for (std::size_t j = 1; j < t.size(); ++j) {
      EXPECT_NEAR(t[j].t - t[j - 1].t, 0.02, 1e-12);
      EXPECT_EQ(t[j].n_left, static_cast<float>(t[j].n_left));  // commands are the env's floats
    }
  }
  // Same inputs, same results.
  const RunResult r2 = run_suite(cfg, suite, pol, RunOptions{});
  for (int k = 0; k < 5; ++k) {
    EXPECT_EQ(r2.episodes[k].steps, r.episodes[k].steps);
    EXPECT_EQ(r2.episodes[k].final_x, r.episodes[k].final_x);
  }

  const fs::path dir = temp_dir("t71");
  RunInfo info;
  info.suite = suite.name;
  info.policy = "scripted";
  info.policy_kind = "scripted";
  info.config_toml = to_toml(cfg);
  info.config_name = cfg.name;
  write_outputs(dir.string(), info, suite, r);
  const nlohmann::json js = nlohmann::json::parse(slurp(dir / "summary.json"));
  EXPECT_EQ(js["suite"], "thesis-7.1");
  EXPECT_EQ(js["success_rate"], 1.0) << js;
  EXPECT_EQ(js["outcomes"],
            nlohmann::json::parse(R"({"docked": 5, "out_of_bounds": 0, "step_limit": 0, "diverged": 0, "collision": 0})"));
  // The slow scripted approach berths without a collision with the dock's body.
  EXPECT_EQ(js["collisions"]["episodes"], 0) << js["collisions"];
  EXPECT_EQ(js["collisions"]["events"], 0);
  EXPECT_TRUE(js["collisions"]["max_speed_at_contact"].is_null());
  EXPECT_NEAR(js["success_wilson95"][0].get<double>(), 0.5655, 1e-4) << js;  // 5/5: [0.5655, 1]
  EXPECT_EQ(js["success_wilson95"][1], 1.0);
  EXPECT_EQ(js["config_toml"], info.config_toml);  // quotes and newlines survive the round trip
  EXPECT_EQ(js["final_e_d"]["n"], 5);
  EXPECT_TRUE(js["final_e_d"]["mean"].is_number());
  EXPECT_EQ(js["policy"], "scripted");
  EXPECT_TRUE(js["policy_global_step"].is_null());
  const auto rows = read_csv(dir / "episodes.csv");
  ASSERT_EQ(rows.size(), 6u);
  const std::vector<std::string>& hdr = rows[0];
  auto col = [&](const std::string& n) {
    for (std::size_t i = 0; i < hdr.size(); ++i)
      if (hdr[i] == n) return i;
    ADD_FAILURE() << "no column " << n;
    return std::size_t(0);
  };
  for (int k = 0; k < 5; ++k) {
    const auto& rw = rows[k + 1];
    ASSERT_EQ(rw.size(), hdr.size());
    EXPECT_EQ(rw[col("episode")], std::to_string(k));
    EXPECT_EQ(rw[col("outcome")], "docked");
    EXPECT_EQ(std::stoi(rw[col("steps")]), r.episodes[k].steps);
    EXPECT_NEAR(std::stod(rw[col("x0")]), suite.episodes[k].init.x0, 1e-9);
    EXPECT_NEAR(std::stod(rw[col("y0")]), suite.episodes[k].init.y0, 1e-9);
    EXPECT_NEAR(std::stod(rw[col("psi0_deg")]), suite.episodes[k].init.psi0 * 180 / kPi, 1e-6);
    EXPECT_NEAR(std::stod(rw[col("final_e_d")]), r.episodes[k].final_e_d, 1e-5);
    EXPECT_LE(std::stod(rw[col("final_abs_e_psi_deg")]), 45.0);
    EXPECT_FALSE(rw[col("time_to_dock")].empty());
    EXPECT_EQ(rw[col("collisions")], "0");
    EXPECT_TRUE(rw[col("collision_speed")].empty());
    // No drawn model without randomize.enabled: the model columns are empty, and last.
    EXPECT_TRUE(rw[col("payload_mass_kg")].empty());
    EXPECT_TRUE(rw[col("thrust_right_factor")].empty());
    EXPECT_EQ(col("thrust_right_factor"), hdr.size() - 1);
  }
  for (int k = 0; k < 5; ++k) {
    const auto tr = read_csv(dir / "trajectories" / trajectory_filename(k));
    ASSERT_EQ(tr.size(), r.trajectories[k].size() + 1);
    EXPECT_EQ(tr[0][0], "step");
    EXPECT_EQ(tr[0].size(), 17u);
    EXPECT_EQ(tr[0][14], "faults");
    EXPECT_EQ(tr.back()[14], "0");  // no sensor faults in this suite
    EXPECT_EQ(tr[0][15], "current_speed");
    EXPECT_EQ(tr[0][16], "current_dir_deg");
    EXPECT_EQ(tr.back()[15], "0");  // case 1: no current, its direction the centre (180 deg)
    EXPECT_NEAR(std::stod(tr.back()[16]), 180.0, 1e-4);
    EXPECT_NEAR(std::stod(tr.back()[2]), r.trajectories[k].back().x, 1e-5);
    EXPECT_NEAR(std::stod(tr[1][4]), suite.episodes[k].init.psi0 * 180 / kPi, 1e-4);  // psi_deg at row 0
  }
  fs::remove_all(dir);
}

TEST(EvalRun, SeedColumnPinsTheNoiseOfAnEpisode) {
  // Case 2 has sensor noise: an episode's result depends on its seed (and its place among the
  // episodes with that seed), not on the other rows of the file.
  TaskConfig cfg = case1();
  cfg.sim.h = 0.05;
  cfg.sensors.enabled = true;
  cfg.sensors.sigma_pos = 0.3;  // large noise so that seeds visibly matter
  const std::string H = "x0,y0,psi0_deg,u0,current_speed,current_dir_deg,seed\n";
  const Suite alone = parse_scenarios_csv(H + "9,-2,160,1,0,0,42\n");
  const Suite mixed = parse_scenarios_csv(H + "8,3,200,1,0,0,5\n9,-2,160,1,0,0,42\n7,0,180,1,0,0,6\n");
  const Suite other = parse_scenarios_csv(H + "9,-2,160,1,0,0,43\n");
  ScriptedPolicy pol(cfg);
  const RunResult a = run_suite(cfg, alone, pol, RunOptions{});
  const RunResult m = run_suite(cfg, mixed, pol, RunOptions{});
  const RunResult o = run_suite(cfg, other, pol, RunOptions{});
  EXPECT_EQ(a.episodes[0].steps, m.episodes[1].steps);
  EXPECT_EQ(a.episodes[0].final_x, m.episodes[1].final_x);
  EXPECT_EQ(a.episodes[0].seed, 42u);
  EXPECT_EQ(m.episodes[0].seed, 5u);
  EXPECT_NE(a.episodes[0].final_x, o.episodes[0].final_x);
}

TEST(EvalRun, ScriptedBaselineOnTheCurrentGrid) {
  // The reference numbers of the README: with the measured current (x2) the baseline docks most of
  // the grid; without it (x1) it fails in the side currents.
  TaskConfig cfg;  // case 3, measured current
  const Suite grid = make_suite("current-grid", SuiteOptions{}, cfg);
  ScriptedPolicy dvl(cfg);
  RunOptions ro;
  ro.keep_trajectories = false;
  const Summary s = summarize(grid, run_suite(cfg, grid, dvl, ro).episodes);
  EXPECT_GE(s.docked, 243) << "baseline regressed below 90 % on the current grid";
  EXPECT_EQ(s.diverged, 0);
  int no_current = 0;
  for (const GroupSummary& g : s.groups) {
    if (g.V_c == 0.0) no_current += g.docked;
  }
  EXPECT_EQ(no_current, 45);
  cfg.obs.measured_current = false;
  ScriptedPolicy blind(cfg);
  const Summary b = summarize(grid, run_suite(cfg, grid, blind, ro).episodes);
  EXPECT_LT(b.docked, s.docked);
}

// A suite that is current-grid under another condition: on its 0.5 m/s cells (45 episodes, to
// keep the test short) the scripted controller's runs differ from the grid's in most episodes and
// repeat exactly with 2 threads.
static void expect_grid_variant_changes_runs_and_repeats(const std::string& name) {
  TaskConfig cfg;
  Suite grid = make_suite("current-grid", SuiteOptions{}, cfg);
  Suite var = make_suite(name, SuiteOptions{}, cfg);
  auto strong = [](Suite s) {
    std::vector<Scenario> keep;
    for (const Scenario& e : s.episodes)
      if (e.init.V_c == 0.5) keep.push_back(e);
    s.episodes = keep;
    return s;
  };
  grid = strong(grid);
  var = strong(var);
  ASSERT_EQ(var.episodes.size(), 45u) << name;
  ScriptedPolicy pol(cfg);
  RunOptions ro;
  ro.keep_trajectories = false;
  const RunResult g = run_suite(cfg, grid, pol, ro), v1 = run_suite(cfg, var, pol, ro);
  ro.threads = 2;
  const RunResult v2 = run_suite(cfg, var, pol, ro);
  int differ = 0;
  for (std::size_t i = 0; i < g.episodes.size(); ++i) {
    differ += g.episodes[i].steps != v1.episodes[i].steps || g.episodes[i].final_x != v1.episodes[i].final_x;
    EXPECT_EQ(v1.episodes[i].steps, v2.episodes[i].steps) << name;
    EXPECT_EQ(v1.episodes[i].final_x, v2.episodes[i].final_x) << name;
    EXPECT_EQ(v1.episodes[i].outcome, v2.episodes[i].outcome) << name;
  }
  EXPECT_GT(differ, 40) << name;
}

TEST(EvalRun, VaryingCurrentChangesTheRunsAndRepeats) { expect_grid_variant_changes_runs_and_repeats("varying-current"); }

// randomized-model: the grid's 270 episodes under the config's [randomize] strengths.
TEST(EvalSuites, RandomizedModelIsTheGridUnderDrawnModels) {
  const TaskConfig cfg;  // randomize off by default
  const Suite grid = make_suite("current-grid", SuiteOptions{}, cfg);
  const Suite rnd = make_suite("randomized-model", SuiteOptions{}, cfg);
  ASSERT_EQ(rnd.episodes.size(), 270u);
  for (std::size_t i = 0; i < grid.episodes.size(); ++i) {
    EXPECT_EQ(rnd.episodes[i].init.y0, grid.episodes[i].init.y0);
    EXPECT_EQ(rnd.episodes[i].init.u0, grid.episodes[i].init.u0);
    EXPECT_EQ(rnd.episodes[i].init.beta_c, grid.episodes[i].init.beta_c);
    EXPECT_EQ(rnd.episodes[i].group, grid.episodes[i].group);
  }
  EXPECT_TRUE(rnd.randomized_model);
  EXPECT_FALSE(rnd.varying_current);
  EXPECT_FALSE(grid.randomized_model);
  const TaskConfig rc = suite_task_config(rnd, cfg);
  EXPECT_TRUE(rc.randomize.enabled);
  EXPECT_EQ(rc.randomize.payload_mass_frac, 0.2);
  EXPECT_EQ(rc.current.model, CurrentModel::constant);
  EXPECT_NE(rnd.description.find("payload mass x(1 +- 0.2)"), std::string::npos) << rnd.description;
  RunConfig over;
  apply_override(over, "randomize.damping_frac=0.4");
  EXPECT_EQ(suite_task_config(rnd, over.task).randomize.damping_frac, 0.4);
  SuiteOptions o;
  o.current_speed = 0.1;
  o.current_dir_deg = 180;
  EXPECT_THROW(make_suite("randomized-model", o, cfg), EvalError);
  const std::vector<std::string> names = suite_names();
  EXPECT_NE(std::find(names.begin(), names.end(), "randomized-model"), names.end());
}

TEST(EvalRun, RandomizedModelChangesTheRunsAndRepeats) { expect_grid_variant_changes_runs_and_repeats("randomized-model"); }

// The column of `name` in a CSV's header row (fails the test if absent).
static std::size_t column(const std::vector<std::string>& hdr, const std::string& name) {
  const auto it = std::find(hdr.begin(), hdr.end(), name);
  if (it == hdr.end()) ADD_FAILURE() << "no column " << name;
  return static_cast<std::size_t>(it - hdr.begin());
}

// randomized-model: episodes.csv holds the Otter each episode drew, the one the env built for it
// (a fresh env with the runner's setup reports the same factors), within the configured strengths.
TEST(EvalRun, RandomizedModelWritesEachEpisodesDrawnModel) {
  TaskConfig cfg;
  cfg.randomize.payload_mass_frac = 0.3;  // not the defaults, so that the bounds are the config's
  cfg.randomize.thrust_frac = 0.05;
  Suite s = make_suite("randomized-model", SuiteOptions{}, cfg);
  s.episodes.resize(8);  // keep the test short
  ScriptedPolicy pol(cfg);
  RunOptions ro;
  ro.keep_trajectories = false;
  const RunResult r = run_suite(cfg, s, pol, ro);
  const fs::path dir = temp_dir("randomized");
  RunInfo info;
  info.config_toml = to_toml(suite_task_config(s, cfg));
  write_outputs(dir.string(), info, s, r);
  const auto rows = read_csv(dir / "episodes.csv");
  ASSERT_EQ(rows.size(), 9u);
  const auto& hdr = rows[0];
  const char* names[6] = {"payload_mass_kg", "payload_dx_m", "payload_dy_m", "damping_factor", "thrust_left_factor",
                          "thrust_right_factor"};
  std::size_t c[6];
  for (int j = 0; j < 6; ++j) c[j] = column(hdr, names[j]);
  EXPECT_EQ(c[0], column(hdr, "dvl_dropout_steps") + 1);  // appended after the existing columns
  EXPECT_EQ(c[5], hdr.size() - 1);
  // The env the runner builds for these episodes (one seed: one env, one env per episode).
  TaskConfig rc = suite_task_config(s, cfg);
  ASSERT_TRUE(rc.randomize.enabled);
  DockingEnv env(rc, 8, ro.seed, 1);
  for (int k = 0; k < 8; ++k) env.set_fixed_init(k, s.episodes[k].init);
  env.reset(ro.seed);
  const double mp = env.model().p.mp;
  std::set<std::string> distinct[6];
  for (int k = 0; k < 8; ++k) {
    const auto& rw = rows[k + 1];
    ASSERT_EQ(rw.size(), hdr.size());
    double v[6];
    for (int j = 0; j < 6; ++j) {
      ASSERT_FALSE(rw[c[j]].empty()) << names[j];
      v[j] = std::stod(rw[c[j]]);
      distinct[j].insert(rw[c[j]]);
    }
    const ModelFactors& f = env.model_factors(k);
    const double want[6] = {f.payload_mass * mp, f.payload_dx, f.payload_dy, f.damping, f.thrust_left, f.thrust_right};
    for (int j = 0; j < 6; ++j) EXPECT_NEAR(v[j], want[j], 1e-8 * std::max(1.0, std::abs(want[j]))) << k << " " << names[j];
    const EpisodeMetrics& m = r.episodes[k];
    EXPECT_TRUE(m.model_drawn);
    EXPECT_EQ(m.payload_mass_kg, f.payload_mass * mp);
    EXPECT_EQ(m.damping_factor, f.damping);
    EXPECT_EQ(m.thrust_right_factor, f.thrust_right);
    EXPECT_LE(std::abs(v[0] / mp - 1.0), 0.3 + 1e-9) << k;
    EXPECT_LE(std::abs(v[1]), cfg.randomize.payload_x_m + 1e-9) << k;
    EXPECT_LE(std::abs(v[2]), cfg.randomize.payload_y_m + 1e-9) << k;
    EXPECT_LE(std::abs(v[3] - 1.0), cfg.randomize.damping_frac + 1e-9) << k;
    EXPECT_LE(std::abs(v[4] - 1.0), 0.05 + 1e-9) << k;
    EXPECT_LE(std::abs(v[5] - 1.0), 0.05 + 1e-9) << k;
    EXPECT_NE(v[4], v[5]) << k;  // each propeller its own draw
  }
  for (int j = 0; j < 6; ++j) EXPECT_EQ(distinct[j].size(), 8u) << names[j];  // every episode its own Otter
  fs::remove_all(dir);
}

// The trajectories hold the true current of every step: constant with the constant current; with
// the Gauss-Markov current it varies, and is what the env's current_speed()/current_dir() report
// for the step into the row (checked by replaying the runner's env with the recorded actions).
TEST(EvalRun, TrajectoriesRecordTheCurrentOfEveryStep) {
  TaskConfig cfg;  // case 3
  SuiteOptions o;
  o.current_speed = 0.4;
  o.current_dir_deg = 120;
  Suite con = make_suite("thesis-7.2", o, cfg);
  con.episodes.resize(3);
  ScriptedPolicy pol(cfg);
  const RunResult rc = run_suite(cfg, con, pol, RunOptions{});
  for (const Trajectory& t : rc.trajectories)
    for (const TrajRow& row : t) {
      ASSERT_EQ(row.current_speed, 0.4f);
      ASSERT_EQ(row.current_dir, static_cast<float>(con.episodes[0].init.beta_c));
    }

  Suite var = make_suite("varying-current", SuiteOptions{}, cfg);
  std::vector<Scenario> keep;  // six episodes in currents of 0.2 m/s and more
  for (const Scenario& e : var.episodes)
    if (e.init.V_c >= 0.2 && keep.size() < 6) keep.push_back(e);
  var.episodes = keep;
  const RunResult rv = run_suite(cfg, var, pol, RunOptions{});
  TaskConfig vc = suite_task_config(var, cfg);
  ASSERT_EQ(vc.current.model, CurrentModel::gauss_markov);
  vc.dock.collision = CollisionMode::report;  // as the runner does
  const int n = static_cast<int>(var.episodes.size());
  DockingEnv env(vc, n, 1, 1);
  for (int k = 0; k < n; ++k) env.set_fixed_init(k, var.episodes[k].init);
  env.reset(1);
  std::vector<float> act(2 * n, 0.f);
  std::vector<std::uint8_t> active(n, 1);
  for (int k = 0; k < n; ++k) {
    const TrajRow& r0 = rv.trajectories[k][0];
    EXPECT_EQ(r0.current_speed, env.current_speed(k)) << k;
    EXPECT_EQ(r0.current_speed, static_cast<float>(var.episodes[k].init.V_c)) << k;  // starts at the draw
  }
  for (int step = 1, left = n; left > 0; ++step) {
    for (int k = 0; k < n; ++k) {
      act[2 * k] = act[2 * k + 1] = 0.f;
      if (!active[k]) continue;
      const TrajRow& row = rv.trajectories[k][step];
      ASSERT_EQ(row.current_speed, env.current_speed(k)) << k << " step " << step;
      ASSERT_EQ(row.current_dir, env.current_dir(k)) << k << " step " << step;
      act[2 * k] = static_cast<float>(row.a_left);
      act[2 * k + 1] = static_cast<float>(row.a_right);
    }
    env.step(act.data(), act.size());
    for (int k = 0; k < n; ++k)
      if (active[k] && env.outcome()[k] != 0) {
        EXPECT_EQ(step + 1, static_cast<int>(rv.trajectories[k].size())) << k;  // ended where the run did
        active[k] = 0;
        --left;
      }
  }
  for (int k = 0; k < n; ++k) {
    const Trajectory& t = rv.trajectories[k];
    double lo = 1e9, hi = -1e9, dlo = 1e9, dhi = -1e9;
    for (const TrajRow& row : t) {
      lo = std::min(lo, row.current_speed);
      hi = std::max(hi, row.current_speed);
      dlo = std::min(dlo, row.current_dir);
      dhi = std::max(dhi, row.current_dir);
    }
    EXPECT_GT(hi - lo, 0.005) << k;                // m/s: it varies within the episode
    EXPECT_GT(dhi - dlo, 0.5 * kPi / 180) << k;    // rad
  }
  // ... and the CSV writes them (m/s, degrees).
  const fs::path dir = temp_dir("current");
  RunInfo info;
  info.config_toml = to_toml(vc);
  write_outputs(dir.string(), info, var, rv);
  for (int k = 0; k < n; ++k) {
    const auto tr = read_csv(dir / "trajectories" / trajectory_filename(k));
    const std::size_t cs = column(tr[0], "current_speed"), cd = column(tr[0], "current_dir_deg");
    ASSERT_EQ(tr.size(), rv.trajectories[k].size() + 1);
    for (std::size_t j = 0; j < rv.trajectories[k].size(); ++j) {
      EXPECT_NEAR(std::stod(tr[j + 1][cs]), rv.trajectories[k][j].current_speed, 1e-6);
      EXPECT_NEAR(std::stod(tr[j + 1][cd]), rv.trajectories[k][j].current_dir * 180 / kPi, 1e-4);
    }
  }
  // The plot script draws the varying current.
  if (access("/usr/bin/python3", X_OK) == 0 &&
      std::system("/usr/bin/python3 -s -c 'import matplotlib, numpy' >/dev/null 2>&1") == 0) {
    ASSERT_TRUE(make_plots(dir.string(), "", true));
    const fs::path p = dir / "plots" / "current_timeseries.png";
    ASSERT_TRUE(fs::exists(p));
    EXPECT_GT(fs::file_size(p), 20000u);
  }
  fs::remove_all(dir);
}

// faults: the grid under sensor faults. The trajectories' faults column and episodes.csv's counts
// are the env's records (every faulty observation is a row: rows 0..T are observations 0..T),
// summary.json totals them, the same for any thread count, and the plot script draws them.
TEST(EvalRun, FaultsSuiteRecordsTheFaultsOfEveryStep) {
  TaskConfig cfg;
  cfg.faults.pos_dropout_rate = 0.2;  // stronger than the defaults, so that a few episodes show all
  cfg.faults.psi_freeze_rate = 0.1;
  cfg.faults.dvl_dropout_rate = 0.1;
  cfg.faults.pos_outlier_prob = 0.01;
  Suite s = make_suite("faults", SuiteOptions{}, cfg);
  s.episodes.resize(12);  // keep the test short
  ScriptedPolicy pol(cfg);
  RunOptions ro;
  ro.keep_trajectories = true;
  const RunResult r = run_suite(cfg, s, pol, ro);
  ro.threads = 2;
  const RunResult r2 = run_suite(cfg, s, pol, ro);
  int total[4] = {0, 0, 0, 0};
  for (std::size_t e = 0; e < r.episodes.size(); ++e) {
    const EpisodeMetrics& m = r.episodes[e];
    int steps[4] = {0, 0, 0, 0};
    for (const TrajRow& row : r.trajectories[e])
      for (int k = 0; k < 4; ++k) steps[k] += (row.faults >> k) & 1u;
    for (int k = 0; k < 4; ++k) {
      EXPECT_EQ(steps[k], m.fault_steps[k]) << "episode " << e << " kind " << k;
      total[k] += m.fault_events[k];
    }
    EXPECT_EQ(r.trajectories[e][0].faults, 0u);
    EXPECT_EQ(m.steps, r2.episodes[e].steps);
    EXPECT_EQ(m.fault_events[0], r2.episodes[e].fault_events[0]);
  }
  for (int k = 0; k < 4; ++k) EXPECT_GT(total[k], 0) << "kind " << k;
  const fs::path dir = temp_dir("faults");
  RunInfo info;
  info.suite = s.name;
  info.policy = info.policy_kind = "scripted";
  info.config_toml = to_toml(suite_task_config(s, cfg));
  info.faults = true;
  write_outputs(dir.string(), info, s, r);
  const auto rows = read_csv(dir / "episodes.csv");
  const auto& hdr = rows[0];
  auto col = [&](const std::string& c) { return std::find(hdr.begin(), hdr.end(), c) - hdr.begin(); };
  ASSERT_LT(col("dvl_dropout_steps"), static_cast<long>(hdr.size()));
  for (std::size_t e = 0; e < r.episodes.size(); ++e) {
    EXPECT_EQ(std::stoi(rows[e + 1][col("pos_dropouts")]), r.episodes[e].fault_events[0]);
    EXPECT_EQ(std::stoi(rows[e + 1][col("dvl_dropout_steps")]), r.episodes[e].fault_steps[3]);
  }
  std::ifstream js(dir / "summary.json");
  const nlohmann::json j = nlohmann::json::parse(js);
  EXPECT_TRUE(j["faults"]["enabled"].get<bool>());
  EXPECT_EQ(j["faults"]["pos_dropout"]["events"].get<int>(), total[0]);
  EXPECT_EQ(j["faults"]["dvl_dropout"]["events"].get<int>(), total[3]);
  if (access("/usr/bin/python3", X_OK) == 0 &&
      std::system("/usr/bin/python3 -s -c 'import matplotlib, numpy' >/dev/null 2>&1") == 0) {
    ASSERT_TRUE(make_plots(dir.string(), "", true));
    const fs::path p = dir / "plots" / "faults_timeseries.png";
    ASSERT_TRUE(fs::exists(p));
    EXPECT_GT(fs::file_size(p), 20000u);
  }
  fs::remove_all(dir);
}

// Collisions are reported in every evaluation, ended by them or not: a policy at full ahead into
// the dock hits it at speed; with dock.collision = "fail" the collision ends the episode.
TEST(EvalRun, CollisionsAreReportedAndFailWithFail) {
  struct FullAhead : Policy {
    std::string name() const override { return "full-ahead"; }
    void act(const float*, int n, float* a, const std::uint64_t*) override {
      for (int i = 0; i < 2 * n; ++i) a[i] = 1.f;
    }
  } pol;
  const Suite s = parse_scenarios_csv(
      "x0,y0,psi0_deg,u0,current_speed,current_dir_deg\n4,0,180,1,0,180\n4,0.5,175,1,0,180\n9,4.5,90,1,0,180\n");
  TaskConfig cfg;
  ASSERT_EQ(cfg.dock.collision, CollisionMode::off);
  const RunResult r = run_suite(cfg, s, pol, RunOptions{});
  for (int k = 0; k < 2; ++k) {
    EXPECT_EQ(r.episodes[k].outcome, Outcome::out_of_bounds) << k;  // through the dock, out of the area
    EXPECT_EQ(r.episodes[k].collisions, 1) << k;
    EXPECT_GT(r.episodes[k].collision_speed, 1.0) << k;
    EXPECT_NEAR(r.episodes[k].collision_x, 1.0, 0.15) << k;
    EXPECT_GT(r.episodes[k].collision_t, 0.5) << k;
  }
  EXPECT_EQ(r.episodes[2].collisions, 0);  // east, away from the dock
  EXPECT_TRUE(std::isnan(r.episodes[2].collision_speed));
  const Summary sum = summarize(s, r.episodes);
  EXPECT_EQ(sum.collided, 2);
  EXPECT_EQ(sum.collision_events, 2);
  EXPECT_EQ(sum.collision_speed.n, 2);
  EXPECT_EQ(sum.collision, 0);
  const fs::path dir = temp_dir("collisions");
  RunInfo info;
  info.config_toml = to_toml(cfg);
  write_outputs(dir.string(), info, s, r);
  const nlohmann::json js = nlohmann::json::parse(slurp(dir / "summary.json"));
  EXPECT_EQ(js["collisions"]["episodes"], 2) << js["collisions"];
  EXPECT_EQ(js["collisions"]["speed_at_contact"]["n"], 2);
  EXPECT_GT(js["collisions"]["max_speed_at_contact"].get<double>(), 1.0);
  const auto rows = read_csv(dir / "episodes.csv");
  ASSERT_EQ(rows.size(), 4u);
  const std::size_t cc = std::find(rows[0].begin(), rows[0].end(), "collisions") - rows[0].begin();
  ASSERT_LT(cc, rows[0].size());
  EXPECT_EQ(rows[0][cc + 4], "collision_y");
  EXPECT_EQ(rows[1][cc], "1");
  fs::remove_all(dir);

  cfg.dock.collision = CollisionMode::fail;
  const RunResult f = run_suite(cfg, s, pol, RunOptions{});
  for (int k = 0; k < 2; ++k) {
    EXPECT_EQ(f.episodes[k].outcome, Outcome::collision) << k;
    EXPECT_EQ(f.episodes[k].collision_t, r.episodes[k].collision_t) << k;
    EXPECT_EQ(f.episodes[k].steps * cfg.sim.h, f.episodes[k].collision_t) << k;
  }
  EXPECT_EQ(summarize(s, f.episodes).collision, 2);
}

TEST(EvalRun, PolicyWithTheWrongObservationSizeIsAnError) {
  TaskConfig cfg;  // x2 (10)
  TaskConfig x1 = cfg;
  x1.obs.measured_current = false;
  ScriptedPolicy pol(x1);  // expects 8
  const Suite s = make_suite("thesis-7.1", SuiteOptions{}, cfg);
  const std::string e = error_of([&] { run_suite(cfg, s, pol, RunOptions{}); });
  EXPECT_NE(e.find("expects 8 observations"), std::string::npos) << e;
}

TEST(EvalRun, NonFiniteActionsAreCountedAndTheRunFinishes) {
  struct NaNPolicy : Policy {
    std::string name() const override { return "nan"; }
    void act(const float*, int n, float* a, const std::uint64_t*) override {
      for (int i = 0; i < 2 * n; ++i) a[i] = std::numeric_limits<float>::quiet_NaN();
    }
  } pol;
  TaskConfig cfg = case1();
  cfg.sim.max_steps = 50;
  const Suite s = make_suite("thesis-7.1", SuiteOptions{}, cfg);
  const RunResult r = run_suite(cfg, s, pol, RunOptions{});
  for (const EpisodeMetrics& m : r.episodes) {
    EXPECT_EQ(m.outcome, Outcome::step_limit);
    EXPECT_EQ(m.steps, 50);
    EXPECT_DOUBLE_EQ(m.mean_abs_dn_dt, 0.0);  // NaN -> 0 command
  }
  EXPECT_EQ(r.counters.nonfinite_actions, 5 * 50 * 2);
}

TEST(EvalPlots, MissingPythonIsAWarningNotAnError) {
  const fs::path dir = temp_dir("noplot");
  setenv("OTTER_PYTHON", "/nonexistent/python3", 1);
  EXPECT_FALSE(make_plots(dir.string(), "", true));
  unsetenv("OTTER_PYTHON");
  EXPECT_FALSE(make_plots(dir.string(), "/nonexistent/plot_eval.py", true));
  fs::remove_all(dir);
}

TEST(EvalPlots, PlotScriptMakesThePngs) {
  if (access("/usr/bin/python3", X_OK) != 0 ||
      std::system("/usr/bin/python3 -s -c 'import matplotlib, numpy' >/dev/null 2>&1") != 0)
    GTEST_SKIP() << "no /usr/bin/python3 with matplotlib";
  const TaskConfig cfg;  // case 3
  SuiteOptions o;
  o.current_speed = 0.4;
  o.current_dir_deg = 120;
  const Suite suite = make_suite("thesis-7.2", o, cfg);
  ScriptedPolicy pol(cfg);
  const RunResult r = run_suite(cfg, suite, pol, RunOptions{});
  const fs::path dir = temp_dir("plots");
  RunInfo info;
  info.suite = suite.name;
  info.policy = info.policy_kind = "scripted";
  info.config_toml = to_toml(cfg);
  write_outputs(dir.string(), info, suite, r);
  ASSERT_TRUE(make_plots(dir.string(), "", true));
  for (const char* f : {"ned_Vc0.40_b120.png", "timeseries_Vc0.40_b120.png", "thrusters_Vc0.40_b120.png"}) {
    const fs::path p = dir / "plots" / f;
    ASSERT_TRUE(fs::exists(p)) << p;
    EXPECT_GT(fs::file_size(p), 20000u) << p;
    std::ifstream png(p, std::ios::binary);
    char sig[8];
    png.read(sig, 8);
    EXPECT_EQ(std::string(sig + 1, 3), "PNG");
  }
  EXPECT_FALSE(fs::exists(dir / "plots" / "current_timeseries.png"));  // a constant current: no current figure
  fs::remove_all(dir);
}
