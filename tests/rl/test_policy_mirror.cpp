// ppo.mirror: mirror-equivariant actor-critic networks (policy.hpp), the symmetrised observation
// statistics (running_stats.hpp), the mirror in checkpoints (eval_policy.hpp) and in the trainer.
#include <gtest/gtest.h>

#include <ATen/CPUGeneratorImpl.h>

#include <cmath>
#include <fstream>
#include <string>

#include "otter/docking_env.hpp"
#include "otter/eval.hpp"
#include "otter_paths.hpp"  // OTTER_SOURCE_DIR
#include "otter_rl/eval_policy.hpp"
#include "otter_policy_writer.h"
#include "otter_rl/export_policy.hpp"
#include "otter_rl/policy.hpp"
#include "otter_rl/running_stats.hpp"
#include "otter_rl/trainer.hpp"
#include "rl/toy_envs.hpp"

using namespace otter;
using namespace otter::rl;

namespace {

// The docking task's mirror of x2 (case 3, measured current): the rows DockingEnv::mirror gives.
Mirror x2_mirror() {
  DockingEnv env(TaskConfig{}, 1);
  return *env.mirror();
}

NetSpec spec_with(std::optional<Mirror> m) {
  NetSpec s;
  s.obs_dim = 10;
  s.act_dim = 2;
  s.mirror = std::move(m);
  return s;
}

torch::Tensor mirrored(const torch::Tensor& x, const std::vector<int>& index, const std::vector<float>& sign) {
  std::vector<std::int64_t> idx(index.begin(), index.end());
  return x.index_select(1, torch::tensor(idx, torch::kInt64)) * torch::tensor(sign, torch::kFloat32);
}

torch::Tensor random_obs(int n, int dim, std::uint64_t seed) {
  auto gen = at::make_generator<at::CPUGeneratorImpl>(seed);
  return at::normal(0.0, 1.0, {n, dim}, gen).to(torch::kFloat32);
}

// Scale the actor's output layer up so that its outputs are far from 0 (the init's 0.01 gain
// would make every comparison below small).
void spread_outputs(ActorCritic& m) {
  torch::NoGradGuard ng;
  for (auto& np : m->named_parameters())
    if (np.key() == "actor.4.weight") np.value().mul_(100.0);
  m->log_std.copy_(torch::tensor({-0.3f, -0.9f}));
}

}  // namespace

TEST(PolicyMirror, MeanIsEquivariantValueInvariantAndLogProbTheSame) {
  const Mirror m = x2_mirror();
  ActorCritic net(spec_with(m), 7);
  spread_outputs(net);
  torch::NoGradGuard ng;
  const auto o = random_obs(256, 10, 1);
  const auto so = mirrored(o, m.obs_index, m.obs_sign);
  const auto mean = net->action_mean(o), mean_s = net->action_mean(so);
  EXPECT_TRUE(torch::allclose(mean_s, mirrored(mean, m.act_index, m.act_sign), 1e-5, 1e-6));
  EXPECT_TRUE(torch::allclose(net->value(so), net->value(o), 1e-5, 1e-6));
  const auto a = random_obs(256, 2, 2);
  const auto lp = gaussian_log_prob(a, mean, net->policy_log_std());
  const auto lp_s = gaussian_log_prob(mirrored(a, m.act_index, m.act_sign), mean_s, net->policy_log_std());
  EXPECT_TRUE(torch::allclose(lp, lp_s, 1e-5, 1e-5));
  // The log-std of the two propellers is tied: (-0.3 + -0.9) / 2 each.
  EXPECT_TRUE(torch::allclose(net->policy_log_std(), torch::tensor({-0.6f, -0.6f})));
  EXPECT_FLOAT_EQ(net->log_std[0].item<float>(), -0.3f);  // the parameter itself is untouched
  // The outputs are not trivially symmetric: the mean differs between o and S o.
  EXPECT_GT((mean_s - mean).abs().max().item<float>(), 0.1f);
}

