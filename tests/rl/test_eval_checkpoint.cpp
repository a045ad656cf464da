// otter_eval with checkpoints: the checkpoint-backed evaluation policy against the
// trainer's own actor, deterministic and stochastic runs of the CLI, its errors, and an end-to-end
// run of every shipped policy (models/*.pt; skipped while there is none).
#include <gtest/gtest.h>
#include <unistd.h>

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <iterator>
#include <limits>
#include <sstream>
#include <string>
#include <vector>

#include <nlohmann/json.hpp>

#include "otter/docking_env.hpp"
#include "otter/eval.hpp"
#include "test_util.hpp"
#include "otter/rng.hpp"
#include "otter_rl/eval_policy.hpp"
#include "otter_rl/threads.hpp"
#include "otter_rl/trainer.hpp"

using namespace otter;
using namespace otter::rl;
namespace fs = std::filesystem;

namespace {

fs::path temp_dir(const std::string& name) { return otter::test_util::fresh_temp_dir("otter_evalck", name); }
using otter::test_util::slurp;

int count_lines(const std::string& s) {
  int n = 0;
  for (char c : s) n += c == '\n';
  return n;
}

using otter::test_util::Cmd;

// Runs otter_eval with `args`; stdout and stderr together.
Cmd otter_eval(const std::string& args) {
  return otter::test_util::run_shell(std::string(OTTER_BUILD_DIR) + "/otter_eval " + args);
}

bool have_cli() { return access((std::string(OTTER_BUILD_DIR) + "/otter_eval").c_str(), X_OK) == 0; }

// A briefly trained checkpoint of the docking task (case 3, measured current), made once.
const std::string& trained_checkpoint() {
  static std::string path = [] {
    configure_threads(1);
    const fs::path dir = temp_dir("ckpt");
    RunConfig cfg;
    cfg.train.seed = 5;
    cfg.train.threads = 1;
    cfg.ppo.steps_per_env = 8;
    cfg.train.total_steps = 10'000;
    DockingEnv env(cfg.task, 32, 5, 1);
    Trainer tr(cfg, env);
    tr.iterate();
    tr.iterate();
    const std::string p = (dir / "tiny.pt").string();
    tr.save_checkpoint(p);
    return p;
  }();
  static const struct Cleanup {
    ~Cleanup() {
      std::error_code ec;
      fs::remove_all(fs::path(path).parent_path(), ec);
    }
  } cleanup;
  return path;
}

}  // namespace

TEST(EvalCheckpoint, DeterministicPolicyIsTheTrainersActor) {
  configure_threads(1);
  const std::string& path = trained_checkpoint();
  auto cp = CheckpointPolicy::load(path, false);
  auto ref = DeterministicPolicy::load(path);
  EXPECT_EQ(cp->obs_dim(), 10);
  EXPECT_EQ(cp->config_toml(), ref.config_toml());
  EXPECT_EQ(cp->global_step(), 2 * 8 * 32);
  auto obs = torch::randn({20, 10}) * 0.7;
  std::vector<float> a(40), b(40);
  cp->act(obs.data_ptr<float>(), 20, a.data(), nullptr);
  ref.act(obs.data_ptr<float>(), 20, b.data());
  EXPECT_EQ(a, b);
}

