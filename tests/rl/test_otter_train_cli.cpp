// otter_train end to end on the real DockingEnv (tiny runs): run-dir layout, resume, SIGTERM,
// bad arguments.
#include <gtest/gtest.h>

#include <signal.h>
#include <sys/wait.h>
#include <unistd.h>

#include <chrono>
#include <cmath>
#include <filesystem>
#include <fstream>
#include <sstream>
#include <thread>

#include "otter/config.hpp"
#include "otter_rl/checkpoint.hpp"
#include "otter_rl/eval_policy.hpp"
#include "otter_rl/trainer.hpp"
#include "process_util.hpp"
#include "test_util.hpp"

using namespace otter;
using namespace otter::rl;
namespace fs = std::filesystem;

namespace {

const std::string kExe = std::string(OTTER_BUILD_DIR) + "/otter_train";

fs::path fresh_dir(const std::string& name) {
  auto d = fs::temp_directory_path() / ("otter_train_cli_" + name + "_" + std::to_string(::getpid()));
  fs::remove_all(d);
  return d;
}

// Start otter_train with args; stdout and stderr to `log`. Returns the pid.
pid_t spawn(const std::vector<std::string>& args, const fs::path& log) { return test_util::spawn_process(kExe, args, log); }

using test_util::csv_rows;
using test_util::wait_exit;

int run(const std::vector<std::string>& args, const fs::path& log) { return wait_exit(spawn(args, log)); }

using otter::test_util::slurp;


}  // namespace

TEST(OtterTrainCli, RunDirLayoutAndResume) {
  ASSERT_TRUE(fs::exists(kExe)) << kExe;
  const fs::path dir = fresh_dir("layout"), log = dir.string() + ".log";
  // 64 envs x 64 steps = 4096 steps per iteration.
  ASSERT_EQ(run({"--envs", "64", "--total-steps", "12288", "--seed", "4", "--threads", "1", "--run-dir", dir.string(),
                 "--set", "train.checkpoint_every=2"},
                log),
            0)
      << slurp(log);
  EXPECT_EQ(csv_rows(dir / "metrics.csv"), 3);
  EXPECT_NE(slurp(log).find("it     3 |"), std::string::npos) << slurp(log);
  const RunConfig cfg = load_run_config((dir / "config.toml").string());
  EXPECT_EQ(cfg.train.envs, 64);
  EXPECT_EQ(cfg.train.seed, 4u);
  EXPECT_EQ(cfg.train.checkpoint_every, 2);
  EXPECT_EQ(checkpoint_config_toml((dir / "checkpoints" / "latest.pt").string()), to_toml(cfg));
  EXPECT_EQ(tensor_int(load_tensors((dir / "checkpoints" / "latest.pt").string()).at("progress.iteration")), 3);

  // Resume for two more iterations: the metrics continue at iteration 4.
  ASSERT_EQ(run({"--resume", dir.string(), "--total-steps", "20480"}, log), 0) << slurp(log);
  EXPECT_NE(slurp(log).find("resumed"), std::string::npos);
  EXPECT_EQ(csv_rows(dir / "metrics.csv"), 5);
  EXPECT_EQ(tensor_int(load_tensors((dir / "checkpoints" / "latest.pt").string()).at("progress.iteration")), 5);

  // Refuses to overwrite a run, and resume refuses to change the run's config.
  EXPECT_EQ(run({"--envs", "64", "--run-dir", dir.string()}, log), 1);
  EXPECT_NE(slurp(log).find("already holds a run"), std::string::npos) << slurp(log);
  EXPECT_EQ(run({"--resume", dir.string(), "--set", "ppo.lr=1"}, log), 1);
  fs::remove_all(dir);
  fs::remove(log);
}

// What a SIGKILL can leave behind (scripts/kill_test.sh kills real runs): a partial last row in
// metrics.csv (here a prefix that still parses, "2,40" of the next row, plus a garbled row) and
// the temporary file of an interrupted atomic write. Resume keeps whole rows only, removes the
// temporary file (its writer is dead) and leaves a live writer's alone.
TEST(OtterTrainCli, ResumeCleansWhatAKilledRunLeft) {
  ASSERT_TRUE(fs::exists(kExe)) << kExe;
  const fs::path dir = fresh_dir("killed"), log = dir.string() + ".log";
  ASSERT_EQ(run({"--envs", "64", "--total-steps", "8192", "--seed", "2", "--threads", "1", "--run-dir", dir.string()}, log), 0)
      << slurp(log);
  const std::string whole = slurp(dir / "metrics.csv");
  ASSERT_EQ(csv_rows(dir / "metrics.csv"), 2);
  {
    std::ofstream csv(dir / "metrics.csv", std::ios::app);
    csv << "2,x\n" << "2,40";  // a garbled row, then a partial one without its newline
  }
  // A dead writer's temp file (pid 0x3ffffffe is above any pid_max) and a live one's (ours).
  const fs::path stale = dir / "checkpoints" / ".latest.pt.tmp.1073741822";
  const fs::path live = dir / "checkpoints" / (".latest.pt.tmp." + std::to_string(::getpid()));
  std::ofstream(stale) << "partial";
  std::ofstream(live) << "being written";
  ASSERT_EQ(run({"--resume", dir.string(), "--total-steps", "12288"}, log), 0) << slurp(log);
  EXPECT_FALSE(fs::exists(stale));
  EXPECT_TRUE(fs::exists(live));
  EXPECT_NE(slurp(log).find("removed " + stale.string()), std::string::npos) << slurp(log);
  const std::string after = slurp(dir / "metrics.csv");
  EXPECT_EQ(csv_rows(dir / "metrics.csv"), 3) << after;
  EXPECT_EQ(after.substr(0, whole.size()), whole);  // the whole rows kept as they were
  EXPECT_EQ(after.find("2,x"), std::string::npos) << after;
  EXPECT_EQ(after.back(), '\n');
  fs::remove_all(dir);
  fs::remove(log);
}

