// Data-parallel PPO over c10d Gloo (dist.hpp): 2 local ranks over loopback.
//
//  * Trainer level (two ranks as two threads of this process, each with its own Gloo process
//    group): 2 ranks x N envs x 1 worker follow 1 process x 2N envs x 2 workers on the real
//    DockingEnv to within float rounding; the distributed checkpoint resumes exactly on every
//    rank; a rank whose parameters differ stops the job at the checkpoint's hash check.
//  * otter_train level (two processes): a rank killed with SIGKILL makes the other stop within the
//    timeout with an error naming it; the last checkpoint loads and the restarted job resumes.
#include <gtest/gtest.h>

#include <netinet/in.h>
#include <signal.h>
#include <sys/socket.h>
#include <sys/wait.h>
#include <unistd.h>

#include <chrono>
#include <cmath>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <functional>
#include <future>
#include <thread>

#include "otter/config.hpp"
#include "otter/docking_env.hpp"
#include "otter_rl/checkpoint.hpp"
#include "otter_rl/dist.hpp"
#include "otter_rl/threads.hpp"
#include "otter_rl/trainer.hpp"
#include "process_util.hpp"
#include "test_util.hpp"

using namespace otter;
using namespace otter::rl;
namespace fs = std::filesystem;

namespace {

// A port the kernel just handed out (free, barring a race).
int free_port() {
  const int s = ::socket(AF_INET, SOCK_STREAM, 0);
  sockaddr_in a{};
  a.sin_family = AF_INET;
  a.sin_addr.s_addr = htonl(INADDR_LOOPBACK);
  a.sin_port = 0;
  ::bind(s, reinterpret_cast<sockaddr*>(&a), sizeof a);
  socklen_t len = sizeof a;
  ::getsockname(s, reinterpret_cast<sockaddr*>(&a), &len);
  ::close(s);
  return ntohs(a.sin_port);
}

DistConfig dist_cfg(int rank, int world, int port, double timeout_s = 30) {
  DistConfig c;
  c.master_addr = "127.0.0.1";
  c.master_port = port;
  c.world_size = world;
  c.rank = rank;
  c.timeout_s = timeout_s;
  return c;
}

// Run f(rank, comm) on `world` threads, each with its own process group; rethrows the first error.
void run_ranks(int world, const std::function<void(int, Comm&)>& f, double timeout_s = 30) {
  const int port = free_port();
  std::vector<std::future<void>> fs;
  for (int r = 0; r < world; ++r)
    fs.push_back(std::async(std::launch::async, [&, r] {
      auto comm = make_comm(dist_cfg(r, world, port, timeout_s));
      f(r, *comm);
    }));
  // Every rank's error (the first one to fail is the cause; the others see it leave).
  std::string errors;
  for (int r = 0; r < world; ++r) {
    try {
      fs[static_cast<std::size_t>(r)].get();
    } catch (const std::exception& e) {
      errors += "rank " + std::to_string(r) + ": " + e.what() + "\n";
    }
  }
  if (!errors.empty()) throw std::runtime_error(errors);
}

RunConfig small_cfg(int envs, int threads) {
  RunConfig cfg;
  cfg.train.seed = 11;
  cfg.train.envs = envs;
  cfg.train.threads = threads;
  cfg.ppo.steps_per_env = 32;
  cfg.ppo.minibatches = 4;
  cfg.ppo.epochs = 2;
  cfg.train.total_steps = 128 * 32 * 6;
  return cfg;
}

std::vector<double> numbers(const IterationMetrics& m) {
  const auto& u = m.update;
  return {double(m.global_step), double(m.episodes), m.mean_return, m.success_rate, m.mean_length, m.action_std,
          u.lr, u.approx_kl, u.clip_frac, u.pg_loss, u.v_loss, u.entropy, u.grad_norm, u.explained_variance};
}

torch::Tensor flat_params(Trainer& t) {
  std::vector<torch::Tensor> v;
  for (const auto& p : t.model()->parameters()) v.push_back(p.detach().reshape({-1}));
  return torch::cat(v);
}

// Equal, NaN included (a mean over no episodes is NaN).
bool same(const std::vector<double>& a, const std::vector<double>& b) {
  if (a.size() != b.size()) return false;
  for (std::size_t i = 0; i < a.size(); ++i)
    if (!(a[i] == b[i] || (std::isnan(a[i]) && std::isnan(b[i])))) return false;
  return true;
}

struct RunResult {
  std::vector<std::vector<double>> metrics;
  torch::Tensor params, obs_mean;
};

constexpr int kN = 64, kIters = 4;

// One process, 2 kN envs, 2 workers.
RunResult single_process() {
  configure_threads(2);
  RunConfig cfg = small_cfg(2 * kN, 2);
  DockingEnv env(cfg.task, 2 * kN, cfg.train.seed, 1);
  Trainer tr(cfg, env);
  RunResult out;
  for (int i = 0; i < kIters; ++i) out.metrics.push_back(numbers(tr.iterate()));
  out.params = flat_params(tr);
  out.obs_mean = tr.obs_normalizer().stats().mean().clone();
  configure_threads(1);
  return out;
}

}  // namespace