TEST(EvalCheckpoint, StochasticActionsAreMeanPlusKeyedNoise) {
  configure_threads(1);
  const std::string& path = trained_checkpoint();
  auto det = CheckpointPolicy::load(path, false);
  auto sto = CheckpointPolicy::load(path, true);
  auto sto2 = CheckpointPolicy::load(path, true);
  const int n = 400;
  auto obs = (torch::randn({1, 10}) * 0.3).expand({n, 10}).contiguous();
  std::vector<std::uint64_t> keys(n);
  for (int k = 0; k < n; ++k) keys[k] = rng::Stream::make(3, k, 1, rng::kPolicy).key;
  std::vector<float> m(2 * n), s1(2 * n), s2(2 * n);
  det->act(obs.data_ptr<float>(), n, m.data(), keys.data());
  sto->act(obs.data_ptr<float>(), n, s1.data(), keys.data());
  sto2->act(obs.data_ptr<float>(), n, s2.data(), keys.data());
  EXPECT_EQ(s1, s2);  // same keys, same actions
  // The noise is exp(log_std) * N(0, 1) around the (here unclipped) mean: check mean and spread.
  const double sd = std::exp(-0.5);  // log_std barely moves in two iterations
  for (int j = 0; j < 2; ++j) {
    double sum = 0, sq = 0;
    for (int k = 0; k < n; ++k) {
      const double d = s1[2 * k + j] - m[2 * k + j];
      sum += d;
      sq += d * d;
    }
    const double mean = sum / n, sdev = std::sqrt(sq / n - mean * mean);
    EXPECT_NEAR(mean, 0.0, 4 * sd / std::sqrt(n));
    EXPECT_NEAR(sdev, sd, 0.15 * sd);
  }
  keys[0] ^= 1;
  sto->act(obs.data_ptr<float>(), 1, s2.data(), keys.data());
  EXPECT_NE(s2[0], s1[0]);
}

TEST(EvalCheckpoint, CliRunsACheckpointDeterministicallyAndReproducibly) {
  if (!have_cli()) GTEST_SKIP() << "otter_eval not built";
  const std::string& ck = trained_checkpoint();
  const fs::path d = temp_dir("cli");
  const std::string common = "--policy " + ck + " --suite thesis-7.2 --current-speed 0.3 --current-dir-deg 150 "
                             "--threads 1 --no-plots --seed 4 ";
  Cmd a = otter_eval(common + "--out " + (d / "a").string());
  ASSERT_EQ(a.status, 0) << a.output;
  Cmd b = otter_eval(common + "--deterministic --out " + (d / "b").string());
  ASSERT_EQ(b.status, 0) << b.output;
  const std::string ea = slurp(d / "a" / "episodes.csv");
  EXPECT_EQ(count_lines(ea), 10);
  EXPECT_EQ(ea, slurp(d / "b" / "episodes.csv"));
  EXPECT_EQ(slurp(d / "a" / "trajectories" / "ep_0004.csv"), slurp(d / "b" / "trajectories" / "ep_0004.csv"));
  const nlohmann::json js = nlohmann::json::parse(slurp(d / "a" / "summary.json"));
  EXPECT_EQ(js["policy_kind"], "checkpoint");
  EXPECT_EQ(js["policy_global_step"], 512) << js;
  EXPECT_EQ(js["deterministic"], true);
  EXPECT_EQ(js["seed"], 4);
  EXPECT_EQ(js["config_name"], "case3_dvl");
  bool group = false;
  for (const auto& g : js["groups"]) group |= g["name"] == "Vc0.30_b150";
  EXPECT_TRUE(group) << js["groups"];
  // Stochastic: reproducible for a seed, different from the mean actions.
  Cmd s1 = otter_eval(common + "--stochastic --out " + (d / "s1").string());
  Cmd s2 = otter_eval(common + "--stochastic --out " + (d / "s2").string());
  ASSERT_EQ(s1.status, 0) << s1.output;
  ASSERT_EQ(s2.status, 0) << s2.output;
  EXPECT_EQ(slurp(d / "s1" / "trajectories" / "ep_0000.csv"), slurp(d / "s2" / "trajectories" / "ep_0000.csv"));
  EXPECT_NE(slurp(d / "s1" / "trajectories" / "ep_0000.csv"), slurp(d / "a" / "trajectories" / "ep_0000.csv"));
  EXPECT_EQ(nlohmann::json::parse(slurp(d / "s1" / "summary.json"))["deterministic"], false);
  // A config override that changes the observation is caught.
  Cmd bad = otter_eval("--policy " + ck + " --suite thesis-7.1 --set obs.measured_current=false --no-plots --out " +
                       (d / "bad").string());
  EXPECT_EQ(bad.status, 1);
  EXPECT_NE(bad.output.find("expects 10 observations"), std::string::npos) << bad.output;
  fs::remove_all(d);
}

