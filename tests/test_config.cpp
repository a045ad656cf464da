// Tests of the strict configuration system (include/otter/config.hpp) and of the shipped
// configs/*.toml against docs/docking-task.md.
#include "otter/config.hpp"

#include <gtest/gtest.h>
#include <toml++/toml.h>

#include <cmath>
#include <cstdio>
#include <filesystem>
#include <fstream>
#include <functional>
#include <initializer_list>
#include <limits>
#include <string>
#include <vector>

#include <unistd.h>

using namespace otter;

namespace {

std::string config_path(const std::string& file) { return std::string(OTTER_SOURCE_DIR) + "/configs/" + file; }

const char* const kTaskFiles[] = {"case1.toml", "case2.toml", "case3_unknown.toml", "case3_dvl.toml"};

// The message of the ConfigError that f throws ("<no error>" if it does not throw).
std::string error_of(const std::function<void()>& f) {
  try {
    f();
  } catch (const ConfigError& e) {
    return e.what();
  }
  return "<no error>";
}

// Expects every part to appear in msg.
void expect_contains(const std::string& msg, std::initializer_list<std::string> parts) {
  for (const std::string& p : parts) EXPECT_NE(msg.find(p), std::string::npos) << "missing '" << p << "' in: " << msg;
}

std::string parse_error(const std::string& text) {
  return error_of([&] { parse_run_config(text, "x.toml"); });
}

// A scratch directory with files, removed at the end of the test.
struct TempDir {
  std::filesystem::path dir = std::filesystem::temp_directory_path() /
                              ("otter_test_config_" + std::to_string(::getpid()));
  TempDir() { std::filesystem::create_directories(dir); }
  ~TempDir() { std::filesystem::remove_all(dir); }
  std::string write(const std::string& name, const std::string& text) const {
    std::string p = (dir / name).string();
    std::ofstream(p) << text;
    return p;
  }
};

// A double as TOML float text that reads back exactly.
std::string toml_double(double x) {
  char buf[64];
  std::snprintf(buf, sizeof buf, "%.17g", x);
  std::string s(buf);
  if (s.find_first_of(".en") == std::string::npos) s += ".0";
  return s;
}

}  // namespace

// ---- Shipped configs --------------------------------------------------------------------------

TEST(ShippedConfigs, AllLoadAndValidate) {
  for (const char* f : kTaskFiles) {
    SCOPED_TRACE(f);
    TaskConfig t;
    EXPECT_NO_THROW(t = load_task_config(config_path(f)));
    EXPECT_NO_THROW(validate(t));
    EXPECT_EQ(t.name, std::string(f).substr(0, std::string(f).size() - 5));
    EXPECT_EQ(load_run_config(config_path(f)).task, t);
    RunConfig merged;
    EXPECT_NO_THROW(merged = load_run_config_files({config_path(f), config_path("ppo_thesis.toml")}));
    EXPECT_NO_THROW(validate(merged));
    EXPECT_EQ(merged.task, t);
  }
}

TEST(ShippedConfigs, TaskFilesListEveryTaskKeyAndNothingElse) {
  // The keys of a resolved task, from to_toml(), must all be written in each task file.
  const toml::table all = toml::parse(to_toml(TaskConfig{}));
  for (const char* f : kTaskFiles) {
    SCOPED_TRACE(f);
    const toml::table file = toml::parse_file(config_path(f));
    int keys = 0;
    for (auto&& [k, node] : all) {
      if (!node.is_table()) {
        EXPECT_TRUE(file.contains(k.str())) << k.str();
        ++keys;
        continue;
      }
      EXPECT_TRUE(file[k.str()].is_table()) << k.str();
      for (auto&& [k2, n2] : *node.as_table()) {
        EXPECT_TRUE(static_cast<bool>(file[k.str()][k2.str()])) << k.str() << "." << k2.str();
        ++keys;
      }
    }
    EXPECT_GT(keys, 60);
    EXPECT_FALSE(file.contains("ppo"));
    EXPECT_FALSE(file.contains("train"));
  }
}