TEST(Dist, ConfigFromTorchrunVariables) {
  ::setenv("MASTER_ADDR", "10.1.2.3", 1);
  ::setenv("MASTER_PORT", "29123", 1);
  ::setenv("WORLD_SIZE", "4", 1);
  ::setenv("RANK", "3", 1);
  ::setenv("LOCAL_RANK", "1", 1);
  ::setenv("OTTER_DIST_TIMEOUT", "7.5", 1);
  const DistConfig c = dist_config_from_env();
  EXPECT_EQ(c.master_addr, "10.1.2.3");
  EXPECT_EQ(c.master_port, 29123);
  EXPECT_EQ(c.world_size, 4);
  EXPECT_EQ(c.rank, 3);
  EXPECT_EQ(c.local_rank, 1);
  EXPECT_DOUBLE_EQ(c.timeout_s, 7.5);
  ::setenv("RANK", "4", 1);
  EXPECT_THROW(validate(dist_config_from_env()), DistError);
  ::setenv("RANK", "x", 1);
  EXPECT_THROW(dist_config_from_env(), DistError);
  for (const char* v : {"MASTER_ADDR", "MASTER_PORT", "WORLD_SIZE", "RANK", "LOCAL_RANK", "OTTER_DIST_TIMEOUT"}) ::unsetenv(v);
  EXPECT_FALSE(dist_config_from_env().enabled());
}

// Rank r's envs are envs r*N .. (r+1)*N-1 of one big env: the same initial states, sensor noise
// and autoresets, bit for bit.
TEST(Dist, EnvIndexOffsetGivesTheBigEnvsStreams) {
  TaskConfig task;
  const int N = 48;
  DockingEnv big(task, 2 * N, 5, 1), part(task, N, 5, 1);
  part.set_env_index_offset(N);
  part.reset(5);
  std::vector<float> act(2 * 2 * N);
  for (std::size_t i = 0; i < act.size(); ++i) act[i] = i % 2 ? 1.0f : 0.6f + 0.4f * std::sin(0.37f * static_cast<float>(i));
  const int D = big.obs_dim();
  for (int step = 0; step < 400; ++step) {
    ASSERT_EQ(0, std::memcmp(big.obs() + N * D, part.obs(), sizeof(float) * N * D)) << "step " << step;
    ASSERT_EQ(0, std::memcmp(big.reward() + N, part.reward(), sizeof(float) * N)) << "step " << step;
    big.step(act.data(), act.size());
    part.step(act.data() + 2 * N, 2 * N);
  }
  std::int64_t ended = 0;
  for (int i = 0; i < N; ++i) {
    EXPECT_EQ(big.episode_index(N + i), part.episode_index(i));
    ended += part.episode_index(i);
  }
  EXPECT_GT(ended, 0) << "no episode ended: the autoreset went untested";
}