TEST(EvalCheckpoint, CliErrors) {
  if (!have_cli()) GTEST_SKIP() << "otter_eval not built";
  const fs::path d = temp_dir("clierr");
  std::ofstream(d / "bad.csv") << "x0,y0,psi0_deg,u0,current_speed,current_dir_deg\n9,0,180,1,0,0\n9,0,180,fast,0,0\n";
  Cmd r = otter_eval("--policy scripted --scenarios " + (d / "bad.csv").string() + " --out " + (d / "o").string());
  EXPECT_EQ(r.status, 1);
  EXPECT_NE(r.output.find("bad.csv:3:4: column 'u0': 'fast' is not a number"), std::string::npos) << r.output;
  r = otter_eval("--policy scripted --suite nope --out " + (d / "o").string());
  EXPECT_EQ(r.status, 1);
  EXPECT_NE(r.output.find("unknown suite 'nope'"), std::string::npos) << r.output;
  r = otter_eval("--policy " + (d / "missing.pt").string() + " --suite random --out " + (d / "o").string());
  EXPECT_EQ(r.status, 1);
  EXPECT_NE(r.output.find("missing.pt"), std::string::npos) << r.output;
  r = otter_eval("--policy scripted --suite thesis-7.1 --scenarios x.csv --out o");
  EXPECT_NE(r.status, 0);
  r = otter_eval("--policy scripted --suite thesis-7.1 --deterministic --stochastic --out o");
  EXPECT_NE(r.status, 0);
  fs::remove_all(d);
}

TEST(EvalCheckpoint, CliScriptedBaselineWithPlots) {
  if (!have_cli()) GTEST_SKIP() << "otter_eval not built";
  const fs::path d = temp_dir("scripted");
  Cmd r = otter_eval("--policy scripted --suite thesis-7.1 --config " + std::string(OTTER_SOURCE_DIR) +
                     "/configs/case1.toml --threads 1 --out " + d.string());
  ASSERT_EQ(r.status, 0) << r.output;
  EXPECT_NE(r.output.find("thesis-7.1: 5/5 docked"), std::string::npos) << r.output;
  const nlohmann::json js = nlohmann::json::parse(slurp(d / "summary.json"));
  EXPECT_EQ(js["success_rate"], 1.0);
  EXPECT_EQ(js["config_name"], "case1");
  EXPECT_EQ(count_lines(slurp(d / "episodes.csv")), 6);
  const bool plots = std::system("/usr/bin/python3 -s -c 'import matplotlib' >/dev/null 2>&1") == 0;
  if (plots) {
    EXPECT_TRUE(fs::exists(d / "plots" / "ned_thesis-7.1.png")) << r.output;
    EXPECT_TRUE(fs::exists(d / "plots" / "timeseries_thesis-7.1.png"));
  }
  // Missing python: still a success, with a warning.
  r = otter_eval("--policy scripted --suite thesis-7.1 --threads 1 --plot-script /nonexistent.py --out " + d.string());
  EXPECT_EQ(r.status, 0) << r.output;
  EXPECT_NE(r.output.find("warning"), std::string::npos) << r.output;
  EXPECT_FALSE(fs::exists(d / "plots" / "ned_thesis-7.1.png"));  // the old plots were cleared
  fs::remove_all(d);
}

