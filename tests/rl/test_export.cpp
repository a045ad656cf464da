// The exported policy (otter_rl::export_policy -> embedded/otter_policy) against LibTorch and the
// env: actions equal DeterministicPolicy's to 1e-5 on every shipped model and on tiny checkpoints
// (tanh and relu, other sizes, x1 and x2, without normalisation) over thousands of observations,
// also far outside the normaliser's clip; the build-time binary and header are the same policy;
// in closed loop with the env (sensors off), observe() gives the env's observations and control()
// the env's propeller commands; export errors name the file.
#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <functional>
#include <string>
#include <vector>

#include "otter/docking_env.hpp"
#include "otter/rng.hpp"
#include "otter_policy.h"
#include "otter_rl/checkpoint.hpp"
#include "otter_rl/eval_policy.hpp"
#include "otter_rl/export_policy.hpp"
#include "otter_rl/threads.hpp"
#include "otter_rl/trainer.hpp"
#include "test_util.hpp"

#ifdef OTTER_GENERATED_POLICY_DIR
#include "case3_dvl.h"  // models/case3_dvl.pt exported at build time (CMakeLists.txt)
#endif

using namespace otter;
using namespace otter::rl;
namespace fs = std::filesystem;

namespace {

constexpr double kTolerance = 1e-5;

fs::path temp_dir(const std::string& name) { return otter::test_util::fresh_temp_dir("otter_export", name); }

std::vector<fs::path> shipped_models() {
  std::vector<fs::path> m;
  const fs::path dir = fs::path(OTTER_SOURCE_DIR) / "models";
  if (fs::is_directory(dir))
    for (const auto& e : fs::directory_iterator(dir))
      if (e.path().extension() == ".pt") m.push_back(e.path());
  std::sort(m.begin(), m.end());
  return m;
}

// A checkpoint of two tiny training iterations of `cfg` (made once per name).
std::string tiny_checkpoint(const std::string& name, const std::function<void(RunConfig&)>& edit) {
  configure_threads(1);
  static const fs::path dir = temp_dir("ckpts");
  static const struct Cleanup {
    ~Cleanup() {
      std::error_code ec;
      fs::remove_all(dir, ec);
    }
  } cleanup;
  const fs::path p = dir / (name + ".pt");
  if (fs::exists(p)) return p.string();
  RunConfig cfg;
  cfg.train.seed = 3;
  cfg.train.threads = 1;
  cfg.ppo.steps_per_env = 8;
  cfg.train.total_steps = 10'000;
  edit(cfg);
  DockingEnv env(cfg.task, 32, 3, 1);
  Trainer tr(cfg, env);
  tr.iterate();
  tr.iterate();
  tr.save_checkpoint(p.string());
  return p.string();
}

// Every checkpoint the tests export: the shipped models and tiny runs that cover the other
// network shapes and settings.
std::vector<std::string> checkpoints() {
  std::vector<std::string> c;
  for (const auto& m : shipped_models()) c.push_back(m.string());
  c.push_back(tiny_checkpoint("tanh_x2", [](RunConfig&) {}));
  c.push_back(tiny_checkpoint("relu_x1_3layers", [](RunConfig& r) {
    r.task = load_task_config(std::string(OTTER_SOURCE_DIR) + "/configs/case2.toml");
    r.ppo.activation = "relu";
    r.ppo.actor_hidden = {32, 16, 8};
  }));
  c.push_back(tiny_checkpoint("no_norm_wide", [](RunConfig& r) {
    r.ppo.norm_obs = false;
    r.ppo.actor_hidden = {200, 100};
    r.task.sim.h = 0.02;
  }));
  return c;
}

otter_policy::Policy load_exported(const otter_policy::PolicyData& d) {
  const std::vector<unsigned char> bytes = otter_policy::encode_binary(d);
  otter_policy::Policy p;
  otter_policy::Error err;
  EXPECT_EQ(p.load_bytes(bytes.data(), bytes.size(), &err, "exported"), otter_policy::Status::ok) << err.message;
  return p;
}

// Observations the env produces under the policy's own actions (sensors on, as in training).
std::vector<float> env_observations(DeterministicPolicy& ref, int steps) {
  const RunConfig cfg = parse_run_config(ref.config_toml(), "stored");
  DockingEnv env(cfg.task, 16, 11, 1);
  std::vector<float> obs, act(32);
  for (int t = 0; t < steps; ++t) {
    obs.insert(obs.end(), env.obs(), env.obs() + 16 * env.obs_dim());
    ref.act(env.obs(), 16, act.data());
    for (int i = 0; i < 32; i += 5) act[i] = rng::random_action(4, i, t, 0);  // some off-policy actions
    env.step(act.data(), act.size());
  }
  return obs;
}

}  // namespace

