// Checkpoints: bit-exact round trip, layout errors naming the tensor, corrupt/truncated files,
// and atomicity under SIGKILL at random moments of a write.
#include <gtest/gtest.h>

#include <signal.h>
#include <sys/wait.h>
#include <unistd.h>

#include <filesystem>
#include <fstream>
#include <random>

#include "otter/docking_env.hpp"
#include "otter_rl/checkpoint.hpp"
#include "otter_rl/eval_policy.hpp"
#include "otter_rl/threads.hpp"
#include "otter_rl/trainer.hpp"
#include "rl/toy_envs.hpp"

using namespace otter;
using namespace otter::rl;
namespace fs = std::filesystem;

namespace {

fs::path temp_dir(const std::string& name) {
  auto d = fs::temp_directory_path() / ("otter_rl_" + name + "_" + std::to_string(::getpid()));
  fs::remove_all(d);
  fs::create_directories(d);
  return d;
}

RunConfig small_config() {
  RunConfig cfg;
  cfg.train.seed = 11;
  cfg.ppo.steps_per_env = 16;
  cfg.train.total_steps = 100'000;
  return cfg;
}

std::string error_of(const std::function<void()>& f) {
  try {
    f();
  } catch (const CheckpointError& e) {
    return e.what();
  }
  return "<no CheckpointError>";
}

std::string read_all(const fs::path& p) {
  std::ifstream in(p, std::ios::binary);
  return std::string((std::istreambuf_iterator<char>(in)), std::istreambuf_iterator<char>());
}
void write_all(const fs::path& p, const std::string& s) { std::ofstream(p, std::ios::binary) << s; }

void expect_dicts_equal(const TensorDict& a, const TensorDict& b) {
  ASSERT_EQ(a.size(), b.size());
  for (const auto& [k, t] : a) {
    ASSERT_TRUE(b.count(k)) << k;
    EXPECT_EQ(t.scalar_type(), b.at(k).scalar_type()) << k;
    EXPECT_TRUE(torch::equal(t, b.at(k))) << "tensor " << k << " differs";
  }
}

}  // namespace

TEST(Checkpoint, RoundTripIsBitExact) {
  configure_threads(1);
  auto dir = temp_dir("roundtrip");
  toy::PointMass env_a(32);
  Trainer a(small_config(), env_a);
  a.iterate();
  a.iterate();
  const auto path = (dir / "latest.pt").string();
  a.save_checkpoint(path);
  const TensorDict saved = a.state_dict();
  expect_dicts_equal(load_tensors(path), saved);

  toy::PointMass env_b(32);
  Trainer b(small_config(), env_b);
  EXPECT_TRUE(b.load_checkpoint(path));  // exact: the toy env supports EnvSnapshot
  expect_dicts_equal(b.state_dict(), saved);
  EXPECT_EQ(b.iteration(), 2);
  EXPECT_EQ(b.global_step(), 2 * 16 * 32);
  fs::remove_all(dir);
}

TEST(Checkpoint, MissingExtraAndMismatchedTensorsAreNamed) {
  configure_threads(1);
  auto dir = temp_dir("layout");
  toy::PointMass env(8);
  Trainer tr(small_config(), env);
  TensorDict d = tr.state_dict();
  const auto path = (dir / "x.pt").string();

  TensorDict missing = d;
  missing.erase("model.actor.2.weight");
  missing.erase("optim.critic.0.bias.exp_avg_sq");
  save_tensors(path, missing);
  auto msg = error_of([&] { tr.load_checkpoint(path); });
  EXPECT_NE(msg.find("missing tensor(s): model.actor.2.weight, optim.critic.0.bias.exp_avg_sq"), std::string::npos) << msg;

  TensorDict extra = d;
  extra["model.actor.9.weight"] = torch::zeros({3});
  save_tensors(path, extra);
  msg = error_of([&] { tr.load_checkpoint(path); });
  EXPECT_NE(msg.find("extra tensor(s): model.actor.9.weight"), std::string::npos) << msg;

  RunConfig wide = small_config();
  wide.ppo.actor_hidden = {32, 64};
  toy::PointMass env2(8);
  Trainer other(wide, env2);
  other.save_checkpoint(path);
  msg = error_of([&] { tr.load_checkpoint(path); });
  EXPECT_NE(msg.find("tensor 'model.actor.0.bias' is Float[32], expected Float[64]"), std::string::npos) << msg;

  toy::PointMass env3(9);  // another number of envs
  Trainer bigger(small_config(), env3);
  bigger.save_checkpoint(path);
  msg = error_of([&] { tr.load_checkpoint(path); });
  EXPECT_NE(msg.find("was written for 9 envs, this run has 8"), std::string::npos) << msg;
  fs::remove_all(dir);
}