TEST(EvalCheckpoint, ShippedPoliciesEndToEnd) {
  if (!have_cli()) GTEST_SKIP() << "otter_eval not built";
  std::vector<fs::path> models;
  // OTTER_MODELS_DIR overrides the source tree's models/ (to test other policies).
  const char* env_dir = std::getenv("OTTER_MODELS_DIR");
  const fs::path dir = env_dir ? fs::path(env_dir) : fs::path(OTTER_SOURCE_DIR) / "models";
  if (fs::is_directory(dir))
    for (const auto& e : fs::directory_iterator(dir))
      if (e.path().extension() == ".pt") models.push_back(e.path());
  if (models.empty()) GTEST_SKIP() << "no shipped policy in " << dir << " yet";
  std::sort(models.begin(), models.end());
  for (const fs::path& m : models) {
    SCOPED_TRACE(m.string());
    const fs::path d = temp_dir("shipped_" + m.stem().string());
    Cmd r = otter_eval("--policy " + m.string() + " --suite thesis-7.1 --threads 1 --out " + d.string());
    ASSERT_EQ(r.status, 0) << r.output;
    const nlohmann::json js = nlohmann::json::parse(slurp(d / "summary.json"));
    EXPECT_EQ(js["policy_kind"], "checkpoint");
    EXPECT_EQ(js["episodes"], 5);
    EXPECT_EQ(js["success_wilson95"].size(), 2u);
    const std::string ep = slurp(d / "episodes.csv");
    EXPECT_EQ(count_lines(ep), 6);
    for (int k = 0; k < 5; ++k) {
      const fs::path t = d / "trajectories" / eval::trajectory_filename(k);
      ASSERT_TRUE(fs::exists(t));
      EXPECT_GT(count_lines(slurp(t)), 2);
    }
    // A shipped policy docks at least one of the thesis's five case-1 starts.
    EXPECT_EQ(ep.find(",docked,") == std::string::npos, false) << ep;
    if (std::system("/usr/bin/python3 -s -c 'import matplotlib' >/dev/null 2>&1") == 0) {
      EXPECT_TRUE(fs::exists(d / "plots" / "ned_thesis-7.1.png")) << r.output;
    }
    fs::remove_all(d);
  }
}

// The shipped policies hold the results the README reports for them (deterministic, default seed,
// one thread), with at most one episode of slack per suite for another CPU's float rounding.
TEST(EvalCheckpoint, ShippedPoliciesHoldTheirReportedResults) {
  if (!have_cli()) GTEST_SKIP() << "otter_eval not built";
  struct Row {
    const char* model;
    const char* suite;
    int docked, episodes;
  };
  const Row rows[] = {
      {"case1", "thesis-7.1", 5, 5},         {"case1", "random", 1000, 1000},
      {"case2", "thesis-case2", 50, 50},     {"case2", "random", 1000, 1000},
      {"case3_dvl", "thesis-7.2", 46, 46},   {"case3_dvl", "current-grid", 270, 270},
      {"case3_dvl", "random", 999, 1000},    {"case3_unknown", "thesis-7.2", 46, 46},
      {"case3_unknown", "current-grid", 270, 270}, {"case3_unknown", "random", 1000, 1000},
  };
  const fs::path models = fs::path(OTTER_SOURCE_DIR) / "models";
  for (const Row& r : rows) {
    const fs::path m = models / (std::string(r.model) + ".pt");
    if (!fs::exists(m)) {
      ADD_FAILURE() << m << " is missing";
      continue;
    }
    const fs::path d = temp_dir(std::string("held_") + r.model + "_" + r.suite);
    Cmd c = otter_eval("--policy " + m.string() + " --suite " + r.suite + " --threads 1 --no-plots --no-trajectories --out " +
                       d.string());
    ASSERT_EQ(c.status, 0) << c.output;
    // The summary line, e.g. "random: 991/1000 docked (...)", at the start of a line of stdout.
    const std::string out = "\n" + c.output;
    const std::size_t at = out.find("\n" + std::string(r.suite) + ": ");
    ASSERT_NE(at, std::string::npos) << c.output;
    int docked = -1, episodes = -1;
    ASSERT_EQ(std::sscanf(out.c_str() + at + 1, "%*[^:]: %d/%d docked", &docked, &episodes), 2) << c.output;
    EXPECT_EQ(episodes, r.episodes) << r.model << " " << r.suite;
    EXPECT_GE(docked, r.docked - 1) << r.model << " " << r.suite << "\n" << c.output;
    fs::remove_all(d);
  }
}