// A time budget alone lifts the step limit, says so at the start, anneals the learning rate over
// the minutes, and stops on the minutes; each iteration line shows progress and the time left.
TEST(OtterTrainCli, TimeBudgetSpansTheScheduleAndSaysWhichLimitEndsTheRun) {
  const fs::path dir = fresh_dir("minutes"), log = dir.string() + ".log";
  ASSERT_EQ(run({"--envs", "64", "--minutes", "0.05", "--seed", "2", "--threads", "1", "--run-dir", dir.string()}, log), 0)
      << slurp(log);
  const std::string out = slurp(log);
  EXPECT_NE(out.find("stops after 0.05 min of training (time budget"), std::string::npos) << out;
  EXPECT_NE(out.find("reached train.minutes"), std::string::npos) << out;
  EXPECT_NE(out.find("% left "), std::string::npos) << out;
  const RunConfig cfg = load_run_config((dir / "config.toml").string());
  EXPECT_EQ(cfg.train.total_steps, 0);  // no hidden step limit
  EXPECT_EQ(cfg.train.minutes, 0.05);
  // The learning rate falls with the time used: the last iteration's is below the first one's, and
  // what is left of it matches the time left (lr = lr0 * (1 - wall_s / 3 s) at the iteration start).
  std::ifstream in(dir / "metrics.csv");
  std::string header, line, first, last;
  int rows = 0;
  std::getline(in, header);
  while (std::getline(in, line)) {
    if (rows++ == 0) first = line;
    last = line;
  }
  auto field = [&](const std::string& row, const std::string& name) {
    std::stringstream hs(header), rs(row);
    std::string h, v;
    while (std::getline(hs, h, ',') && std::getline(rs, v, ','))
      if (h == name) return std::stod(v);
    return std::nan("");
  };
  ASSERT_GE(rows, 2) << "needs at least two iterations in 3 s";
  EXPECT_LT(field(last, "lr"), field(first, "lr"));
  EXPECT_GE(field(last, "wall_s"), 3.0);
  fs::remove_all(dir);
  fs::remove(log);
}

TEST(OtterTrainCli, StepBudgetWithMinutesNamesBothLimits) {
  const fs::path dir = fresh_dir("both"), log = dir.string() + ".log";
  ASSERT_EQ(run({"--envs", "64", "--total-steps", "4096", "--minutes", "5", "--threads", "1", "--run-dir", dir.string()}, log), 0)
      << slurp(log);
  const std::string out = slurp(log);
  EXPECT_NE(out.find("stops at 4.1k env steps or 5 min of training, whichever comes first"), std::string::npos) << out;
  EXPECT_NE(out.find("reached train.total_steps"), std::string::npos) << out;
  fs::remove_all(dir);
  fs::remove(log);
}

TEST(OtterTrainCli, SigtermFinishesTheIterationAndCheckpoints) {
  const fs::path dir = fresh_dir("sigterm"), log = dir.string() + ".log";
  pid_t pid = spawn({"--envs", "256", "--total-steps", "1000000000", "--threads", "1", "--run-dir", dir.string()}, log);
  const auto deadline = std::chrono::steady_clock::now() + std::chrono::seconds(60);
  while (csv_rows(dir / "metrics.csv") < 2 && std::chrono::steady_clock::now() < deadline)
    std::this_thread::sleep_for(std::chrono::milliseconds(50));
  ASSERT_GE(csv_rows(dir / "metrics.csv"), 2) << slurp(log);
  ::kill(pid, SIGTERM);
  EXPECT_EQ(wait_exit(pid), 0) << slurp(log);
  const std::string out = slurp(log);
  EXPECT_NE(out.find("interrupted by SIGTERM"), std::string::npos) << out;
  EXPECT_NE(out.find("--resume " + dir.string()), std::string::npos) << out;
  const auto d = load_tensors((dir / "checkpoints" / "latest.pt").string());
  EXPECT_EQ(tensor_int(d.at("progress.iteration")), csv_rows(dir / "metrics.csv"));
  fs::remove_all(dir);
  fs::remove(log);
}

TEST(OtterTrainCli, BadArgumentsGiveExitCode1AndAMessage) {
  const fs::path dir = fresh_dir("bad"), log = dir.string() + ".log";
  EXPECT_EQ(run({"--set", "ppo.no_such_key=1", "--run-dir", dir.string()}, log), 1);
  EXPECT_NE(slurp(log).find("ppo.no_such_key"), std::string::npos) << slurp(log);
  EXPECT_EQ(run({"--resume", dir.string()}, log), 1);
  EXPECT_NE(slurp(log).find("cannot open checkpoint"), std::string::npos) << slurp(log);
  fs::remove_all(dir);
  fs::remove(log);
}
