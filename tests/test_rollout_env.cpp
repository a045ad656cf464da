// otter_rollout env: exact output, byte-identical for any thread count; env k's rows independent
// of the number of envs; bad options fail.
#include <gtest/gtest.h>

#include <cstdlib>
#include <fstream>
#include <sstream>
#include <string>
#include <vector>

namespace {

const std::string kTool = std::string(OTTER_BUILD_DIR) + "/otter_rollout";

std::string tmp(const std::string& name) { return ::testing::TempDir() + "rollout_env_" + name; }

int run(const std::string& args) { return std::system((kTool + " " + args + " > /dev/null 2>&1").c_str()); }

std::string slurp(const std::string& path) {
  std::ifstream in(path, std::ios::binary);
  std::stringstream ss;
  ss << in.rdbuf();
  return ss.str();
}

std::vector<std::string> lines(const std::string& text) {
  std::vector<std::string> out;
  std::stringstream ss(text);
  for (std::string l; std::getline(ss, l);) out.push_back(l);
  return out;
}

}  // namespace

TEST(RolloutEnv, ByteIdenticalForAnyThreadCount) {
  const std::string common = "env --config " + std::string(OTTER_SOURCE_DIR) +
                             "/configs/case3_dvl.toml --envs 40 --steps 120 --policy random";
  const std::string base = common + " --seed 3";
  ASSERT_EQ(run(base + " --threads 1 --out " + tmp("k1.csv")), 0);
  ASSERT_EQ(run(base + " --threads 2 --out " + tmp("k2.csv")), 0);
  ASSERT_EQ(run(base + " --threads 7 --out " + tmp("k7.csv")), 0);
  const std::string a = slurp(tmp("k1.csv"));
  EXPECT_EQ(a, slurp(tmp("k2.csv")));
  EXPECT_EQ(a, slurp(tmp("k7.csv")));
  const auto ls = lines(a);
  ASSERT_EQ(ls.size(), 1u + 40u * 121u);
  EXPECT_EQ(ls[0], "step,env,obs_0,obs_1,obs_2,obs_3,obs_4,obs_5,obs_6,obs_7,obs_8,obs_9,reward,terminated,truncated");
  // Another seed gives another run.
  ASSERT_EQ(run(common + " --threads 2 --seed 4 --out " + tmp("s4.csv")), 0);
  EXPECT_NE(a, slurp(tmp("s4.csv")));
}

TEST(RolloutEnv, EnvRowsIndependentOfBatchSize) {
  ASSERT_EQ(run("env --envs 3 --steps 80 --seed 9 --threads 2 --policy random --out " + tmp("n3.csv")), 0);
  ASSERT_EQ(run("env --envs 50 --steps 80 --seed 9 --threads 2 --policy random --out " + tmp("n50.csv")), 0);
  const auto small = lines(slurp(tmp("n3.csv")));
  const auto big = lines(slurp(tmp("n50.csv")));
  std::vector<std::string> filtered;
  for (const auto& l : big) {
    const auto c1 = l.find(','), c2 = l.find(',', c1 + 1);
    const std::string env = l.substr(c1 + 1, c2 - c1 - 1);
    if (env == "env" || env == "0" || env == "1" || env == "2") filtered.push_back(l);
  }
  EXPECT_EQ(small, filtered);
}

TEST(RolloutEnv, ZeroPolicyAndBadInput) {
  ASSERT_EQ(run("env --envs 2 --steps 5 --policy zero --out " + tmp("zero.csv")), 0);
  EXPECT_EQ(lines(slurp(tmp("zero.csv"))).size(), 1u + 2u * 6u);
  EXPECT_NE(run("env --envs 2 --steps 5 --policy wild --out " + tmp("bad.csv")), 0);
  EXPECT_NE(run("env --envs 0 --steps 5 --out " + tmp("bad.csv")), 0);
  EXPECT_NE(run("env --config /nonexistent.toml --envs 2 --steps 5 --out " + tmp("bad.csv")), 0);
}