// Case 3 with measured current, every number against docs/docking-task.md §1-§9.
TEST(ShippedConfigs, Case3DvlMatchesTheSpec) {
  const TaskConfig t = load_task_config(config_path("case3_dvl.toml"));
  EXPECT_EQ(t.sim.h, 0.05);
  EXPECT_EQ(t.sim.substeps, 1);
  EXPECT_EQ(t.sim.propeller, PropellerModel::instant);
  EXPECT_EQ(t.sim.max_steps, 3000);
  // §1
  EXPECT_EQ(t.world.x_min, -2.0);
  EXPECT_EQ(t.world.x_max, 10.0);
  EXPECT_EQ(t.world.y_min, -5.0);
  EXPECT_EQ(t.world.y_max, 5.0);
  EXPECT_EQ(t.world.x_d, 0.0);
  EXPECT_EQ(t.world.y_d, 0.0);
  EXPECT_EQ(t.world.psi_d_deg, 180.0);
  // §2
  EXPECT_EQ(t.init.x0_min, 5.0);
  EXPECT_EQ(t.init.x0_max, 9.5);
  EXPECT_EQ(t.init.y0_min, -4.0);
  EXPECT_EQ(t.init.y0_max, 4.0);
  EXPECT_EQ(t.init.psi0_span_deg, 30.0);
  EXPECT_EQ(t.init.u0_min, 0.8);
  EXPECT_EQ(t.init.u0_max, 1.2);
  // Project choice: the whole psi0 range on either side (the thesis-case2 test's space), not eq. 6.3.
  EXPECT_FALSE(t.init.psi0_by_side);
  // §3
  EXPECT_TRUE(t.current.enabled);
  EXPECT_EQ(t.current.speed_min, 0.0);
  EXPECT_EQ(t.current.speed_max, 0.5);
  EXPECT_EQ(t.current.dir_min_deg, 120.0);
  EXPECT_EQ(t.current.dir_max_deg, 240.0);
  // §4
  EXPECT_TRUE(t.sensors.enabled);
  EXPECT_EQ(t.sensors.sigma_pos, 0.02);
  EXPECT_EQ(t.sensors.sigma_psi_deg, 0.1);
  EXPECT_EQ(t.sensors.sigma_u, 0.001);
  EXPECT_EQ(t.sensors.sigma_v, 0.001);
  EXPECT_EQ(t.sensors.sigma_r_deg_s, 0.1);
  EXPECT_EQ(t.sensors.sigma_current_speed, 0.001);
  EXPECT_EQ(t.sensors.sigma_current_dir_deg, 0.0);
  // §5
  EXPECT_TRUE(t.obs.measured_current);
  // §7, table row 3
  const RewardConfig& r = t.reward;
  const double row3[] = {2.0, 1.0, 20, 1.5, 2.0, 3.0, 0.02, 2.5, 0.17, 0.05, 0.0, 1.5};
  const double got[] = {r.C_ed, r.C_edd, r.K, r.C_epsi, r.C_u, r.C_n, r.C_adot, r.s_ed, r.s_epsi, r.s_u, r.alpha, r.beta};
  for (int i = 0; i < 12; ++i) EXPECT_EQ(got[i], row3[i]) << "column " << i;
  EXPECT_EQ(r.u_d_far, 1.0);
  EXPECT_EQ(r.u_d_near, 0.2);
  EXPECT_EQ(r.e_d_near, 3.0);
  // Project choice: shaping per 0.05 s of simulated time (the same as per step at h = 0.05).
  EXPECT_EQ(r.time_base_s, 0.05);
  // Project choice: g above the best shaping stream (docs/training.md); the thesis pays 300.
  EXPECT_EQ(r.dock_bonus, 850.0);
  RunConfig run;
  run.task = t;
  EXPECT_GT(r.dock_bonus, best_shaping_stream(run) + 300.0);
  EXPECT_EQ(r.fail_penalty, -200.0);
  // Project choice: a speed limit above the start speeds (docs/training.md); the thesis has none.
  EXPECT_EQ(r.C_over, 10.0);
  EXPECT_EQ(r.u_over, 1.2);
  // r_u every step, as the thesis (only case 2 pays it only while approaching).
  EXPECT_FALSE(r.u_only_approaching);
  // §8
  EXPECT_EQ(t.dock.e_d_max, 1.0);
  EXPECT_EQ(t.dock.x_min, 0.0);
  EXPECT_EQ(t.dock.u_min, 0.0);
  EXPECT_EQ(t.dock.u_max, 0.2);
  EXPECT_EQ(t.dock.e_psi_max_deg, 45.0);
}

// The other cases are case 3 (DVL) with exactly the differences of §7 and §9: comparing whole
// configs also proves that nothing else differs.
TEST(ShippedConfigs, CasesDifferExactlyWhereTheSpecSays) {
  const TaskConfig dvl = load_task_config(config_path("case3_dvl.toml"));

  TaskConfig unknown = dvl;
  unknown.name = "case3_unknown";
  unknown.obs.measured_current = false;  // x1
  EXPECT_EQ(load_task_config(config_path("case3_unknown.toml")), unknown);

  TaskConfig case2 = unknown;
  case2.name = "case2";
  case2.current.enabled = false;
  case2.reward.C_adot = 0.0;  // row 2
  case2.reward.u_only_approaching = true;  // project choice for case 2 (docs/training.md)
  EXPECT_EQ(load_task_config(config_path("case2.toml")), case2);

  TaskConfig case1 = case2;
  case1.name = "case1";
  case1.sim.h = 0.02;
  case1.sensors.enabled = false;
  case1.reward.C_n = 2.0;  // row 1
  case1.reward.alpha = 0.5;
  case1.reward.u_only_approaching = false;
  EXPECT_EQ(load_task_config(config_path("case1.toml")), case1);
}

// configs/thesis_task.toml after a case file gives the thesis's exact task: it undoes the
// project's five choices and nothing else.
// The built-in defaults are configs/case3_dvl.toml's task.
TEST(ShippedConfigs, BuiltInDefaultsAreCase3Dvl) {
  TaskConfig d;
  d.name = "case3_dvl";
  EXPECT_EQ(load_task_config(config_path("case3_dvl.toml")), d);
}