TEST(Dist, CollectivesOverLoopback) {
  if (!comm_available()) GTEST_SKIP() << "built without Gloo";
  run_ranks(2, [](int r, Comm& c) {
    auto t = torch::full({3}, double(r + 1), torch::kFloat64);
    c.allreduce_sum(t, "test");
    EXPECT_EQ(t[0].item<double>(), 3.0);
    EXPECT_EQ(broadcast_bytes(c, r == 0 ? "hello" : "", 0, "test"), "hello");
    const auto g = gather_bytes(c, std::string(static_cast<std::size_t>(r + 2), char('a' + r)), 0, "test");
    if (r == 0) {
      ASSERT_EQ(g.size(), 2u);
      EXPECT_EQ(g[0], "aa");
      EXPECT_EQ(g[1], "bbb");
    } else {
      EXPECT_TRUE(g.empty());
    }
    EXPECT_TRUE(any_rank(c, r == 1, "test"));
    EXPECT_FALSE(any_rank(c, false, "test"));
    EXPECT_EQ(allgather_int(c, 10 + r, "test"), (std::vector<std::int64_t>{10, 11}));
  });
}

// The correctness criterion at small sizes: rank r's envs are envs r*N..(r+1)*N-1 of the
// single-process env, and the job follows the single process to within float rounding.
TEST(Dist, TwoRanksFollowOneProcess) {
  if (!comm_available()) GTEST_SKIP() << "built without Gloo";
  const RunResult ref = single_process();
  configure_threads(1);
  std::vector<RunResult> ranks(2);
  run_ranks(2, [&](int r, Comm& c) {
    RunConfig cfg = small_cfg(kN, 1);
    DockingEnv env(cfg.task, kN, cfg.train.seed, 1);
    env.set_env_index_offset(static_cast<std::uint64_t>(r) * kN);
    Trainer tr(cfg, env, &c);
    EXPECT_EQ(tr.num_envs_total(), 2 * kN);
    for (int i = 0; i < kIters; ++i) ranks[r].metrics.push_back(numbers(tr.iterate()));
    ranks[r].params = flat_params(tr);
    ranks[r].obs_mean = tr.obs_normalizer().stats().mean().clone();
  });
  // Every rank holds the same parameters and reports the same job-wide metrics.
  EXPECT_TRUE(torch::equal(ranks[0].params, ranks[1].params));
  for (int i = 0; i < kIters; ++i) EXPECT_TRUE(same(ranks[0].metrics[i], ranks[1].metrics[i])) << "iteration " << i + 1;
  // And they follow the single process: episode counts exactly, the rest to float rounding.
  double worst_rel = 0;
  for (int i = 0; i < kIters; ++i) {
    const auto &a = ref.metrics[static_cast<std::size_t>(i)], &b = ranks[0].metrics[static_cast<std::size_t>(i)];
    EXPECT_EQ(a[0], b[0]) << "global_step, iteration " << i + 1;
    EXPECT_EQ(a[1], b[1]) << "episodes, iteration " << i + 1;
    for (std::size_t k = 2; k < a.size(); ++k) {
      if (std::isnan(a[k]) || std::isnan(b[k])) {
        EXPECT_TRUE(std::isnan(a[k]) && std::isnan(b[k])) << "metric " << k << ", iteration " << i + 1;
        continue;
      }
      const double rel = std::fabs(a[k] - b[k]) / std::max(1e-3, std::fabs(a[k]));
      worst_rel = std::max(worst_rel, rel);
      EXPECT_LT(rel, 1e-3) << "metric " << k << ", iteration " << i + 1 << ": " << a[k] << " vs " << b[k];
    }
  }
  const double dp = (ref.params - ranks[0].params).abs().max().item<double>();
  const double dm = (ref.obs_mean - ranks[0].obs_mean).abs().max().item<double>();
  std::printf("2 ranks vs 1 process after %d iterations: max |param diff| %.3g, max |obs mean diff| %.3g, "
              "worst relative metric diff %.3g\n",
              kIters, dp, dm, worst_rel);
  EXPECT_LT(dp, 1e-4);
  EXPECT_LT(dm, 1e-6);
}