// train.init_from: a new run takes the networks and the normaliser statistics of a checkpoint
// (also one written for another number of envs) and nothing else: fresh optimiser, iteration 0.
TEST(Checkpoint, WarmStartTakesTheNetworksAndNormalisersOnly) {
  configure_threads(1);
  auto dir = temp_dir("warm");
  toy::PointMass env_a(32);
  Trainer a(small_config(), env_a);
  a.iterate();
  a.iterate();
  const auto path = (dir / "a.pt").string();
  a.save_checkpoint(path);
  const TensorDict da = a.state_dict();

  RunConfig cb = small_config();
  cb.train.seed = 12;
  toy::PointMass env_b(8);
  Trainer b(cb, env_b);
  const TensorDict before = b.state_dict();
  b.warm_start(path);
  const TensorDict db = b.state_dict();
  int params = 0;
  for (const auto& [k, t] : da) {
    if (k.rfind("model.", 0) != 0) continue;
    EXPECT_TRUE(torch::equal(t, db.at(k))) << k;
    EXPECT_FALSE(torch::equal(t, before.at(k))) << k << " (the runs start from other weights)";
    ++params;
  }
  EXPECT_GT(params, 4);
  // The observation statistics continue from a's, with b's first observations (8 envs) added.
  EXPECT_EQ(db.at("obs_rms.count").item<double>(), da.at("obs_rms.count").item<double>() + 8);
  EXPECT_TRUE(torch::equal(db.at("ret_rms.mean"), da.at("ret_rms.mean")));
  EXPECT_TRUE(torch::equal(db.at("ret_rms.var"), da.at("ret_rms.var")));
  EXPECT_TRUE(torch::equal(db.at("ret_rms.returns"), torch::zeros({8}, torch::kFloat64)));
  EXPECT_EQ(b.iteration(), 0);
  EXPECT_EQ(b.global_step(), 0);
  for (const auto& [k, t] : db) {
    if (k.rfind("optim.", 0) != 0) continue;
    EXPECT_TRUE(torch::equal(t, before.at(k))) << k << " (a fresh optimiser)";
  }
  b.iterate();
  EXPECT_EQ(b.iteration(), 1);

  // Another network, or another learner's checkpoint: refused, naming the key and the difference.
  RunConfig wide = small_config();
  wide.ppo.actor_hidden = {32, 64};
  toy::PointMass env_c(8);
  Trainer c(wide, env_c);
  std::string msg = error_of([&] { c.warm_start(path); });
  EXPECT_NE(msg.find("train.init_from"), std::string::npos) << msg;
  EXPECT_NE(msg.find("model.actor.0.bias"), std::string::npos) << msg;
  RunConfig relu = small_config();
  relu.ppo.activation = "relu";
  toy::PointMass env_d(8);
  Trainer d(relu, env_d);
  msg = error_of([&] { d.warm_start(path); });
  EXPECT_NE(msg.find("another activation"), std::string::npos) << msg;
  msg = error_of([&] { d.warm_start((dir / "missing.pt").string()); });
  EXPECT_NE(msg.find("missing.pt"), std::string::npos) << msg;
  fs::remove_all(dir);
}