TEST(ShippedConfigs, ThesisTaskOverlayRestoresTheThesisTask) {
  for (const char* name : {"case1.toml", "case2.toml", "case3_dvl.toml", "case3_unknown.toml"}) {
    const RunConfig project = load_run_config(config_path(name));
    const RunConfig thesis = load_run_config_files({config_path(name), config_path("thesis_task.toml")});
    RunConfig expected = project;
    expected.task.init.psi0_by_side = true;
    expected.task.reward.time_base_s = 0.0;
    expected.task.reward.dock_bonus = 300.0;
    expected.task.reward.C_over = 0.0;
    expected.task.reward.u_only_approaching = false;
    EXPECT_EQ(thesis, expected) << name;
    EXPECT_NE(project, thesis) << name;
  }
}

TEST(ShippedConfigs, PpoThesisHoldsTheThesisSettings) {
  const RunConfig c = load_run_config(config_path("ppo_thesis.toml"));
  EXPECT_EQ(c.task, TaskConfig{});  // learner only
  EXPECT_EQ(c.train.envs, TrainConfig{}.envs);
  EXPECT_EQ(c.ppo.actor_hidden, (std::vector<int>{400, 300}));
  EXPECT_EQ(c.ppo.critic_hidden, (std::vector<int>{400, 300}));
  EXPECT_EQ(c.ppo.activation, "relu");
  EXPECT_EQ(c.ppo.lr, 2.5e-4);
  EXPECT_EQ(c.ppo.gamma, 0.99);
  EXPECT_EQ(c.ppo.gae_lambda, 0.95);
  EXPECT_EQ(c.ppo.epochs, 10);
  EXPECT_EQ(c.ppo.clip_coef, 0.2);
  // Minibatches of about 125 samples (thesis) for the default rollout.
  const double size = double(c.train.envs) * c.ppo.steps_per_env / c.ppo.minibatches;
  EXPECT_GE(size, 100.0);
  EXPECT_LE(size, 150.0);
  // Not a task file.
  expect_contains(error_of([] { load_task_config(config_path("ppo_thesis.toml")); }), {"ppo_thesis.toml:5", "[ppo]"});
}

// ---- Strictness -------------------------------------------------------------------------------

TEST(Strict, UnknownKeyNamesDottedKeyAndLine) {
  const std::string msg = parse_error("name = \"t\"\n[reward]\nC_ed = 2.0\nC_edd2 = 1.0\n");
  expect_contains(msg, {"x.toml:4: unknown key 'reward.C_edd2'"});
}

TEST(Strict, UnknownKeyInDottedFormAndAtTopLevel) {
  expect_contains(parse_error("\n\nsim.hh = 0.1\n"), {"x.toml:3: unknown key 'sim.hh'"});
  expect_contains(parse_error("nam = \"t\"\n"), {"x.toml:1: unknown key 'nam'"});
  expect_contains(parse_error("[sim]\n[sim.extra]\nx = 1\n"), {"x.toml:2: unknown key 'sim.extra'"});
}

TEST(Strict, UnknownTable) {
  expect_contains(parse_error("# comment\n[rewards]\nC_ed = 2.0\n"), {"x.toml:2: unknown table 'rewards'"});
}

TEST(Strict, AllErrorsReportedInLineOrder) {
  const std::string msg = parse_error("[sim]\nh = \"fast\"\n[reward]\nzzz = 1\naaa = 2\n");
  const auto a = msg.find("x.toml:2: sim.h"), b = msg.find("x.toml:4: unknown key 'reward.zzz'"),
             c = msg.find("x.toml:5: unknown key 'reward.aaa'");
  ASSERT_NE(a, std::string::npos) << msg;
  ASSERT_NE(b, std::string::npos) << msg;
  ASSERT_NE(c, std::string::npos) << msg;
  EXPECT_LT(a, b);
  EXPECT_LT(b, c);
}

TEST(Strict, TaskParseRejectsLearnerTables) {
  for (const char* t : {"ppo", "train"}) {
    const std::string text = std::string("name = \"x\"\n[") + t + "]\n";
    expect_contains(error_of([&] { parse_task_config(text, "task.toml"); }),
                    {"task.toml:2", std::string("[") + t + "]", "not allowed"});
    EXPECT_NO_THROW(parse_run_config(text));
  }
}