TEST(Export, ActionsEqualLibTorchsActorOnEveryCheckpoint) {
  configure_threads(1);
  for (const std::string& ck : checkpoints()) {
    SCOPED_TRACE(ck);
    DeterministicPolicy ref = DeterministicPolicy::load(ck);
    const otter_policy::PolicyData d = export_policy(ref, ck);
    const otter_policy::Policy p = load_exported(d);
    ASSERT_TRUE(p.loaded());
    EXPECT_EQ(p.obs_dim(), ref.obs_dim());
    EXPECT_EQ(p.num_hidden(), static_cast<int>(ref.spec().actor_hidden.size()));
    EXPECT_EQ(p.global_step(), ref.global_step());
    EXPECT_STREQ(p.source(), ck.c_str());
    // 8000 probes (a quarter at 30 standard deviations: clipped), 3200 observations the env gives,
    // and 1000 raw values up to 1e4 in every entry.
    const auto probes = probe_observations(ref, 8000, 5);
    const double probe_diff = max_action_difference(ref, p, probes.data(), 8000);
    const auto seen = env_observations(ref, 200);
    const int n_seen = static_cast<int>(seen.size()) / ref.obs_dim();
    const double env_diff = max_action_difference(ref, p, seen.data(), n_seen);
    std::vector<float> wild(1000 * static_cast<std::size_t>(ref.obs_dim()));
    const rng::Stream s = rng::Stream::make(8, 0, 0, rng::kUser);
    for (std::size_t k = 0; k < wild.size(); ++k) wild[k] = static_cast<float>(s.uniform(k, -1e4, 1e4));
    const double wild_diff = max_action_difference(ref, p, wild.data(), 1000);
    EXPECT_LE(probe_diff, kTolerance);
    EXPECT_LE(env_diff, kTolerance);
    EXPECT_LE(wild_diff, kTolerance);
    std::printf("  %s: max |a - a_libtorch| %.2g (probes), %.2g (%d env observations), %.2g (wild)\n", ck.c_str(),
                probe_diff, env_diff, n_seen, wild_diff);
    // The probes reach the clip: some normalised entries are at +-obs_clip.
    if (ref.obs_normalizer().enabled()) {
      const auto o = torch::from_blob(const_cast<float*>(probes.data()), {8000, ref.obs_dim()}, torch::kFloat32);
      const double clip = ref.obs_normalizer().clip();
      EXPECT_GT(ref.obs_normalizer().normalize(o).abs().ge(clip).sum().item<std::int64_t>(), 1000);
    }
  }
}

TEST(Export, BuildTimeBinaryAndHeaderAreTheShippedPolicy) {
#ifndef OTTER_GENERATED_POLICY_DIR
  GTEST_SKIP() << "no build-time export (needs models/case3_dvl.pt)";
#else
  configure_threads(1);
  otter_policy::Policy bin, hdr;
  otter_policy::Error err;
  const std::string path = std::string(OTTER_GENERATED_POLICY_DIR) + "/case3_dvl.bin";
  ASSERT_EQ(bin.load_file(path.c_str(), &err), otter_policy::Status::ok) << err.message;
  ASSERT_EQ(hdr.load_view(case3_dvl::view(), &err), otter_policy::Status::ok) << err.message;
  EXPECT_STREQ(hdr.config_name(), "case3_dvl");
  EXPECT_STREQ(bin.source(), hdr.source());
  DeterministicPolicy ref = DeterministicPolicy::load(std::string(OTTER_SOURCE_DIR) + "/models/case3_dvl.pt");
  EXPECT_EQ(hdr.global_step(), ref.global_step());
  const auto obs = probe_observations(ref, 4096, 9);
  for (int k = 0; k < 4096; ++k) {
    float a[2], b[2];
    ASSERT_EQ(bin.act(&obs[k * 10], a), otter_policy::Status::ok);
    ASSERT_EQ(hdr.act(&obs[k * 10], b), otter_policy::Status::ok);
    ASSERT_EQ(std::memcmp(a, b, sizeof a), 0) << k;  // bit for bit
  }
  EXPECT_LE(max_action_difference(ref, hdr, obs.data(), 4096), kTolerance);
  // And the file is what export_policy writes today.
  const auto bytes = otter_policy::encode_binary(export_policy(ref, std::string(OTTER_SOURCE_DIR) + "/models/case3_dvl.pt"));
  EXPECT_EQ(std::string(bytes.begin(), bytes.end()), otter::test_util::slurp(path));
#endif
}