// The distributed checkpoint: rank 0's dictionary carries every rank's env and returns; a new job
// loaded from it continues exactly as the uninterrupted one.
TEST(Dist, CheckpointResumesEveryRankExactly) {
  if (!comm_available()) GTEST_SKIP() << "built without Gloo";
  configure_threads(1);
  std::vector<std::vector<double>> straight(2), resumed(2);
  TensorDict ckpt;
  run_ranks(2, [&](int r, Comm& c) {
    RunConfig cfg = small_cfg(kN, 1);
    DockingEnv env(cfg.task, kN, cfg.train.seed, 1);
    env.set_env_index_offset(static_cast<std::uint64_t>(r) * kN);
    Trainer tr(cfg, env, &c);
    tr.iterate();
    TensorDict d = tr.state_dict();
    if (r == 0) {
      ckpt = decode_tensors(encode_tensors(d), "test");  // as written to a file
      EXPECT_EQ(tensor_int(ckpt.at("dist.world_size")), 2);
      EXPECT_TRUE(ckpt.count("dist.rank_1"));
    }
    straight[r] = numbers(tr.iterate());
  });
  run_ranks(2, [&](int r, Comm& c) {
    RunConfig cfg = small_cfg(kN, 1);
    DockingEnv env(cfg.task, kN, cfg.train.seed, 1);
    env.set_env_index_offset(static_cast<std::uint64_t>(r) * kN);
    Trainer tr(cfg, env, &c);
    EXPECT_TRUE(tr.load_state_dict(ckpt, "test"));
    resumed[r] = numbers(tr.iterate());
  });
  EXPECT_TRUE(same(straight[0], resumed[0]));
  EXPECT_TRUE(same(straight[1], resumed[1]));
  EXPECT_TRUE(same(straight[0], straight[1]));
  // A single process refuses the job's checkpoint, naming the world size.
  RunConfig cfg = small_cfg(kN, 1);
  DockingEnv env(cfg.task, kN, cfg.train.seed, 1);
  Trainer tr(cfg, env);
  try {
    tr.load_state_dict(ckpt, "job.pt");
    ADD_FAILURE() << "loaded";
  } catch (const CheckpointError& e) {
    EXPECT_NE(std::string(e.what()).find("WORLD_SIZE=2"), std::string::npos) << e.what();
  }
}

// --dist-sampling rank: each rank its own draws; the ranks still agree on every parameter and
// metric, and the run is another one than the exact job's.
TEST(Dist, RankSamplingKeepsTheRanksEqual) {
  if (!comm_available()) GTEST_SKIP() << "built without Gloo";
  configure_threads(1);
  std::vector<RunResult> ranks(2), exact(2);
  for (bool rs : {true, false})
    run_ranks(2, [&](int r, Comm& c) {
      RunConfig cfg = small_cfg(kN, 1);
      DockingEnv env(cfg.task, kN, cfg.train.seed, 1);
      env.set_env_index_offset(static_cast<std::uint64_t>(r) * kN);
      Trainer tr(cfg, env, &c, rs);
      auto& out = rs ? ranks[r] : exact[r];
      for (int i = 0; i < 2; ++i) out.metrics.push_back(numbers(tr.iterate()));
      out.params = flat_params(tr);
      if (rs) {
        const TensorDict d = tr.state_dict();
        if (r == 0) {
          EXPECT_EQ(tensor_int(d.at("dist.rank_sampling")), 1);
        }
      }
    });
  EXPECT_TRUE(torch::equal(ranks[0].params, ranks[1].params));
  for (int i = 0; i < 2; ++i) EXPECT_TRUE(same(ranks[0].metrics[i], ranks[1].metrics[i])) << "iteration " << i + 1;
  EXPECT_TRUE(torch::isfinite(ranks[0].params).all().item<bool>());
  EXPECT_FALSE(torch::equal(ranks[0].params, exact[0].params));
}