TEST(Strict, WrongTypesNameKeyExpectedTypeAndLine) {
  struct Case {
    const char* text;  // the bad value is on line 2
    std::vector<std::string> parts;
  };
  const Case cases[] = {
      {"[reward]\nC_ed = \"2.5\"", {"reward.C_ed", "expected a number", "got string"}},
      {"[ppo]\nepochs = 10.0", {"ppo.epochs", "expected an integer", "got float"}},
      {"[train]\nseed = 1.5", {"train.seed", "expected an integer"}},
      {"[train]\nseed = -1", {"train.seed", ">= 0"}},
      {"[train]\ntotal_steps = true", {"train.total_steps", "expected an integer", "got boolean"}},
      {"[current]\nenabled = 1", {"current.enabled", "expected a boolean", "got integer"}},
      {"[sim]\npropeller = \"fast\"", {"sim.propeller", "\"instant\" or \"lag\"", "\"fast\""}},
      {"[sim]\npropeller = 1", {"sim.propeller", "expected a string"}},
      {"[sim]\nsubsteps = 3000000000", {"sim.substeps", "out of range"}},
      {"[ppo]\nactor_hidden = 400", {"ppo.actor_hidden", "expected an array"}},
      {"[ppo]\nactor_hidden = [400, 3.5]", {"ppo.actor_hidden", "element 1", "expected an integer"}},
      {"[ppo]\nactivation = 1", {"ppo.activation", "expected a string"}},
      {"\nname = 3", {"name", "expected a string"}},
      {"\nsim = 3", {"'sim' must be a table"}},
      {"[world]\nx_min = 1979-05-27", {"world.x_min", "expected a number", "got date"}},
  };
  for (const Case& c : cases) {
    SCOPED_TRACE(c.text);
    const std::string msg = parse_error(c.text);
    expect_contains(msg, {"x.toml:2: "});
    for (const std::string& p : c.parts) expect_contains(msg, {p});
  }
}

TEST(Strict, IntegerAcceptedForDouble) {
  const RunConfig c = parse_run_config("[reward]\nK = 25\n[sim]\nh = 1");
  EXPECT_EQ(c.task.reward.K, 25.0);
  EXPECT_EQ(c.task.sim.h, 1.0);
}

TEST(Strict, SyntaxErrorNamesSourceAndLine) {
  expect_contains(parse_error("[sim]\nh = 0.1\nsubsteps = = 2\n"), {"x.toml:3", "syntax error"});
}

TEST(Strict, MissingKeysKeepDefaults) {
  EXPECT_EQ(parse_run_config(""), RunConfig{});
  RunConfig expected;
  expected.task.reward.C_ed = 5.0;
  expected.ppo.actor_hidden = {8};
  EXPECT_EQ(parse_run_config("[reward]\nC_ed = 5\n[ppo]\nactor_hidden = [8]\n"), expected);
}

// ---- Validation -------------------------------------------------------------------------------

TEST(Validation, EachRuleNamesItsKeyAndLine) {
  struct Case {
    const char* text;  // the bad value is on line 2
    const char* key;
  };
  const Case cases[] = {
      {"[sim]\nh = 0", "sim.h"},
      {"[sim]\nh = -0.05", "sim.h"},
      {"[sim]\nh = nan", "sim.h"},
      {"[sim]\nsubsteps = 0", "sim.substeps"},
      {"[sim]\nmax_steps = 0", "sim.max_steps"},
      {"[sensors]\nsigma_pos = -0.01", "sensors.sigma_pos"},
      {"[sensors]\nsigma_current_dir_deg = -1", "sensors.sigma_current_dir_deg"},
      {"[init]\nx0_min = 9.6", "init.x0_min"},  // empty range (x0_max = 9.5)
      {"[init]\nu0_max = 0.7", "init.u0_max"},
      {"[init]\nx0_max = 11", "init.x0_max"},   // outside the world
      {"[init]\npsi0_span_deg = -1", "init.psi0_span_deg"},
      {"[world]\nx_max = -2", "world.x_max"},   // x_min < x_max strictly
      {"[world]\ny_min = 6", "world.y_min"},
      {"[world]\nx_d = 20", "world.x_d"},       // dock outside the world
      {"[current]\nspeed_max = -0.1", "current.speed_max"},
      {"[current]\ndir_max_deg = 100", "current.dir_max_deg"},
      {"[reward]\nC_ed = nan", "reward.C_ed"},
      {"[reward]\nC_ed = inf", "reward.C_ed"},
      {"[reward]\ns_ed = 0", "reward.s_ed"},
      {"[obs]\npos_scale = 0", "obs.pos_scale"},
      {"[obs]\ncurrent_dir_scale_deg = -60", "obs.current_dir_scale_deg"},
      {"[dock]\nu_max = -0.1", "dock.u_max"},
      {"[dock]\ne_d_max = 0", "dock.e_d_max"},
      {"[ppo]\ngamma = 0", "ppo.gamma"},
      {"[ppo]\ngamma = 1.01", "ppo.gamma"},
      {"[ppo]\ngae_lambda = -0.1", "ppo.gae_lambda"},
      {"[ppo]\ngae_lambda = 1.5", "ppo.gae_lambda"},
      {"[ppo]\nlr = 0", "ppo.lr"},
      {"[ppo]\nepochs = 0", "ppo.epochs"},
      {"[ppo]\nminibatches = 0", "ppo.minibatches"},
      {"[ppo]\nsteps_per_env = 0", "ppo.steps_per_env"},
      {"[ppo]\nactor_hidden = []", "ppo.actor_hidden"},
      {"[ppo]\ncritic_hidden = [64, 0]", "ppo.critic_hidden"},
      {"[ppo]\nactivation = \"sigmoid\"", "ppo.activation"},
      {"[train]\nenvs = 0", "train.envs"},
      {"[train]\ntotal_steps = -1", "train.total_steps"},
      {"[train]\nminutes = -1", "train.minutes"},
      {"[train]\ncheckpoint_every = 0", "train.checkpoint_every"},
  };
  for (const Case& c : cases) {
    SCOPED_TRACE(c.text);
    expect_contains(parse_error(c.text), {std::string("x.toml:2: ") + c.key + ":"});
  }
}