// The boat's loop against training's: env (sensors off, so the measurement is the true state)
// stepped with LibTorch's actions; at every step the exported policy builds the observation from
// the measurement, acts on it and maps the actions to propeller commands.
TEST(Export, InClosedLoopObservationsAndCommandsAreTheEnvs) {
  configure_threads(1);
  for (const std::string& ck : checkpoints()) {
    SCOPED_TRACE(ck);
    DeterministicPolicy ref = DeterministicPolicy::load(ck);
    const otter_policy::Policy p = load_exported(export_policy(ref, ck));
    RunConfig cfg = parse_run_config(ref.config_toml(), "stored");
    cfg.task.sensors.enabled = false;
    const int N = 16, D = ref.obs_dim();
    DockingEnv env(cfg.task, N, 21, 1);
    std::vector<float> act(2 * N);
    std::vector<otter_policy::PropellerCommand> cmd(N);
    double obs_diff = 0, act_diff = 0, cmd_diff = 0;
    long unequal = 0, compared = 0, episodes = 0;
    for (int t = 0; t < 400; ++t) {
      ref.act(env.obs(), N, act.data());
      for (int i = 0; i < N; ++i) {
        const VesselState s = env.true_state(i);
        otter_policy::Measurement m;
        m.x = s.eta[0];
        m.y = s.eta[1];
        m.psi = s.eta[5];
        m.u = s.nu[0];
        m.v = s.nu[1];
        m.r = s.nu[5];
        m.current_speed = env.episode_init(i).V_c;
        m.current_dir = env.episode_init(i).beta_c;
        m.step = env.episode_step(i);
        float o[otter_policy::kMaxObsDim], a[2];
        ASSERT_EQ(p.control(m, cmd[i], o, a), otter_policy::Status::ok);
        for (int j = 0; j < D; ++j) {
          const float e = env.obs()[i * D + j];
          obs_diff = std::max(obs_diff, static_cast<double>(std::abs(o[j] - e)));
          unequal += std::memcmp(&o[j], &e, sizeof e) != 0;
          ++compared;
        }
        for (int j = 0; j < 2; ++j) act_diff = std::max(act_diff, static_cast<double>(std::abs(a[j] - act[2 * i + j])));
      }
      // Now and then a heading a turn or two away: the observation must not change.
      if (t % 50 == 25)
        for (int i = 0; i < N; i += 3) {
          VesselState s = env.true_state(i);
          s.eta[5] += (i % 2 ? -2.0 : 4.0) * task::kPi;
          env.set_true_state(i, s);
        }
      env.step(act.data(), act.size());
      for (int i = 0; i < N; ++i) {
        const bool ended = env.outcome()[i] != static_cast<std::uint8_t>(Outcome::running);
        episodes += ended;
        const std::array<float, 2> n =
            ended ? env.final_command(i) : std::array<float, 2>{env.state().n_cmd[0][i], env.state().n_cmd[1][i]};
        cmd_diff = std::max({cmd_diff, static_cast<double>(std::abs(cmd[i].left - n[0])),
                             static_cast<double>(std::abs(cmd[i].right - n[1]))});
      }
    }
    std::printf("  %s: observations %ld/%ld bit-equal (max diff %.2g), actions max diff %.2g, commands max diff "
                "%.2g rad/s, %ld episodes ended\n",
                ck.c_str(), compared - unequal, compared, obs_diff, act_diff, cmd_diff, episodes);
    EXPECT_EQ(unequal, 0) << "max diff " << obs_diff;
    EXPECT_LE(act_diff, kTolerance);
    EXPECT_LE(cmd_diff, kTolerance * p.n_max());  // the actions' 1e-5 times n_max
  }
}

TEST(Export, ErrorsNameTheFile) {
  configure_threads(1);
  const fs::path d = temp_dir("errors");
  const std::string missing = (d / "missing.pt").string();
  try {
    export_policy(missing);
    ADD_FAILURE() << "no error";
  } catch (const CheckpointError& e) {
    EXPECT_NE(std::string(e.what()).find(missing), std::string::npos) << e.what();
  }
  std::ofstream(d / "notes.pt") << "not a checkpoint\n";
  EXPECT_THROW(export_policy((d / "notes.pt").string()), CheckpointError);
  // A checkpoint whose stored task observes 8 entries while its network takes 10.
  TensorDict t = load_tensors(tiny_checkpoint("tanh_x2", [](RunConfig&) {}));
  RunConfig x1;
  x1.task = load_task_config(std::string(OTTER_SOURCE_DIR) + "/configs/case2.toml");
  t["meta.config_toml"] = bytes_to_tensor(to_toml(x1));
  save_tensors((d / "mismatch.pt").string(), t);
  try {
    export_policy((d / "mismatch.pt").string());
    ADD_FAILURE() << "no error";
  } catch (const CheckpointError& e) {
    EXPECT_NE(std::string(e.what()).find("the network takes 10 observations, its stored config 'case2' gives 8"),
              std::string::npos)
        << e.what();
  }
  fs::remove_all(d);
}
