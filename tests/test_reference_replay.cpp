// Replays every reference trajectory of shared/reference/otter (generated with Fossen's unmodified
// otter.py, see its README.md) through the batched kernel, in double and in float, and checks the
// whole 60 s against the file; then the `otter_rollout replay` command line. Without shared/, the
// same checks run on the in-tree subset tests/data/reference/otter (its README.md): 6 of the files,
// their first 20 s.
#include <gtest/gtest.h>

#include <sys/wait.h>
#include <unistd.h>

#include <algorithm>
#include <cctype>
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <map>
#include <regex>
#include <sstream>
#include <string>
#include <vector>

#include "otter/model.hpp"
#include "otter/reference_csv.hpp"
#include "test_util.hpp"

namespace fs = std::filesystem;

namespace {

constexpr double kPi = 3.14159265358979323846;

const otter::test_util::ReferenceSet& ref_set() { return otter::test_util::reference_set(); }
std::string reference_dir() { return ref_set().dir; }

// The files of the in-tree subset (tests/data/reference/otter/README.md).
const std::vector<std::string> kSubsetFiles = {
    "a_const60_prop-dyn_h0.02.csv",          "a_const60_prop-dyn_h0.05.csv",
    "c_diffwave_cur_prop-instant_h0.05.csv", "d_reverse70_cur_prop-dyn_h0.05.csv",
    "e_random_cur_prop-instant_h0.02.csv",   "f_init_state_prop-instant_h0.05.csv"};

// All trajectory files of a reference folder, sorted by name.
std::vector<std::string> reference_files(const std::string& dir = reference_dir()) {
  std::vector<std::string> names;
  std::error_code ec;
  for (const auto& e : fs::directory_iterator(dir, ec))
    if (e.is_regular_file() && e.path().extension() == ".csv") names.push_back(e.path().filename().string());
  std::sort(names.begin(), names.end());
  return names;
}

// <scenario>_prop-<dyn|instant>_h<h>.csv
struct FileInfo {
  std::string scenario;
  otter::PropellerModel propeller;
  double h;
};
FileInfo parse_name(const std::string& name) {
  static const std::regex re(R"(^(.+)_prop-(dyn|instant)_h([0-9.]+)\.csv$)");
  std::smatch m;
  if (!std::regex_match(name, m, re)) throw std::runtime_error("unexpected reference file name: " + name);
  return {m[1].str(), m[2].str() == "instant" ? otter::PropellerModel::instant : otter::PropellerModel::lag,
          std::stod(m[3].str())};
}

std::string read_text(const std::string& path) {
  std::ifstream in(path, std::ios::binary);
  std::stringstream ss;
  ss << in.rdbuf();
  return ss.str();
}

// The current of one scenario from scenarios.json, by a minimal scan: the object "<name>": { ... }
// inside "scenarios" and its "V_c" and "beta_c_deg" numbers.
struct Current {
  double V_c, beta_c_deg;
};
Current scenario_current(const std::string& json, const std::string& name) {
  const std::size_t sc = json.find("\"scenarios\"");
  if (sc == std::string::npos) throw std::runtime_error("scenarios.json: no \"scenarios\"");
  const std::size_t at = json.find("\"" + name + "\"", sc);
  if (at == std::string::npos) throw std::runtime_error("scenarios.json: no scenario " + name);
  const std::size_t end = json.find("\"desc\"", at);
  auto number = [&](const std::string& key) {
    const std::size_t k = json.find("\"" + key + "\"", at);
    if (k == std::string::npos || k > end) throw std::runtime_error("scenarios.json: " + name + " has no " + key);
    const std::size_t colon = json.find(':', k);
    return std::strtod(json.c_str() + colon + 1, nullptr);
  };
  return {number("V_c"), number("beta_c_deg")};
}

// The README's table (and scenarios.json) for the 7 scenarios.
const std::map<std::string, Current> kCurrents = {
    {"a_const60", {0.0, 0.0}},         {"b_turn80m40", {0.0, 0.0}},     {"c_diffwave_cur", {0.3, 150.0}},
    {"d_reverse70_cur", {0.5, 240.0}}, {"e_random_cur", {0.4, 120.0}}, {"f_init_state", {0.0, 0.0}},
    {"g_zero_input", {0.0, 0.0}}};

const otter::OtterModel& model() {
  static const otter::OtterModel m = otter::make_model();
  return m;
}

// Max |replay - reference| per group of columns over all rows.
struct Errors {
  double pos = 0, ang = 0, vel = 0, n = 0;  // x y z | phi theta psi | u..r | n_act
  double col[otter::kNumTrajectoryColumns] = {};
};
Errors compare(const otter::Trajectory& a, const otter::Trajectory& ref) {
  Errors e;
  for (std::size_t i = 0; i < ref.rows.size(); ++i)
    for (int c = 4; c < otter::kNumTrajectoryColumns; ++c) {
      const double d = std::abs(a.rows[i].column(c) - ref.rows[i].column(c));
      e.col[c] = std::max(e.col[c], std::isnan(d) ? INFINITY : d);
    }
  for (int c = 4; c < 7; ++c) e.pos = std::max(e.pos, e.col[c]);
  for (int c = 7; c < 10; ++c) e.ang = std::max(e.ang, e.col[c]);
  for (int c = 10; c < 16; ++c) e.vel = std::max(e.vel, e.col[c]);
  for (int c = 16; c < 18; ++c) e.n = std::max(e.n, e.col[c]);
  return e;
}
std::string worst_columns(const Errors& e) {
  std::string s;
  char buf[64];
  for (int c = 4; c < otter::kNumTrajectoryColumns; ++c) {
    std::snprintf(buf, sizeof buf, " %s=%.2g", otter::kTrajectoryColumns[c], e.col[c]);
    s += buf;
  }
  return s;
}

// Worst case over all files, printed at the end.
struct Worst {
  Errors d, f;
  std::string d_file[4], f_file[4];
  void update(const Errors& e, const std::string& file, Errors& w, std::string* wf) {
    const double v[4] = {e.pos, e.ang, e.vel, e.n};
    double* wv[4] = {&w.pos, &w.ang, &w.vel, &w.n};
    for (int i = 0; i < 4; ++i)
      if (v[i] >= *wv[i]) *wv[i] = v[i], wf[i] = file;
  }
};
Worst g_worst;
int g_files_done = 0;

class SummaryEnv : public ::testing::Environment {
 public:
  void SetUp() override {
    std::printf("[ info ] reference data: %s\n", ref_set().describe().c_str());
    ::testing::Test::RecordProperty("reference_set", ref_set().full ? "full" : "subset");
  }
  void TearDown() override {
    if (g_files_done == 0) return;
    const char* what[4] = {"pos [m]", "angles [rad]", "nu [m/s, rad/s]", "n_act [rad/s]"};
    const double d[4] = {g_worst.d.pos, g_worst.d.ang, g_worst.d.vel, g_worst.d.n};
    const double f[4] = {g_worst.f.pos, g_worst.f.ang, g_worst.f.vel, g_worst.f.n};
    std::printf("[ info ] reference replay, worst over %d files of the %s:\n", g_files_done,
                ref_set().full ? "full set" : "in-tree subset");
    for (int i = 0; i < 4; ++i)
      std::printf("[ info ]   %-16s double %.3g (%s)   float %.3g (%s)\n", what[i], d[i], g_worst.d_file[i].c_str(),
                  f[i], g_worst.f_file[i].c_str());
  }
};
const auto* const g_env = ::testing::AddGlobalTestEnvironment(new SummaryEnv);

TEST(ReferenceFiles, AllTwentyEightArePresent) {
  if (!ref_set().full) GTEST_SKIP() << "needs the full set, not found at " << ref_set().full_dir();
  const std::vector<std::string> files = reference_files();
  ASSERT_EQ(files.size(), 28u) << "in " << reference_dir();
  for (const auto& [scenario, cur] : kCurrents)
    for (const char* variant : {"dyn", "instant"})
      for (const char* h : {"0.02", "0.05"}) {
        const std::string name = scenario + "_prop-" + variant + "_h" + h + ".csv";
        EXPECT_TRUE(std::count(files.begin(), files.end(), name)) << name;
      }
}

// The subset is part of the tree: it is there whichever set the tests use.
TEST(ReferenceFiles, InTreeSubsetIsPresent) {
  const std::string dir = ref_set().subset_dir();
  EXPECT_EQ(reference_files(dir), kSubsetFiles) << "in " << dir;
  EXPECT_TRUE(fs::is_regular_file(dir + "/scenarios.json")) << dir;
}

// Every subset file is the header and first rows of the full file, byte for byte, and every line of
// the subset's scenarios.json is a line of the full one, in the same order.
TEST(ReferenceFiles, InTreeSubsetIsAVerbatimPrefix) {
  if (!ref_set().full) GTEST_SKIP() << "needs the full set, not found at " << ref_set().full_dir();
  const std::string sub_dir = ref_set().subset_dir(), full_dir = ref_set().full_dir();
  for (const std::string& file : kSubsetFiles) {
    const std::string sub = read_text(sub_dir + "/" + file), full = read_text(full_dir + "/" + file);
    const long rows = std::lround(ref_set().kSubsetTEnd / parse_name(file).h) + 1;
    EXPECT_EQ(std::count(sub.begin(), sub.end(), '\n'), rows + 1) << file;
    EXPECT_TRUE(!sub.empty() && sub.back() == '\n') << file;
    EXPECT_EQ(full.compare(0, sub.size(), sub), 0) << file;
  }
  std::istringstream sub(read_text(sub_dir + "/scenarios.json")), full(read_text(full_dir + "/scenarios.json"));
  std::string s, f;
  int lines = 0;
  while (std::getline(sub, s)) {
    ++lines;
    bool found = false;
    while (!found && std::getline(full, f)) found = f == s;
    ASSERT_TRUE(found) << "subset scenarios.json line " << lines << " is not in the full one (in order): " << s;
  }
  EXPECT_GT(lines, 100);
}

TEST(ReferenceFiles, ScenarioCurrentsMatchScenariosJson) {
  const std::string json = read_text(reference_dir() + "/scenarios.json");
  ASSERT_FALSE(json.empty());
  std::vector<std::string> scenarios;  // those of the files in use (the full set: all 7)
  for (const std::string& file : reference_files()) scenarios.push_back(parse_name(file).scenario);
  for (const auto& [scenario, cur] : kCurrents) {
    if (!std::count(scenarios.begin(), scenarios.end(), scenario)) continue;
    const Current c = scenario_current(json, scenario);
    EXPECT_EQ(c.V_c, cur.V_c) << scenario;
    EXPECT_EQ(c.beta_c_deg, cur.beta_c_deg) << scenario;
  }
}

class ReferenceReplay : public ::testing::TestWithParam<std::string> {};

TEST_P(ReferenceReplay, DoubleAndFloatMatchTheReference) {
  const std::string file = GetParam();
  const FileInfo info = parse_name(file);
  ASSERT_TRUE(kCurrents.count(info.scenario)) << info.scenario;
  const Current cur = scenario_current(read_text(reference_dir() + "/scenarios.json"), info.scenario);

  const otter::Trajectory ref = otter::read_trajectory_csv(reference_dir() + "/" + file);
  // Full set: 3001 rows at h = 0.02, 1201 at 0.05 (60 s); subset: 1001 and 401 (20 s).
  ASSERT_EQ(ref.rows.size(), static_cast<std::size_t>(std::lround(ref_set().t_end / info.h)) + 1);
  EXPECT_NEAR(otter::trajectory_step(ref), info.h, 1e-15);
  EXPECT_NEAR(ref.rows.back().t, ref_set().t_end, 1e-9);

  otter::ReplayOptions opts;
  opts.V_c = cur.V_c;
  opts.beta_c = cur.beta_c_deg * (kPi / 180.0);
  opts.propeller = info.propeller;

  const otter::Trajectory d = otter::replay_trajectory<double>(model(), ref, opts);
  const otter::Trajectory f = otter::replay_trajectory<float>(model(), ref, opts);
  for (const otter::Trajectory* out : {&d, &f}) {
    ASSERT_EQ(out->rows.size(), ref.rows.size());
    for (std::size_t i = 0; i < ref.rows.size(); ++i) {
      ASSERT_EQ(out->rows[i].k, ref.rows[i].k);
      ASSERT_EQ(out->rows[i].t, ref.rows[i].t);
      ASSERT_EQ(out->rows[i].n_cmd[0], ref.rows[i].n_cmd[0]);
      ASSERT_EQ(out->rows[i].n_cmd[1], ref.rows[i].n_cmd[1]);
    }
  }
  // Row 0 is the initial state itself.
  for (int c = 4; c < otter::kNumTrajectoryColumns; ++c) EXPECT_EQ(d.rows[0].column(c), ref.rows[0].column(c)) << c;

  const Errors ed = compare(d, ref), ef = compare(f, ref);
  std::printf("[ info ] %-34s double: pos %.2g ang %.2g nu %.2g n %.2g | float: pos %.2g ang %.2g nu %.2g n %.2g\n",
              file.c_str(), ed.pos, ed.ang, ed.vel, ed.n, ef.pos, ef.ang, ef.vel, ef.n);
  g_worst.update(ed, file, g_worst.d, g_worst.d_file);
  g_worst.update(ef, file, g_worst.f, g_worst.f_file);
  ++g_files_done;

  // Double: every state within 1e-9 over the whole file (60 s; the subset: 20 s).
  for (int c = 4; c < otter::kNumTrajectoryColumns; ++c)
    EXPECT_LE(ed.col[c], 1e-9) << "double, column " << otter::kTrajectoryColumns[c] << ";" << worst_columns(ed);
  // Float: 2e-3 m and 1e-3 rad (spec §10 measured 1.1e-3 m and 3.4e-4 rad with its own float32
  // port). Velocities and the propeller state stay much closer (spec: 6e-6 in nu; here at most
  // 6.4e-6 and 1.8e-5 rad/s), so they get 1e-4.
  EXPECT_LE(ef.pos, 2e-3) << "float positions;" << worst_columns(ef);
  EXPECT_LE(ef.ang, 1e-3) << "float angles;" << worst_columns(ef);
  EXPECT_LE(ef.vel, 1e-4) << "float velocities;" << worst_columns(ef);
  EXPECT_LE(ef.n, 1e-4) << "float propeller state;" << worst_columns(ef);
}

std::string param_name(const ::testing::TestParamInfo<std::string>& info) {
  std::string s = info.param.substr(0, info.param.size() - 4);  // drop ".csv"
  for (char& ch : s)
    if (!std::isalnum(static_cast<unsigned char>(ch))) ch = '_';
  return s;
}

INSTANTIATE_TEST_SUITE_P(Otter, ReferenceReplay, ::testing::ValuesIn(reference_files()), param_name);
GTEST_ALLOW_UNINSTANTIATED_PARAMETERIZED_TEST(ReferenceReplay);

// ---- the command line --------------------------------------------------------------------------

std::string rollout_exe() { return std::string(OTTER_BUILD_DIR) + "/otter_rollout"; }

// A temporary file name private to this process (ctest runs tests in parallel processes).
std::string tmp_path(const std::string& name) {
  return ::testing::TempDir() + "otter_rollout_test_" + std::to_string(::getpid()) + "_" + name;
}

// Runs otter_rollout with args; returns the exit status, stderr in *err.
int run_rollout(const std::string& args, std::string* err) {
  const std::string err_file = tmp_path("stderr.txt");
  const std::string cmd = "'" + rollout_exe() + "' " + args + " > /dev/null 2> '" + err_file + "'";
  const int rc = std::system(cmd.c_str());
  if (err) *err = read_text(err_file);
  return WIFEXITED(rc) ? WEXITSTATUS(rc) : -1;
}

class RolloutCli : public ::testing::Test {
 protected:
  void SetUp() override {
    if (!fs::exists(rollout_exe())) GTEST_SKIP() << rollout_exe() << " not built";
  }
  void TearDown() override {
    for (const char* f : {"stderr.txt", "replay_double.csv", "replay_float.csv", "sub.csv", "err.csv", "blowup.csv"})
      std::remove(tmp_path(f).c_str());
  }
};

TEST_F(RolloutCli, ReplayWritesTheLibraryResult) {
  const std::string in = reference_dir() + "/c_diffwave_cur_prop-instant_h0.05.csv";
  for (const char* precision : {"double", "float"}) {
    const std::string out = tmp_path(std::string("replay_") + precision + ".csv");
    std::string err;
    ASSERT_EQ(run_rollout("replay --input '" + in + "' --current-speed 0.3 --current-dir-deg 150 --propeller instant "
                              "--precision " + precision + " --out '" + out + "'",
                          &err),
              0)
        << err;
    const std::string text = read_text(out);
    EXPECT_EQ(text.substr(0, text.find('\n')), otter::trajectory_csv_header());
    const otter::Trajectory got = otter::read_trajectory_csv(out);
    const otter::Trajectory ref = otter::read_trajectory_csv(in);
    otter::ReplayOptions opts;
    opts.V_c = 0.3;
    opts.beta_c = 150.0 * (kPi / 180.0);
    opts.propeller = otter::PropellerModel::instant;
    const otter::Trajectory want = std::string(precision) == "float"
                                       ? otter::replay_trajectory<float>(model(), ref, opts)
                                       : otter::replay_trajectory<double>(model(), ref, opts);
    ASSERT_EQ(got.rows.size(), want.rows.size());
    // %.17g round-trips: bit for bit.
    for (std::size_t i = 0; i < want.rows.size(); ++i) {
      ASSERT_EQ(got.rows[i].k, want.rows[i].k);
      for (int c = 1; c < otter::kNumTrajectoryColumns; ++c)
        ASSERT_EQ(got.rows[i].column(c), want.rows[i].column(c)) << "row " << i << " column " << c;
      // Instant model: the n_act column is the command (as in the reference).
      ASSERT_EQ(got.rows[i].n_act[0], got.rows[i].n_cmd[0]);
    }
    // And it matches the reference.
    const Errors e = compare(got, ref);
    EXPECT_LE(e.pos, std::string(precision) == "float" ? 2e-3 : 1e-9);
  }
}

TEST_F(RolloutCli, SubstepsChangeTheResult) {
  const std::string in = reference_dir() + "/a_const60_prop-dyn_h0.05.csv";
  const std::string out = tmp_path("sub.csv");
  std::string err;
  ASSERT_EQ(run_rollout("replay --input '" + in + "' --current-speed 0 --current-dir-deg 0 --propeller lag "
                            "--precision double --substeps 5 --out '" + out + "'",
                        &err),
            0)
      << err;
  const otter::Trajectory got = otter::read_trajectory_csv(out), ref = otter::read_trajectory_csv(in);
  const Errors e = compare(got, ref);
  // Five substeps of 0.01 s are a different (finer) integration: close, but not the reference.
  EXPECT_GT(e.pos, 1e-6);
  EXPECT_LT(e.pos, 1.0);
}

TEST_F(RolloutCli, ErrorsExitNonZeroWithAMessage) {
  const std::string good = reference_dir() + "/a_const60_prop-dyn_h0.02.csv";
  const std::string out = tmp_path("err.csv");
  const std::string rest = " --current-speed 0 --current-dir-deg 0 --out '" + out + "'";
  std::string err;
  // Missing input file.
  EXPECT_NE(run_rollout("replay --input /nonexistent/ref.csv --propeller lag --precision double" + rest, &err), 0);
  EXPECT_NE(err.find("/nonexistent/ref.csv"), std::string::npos) << err;
  // Bad option values, missing options, no subcommand.
  EXPECT_NE(run_rollout("replay --input '" + good + "' --propeller slow --precision double" + rest, &err), 0);
  EXPECT_NE(err.find("propeller"), std::string::npos) << err;
  EXPECT_NE(run_rollout("replay --input '" + good + "' --propeller lag --precision half" + rest, &err), 0);
  EXPECT_NE(run_rollout("replay --input '" + good + "' --propeller lag --precision double --substeps 0" + rest, &err),
            0);
  EXPECT_NE(run_rollout("replay --input '" + good + "' --propeller lag --precision double", &err), 0);
  EXPECT_NE(run_rollout("", &err), 0);
  // Output cannot be written.
  EXPECT_NE(run_rollout("replay --input '" + good +
                            "' --propeller lag --precision double --current-speed 0 --current-dir-deg 0 "
                            "--out /nonexistent/dir/out.csv",
                        &err),
            0);
  EXPECT_NE(err.find("/nonexistent/dir/out.csv"), std::string::npos) << err;

  // A state that becomes non-finite: the error names the step.
  const std::string blow = tmp_path("blowup.csv");
  {
    std::ofstream f(blow);
    f << otter::trajectory_csv_header() << "\n";
    f << "0,0,0,0,0,0,0,0,0,0,1e200,0,0,0,0,0,0,0\n";
    f << "1,0.02,0,0,0,0,0,0,0,0,0,0,0,0,0,0,0,0\n";
    f << "2,0.04,0,0,0,0,0,0,0,0,0,0,0,0,0,0,0,0\n";
  }
  EXPECT_NE(run_rollout("replay --input '" + blow + "' --propeller lag --precision double" + rest, &err), 0);
  EXPECT_NE(err.find("step 0"), std::string::npos) << err;
  EXPECT_NE(run_rollout("replay --input '" + blow + "' --propeller instant --precision float" + rest, &err), 0);
  EXPECT_NE(err.find("non-finite"), std::string::npos) << err;
}

}  // namespace