TEST(Validation, MoreMinibatchesThanSamplesNamesTheKeys) {
  const std::string err = parse_error("[train]\nenvs = 2\n[ppo]\nsteps_per_env = 4\nminibatches = 9\n");
  expect_contains(err, {"x.toml:5: ppo.minibatches:", "train.envs * ppo.steps_per_env", "got 9.0 vs 8.0"});
  EXPECT_NO_THROW(parse_run_config("[train]\nenvs = 2\n[ppo]\nsteps_per_env = 4\nminibatches = 8\n"));
}

TEST(Validation, NoStepLimitNeedsATimeLimit) {
  expect_contains(parse_error("[train]\ntotal_steps = 0\n"), {"x.toml:2: train.total_steps:", "train.minutes > 0"});
  EXPECT_NO_THROW(parse_run_config("[train]\ntotal_steps = 0\nminutes = 5\n"));
}

// ppo.time_base_s: 0 keeps gamma, lambda and the initial noise per step; > 0 turns them into
// per-step values with the same discount and noise per second at every control period.
TEST(TimeBase, LearnerSettingsGiveTheSameHorizonAndNoisePerSecond) {
  PPOConfig p;
  p.gamma = 0.99;
  p.gae_lambda = 0.95;
  p.time_base_s = 0.0;
  EXPECT_EQ(step_gamma(p, 0.02), 0.99);
  EXPECT_EQ(step_lambda(p, 0.02), 0.95);
  p.time_base_s = 0.05;
  EXPECT_EQ(step_gamma(p, 0.05), 0.99);
  EXPECT_EQ(step_lambda(p, 0.05), 0.95);
  EXPECT_NEAR(std::pow(step_gamma(p, 0.02), 50), std::pow(0.99, 20), 1e-12);  // one second
  EXPECT_NEAR(std::pow(step_lambda(p, 0.02), 50), std::pow(0.95, 20), 1e-12);
  // White noise: std^2 * h per step is the same, so a second's integral has the same variance.
  p.log_std_init = -0.5;
  EXPECT_EQ(step_log_std_init(p, 0.05), -0.5);
  EXPECT_NEAR(std::exp(2 * step_log_std_init(p, 0.02)) * 0.02, std::exp(-1.0) * 0.05, 1e-15);
  p.time_base_s = 0;
  EXPECT_EQ(step_log_std_init(p, 0.02), -0.5);
  expect_contains(parse_error("[ppo]\ntime_base_s = -1\n"), {"ppo.time_base_s", "must be >= 0"});
}

// r_max gamma / (1 - gamma): 5.5 per 0.05 s at gamma 0.99 is worth 544.5, at 50 Hz as at 20 Hz.
TEST(TimeBase, BestShapingStreamIsTheSamePerSecond) {
  RunConfig c;
  c.ppo.gamma = 0.99;
  c.task.reward.time_base_s = 0.05;
  EXPECT_NEAR(best_shaping_stream(c), 5.5 * 99, 1e-9);
  c.task.sim.h = 0.02;  // 0.4 x the reward per step, 2.5 x the steps
  EXPECT_NEAR(best_shaping_stream(c), 5.5 * 99, 2.0);  // discrete sums: 546.1
  c.task.reward.time_base_s = 0.0;  // the thesis: the full amplitudes every 0.02 s
  EXPECT_GT(best_shaping_stream(c), 1300.0);
  c.ppo.gamma = 1.0;
  EXPECT_TRUE(std::isinf(best_shaping_stream(c)));
}

TEST(Validation, BoundaryValuesAreAccepted) {
  for (const char* text : {"[ppo]\ngamma = 1", "[ppo]\ngae_lambda = 0", "[ppo]\ngae_lambda = 1",
                           "[train]\ntotal_steps = 0\nminutes = 1", "[train]\nminutes = 0", "[init]\nx0_min = 9.5",
                           "[current]\nspeed_min = 0.5", "[init]\npsi0_span_deg = 0",
                           "[reward]\nC_adot = 0", "[train]\nseed = 9223372036854775807"}) {
    EXPECT_NO_THROW(parse_run_config(text)) << text;
  }
}

