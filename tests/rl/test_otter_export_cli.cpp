// otter_export and the example control loop as programs: what the export directory holds (and
// that it builds on its own with a plain compiler), --format and --name, bad arguments; the
// example loop fed with measurements from the env reproduces the env's propeller commands, from
// the binary file and from the compiled-in header alike; it links nothing but the C++ runtime.
#include <gtest/gtest.h>
#include <unistd.h>

#include <algorithm>
#include <array>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <filesystem>
#include <fstream>
#include <sstream>
#include <string>
#include <vector>

#include "otter/docking_env.hpp"
#include "otter_policy.h"
#include "otter_rl/eval_policy.hpp"
#include "otter_rl/threads.hpp"
#include "otter_rl/trainer.hpp"
#include "test_util.hpp"

using namespace otter;
using namespace otter::rl;
namespace fs = std::filesystem;
using otter::test_util::slurp;

namespace {

const std::string kBuild = OTTER_BUILD_DIR;

fs::path temp_dir(const std::string& name) { return otter::test_util::fresh_temp_dir("otter_export_cli", name); }

using otter::test_util::Cmd;
Cmd sh(const std::string& cmd, bool with_stderr = true) { return otter::test_util::run_shell(cmd, with_stderr); }

Cmd otter_export(const std::string& args) { return sh(kBuild + "/otter_export " + args); }

// models/case3_dvl.pt, or a tiny checkpoint of the same task when it is not shipped.
const std::string& checkpoint() {
  static const std::string path = [] {
    const fs::path shipped = fs::path(OTTER_SOURCE_DIR) / "models" / "case3_dvl.pt";
    if (fs::exists(shipped)) return shipped.string();
    configure_threads(1);
    RunConfig cfg;
    cfg.train.threads = 1;
    cfg.ppo.steps_per_env = 8;
    DockingEnv env(cfg.task, 32, 1, 1);
    Trainer tr(cfg, env);
    tr.iterate();
    const fs::path p = temp_dir("ckpt") / "case3_dvl.pt";
    tr.save_checkpoint(p.string());
    return p.string();
  }();
  return path;
}

}  // namespace

TEST(OtterExportCli, WritesTheBinaryTheHeaderAndALibraryThatBuildsAlone) {
  const fs::path d = temp_dir("all");
  const Cmd r = otter_export("--policy " + checkpoint() + " --out " + (d / "policy").string());
  ASSERT_EQ(r.status, 0) << r.output;
  EXPECT_NE(r.output.find("config 'case3_dvl'"), std::string::npos) << r.output;
  EXPECT_NE(r.output.find("actor 10 -> 64x64 tanh -> 2, observation x2"), std::string::npos) << r.output;
  EXPECT_NE(r.output.find("check: largest |action - LibTorch action|"), std::string::npos) << r.output;
  EXPECT_NE(r.output.find("over 4096 observations (limit 1e-5)"), std::string::npos) << r.output;
  const fs::path p = d / "policy";
  ASSERT_TRUE(fs::exists(p / "case3_dvl.bin"));
  ASSERT_TRUE(fs::exists(p / "case3_dvl.h"));
  EXPECT_EQ(slurp(p / "otter_policy.h"), slurp(fs::path(OTTER_SOURCE_DIR) / "embedded" / "otter_policy.h"));
  EXPECT_EQ(slurp(p / "otter_policy.cpp"), slurp(fs::path(OTTER_SOURCE_DIR) / "embedded" / "otter_policy.cpp"));
  EXPECT_LT(fs::file_size(p / "case3_dvl.bin"), 32u * 1024);  // small: 4.9 k weights
  otter_policy::Policy pol;
  otter_policy::Error err;
  ASSERT_EQ(pol.load_file((p / "case3_dvl.bin").c_str(), &err), otter_policy::Status::ok) << err.message;

  // The directory alone, a plain compiler, no include path: header and binary give the same bits.
  std::ofstream(p / "main.cpp") << R"(#include <cstdio>
#include <cstring>
#include "case3_dvl.h"
int main(int, char** argv) {
  otter_policy::Policy a, b;
  otter_policy::Error err;
  if (a.load_file(argv[1], &err) != otter_policy::Status::ok) { std::puts(err.message); return 3; }
  if (b.load_view(case3_dvl::view(), &err) != otter_policy::Status::ok) { std::puts(err.message); return 4; }
  otter_policy::Measurement m;
  m.x = 7.0; m.y = -2.0; m.psi = 2.9; m.u = 1.0; m.current_speed = 0.3; m.current_dir = 2.6;
  for (int k = 0; k < 100; ++k) {
    m.step = k;
    m.x -= 0.05;
    otter_policy::PropellerCommand c, d;
    if (a.control(m, c) != otter_policy::Status::ok || b.control(m, d) != otter_policy::Status::ok) return 5;
    if (std::memcmp(&c, &d, sizeof c) != 0) return 6;
  }
  std::puts("same");
  return 0;
}
)";
  const std::string exe = (p / "check").string();
  Cmd c = sh(std::string(OTTER_CXX_COMPILER) + " -std=c++17 -O2 -Wall -Wextra -Werror -fno-exceptions -fno-rtti " +
             (p / "main.cpp").string() + " " + (p / "otter_policy.cpp").string() + " -o " + exe);
  ASSERT_EQ(c.status, 0) << c.output;
  c = sh(exe + " " + (p / "case3_dvl.bin").string());
  EXPECT_EQ(c.status, 0) << c.output;
  EXPECT_EQ(c.output, "same\n");
  fs::remove_all(d);
}