// A docking checkpoint trained without obs.valid_flags / obs.shaft_speeds warm-starts a run that
// observes them: the new rows enter both first layers with zero weights (the networks compute what
// they did), their normaliser statistics start fresh; rows that would not be a prefix are refused.
TEST(Checkpoint, WarmStartAddsObservationBlocksAfterTheCheckpoints) {
  configure_threads(1);
  auto dir = temp_dir("widen");
  RunConfig ca;
  ca.train.seed = 3;
  ca.ppo.steps_per_env = 8;
  ca.train.total_steps = 100'000;
  DockingEnv env_a(ca.task, 16, 0, 1);
  Trainer a(ca, env_a);
  a.iterate();
  const auto path = (dir / "x2.pt").string();
  a.save_checkpoint(path);
  const TensorDict da = a.state_dict();
  ASSERT_EQ(da.at("model.actor.0.weight").size(1), 10);

  RunConfig cb = ca;
  cb.task.faults.enabled = true;
  cb.task.obs.valid_flags = true;
  cb.task.obs.shaft_speeds = true;
  cb.task.sim.propeller = PropellerModel::lag;
  DockingEnv env_b(cb.task, 16, 0, 1);
  Trainer b(cb, env_b);
  EXPECT_EQ(b.warm_start(path), 4);
  const TensorDict db = b.state_dict();
  for (const char* k : {"model.actor.0.weight", "model.critic.0.weight"}) {
    const auto& w = db.at(k);
    ASSERT_EQ(w.size(1), 14) << k;
    EXPECT_TRUE(torch::equal(w.narrow(1, 0, 10), da.at(k))) << k;
    EXPECT_TRUE(torch::equal(w.narrow(1, 10, 4), torch::zeros({w.size(0), 4}))) << k;
  }
  for (const auto& [k, t] : da)
    if (k.rfind("model.", 0) == 0 && k.find(".0.weight") == std::string::npos) {
      EXPECT_TRUE(torch::equal(t, db.at(k))) << k;
    }
  // The old rows' statistics continue from a's (with b's first observations added, as always).
  EXPECT_EQ(db.at("obs_rms.count").item<double>(), da.at("obs_rms.count").item<double>() + 16);
  // So the actions are a's on the first ten rows, whatever the new rows hold.
  {
    torch::NoGradGuard ng;
    auto o = torch::randn({5, 14});
    auto o10 = o.narrow(1, 0, 10).contiguous();
    EXPECT_TRUE(torch::allclose(b.model()->action_mean(o), a.model()->action_mean(o10), 1e-6, 1e-6));
  }
  b.iterate();

  // The flags without the current (x1 + flags) are not a prefix of x2 + flags: refused.
  RunConfig cc = cb;
  cc.task.obs.measured_current = false;
  cc.task.obs.shaft_speeds = false;
  DockingEnv env_c(cc.task, 16, 0, 1);
  Trainer c(cc, env_c);
  const auto x1 = (dir / "x1flags.pt").string();
  c.save_checkpoint(x1);
  RunConfig cd = ca;
  cd.task.obs.valid_flags = true;
  cd.task.faults.enabled = true;
  DockingEnv env_d(cd.task, 16, 0, 1);
  Trainer d(cd, env_d);
  const std::string msg = error_of([&] { d.warm_start(x1); });
  EXPECT_NE(msg.find("observes 10 rows (x1, valid_flags), this run 12 (x1, current, valid_flags)"), std::string::npos)
      << msg;
  fs::remove_all(dir);
}

TEST(Checkpoint, CorruptOrTruncatedFilesGiveClearErrors) {
  configure_threads(1);
  auto dir = temp_dir("corrupt");
  toy::PointMass env(8);
  Trainer tr(small_config(), env);
  const auto good = dir / "good.pt", bad = dir / "bad.pt";
  tr.save_checkpoint(good.string());
  const std::string bytes = read_all(good);

  for (std::size_t keep : {std::size_t{0}, std::size_t{10}, bytes.size() / 2, bytes.size() - 1}) {
    write_all(bad, bytes.substr(0, keep));
    auto msg = error_of([&] { load_tensors(bad.string()); });
    EXPECT_NE(msg.find("truncated"), std::string::npos) << keep << ": " << msg;
    EXPECT_NE(msg.find(bad.string()), std::string::npos) << msg;
  }
  std::string flipped = bytes;
  flipped[bytes.size() / 3] ^= 0x5a;
  write_all(bad, flipped);
  auto msg = error_of([&] { load_tensors(bad.string()); });
  EXPECT_NE(msg.find("corrupt: checksum mismatch"), std::string::npos) << msg;

  write_all(bad, std::string(5000, 'x'));
  msg = error_of([&] { load_tensors(bad.string()); });
  EXPECT_NE(msg.find("not an otter checkpoint"), std::string::npos) << msg;

  msg = error_of([&] { load_tensors((dir / "nope.pt").string()); });
  EXPECT_NE(msg.find("cannot open checkpoint"), std::string::npos) << msg;

  // A correct trailer around bytes that are not a LibTorch archive: refused before LibTorch parses
  // them (archive_check.hpp), with the file's name.
  const std::string payload(100, 'q');
  std::string wrapped = payload + "OTRLCKP1";
  std::uint64_t h = 1469598103934665603ull;  // FNV-1a-64, as in checkpoint.cpp
  for (char ch : payload) h = (h ^ static_cast<unsigned char>(ch)) * 1099511628211ull;
  for (std::uint64_t v : {static_cast<std::uint64_t>(payload.size()), h})
    for (int i = 0; i < 8; ++i) wrapped.push_back(static_cast<char>((v >> (8 * i)) & 0xff));
  msg = error_of([&] { decode_tensors(wrapped, "wrapped"); });
  EXPECT_NE(msg.find("'wrapped' is not a valid archive: no end-of-central-directory record"), std::string::npos)
      << msg;
  fs::remove_all(dir);
}