TEST(Validation, StructsWithoutFileNameTheKey) {
  struct Case {
    std::function<void(RunConfig&)> set;
    const char* key;
  };
  const Case cases[] = {
      {[](RunConfig& c) { c.task.sim.h = -1; }, "sim.h"},
      {[](RunConfig& c) { c.task.reward.C_ed = std::nan(""); }, "reward.C_ed"},
      {[](RunConfig& c) { c.task.sensors.sigma_psi_deg = -0.1; }, "sensors.sigma_psi_deg"},
      {[](RunConfig& c) { c.task.init.y0_min = 4.5; }, "init.y0_min"},
      {[](RunConfig& c) { c.ppo.gamma = 0; }, "ppo.gamma"},
      {[](RunConfig& c) { c.train.seed = std::numeric_limits<std::uint64_t>::max(); }, "train.seed"},
      {[](RunConfig& c) { c.task.sim.propeller = static_cast<PropellerModel>(7); }, "sim.propeller"},
  };
  EXPECT_NO_THROW(validate(RunConfig{}));
  EXPECT_NO_THROW(validate(TaskConfig{}));
  for (const Case& c : cases) {
    SCOPED_TRACE(c.key);
    RunConfig cfg;
    c.set(cfg);
    const std::string msg = error_of([&] { validate(cfg); });
    EXPECT_EQ(msg.rfind(std::string(c.key) + ":", 0), 0u) << msg;  // starts with the key
    const std::string key = c.key;
    if (key.rfind("ppo.", 0) != 0 && key.rfind("train.", 0) != 0) {
      EXPECT_EQ(error_of([&] { validate(cfg.task); }), msg);  // task keys: same error
    }
  }
}

// ---- Round trip and equality ------------------------------------------------------------------

TEST(RoundTrip, DefaultsAndAwkwardValues) {
  RunConfig c;
  EXPECT_EQ(parse_run_config(to_toml(c)), c);

  c.task.name = "quote \" backslash \\ tab \t newline \n bell \x07 unicode \xc3\xa9";
  c.task.sim.propeller = PropellerModel::lag;
  c.task.sim.h = 0.1 + 0.2;  // 0.30000000000000004
  c.task.world.psi_d_deg = 1.0 / 3.0;
  c.task.reward.fail_penalty = -0.0;
  c.task.reward.dock_bonus = 1e300;
  c.task.reward.u_d_far = -5e-324;  // denormal
  c.task.reward.C_adot = 1e-5;
  c.task.obs.current_dir_center_deg = 123456789.125;
  c.task.current.enabled = false;
  c.ppo.actor_hidden = {1, 2, 3};
  c.ppo.critic_hidden = {1000000};
  c.ppo.activation = "relu";
  c.train.seed = std::numeric_limits<std::int64_t>::max();
  c.train.total_steps = std::numeric_limits<std::int64_t>::max();
  c.train.threads = 2147483647;

  const std::string text = to_toml(c);
  const RunConfig back = parse_run_config(text);
  EXPECT_EQ(back, c) << text;
  EXPECT_EQ(to_toml(back), text);
  EXPECT_TRUE(std::signbit(back.task.reward.fail_penalty));

  // The task part alone.
  EXPECT_EQ(parse_task_config(to_toml(c.task)), c.task);
  EXPECT_EQ(to_toml(c.task), to_toml(parse_task_config(to_toml(c.task))));
}

TEST(RoundTrip, ShippedConfigs) {
  for (const char* f : kTaskFiles) {
    const RunConfig c = load_run_config_files({config_path(f), config_path("ppo_thesis.toml")});
    EXPECT_EQ(parse_run_config(to_toml(c)), c) << f;
  }
}

// Every key that to_toml() writes: change it (by the smallest step for doubles) with an
// override, then == must see the change and the round trip must keep it exactly.
TEST(RoundTrip, EveryKeyIsComparedAndRoundTripsExactly) {
  // Every key of the resolved config of each learner (to_toml writes the active learner's table).
  for (const std::string algo : {"ppo", "ddpg", "td3"}) {
    SCOPED_TRACE(algo);
    RunConfig def;
    def.train.algo = algo;
    const toml::table all = toml::parse(to_toml(def));
    int keys = 0;
    auto check = [&](const std::string& key, const toml::node& n) {
      std::string value;
      auto ends = [&](const std::string& suffix) {
        return key.size() >= suffix.size() && key.compare(key.size() - suffix.size(), suffix.size(), suffix) == 0;
      };
      if (auto* d = n.as_floating_point()) value = toml_double(std::nextafter(d->get(), INFINITY));
      else if (auto* i = n.as_integer()) value = std::to_string(i->get() + 1);
      else if (auto* b = n.as_boolean()) value = b->get() ? "false" : "true";
      else if (key == "sim.propeller") value = "\"lag\"";
      else if (key == "current.model") value = "\"gauss-markov\"";
      else if (key == "dock.collision") value = "\"fail\"";
      else if (ends(".activation")) value = n.as_string()->get() == "relu" ? "\"tanh\"" : "\"relu\"";
      else if (ends(".noise")) value = "\"param\"";
      else if (key == "train.algo") value = algo == "td3" ? "\"ddpg\"" : "\"td3\"";
      else if (auto* s = n.as_string()) value = "\"" + s->get() + "x\"";
      else if (auto* a = n.as_array()) value = "[" + std::to_string(a->size() ? **a->get(0)->as_integer() : 1) + ", 7]";
      ASSERT_FALSE(value.empty()) << key;
      RunConfig c = def;
      ASSERT_NO_THROW(apply_override(c, key + "=" + value)) << key << "=" << value;
      EXPECT_NE(c, def) << key;
      EXPECT_FALSE(c == def) << key;
      const RunConfig back = parse_run_config(to_toml(c));
      EXPECT_EQ(back, c) << key;
      ++keys;
    };
    for (auto&& [k, node] : all) {
      if (auto* t = node.as_table())
        for (auto&& [k2, n2] : *t) check(std::string(k.str()) + "." + std::string(k2.str()), n2);
      else
        check(std::string(k.str()), node);
    }
    EXPECT_GT(keys, 90);
  }
}