// A checkpoint whose meta.* entries or weights no trainer could have written is refused with a
// CheckpointError naming the entry, before any network is built from it (found by fuzzing:
// fuzz/fuzz_checkpoint.cpp; LibTorch's own errors were c10::Error or std::out_of_range).
TEST(EvalCheckpoint, ImpossibleEntriesAreRefusedByName) {
  configure_threads(1);
  const TensorDict good = load_tensors(trained_checkpoint());
  EXPECT_NO_THROW(DeterministicPolicy::from_tensors(good, "good"));
  struct Case {
    const char* key;
    torch::Tensor value;
    const char* says;
  };
  const std::vector<Case> cases = {
      {"meta.obs_dim", torch::tensor({10, 10}, torch::kInt64), "meta.obs_dim must be one integer"},
      {"meta.obs_dim", int_tensor(-3), "meta.obs_dim = -3 is outside"},
      {"meta.act_dim", torch::tensor(2.0, torch::kFloat64), "meta.act_dim must be one integer"},
      {"meta.actor_hidden", torch::tensor({64, 0}, torch::kInt64), "meta.actor_hidden has a layer width 0"},
      {"meta.critic_hidden", torch::tensor({60000, 60000}, torch::kInt64), "more than 50000000"},
      {"meta.activation", bytes_to_tensor("sigmoid"), "meta.activation is \"sigmoid\""},
      {"meta.activation", int_tensor(1), "meta.activation must be a 1-d uint8 tensor"},
      {"meta.obs_clip", torch::tensor(0.0, torch::kFloat64), "meta.obs_clip must be > 0"},
      {"meta.norm_obs", int_tensor(7), "meta.norm_obs = 7 is outside [0, 1]"},
      {"progress.global_step", int_tensor(-1), "progress.global_step = -1"},
  };
  for (const Case& c : cases) {
    TensorDict d = good;
    d[c.key] = c.value;
    try {
      DeterministicPolicy::from_tensors(d, "bad.pt");
      ADD_FAILURE() << c.key << ": accepted";
    } catch (const CheckpointError& e) {
      EXPECT_NE(std::string(e.what()).find(c.says), std::string::npos) << e.what();
      EXPECT_NE(std::string(e.what()).find("bad.pt"), std::string::npos) << e.what();
    }
  }
  // Non-finite weights or normaliser statistics, and a negative variance.
  for (const std::string key : {"model.actor.0.weight", "obs_rms.mean"}) {
    TensorDict d = good;
    d[key] = d.at(key).clone();
    d[key].view(-1)[0] = std::numeric_limits<float>::quiet_NaN();
    EXPECT_THROW(
        {
          try {
            DeterministicPolicy::from_tensors(d, "bad.pt");
          } catch (const CheckpointError& e) {
            EXPECT_NE(std::string(e.what()).find(key + "' has non-finite values"), std::string::npos) << e.what();
            throw;
          }
        },
        CheckpointError);
  }
  TensorDict d = good;
  d["obs_rms.var"] = -d.at("obs_rms.var");
  EXPECT_THROW(DeterministicPolicy::from_tensors(d, "bad.pt"), CheckpointError);
}

// What LibTorch's unpickler throws on a corrupt archive that passes the checksum is a
// CheckpointError too (fuzz/regressions/fuzz_checkpoint holds the input that threw std::out_of_range).
TEST(EvalCheckpoint, ACorruptArchiveBehindAValidChecksumIsACheckpointError) {
  configure_threads(1);
  std::ifstream in(trained_checkpoint(), std::ios::binary);
  std::string bytes((std::istreambuf_iterator<char>(in)), std::istreambuf_iterator<char>());
  std::string payload = bytes.substr(0, bytes.size() - 24);
  int refused = 0;
  for (std::size_t at = 100; at < payload.size(); at += payload.size() / 50) {
    std::string p = payload;
    p[at] = static_cast<char>(p[at] ^ 0x5a);
    try {
      const TensorDict d = decode_tensors(seal_payload(p), "flipped.pt");
      (void)DeterministicPolicy::from_tensors(d, "flipped.pt");
    } catch (const CheckpointError&) {
      ++refused;
    }
  }
  EXPECT_GT(refused, 0);
  EXPECT_EQ(seal_payload(payload), bytes);  // seal_payload is encode_tensors' trailer
}