TEST(OtterExportCli, FormatAndNameChooseTheFiles) {
  const fs::path d = temp_dir("formats");
  Cmd r = otter_export("--policy " + checkpoint() + " --out " + (d / "b").string() + " --format bin --check 0");
  ASSERT_EQ(r.status, 0) << r.output;
  EXPECT_TRUE(fs::exists(d / "b" / "case3_dvl.bin"));
  EXPECT_FALSE(fs::exists(d / "b" / "case3_dvl.h"));
  EXPECT_TRUE(fs::exists(d / "b" / "otter_policy.cpp"));
  EXPECT_EQ(r.output.find("check:"), std::string::npos) << r.output;
  r = otter_export("--policy " + checkpoint() + " --out " + (d / "h").string() +
                   " --format header --name my_boat --no-sources --check 16");
  ASSERT_EQ(r.status, 0) << r.output;
  EXPECT_TRUE(fs::exists(d / "h" / "my_boat.h"));
  EXPECT_FALSE(fs::exists(d / "h" / "my_boat.bin"));
  EXPECT_FALSE(fs::exists(d / "h" / "otter_policy.h"));
  EXPECT_NE(slurp(d / "h" / "my_boat.h").find("namespace my_boat {"), std::string::npos);
  EXPECT_NE(r.output.find("over 16 observations"), std::string::npos) << r.output;
  fs::remove_all(d);
}

TEST(OtterExportCli, BadArgumentsGiveANonzeroExitAndAMessage) {
  const fs::path d = temp_dir("bad");
  Cmd r = otter_export("");
  EXPECT_NE(r.status, 0);
  EXPECT_NE(r.output.find("--policy is required"), std::string::npos) << r.output;
  r = otter_export("--policy " + checkpoint() + " --out " + d.string() + " --format xml");
  EXPECT_NE(r.status, 0);
  EXPECT_NE(r.output.find("xml"), std::string::npos) << r.output;
  r = otter_export("--policy " + checkpoint() + " --out " + d.string() + " --check -3");
  EXPECT_NE(r.status, 0);
  r = otter_export("--policy " + (d / "missing.pt").string() + " --out " + d.string());
  EXPECT_EQ(r.status, 1);
  EXPECT_NE(r.output.find("otter_export: error: "), std::string::npos) << r.output;
  EXPECT_NE(r.output.find((d / "missing.pt").string()), std::string::npos) << r.output;
  std::ofstream(d / "notes.txt") << "hello\n";
  r = otter_export("--policy " + (d / "notes.txt").string() + " --out " + d.string());
  EXPECT_EQ(r.status, 1);
  EXPECT_NE(r.output.find("notes.txt"), std::string::npos) << r.output;
  r = otter_export("--policy " + checkpoint() + " --out " + d.string() + " --name '3 boats'");
  EXPECT_EQ(r.status, 1);
  EXPECT_NE(r.output.find("is not a C++ identifier (try '_3_boats')"), std::string::npos) << r.output;
  r = otter_export("--policy " + checkpoint() + " --out " + d.string() + " --name otter_policy");
  EXPECT_EQ(r.status, 1);
  EXPECT_NE(r.output.find("the library's own header"), std::string::npos) << r.output;
  r = otter_export("--policy " + checkpoint() + " --out /proc/otter_export_cannot_write");
  EXPECT_EQ(r.status, 1);
  EXPECT_NE(r.output.find("cannot create output directory"), std::string::npos) << r.output;
  // Nothing was written by the failures.
  EXPECT_FALSE(fs::exists(d / "case3_dvl.bin"));
  fs::remove_all(d);
}