TEST(Equality, DoublesCompareBitwise) {
  RunConfig a, b;
  a.task.reward.alpha = 0.0;
  b.task.reward.alpha = -0.0;
  EXPECT_NE(a, b);
  a.task.reward.C_ed = b.task.reward.C_ed = std::nan("");
  b.task.reward.alpha = 0.0;
  EXPECT_EQ(a, b);  // a config equals itself even when invalid
}

// ---- Overrides --------------------------------------------------------------------------------

TEST(Override, AppliesValuesOfEveryKind) {
  RunConfig c;
  apply_override(c, "reward.C_ed=2.5");
  apply_override(c, " reward.K = 25 ");  // spaces, integer for a double
  apply_override(c, "sim.propeller=\"lag\"");
  apply_override(c, "ppo.actor_hidden=[400,300]");
  apply_override(c, "current.enabled=false");
  apply_override(c, "train.total_steps=1_000_000");
  apply_override(c, "name=\"mine\"");
  EXPECT_EQ(c.task.reward.C_ed, 2.5);
  EXPECT_EQ(c.task.reward.K, 25.0);
  EXPECT_EQ(c.task.sim.propeller, PropellerModel::lag);
  EXPECT_EQ(c.ppo.actor_hidden, (std::vector<int>{400, 300}));
  EXPECT_FALSE(c.task.current.enabled);
  EXPECT_EQ(c.train.total_steps, 1000000);
  EXPECT_EQ(c.task.name, "mine");
}

TEST(Override, RejectsBadInputAndLeavesTheConfigUnchanged) {
  struct Case {
    const char* assignment;
    std::vector<std::string> parts;
  };
  const Case cases[] = {
      {"reward.C_edd2=1", {"unknown key 'reward.C_edd2'"}},
      {"rewards.C_ed=1", {"unknown key 'rewards.C_ed'"}},
      {"reward=1", {"unknown key 'reward'"}},
      {"reward.C_ed=\"x\"", {"reward.C_ed", "expected a number"}},
      {"ppo.epochs=2.5", {"ppo.epochs", "expected an integer"}},
      {"sim.h=-1", {"sim.h", "must be > 0"}},
      {"init.x0_min=9.8", {"init.x0_min", "init.x0_max"}},
      {"reward.C_ed", {"expected table.key=value"}},
      {"reward.C_ed=", {"reward.C_ed", "missing value"}},
      {"reward.C_ed=2.5.1", {"reward.C_ed", "bad TOML value"}},
      {"reward.C_ed=1\nsim.h=2", {"single value"}},
  };
  for (const Case& k : cases) {
    SCOPED_TRACE(k.assignment);
    RunConfig c;
    const std::string msg = error_of([&] { apply_override(c, k.assignment); });
    expect_contains(msg, {"override '"});
    for (const std::string& p : k.parts) expect_contains(msg, {p});
    EXPECT_EQ(c, RunConfig{});
  }
}

// ---- Merging files ----------------------------------------------------------------------------

TEST(Merge, LaterFilesOverrideEarlierOnes) {
  TempDir tmp;
  const std::string a = tmp.write("a.toml", "name = \"a\"\n[reward]\nC_ed = 5\n[sim]\nh = 0.1\n");
  const std::string b = tmp.write("b.toml", "[sim]\nh = 0.2\n[ppo]\nepochs = 7\n");
  const RunConfig c = load_run_config_files({a, b});
  RunConfig expected;
  expected.task.name = "a";
  expected.task.reward.C_ed = 5;
  expected.task.sim.h = 0.2;
  expected.ppo.epochs = 7;
  EXPECT_EQ(c, expected);
  EXPECT_EQ(load_run_config_files({}), RunConfig{});
  EXPECT_EQ(load_run_config_files({a}), load_run_config(a));
}

TEST(Merge, StrictPerFileAndValidatedOnceAtTheEnd) {
  TempDir tmp;
  // Invalid alone (x0_min > default x0_max = 9.5), fixed by the next file.
  const std::string lo = tmp.write("lo.toml", "[init]\nx0_min = 9.8\n");
  const std::string hi = tmp.write("hi.toml", "\n[init]\nx0_max = 9.9\n");
  EXPECT_NO_THROW(load_run_config_files({lo, hi}));
  expect_contains(error_of([&] { load_run_config_files({lo}); }), {"lo.toml:2: init.x0_min:"});

  // Errors name the file (and line) that set the key last.
  const std::string bad = tmp.write("bad.toml", "\n\n[sim]\nh = -1\n");
  expect_contains(error_of([&] { load_run_config_files({lo, hi, bad}); }), {"bad.toml:4: sim.h:"});
  const std::string unknown = tmp.write("unknown.toml", "[sim]\nhh = 1\n");
  expect_contains(error_of([&] { load_run_config_files({lo, unknown}); }), {"unknown.toml:2: unknown key 'sim.hh'"});
  expect_contains(error_of([&] { load_run_config_files({lo, tmp.dir.string() + "/missing.toml"}); }),
                  {"missing.toml", "cannot open"});
}