TEST(Dist, DivergedParametersStopTheJobAtTheCheckpoint) {
  if (!comm_available()) GTEST_SKIP() << "built without Gloo";
  configure_threads(1);
  std::vector<std::string> errors(2);
  run_ranks(2, [&](int r, Comm& c) {
    RunConfig cfg = small_cfg(kN, 1);
    DockingEnv env(cfg.task, kN, cfg.train.seed, 1);
    env.set_env_index_offset(static_cast<std::uint64_t>(r) * kN);
    Trainer tr(cfg, env, &c);
    if (r == 1) {
      torch::NoGradGuard ng;
      tr.model()->parameters()[0].add_(1e-6);
    }
    try {
      tr.state_dict();
    } catch (const DistError& e) {
      errors[r] = e.what();
    }
  });
  for (const auto& e : errors) EXPECT_NE(e.find("rank(s) 1 differ from rank 0"), std::string::npos) << e;
}

TEST(Dist, DifferentEnvCountsAreRefused) {
  if (!comm_available()) GTEST_SKIP() << "built without Gloo";
  configure_threads(1);
  std::vector<std::string> errors(2);
  run_ranks(2, [&](int r, Comm& c) {
    RunConfig cfg = small_cfg(kN + 16 * r, 1);
    DockingEnv env(cfg.task, kN + 16 * r, cfg.train.seed, 1);
    try {
      Trainer tr(cfg, env, &c);
    } catch (const DistError& e) {
      errors[r] = e.what();
    }
  });
  for (const auto& e : errors) EXPECT_NE(e.find("rank 1 has 80 envs, rank 0 has 64"), std::string::npos) << e;
}

// ---- otter_train as two processes ------------------------------------------------------------

namespace {

const std::string kExe = std::string(OTTER_BUILD_DIR) + "/otter_train";

pid_t spawn_rank(int rank, int port, const std::vector<std::string>& args, const fs::path& log) {
  return otter::test_util::spawn_process(kExe, args, log,
                                         {{"MASTER_ADDR", "127.0.0.1"},
                                          {"MASTER_PORT", std::to_string(port)},
                                          {"WORLD_SIZE", "2"},
                                          {"RANK", std::to_string(rank)},
                                          {"LOCAL_RANK", std::to_string(rank)},
                                          {"OMP_NUM_THREADS", "1"}});
}

using otter::test_util::csv_rows;
using otter::test_util::wait_exit;

}  // namespace