// One episode of case 3 (sensors off) under the checkpoint's LibTorch actor, written as the
// example's input; each step's commands as the env applied them.
TEST(OtterExportCli, ExampleLoopReproducesTheEnvsCommands) {
  configure_threads(1);
  const fs::path d = temp_dir("loop");
  ASSERT_EQ(otter_export("--policy " + checkpoint() + " --out " + d.string() + " --no-sources").status, 0);
  DeterministicPolicy ref = DeterministicPolicy::load(checkpoint());
  RunConfig cfg = parse_run_config(ref.config_toml(), "stored");
  cfg.task.sensors.enabled = false;
  DockingEnv env(cfg.task, 1, 1, 1);
  EpisodeInit init;
  init.x0 = 8.0;
  init.y0 = 3.0;
  init.psi0 = 3.3;
  init.u0 = 1.0;
  init.V_c = 0.3;
  init.beta_c = 2.6;
  env.set_fixed_init(0, init);
  env.reset(1);
  std::ofstream in(d / "measurements.txt");
  in << "# x y psi u v r V_c beta_c\n";
  in.precision(17);
  std::vector<std::array<float, 2>> want;
  for (int t = 0; t < 600; ++t) {
    const VesselState s = env.true_state(0);
    in << s.eta[0] << ' ' << s.eta[1] << ' ' << s.eta[5] << ' ' << s.nu[0] << ' ' << s.nu[1] << ' ' << s.nu[5] << ' '
       << init.V_c << ' ' << init.beta_c << '\n';
    float a[2];
    ref.act(env.obs(), 1, a);
    env.step(a, 2);
    const bool ended = env.outcome()[0] != static_cast<std::uint8_t>(Outcome::running);
    want.push_back(ended ? env.final_command(0) : std::array<float, 2>{env.state().n_cmd[0][0], env.state().n_cmd[1][0]});
    if (ended) break;
  }
  in.close();
  const std::string input = (d / "measurements.txt").string();
  Cmd r = sh(kBuild + "/control_loop " + (d / "case3_dvl.bin").string() + " < " + input + " 2>" +
                 (d / "err.txt").string(),
             false);
  ASSERT_EQ(r.status, 0) << r.output << slurp(d / "err.txt");
  EXPECT_NE(slurp(d / "err.txt").find("control_loop: " + std::to_string(want.size()) + " ticks, control() "),
            std::string::npos)
      << slurp(d / "err.txt");
  std::istringstream out(r.output);
  std::string line;
  std::getline(out, line);
  EXPECT_EQ(line.rfind("# policy 'case3_dvl' (x2: measures the current), one tick per 0.05 s", 0), 0u) << line;
  double worst = 0;
  std::size_t ticks = 0;
  while (std::getline(out, line)) {
    int tick = -1;
    double l = 0, rr = 0;
    ASSERT_EQ(std::sscanf(line.c_str(), "%d %lf %lf", &tick, &l, &rr), 3) << line;
    ASSERT_EQ(tick, static_cast<int>(ticks));
    ASSERT_LT(ticks, want.size());
    worst = std::max({worst, std::abs(l - want[ticks][0]), std::abs(rr - want[ticks][1])});
    ++ticks;
  }
  EXPECT_EQ(ticks, want.size());
  EXPECT_LE(worst, 1e-5 * 103.931) << "rad/s";
  std::printf("  %zu ticks, largest command difference %.3g rad/s\n", ticks, worst);

  // The same loop with the policy compiled in: the same output, bit for bit (build-time export of
  // the same checkpoint).
  const fs::path with_header = fs::path(kBuild) / "control_loop_case3_dvl";
  if (fs::exists(with_header) && checkpoint() == (fs::path(OTTER_SOURCE_DIR) / "models" / "case3_dvl.pt").string()) {
    const Cmd h = sh(with_header.string() + " < " + input + " 2>/dev/null", false);
    EXPECT_EQ(h.status, 0);
    EXPECT_EQ(h.output, r.output);
  }

  // A malformed line stops the propellers for that tick, is reported, and the loop goes on.
  std::ofstream(d / "bad.txt") << "8 3 3.3 1 0 0 0.3 2.6\n8 3 3.3\n8 3 3.3 1 0 0 0.3 2.6 7\n7.9 3 3.3 1 0 0 0.3 2.6\n";
  r = sh(kBuild + "/control_loop " + (d / "case3_dvl.bin").string() + " < " + (d / "bad.txt").string());
  EXPECT_EQ(r.status, 1);
  EXPECT_NE(r.output.find("tick 1: expected 8 numbers (x y psi u v r V_c beta_c), got 3: propellers stopped"),
            std::string::npos)
      << r.output;
  EXPECT_NE(r.output.find("\n1 0 0\n"), std::string::npos) << r.output;
  EXPECT_NE(r.output.find("\n2 0 0\n"), std::string::npos) << r.output;
  EXPECT_NE(r.output.find("\n3 "), std::string::npos) << r.output;
  // A file that is not a policy, and no file.
  r = sh(kBuild + "/control_loop " + input + " < /dev/null");
  EXPECT_EQ(r.status, 1);
  EXPECT_NE(r.output.find("not an otter policy file"), std::string::npos) << r.output;
  EXPECT_EQ(sh(kBuild + "/control_loop < /dev/null").status, 2);
  // --realtime paces the ticks at h = 0.05 s: four ticks take at least 0.2 s.
  const auto t0 = std::chrono::steady_clock::now();
  r = sh("head -5 " + input + " | " + kBuild + "/control_loop --realtime " + (d / "case3_dvl.bin").string());
  const double s = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
  EXPECT_EQ(r.status, 0) << r.output;
  EXPECT_GE(s, 0.19);
  fs::remove_all(d);
}