TEST(Misc, PropellerNames) {
  EXPECT_STREQ(to_string(PropellerModel::instant), "instant");
  EXPECT_STREQ(to_string(PropellerModel::lag), "lag");
}

// ---- Learners (train.algo) ---------------------------------------------------------------------

TEST(Learners, UnknownAlgoNamesTheValidOnes) {
  expect_contains(parse_error("[train]\nalgo = \"sac\"\n"),
                  {"x.toml:2", "train.algo", "\"sac\"", "\"ppo\", \"ddpg\", \"td3\""});
}

TEST(Learners, KeysOfAnotherLearnerAreErrorsNamingEachWithItsLine) {
  const std::string m = parse_error("[train]\nalgo = \"td3\"\n[ppo]\nlr = 1e-4\ngamma = 0.99\n[ddpg]\ntau = 0.1\n");
  expect_contains(m, {"x.toml:4: ppo.lr", "x.toml:5: ppo.gamma", "x.toml:7: ddpg.tau", "train.algo = \"td3\""});
  // Even at its default value, a key set explicitly is an error.
  expect_contains(parse_error("[td3]\ntau = 0.05\n"), {"x.toml:2: td3.tau", "train.algo = \"ppo\""});
  // Programmatic configs: a non-default value of another learner.
  RunConfig c;
  c.train.algo = "ddpg";
  c.td3.batch_size = 7;
  expect_contains(error_of([&] { validate(c); }), {"td3.batch_size", "train.algo = \"ddpg\""});
  // --set after the files: the override changes the learner; the overrides may come in any order,
  // and the final validate() names what does not belong.
  RunConfig p = load_run_config(config_path("ppo_thesis.toml"));
  apply_override(p, "td3.batch_size=64");
  apply_override(p, "train.algo=\"td3\"");
  EXPECT_EQ(p.td3.batch_size, 64);
  expect_contains(error_of([&] { validate(p); }), {"ppo.actor_hidden", "ppo.lr"});
}

TEST(Learners, DdpgHasNoTd3OnlyKeys) {
  expect_contains(parse_error("[train]\nalgo = \"ddpg\"\n[ddpg]\npolicy_delay = 2\n"),
                  {"x.toml:4", "unknown key 'ddpg.policy_delay'"});
  EXPECT_EQ(RunConfig{}.ddpg.policy_delay, 1);
  expect_contains(parse_error("[train]\nalgo = \"td3\"\n[td3]\nnoise = \"ou\"\n"), {"td3.noise", "\"gaussian\" or \"param\""});
  expect_contains(parse_error("[train]\nalgo = \"td3\"\n[td3]\nnoise_std_min = 0.5\nnoise_std_max = 0.1\n"),
                  {"td3.noise_std_min", "td3.noise_std_max"});
}

TEST(Learners, ResolvedConfigHoldsOnlyTheActiveLearnerAndRoundTrips) {
  RunConfig c;
  c.train.algo = "td3";
  c.td3.batch_size = 1024;
  c.td3.actor_hidden = {64, 32};
  const std::string t = to_toml(c);
  EXPECT_EQ(t.find("[ppo]"), std::string::npos) << t;
  EXPECT_EQ(t.find("[ddpg]"), std::string::npos) << t;
  EXPECT_NE(t.find("[td3]"), std::string::npos) << t;
  EXPECT_EQ(parse_run_config(t), c);
  EXPECT_EQ(to_toml(RunConfig{}).find("[td3]"), std::string::npos);
}

TEST(ShippedConfigs, DdpgThesisHoldsTheThesisSettings) {
  const RunConfig c = load_run_config_files({config_path("case1.toml"), config_path("ddpg_thesis.toml")});
  EXPECT_EQ(c.train.algo, "ddpg");
  EXPECT_EQ(c.ddpg.actor_hidden, (std::vector<int>{400, 300}));
  EXPECT_EQ(c.ddpg.critic_hidden, (std::vector<int>{400, 300}));
  EXPECT_EQ(c.ddpg.activation, "relu");
  EXPECT_EQ(c.ddpg.actor_lr, 1e-4);
  EXPECT_EQ(c.ddpg.critic_lr, 1e-3);
  EXPECT_EQ(c.ddpg.buffer_size, 1'000'000);
  EXPECT_EQ(c.ddpg.batch_size, 128);
  EXPECT_EQ(c.ddpg.tau, 0.001);
  EXPECT_EQ(c.ddpg.gamma, 0.99);
  EXPECT_EQ(c.ddpg.time_base_s, 0.0);
  EXPECT_EQ(c.ddpg.noise, "param");
  EXPECT_EQ(c.ddpg.param_noise_init, 1.0);
  EXPECT_EQ(c.ddpg.param_noise_target, 0.1);
}