TEST(PolicyMirror, EquivarianceComesFromTheConstructionNotFromTheWeights) {
  // The same weights without the mirror (the same seed draws the same parameters).
  const Mirror m = x2_mirror();
  ActorCritic plain(spec_with(std::nullopt), 7), sym(spec_with(m), 7);
  spread_outputs(plain);
  spread_outputs(sym);
  auto pp = plain->named_parameters(), sp = sym->named_parameters();
  ASSERT_EQ(pp.size(), sp.size());  // the same parameters, so checkpoints keep their names
  for (std::size_t i = 0; i < pp.size(); ++i) {
    EXPECT_EQ(pp[i].key(), sp[i].key());
    EXPECT_TRUE(torch::equal(pp[i].value(), sp[i].value()));
  }
  torch::NoGradGuard ng;
  const auto o = random_obs(256, 10, 3);
  const auto so = mirrored(o, m.obs_index, m.obs_sign);
  const auto err = (plain->action_mean(so) - mirrored(plain->action_mean(o), m.act_index, m.act_sign)).abs().max();
  EXPECT_GT(err.item<float>(), 1e-2f);
  // And the mirrored network is the average of the plain one over {1, S}.
  const auto avg = 0.5 * (plain->action_mean(o) + mirrored(plain->action_mean(so), m.act_index, m.act_sign));
  EXPECT_TRUE(torch::allclose(sym->action_mean(o), avg, 1e-5, 1e-6));
  EXPECT_TRUE(torch::allclose(sym->value(o), 0.5 * (plain->value(o) + plain->value(so)), 1e-5, 1e-6));
}

TEST(PolicyMirror, GradientsReachTheParametersThroughBothPasses) {
  const Mirror m = x2_mirror();
  ActorCritic net(spec_with(m), 9);
  const auto o = random_obs(64, 10, 4);
  (net->action_mean(o).sum() + net->value(o).sum() + net->policy_log_std().sum()).backward();
  for (const auto& np : net->named_parameters()) {
    ASSERT_TRUE(np.value().grad().defined()) << np.key();
    EXPECT_GT(np.value().grad().abs().sum().item<float>(), 0.0f) << np.key();
  }
}

TEST(PolicyMirror, AnInvalidMirrorIsRefused) {
  Mirror m = x2_mirror();
  m.obs_index[1] = 2;  // no longer an involution
  EXPECT_THROW(ActorCritic(spec_with(m), 1), std::invalid_argument);
}

TEST(ObsMirror, SymmetrizedStatisticsAreThoseOfTheDataAndItsMirrorImage) {
  const Mirror m = x2_mirror();
  auto x = random_obs(500, 10, 5) * 2 + 0.7;  // means away from 0
  RunningMeanStd a(10), b(10);
  a.update(x);
  a.symmetrize(m.obs_index, m.obs_sign);
  b.update(torch::cat({x, mirrored(x, m.obs_index, m.obs_sign)}, 0));
  EXPECT_TRUE(torch::allclose(a.mean(), b.mean(), 1e-4, 1e-9));
  EXPECT_TRUE(torch::allclose(a.var(), b.var(), 1e-4, 1e-9));

  ObsNormalizer norm(10, true, 10.0);
  norm.set_mirror(m);
  norm.update(x);
  norm.update(x.narrow(0, 0, 100) * 3);
  const auto y = random_obs(300, 10, 6) * 4;
  const auto lhs = norm.normalize(mirrored(y, m.obs_index, m.obs_sign));
  const auto rhs = mirrored(norm.normalize(y), m.obs_index, m.obs_sign);
  EXPECT_TRUE(torch::equal(lhs, rhs));  // exactly: S commutes with normalisation
  // Without the mirror it does not.
  ObsNormalizer plain(10, true, 10.0);
  plain.update(x);
  EXPECT_FALSE(torch::allclose(plain.normalize(mirrored(y, m.obs_index, m.obs_sign)),
                               mirrored(plain.normalize(y), m.obs_index, m.obs_sign), 1e-3, 1e-3));
}

