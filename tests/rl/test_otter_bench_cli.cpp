// otter_bench --summary on a tiny problem: the output format (one key=value per line, rates > 0,
// the breakdown sums to 100 %) and bad input naming what is wrong. Timing figures themselves are
// measured, not asserted (see bench/).
#include <gtest/gtest.h>

#include <sys/wait.h>
#include <unistd.h>

#include <cstdio>
#include <filesystem>
#include <fstream>
#include <map>
#include <sstream>
#include <string>

#include "test_util.hpp"

namespace fs = std::filesystem;
using otter::test_util::slurp;

namespace {

const std::string kExe = std::string(OTTER_BUILD_DIR) + "/otter_bench";

struct Result {
  int status = -1;
  std::string out, err;
};

Result run(const std::string& args) {
  const fs::path err = fs::temp_directory_path() / ("otter_bench_cli_" + std::to_string(::getpid()) + ".err");
  Result r;
  FILE* p = ::popen((kExe + " " + args + " 2>" + err.string()).c_str(), "r");
  if (!p) return r;
  char buf[4096];
  for (std::size_t n; (n = std::fread(buf, 1, sizeof buf, p)) > 0;) r.out.append(buf, n);
  const int st = ::pclose(p);
  r.status = WIFEXITED(st) ? WEXITSTATUS(st) : -1;
  r.err = slurp(err);
  fs::remove(err);
  return r;
}

// Every stdout line must be key=<number>.
std::map<std::string, double> parse(const std::string& out) {
  std::map<std::string, double> kv;
  std::istringstream in(out);
  for (std::string line; std::getline(in, line);) {
    const auto eq = line.find('=');
    EXPECT_NE(eq, std::string::npos) << "not key=value: " << line;
    if (eq == std::string::npos) continue;
    std::size_t used = 0;
    const std::string val = line.substr(eq + 1);
    const double v = std::stod(val, &used);
    EXPECT_EQ(used, val.size()) << "not a number: " << line;
    EXPECT_TRUE(kv.emplace(line.substr(0, eq), v).second) << "repeated key: " << line;
  }
  return kv;
}

}  // namespace

TEST(OtterBenchCli, SummaryPrintsHeadlineAndBreakdown) {
  const Result r = run("--summary --envs 64 --iterations 3 --warmup 1 --env-seconds 0.2 --set ppo.steps_per_env=8");
  ASSERT_EQ(r.status, 0) << r.err;
  const auto kv = parse(r.out);
  const char* keys[] = {"env_steps_per_second", "train_steps_per_second", "env_step_percent",
                        "policy_inference_percent", "gae_percent", "update_percent", "other_percent"};
  ASSERT_EQ(kv.size(), std::size(keys)) << r.out;
  for (const char* k : keys) ASSERT_TRUE(kv.count(k)) << k << " missing in\n" << r.out;
  // The headline lines come first, in this order.
  EXPECT_EQ(r.out.rfind("env_steps_per_second=", 0), 0u) << r.out;
  EXPECT_LT(r.out.find("env_steps_per_second="), r.out.find("train_steps_per_second="));
  EXPECT_GT(kv.at("env_steps_per_second"), 0);
  EXPECT_GT(kv.at("train_steps_per_second"), 0);
  double sum = 0;
  for (int i = 2; i < 7; ++i) {
    EXPECT_GE(kv.at(keys[i]), 0) << keys[i];
    EXPECT_LE(kv.at(keys[i]), 100) << keys[i];
    sum += kv.at(keys[i]);
  }
  EXPECT_NEAR(sum, 100.0, 0.05);
  // Inference and the update are real work in every iteration.
  EXPECT_GT(kv.at("policy_inference_percent"), 0);
  EXPECT_GT(kv.at("update_percent"), 0);
  EXPECT_NE(r.err.find("64 envs x 8 steps"), std::string::npos) << r.err;
}

// --baseline (scripts/perf_gate.sh): the machine's speed at the same moment and the ratios to it.
TEST(OtterBenchCli, BaselineAddsTheMachineAndTheRatios) {
  const Result r = run("--summary --baseline --envs 64 --iterations 2 --warmup 0 --env-seconds 0.2 --set ppo.steps_per_env=8");
  ASSERT_EQ(r.status, 0) << r.err;
  const auto kv = parse(r.out);
  for (const char* k : {"env_steps_per_second", "aos_env_steps_per_second", "train_steps_per_second", "gemm_per_second",
                        "env_ratio", "train_ratio"}) {
    ASSERT_TRUE(kv.count(k)) << k << " missing in\n" << r.out;
    EXPECT_GT(kv.at(k), 0) << k;
  }
  // The ratios are of the unrounded figures; the speeds are printed to 1 (gemm: 0.1) per second, so
  // the quotient of the printed ones differs by up to their relative rounding (a slow machine runs
  // this tiny training at a few thousand steps/s: 2e-4), plus the ratio's own 6 digits.
  const double sps = kv.at("train_steps_per_second"), gemm = kv.at("gemm_per_second");
  const double env = kv.at("env_steps_per_second"), aos = kv.at("aos_env_steps_per_second");
  EXPECT_NEAR(kv.at("env_ratio"), env / aos, kv.at("env_ratio") * (0.5 / env + 0.5 / aos + 1e-5));
  EXPECT_NEAR(kv.at("train_ratio"), sps / gemm, kv.at("train_ratio") * (0.5 / sps + 0.05 / gemm + 1e-5));
  EXPECT_NE(r.err.find("AoS baseline windows"), std::string::npos) << r.err;
}

TEST(OtterBenchCli, BadConfigKeyIsNamed) {
  const Result r = run("--summary --envs 64 --set ppo.no_such_key=1");
  EXPECT_EQ(r.status, 1);
  EXPECT_TRUE(r.out.empty()) << r.out;
  EXPECT_NE(r.err.find("ppo.no_such_key"), std::string::npos) << r.err;
}

TEST(OtterBenchCli, BadOptionIsRejected) {
  const Result r = run("--summary --envs 0");
  EXPECT_NE(r.status, 0);
  EXPECT_NE(r.err.find("--envs"), std::string::npos) << r.err;
}

// An off-policy learner adds its gradient updates per second; the breakdown still sums to 100 %.
TEST(OtterBenchCli, OffPolicySummaryAddsGradientUpdatesPerSecond) {
  const Result r = run("--summary --envs 64 --iterations 2 --warmup 0 --env-seconds 0.2 --set 'train.algo=\"td3\"' "
                       "--set td3.steps_per_iter=4 --set td3.batch_size=64 --set td3.learning_starts=256 "
                       "--set 'td3.actor_hidden=[16]' --set 'td3.critic_hidden=[16]'");
  ASSERT_EQ(r.status, 0) << r.err;
  const auto kv = parse(r.out);
  ASSERT_TRUE(kv.count("gradient_updates_per_second")) << r.out;
  EXPECT_GT(kv.at("gradient_updates_per_second"), 0);
  EXPECT_GT(kv.at("train_steps_per_second"), 0);
  double sum = 0;
  for (const char* k : {"env_step_percent", "policy_inference_percent", "gae_percent", "update_percent", "other_percent"})
    sum += kv.at(k);
  EXPECT_NEAR(sum, 100.0, 0.05);
  EXPECT_NE(r.err.find("td3, 64 envs x 4 steps"), std::string::npos) << r.err;
}