TEST(Checkpoint, SigkillDuringWritesAlwaysLeavesALoadableCheckpoint) {
  configure_threads(1);
  auto dir = temp_dir("sigkill");
  const auto path = (dir / "latest.pt").string();
  std::mt19937 rng(2024);
  int killed_while_writing = 0;
  std::int64_t last_seen = -1;
  for (int round = 0; round < 40; ++round) {
    int ready[2];
    ASSERT_EQ(::pipe(ready), 0);
    pid_t pid = ::fork();
    ASSERT_GE(pid, 0);
    if (pid == 0) {
      ::close(ready[0]);
      // Child: rewrite the checkpoint forever; every version is self-consistent (all == i).
      for (std::int64_t i = round * 1000000;; ++i) {
        TensorDict d;
        d["progress.iteration"] = int_tensor(i);
        d["payload"] = torch::full({256 * 1024}, static_cast<float>(i % 1000003));
        save_tensors(path, d);
        if (i == round * 1000000) {
          char c = 1;
          if (::write(ready[1], &c, 1) != 1) ::_exit(3);
        }
      }
    }
    ::close(ready[1]);
    char c;
    ASSERT_EQ(::read(ready[0], &c, 1), 1);  // at least one complete write of this round
    ::close(ready[0]);
    if (round % 2 == 0) {
      ::usleep(std::uniform_int_distribution<int>(0, 20000)(rng));
    } else {
      // Odd rounds kill the moment this child's temporary file appears (a write in progress), so
      // that the kills hit writes however the build's speed spreads a write's phases (under ASan
      // most of the time goes into serialising, before the file exists).
      const fs::path tmp = dir / (".latest.pt.tmp." + std::to_string(pid));
      for (int k = 0; k < 200000 && !fs::exists(tmp); ++k) ::usleep(10);
    }
    ::kill(pid, SIGKILL);
    int status = 0;
    ::waitpid(pid, &status, 0);
    ASSERT_TRUE(WIFSIGNALED(status));
    // Whatever moment the kill hit, latest.pt is a complete checkpoint of one version.
    TensorDict d = load_tensors(path);
    const std::int64_t it = tensor_int(d.at("progress.iteration"));
    EXPECT_GE(it, round * 1000000);
    EXPECT_GT(it, last_seen);
    last_seen = it;
    EXPECT_TRUE(torch::all(d.at("payload") == static_cast<float>(it % 1000003)).item<bool>());
  }
  for (const auto& e : fs::directory_iterator(dir))  // one per child killed inside a write
    if (e.path().filename().string().find(".tmp.") != std::string::npos) ++killed_while_writing;
  std::printf("left-over temp files (writes interrupted by SIGKILL): %d of 40 kills\n", killed_while_writing);
  EXPECT_GT(killed_while_writing, 0);  // the kills really did hit writes in progress
  fs::remove_all(dir);
}

TEST(Checkpoint, DeterministicPolicyMatchesTheTrainedActor) {
  configure_threads(1);
  auto dir = temp_dir("policy");
  toy::PointMass env(16);
  Trainer tr(small_config(), env);
  tr.iterate();
  const auto path = (dir / "p.pt").string();
  tr.save_checkpoint(path);
  auto pol = DeterministicPolicy::load(path);
  ASSERT_EQ(pol.obs_dim(), 2);
  ASSERT_EQ(pol.act_dim(), 1);
  auto obs = torch::randn({16, 2}) * 3;
  std::vector<float> act(16);
  pol.act(obs.data_ptr<float>(), 16, act.data());
  torch::NoGradGuard ng;
  // The policy runs the actor on LibTorch's modules, bit for bit; training ran it on the fused
  // kernels (ppo.kernel), which agree to float rounding.
  ASSERT_TRUE(tr.model()->actor_fused());
  auto x = tr.obs_normalizer().normalize(obs);
  auto ref = tr.model()->actor->forward(x).clamp(-1, 1).contiguous();
  auto trained = tr.model()->action_mean(x).clamp(-1, 1).contiguous();
  for (int i = 0; i < 16; ++i) {
    EXPECT_EQ(act[i], ref.data_ptr<float>()[i]);
    EXPECT_NEAR(act[i], trained.data_ptr<float>()[i], 1e-6);
  }
  EXPECT_EQ(pol.config_toml(), to_toml(tr.config()));
  fs::remove_all(dir);
}