TEST(PolicyMirror, CheckpointKeepsTheMirrorAndRefusesABadOne) {
  const Mirror m = x2_mirror();
  ActorCritic net(spec_with(m), 11);
  spread_outputs(net);
  PPOConfig p;
  TensorDict d;
  save_policy(d, net, p);
  ObsNormalizer norm(10, true, 10.0);
  norm.set_mirror(m);
  norm.update(random_obs(100, 10, 7) + 0.5);
  norm.save(d, "obs_rms");
  d["meta.config_toml"] = bytes_to_tensor("");
  d["progress.global_step"] = torch::tensor(std::int64_t{0});
  ASSERT_TRUE(d.count("meta.mirror.obs_index"));

  DeterministicPolicy pol = DeterministicPolicy::from_tensors(d, "mem");
  ASSERT_TRUE(pol.spec().mirror);
  EXPECT_EQ(pol.spec().mirror->obs_index, m.obs_index);
  const auto o = random_obs(64, 10, 8) * 3;
  const auto so = mirrored(o, m.obs_index, m.obs_sign).contiguous();
  std::vector<float> a(128), as(128);
  pol.act(o.contiguous().data_ptr<float>(), 64, a.data());
  pol.act(so.data_ptr<float>(), 64, as.data());
  for (int k = 0; k < 64; ++k) {
    EXPECT_NEAR(as[2 * k], a[2 * k + 1], 1e-5f);
    EXPECT_NEAR(as[2 * k + 1], a[2 * k], 1e-5f);
  }
  // Exported, the embedded library runs the same two passes (flag 4 of the binary format).
  otter_policy::PolicyData data = export_policy(pol, "mem");
  EXPECT_TRUE(data.mirror);
  otter_policy::Policy emb;
  otter_policy::Error err;
  const auto bytes = otter_policy::encode_binary(data);
  ASSERT_EQ(emb.load_bytes(bytes.data(), bytes.size(), &err, "mem"), otter_policy::Status::ok) << err.message;
  EXPECT_TRUE(emb.mirror());
  const auto probes = probe_observations(pol, 4000, 3);
  EXPECT_LT(max_action_difference(pol, emb, probes.data(), 4000), 1e-5);
  EXPECT_NE(otter_policy::header_source(data, "p", "p.h").find("v.mirror = true;"), std::string::npos);
  // Without the mirror flag the same weights give other actions (the flag is what makes them equal).
  otter_policy::PolicyData plain = data;
  plain.mirror = false;
  otter_policy::Policy emb_plain;
  ASSERT_EQ(emb_plain.load_view(plain.view(), &err), otter_policy::Status::ok) << err.message;
  EXPECT_GT(max_action_difference(pol, emb_plain, probes.data(), 4000), 1e-2);
  // Statistics that are not symmetric cannot run mirrored: refused at load.
  otter_policy::PolicyData asym = data;
  asym.norm_mean[1] = 0.25;
  otter_policy::Policy emb_asym;
  EXPECT_EQ(emb_asym.load_view(asym.view(), &err), otter_policy::Status::bad_layout);
  EXPECT_NE(std::string(err.message).find("mirror"), std::string::npos) << err.message;

  TensorDict bad = d;
  bad["meta.mirror.obs_index"] = torch::tensor(std::vector<std::int64_t>{0, 2, 1, 3, 4, 5, 6, 7, 8, 10}, torch::kInt64);
  try {
    DeterministicPolicy::from_tensors(bad, "mem");
    ADD_FAILURE() << "loaded a bad mirror";
  } catch (const CheckpointError& e) {
    EXPECT_NE(std::string(e.what()).find("meta.mirror"), std::string::npos) << e.what();
  }
  bad = d;
  bad["meta.mirror.obs_sign"] = torch::ones({10}, torch::kFloat64);
  EXPECT_THROW(DeterministicPolicy::from_tensors(bad, "mem"), CheckpointError);
  bad = d;
  bad.erase("meta.mirror.act_sign");
  EXPECT_THROW(DeterministicPolicy::from_tensors(bad, "mem"), CheckpointError);
}

TEST(PolicyMirror, TrainerTakesTheEnvsMirrorOrSaysWhyNot) {
  RunConfig cfg;
  cfg.ppo.mirror = true;
  cfg.ppo.steps_per_env = 8;
  cfg.ppo.minibatches = 2;
  cfg.ppo.epochs = 1;
  cfg.train.threads = 1;
  {
    toy::PointMass env(16);
    try {
      Trainer tr(cfg, env);
      ADD_FAILURE() << "a mirror from an env that has none";
    } catch (const std::invalid_argument& e) {
      EXPECT_NE(std::string(e.what()).find("ppo.mirror"), std::string::npos) << e.what();
    }
  }
  {
    TaskConfig t = cfg.task;
    t.world.y_d = 1.0;
    cfg.task = t;
    DockingEnv env(cfg.task, 16);
    try {
      Trainer tr(cfg, env);
      ADD_FAILURE() << "a mirror of an asymmetric task";
    } catch (const std::invalid_argument& e) {
      EXPECT_NE(std::string(e.what()).find("world.y_d"), std::string::npos) << e.what();
    }
  }
  cfg.task = TaskConfig{};
  DockingEnv env(cfg.task, 64);
  Trainer tr(cfg, env);
  ASSERT_TRUE(tr.model()->spec().mirror);
  tr.iterate();
  tr.iterate();
  // The statistics are symmetric: the mean of every sign-flipped row is exactly 0.
  const auto& st = tr.obs_normalizer().stats();
  const Mirror& m = *tr.model()->spec().mirror;
  for (int i = 0; i < 10; ++i)
    if (m.obs_sign[i] < 0) {
      EXPECT_EQ(st.mean()[i].item<double>(), 0.0) << "row " << i;
    }
  EXPECT_GT(std::fabs(st.mean()[0].item<double>()), 0.1);  // x~ is not
  // Its checkpoint carries the mirror.
  const TensorDict d = tr.state_dict();
  EXPECT_TRUE(d.count("meta.mirror.obs_index"));
}