TEST(OtterExportCli, ExampleLinksNothingButTheCppRuntime) {
  const std::string exe = kBuild + "/control_loop";
  ASSERT_TRUE(fs::exists(exe));
  const Cmd r = sh("readelf -d " + exe);
  if (r.status != 0) GTEST_SKIP() << "no readelf: " << r.output;
  std::istringstream in(r.output);
  std::string line;
  int needed = 0;
  while (std::getline(in, line)) {
    const auto at = line.find("Shared library: [");
    if (at == std::string::npos) continue;
    const std::string lib = line.substr(at + 17, line.find(']', at) - at - 17);
    ++needed;
    bool runtime = lib.rfind("libstdc++", 0) == 0 || lib.rfind("libm.", 0) == 0 || lib.rfind("libgcc_s", 0) == 0 ||
                   lib.rfind("libc.", 0) == 0 || lib.rfind("ld-linux", 0) == 0;
#ifdef OTTER_SANITIZED_BUILD
    // The sanitizer build links its runtimes into every executable, the example too.
    runtime = runtime || lib.rfind("libasan", 0) == 0 || lib.rfind("libubsan", 0) == 0;
#endif
    EXPECT_TRUE(runtime) << exe << " needs " << lib;
  }
  EXPECT_GT(needed, 0) << r.output;
}