TEST(DistCli, KilledRankStopsTheOtherAndTheJobResumes) {
  if (!comm_available()) GTEST_SKIP() << "built without Gloo";
  ASSERT_TRUE(fs::exists(kExe)) << kExe;
  const fs::path dir = fs::temp_directory_path() / ("otter_dist_cli_" + std::to_string(::getpid()));
  fs::remove_all(dir);
  const fs::path log0 = dir.string() + ".r0.log", log1 = dir.string() + ".r1.log";
  // 2 x 32 envs x 64 steps = 4096 steps per iteration; a checkpoint every iteration.
  const std::vector<std::string> args{"--envs", "32", "--total-steps", "4096000", "--seed", "2", "--threads", "1",
                                      "--run-dir", dir.string(), "--set", "train.checkpoint_every=1",
                                      "--dist-timeout", "20"};
  int port = free_port();
  pid_t r0 = spawn_rank(0, port, args, log0), r1 = spawn_rank(1, port, args, log1);
  // Wait for a few checkpoints, then kill rank 1.
  const auto t0 = std::chrono::steady_clock::now();
  while (csv_rows(dir / "metrics.csv") < 3 && std::chrono::steady_clock::now() - t0 < std::chrono::seconds(120))
    std::this_thread::sleep_for(std::chrono::milliseconds(100));
  ASSERT_GE(csv_rows(dir / "metrics.csv"), 3) << otter::test_util::slurp(log0);
  ::kill(r1, SIGKILL);
  const auto tk = std::chrono::steady_clock::now();
  wait_exit(r1);
  const int code = wait_exit(r0);
  const double stop_s = std::chrono::duration<double>(std::chrono::steady_clock::now() - tk).count();
  const std::string out = otter::test_util::slurp(log0);
  EXPECT_EQ(code, 4) << out;
  EXPECT_LT(stop_s, 30.0) << out;  // the timeout (20 s) plus the fault report's few seconds
  EXPECT_NE(out.find("rank 1 is not responding"), std::string::npos) << out;
  std::printf("rank 0 stopped %.1f s after rank 1 was killed:\n%s\n", stop_s, out.substr(out.rfind("otter_train: distributed")).c_str());
  // The last checkpoint loads, and the restarted job resumes from it and finishes.
  const TensorDict d = load_tensors((dir / "checkpoints" / "latest.pt").string());
  const std::int64_t at = tensor_int(d.at("progress.iteration"));
  EXPECT_GE(at, 2);
  // otter_ckpt checks a job's checkpoint rank by rank (each part as that rank's --resume loads it)
  // and names the rank whose part is damaged.
  {
    const std::string ckpt = std::string(OTTER_BUILD_DIR) + "/otter_ckpt";
    auto run_ckpt = [&](const fs::path& f, int& status) {
      const fs::path log = dir.string() + ".ckpt.log";
      status = wait_exit(otter::test_util::spawn_process(ckpt, {f.string()}, log));
      const std::string out = otter::test_util::slurp(log);
      fs::remove(log);
      return out;
    };
    int status = -1;
    std::string out = run_ckpt(dir / "checkpoints" / "latest.pt", status);
    EXPECT_EQ(status, 0) << out;
    EXPECT_NE(out.find("ok iteration " + std::to_string(at)), std::string::npos) << out;
    EXPECT_NE(out.find("job of 2 ranks"), std::string::npos) << out;
    TensorDict damaged = d;
    damaged["dist.rank_1"] = bytes_to_tensor("not an encoded dictionary");
    const fs::path bad = dir.string() + ".damaged.pt";
    save_tensors(bad.string(), damaged);
    out = run_ckpt(bad, status);
    EXPECT_EQ(status, 1) << out;
    EXPECT_NE(out.find("UNLOADABLE"), std::string::npos) << out;
    EXPECT_NE(out.find("rank 1 of 2"), std::string::npos) << out;
    fs::remove(bad);
  }
  const std::vector<std::string> resume{"--resume", dir.string(), "--total-steps", std::to_string(4096 * (at + 2)),
                                        "--threads", "1", "--dist-timeout", "20"};
  port = free_port();
  r0 = spawn_rank(0, port, resume, log0);
  r1 = spawn_rank(1, port, resume, log1);
  EXPECT_EQ(wait_exit(r1), 0) << otter::test_util::slurp(log1);
  EXPECT_EQ(wait_exit(r0), 0) << otter::test_util::slurp(log0);
  EXPECT_NE(otter::test_util::slurp(log0).find("resumed"), std::string::npos);
  EXPECT_EQ(tensor_int(load_tensors((dir / "checkpoints" / "latest.pt").string()).at("progress.iteration")), at + 2);
  fs::remove_all(dir);
  fs::remove(log0);
  fs::remove(log1);
}