// Table 7.2's 46 episodes under `task`: at least 45 docked, at most one collision.
void expect_docks_table72(const TaskConfig& task, eval::Policy& policy, int min_docked = 45) {
  const eval::Suite suite = eval::make_suite("thesis-7.2", eval::SuiteOptions{}, task);
  eval::RunOptions opt;
  opt.keep_trajectories = false;
  const eval::RunResult r = eval::run_suite(task, suite, policy, opt);
  int docked = 0, collided = 0;
  for (const auto& e : r.episodes) {
    docked += e.outcome == Outcome::docked;
    collided += e.outcome == Outcome::collision;
  }
  EXPECT_EQ(r.episodes.size(), 46u);
  EXPECT_GE(docked, min_docked);
  EXPECT_LE(collided, 46 - min_docked);
}

// The shipped mirror policy (models/case3_solid.pt, docs/training.md): it is mirrored, and under
// its own config (the dock solid, collisions terminal) it docks table 7.2 as the README says.
TEST(PolicyMirror, ShippedSolidDockPolicyDocksTable72) {
  const std::string path = std::string(OTTER_SOURCE_DIR) + "/models/case3_solid.pt";
  if (!std::ifstream(path).good()) GTEST_SKIP() << "models/case3_solid.pt is not in this tree";
  auto policy = CheckpointPolicy::load(path);
  ASSERT_TRUE(DeterministicPolicy::load(path).spec().mirror);
  const RunConfig cfg = parse_run_config(policy->config_toml(), path);
  ASSERT_EQ(cfg.task.dock.collision, CollisionMode::fail);
  expect_docks_table72(cfg.task, *policy);
}

// The shipped robust policy (models/case3_robust.pt, docs/training.md, #14 item 6): trained with
// the faults, the varying current, the randomised model and propeller lag on, the validity flags
// and shaft speeds observed, the position from the navigation filter, current directions widened
// beyond the tables' 120-240 deg, the dock solid; with those conditions off but the lag kept it
// docks table 7.2 as the README says (46/46).
TEST(PolicyMirror, ShippedRobustPolicyDocksTable72WithLag) {
  const std::string path = std::string(OTTER_SOURCE_DIR) + "/models/case3_robust.pt";
  if (!std::ifstream(path).good()) GTEST_SKIP() << "models/case3_robust.pt is not in this tree";
  auto policy = CheckpointPolicy::load(path);
  ASSERT_TRUE(DeterministicPolicy::load(path).spec().mirror);
  RunConfig cfg = parse_run_config(policy->config_toml(), path);
  EXPECT_TRUE(cfg.task.faults.enabled);
  EXPECT_TRUE(cfg.task.randomize.enabled);
  EXPECT_EQ(cfg.task.current.model, CurrentModel::gauss_markov);
  EXPECT_EQ(cfg.task.sim.propeller, PropellerModel::lag);
  EXPECT_TRUE(cfg.task.obs.valid_flags);
  EXPECT_TRUE(cfg.task.obs.shaft_speeds);
  EXPECT_TRUE(cfg.task.obs.dead_reckoning);
  EXPECT_EQ(cfg.task.obs.nav_filter_tau_s, 0.5);
  EXPECT_EQ(cfg.task.obs.nav_gate_m, 1.0);
  EXPECT_LT(cfg.task.current.dir_min_deg, 120.0);
  EXPECT_GT(cfg.task.current.dir_max_deg, 240.0);
  ASSERT_EQ(cfg.task.dock.collision, CollisionMode::fail);
  cfg.task.faults.enabled = false;
  cfg.task.randomize.enabled = false;
  cfg.task.current.model = CurrentModel::constant;
  expect_docks_table72(cfg.task, *policy);
}
