// The batched evaluation runner.
#include "otter/eval/runner.hpp"

#include <array>
#include <chrono>
#include <cstring>
#include <map>
#include <string>
#include <vector>

#include "otter/docking_env.hpp"
#include "otter/dynamics.hpp"
#include "otter/rng.hpp"
#include "util.hpp"

namespace otter::eval {

using namespace detail;

namespace {

TrajRow make_row(const task::TaskConstants& tc, const VesselState& s, double t, double nl, double nr, double al,
                 double ar) {
  TrajRow r;
  r.t = t;
  r.x = s.eta[0];
  r.y = s.eta[1];
  r.psi = s.eta[5];
  r.u = s.nu[0];
  r.v = s.nu[1];
  r.r = s.nu[5];
  const task::Errors e = task::errors(tc, r.x, r.y, r.psi);
  r.e_d = e.e_d;
  r.e_psi = e.e_psi;
  r.n_left = nl;
  r.n_right = nr;
  r.a_left = al;
  r.a_right = ar;
  return r;
}

void run_group(const TaskConfig& cfg, const Suite& suite, const std::vector<int>& idx, std::uint64_t seed,
               Policy& policy, const RunOptions& opt, RunResult& res) {
  const int n = static_cast<int>(idx.size());
  // Collisions with the dock's body are recorded in every evaluation: "off" becomes "report",
  // which changes nothing else (no outcome, reward or observation depends on it).
  TaskConfig run_cfg = cfg;
  if (run_cfg.dock.collision == CollisionMode::off) run_cfg.dock.collision = CollisionMode::report;
  DockingEnv env(run_cfg, n, seed, opt.threads);
  const int d = env.obs_dim();
  if (policy.obs_dim() >= 0 && policy.obs_dim() != d)
    throw EvalError("policy '" + policy.name() + "' expects " + std::to_string(policy.obs_dim()) +
                    " observations, the task config '" + cfg.name + "' gives " + std::to_string(d) +
                    " (obs.measured_current = " + (cfg.obs.measured_current ? "true" : "false") + ")");
  for (int k = 0; k < n; ++k) env.set_fixed_init(k, suite.episodes[idx[k]].init);
  env.reset(seed);
  const task::TaskConstants tc = task::TaskConstants::from(cfg);
  const KernelConstants<float> kc = make_kernel_constants<float>(env.model());  // propeller limits
  const double h = cfg.sim.h;

  std::vector<Trajectory> traj(n);
  std::vector<std::uint8_t> active(n, 1);
  // The model each episode drew (randomize.enabled): the env's factors at the episode's start,
  // before its autoreset draws the next episode's.
  std::vector<ModelFactors> drawn(n);
  const double mp = env.model().p.mp;
  for (int k = 0; k < n; ++k) {
    const double n0 = env.state().n_cmd[0][k], n1 = env.state().n_cmd[1][k];
    traj[k].reserve(512);
    traj[k].push_back(make_row(tc, env.true_state(k), 0.0, n0, n1, 0.0, 0.0));
    traj[k].back().faults = env.fault_flags(k);
    traj[k].back().current_speed = env.current_speed(k);
    traj[k].back().current_dir = env.current_dir(k);
    drawn[k] = env.model_factors(k);
  }
  // The current acting during the coming step (the env draws the next one after the step's physics).
  std::vector<std::array<float, 2>> cur(n);
  std::vector<float> obs_buf(static_cast<std::size_t>(n) * d), act_buf(2 * static_cast<std::size_t>(n));
  std::vector<float> actions(2 * static_cast<std::size_t>(n), 0.f);
  std::vector<std::uint64_t> keys(n);
  std::vector<int> rows;
  std::vector<double> ret(n, 0.0);
  int remaining = n;
  for (int step = 1; remaining > 0; ++step) {
    rows.clear();
    for (int k = 0; k < n; ++k)
      if (active[k]) rows.push_back(k);
    const int m = static_cast<int>(rows.size());
    for (int j = 0; j < m; ++j) {
      const int k = rows[j];
      std::memcpy(&obs_buf[static_cast<std::size_t>(j) * d], env.obs() + static_cast<std::size_t>(k) * d,
                  sizeof(float) * d);
      keys[j] = rng::Stream::make(seed, static_cast<std::uint64_t>(k), static_cast<std::uint64_t>(step), rng::kPolicy).key;
      cur[k] = {env.current_speed(k), env.current_dir(k)};
    }
    policy.act(obs_buf.data(), m, act_buf.data(), keys.data());
    std::fill(actions.begin(), actions.end(), 0.f);
    for (int j = 0; j < m; ++j) {
      actions[2 * rows[j]] = act_buf[2 * j];
      actions[2 * rows[j] + 1] = act_buf[2 * j + 1];
    }
    env.step(actions.data(), actions.size());
    res.env_steps += n;
    const std::uint8_t* oc = env.outcome();
    for (const EpisodeStats& st : env.finished()) ret[st.env] = st.ret;
    // An ended episode's last row is its final state: the env has already reset that vessel.
    const BatchState<float>& now = env.state();
    for (int k : rows) {
      const bool ended = oc[k] != 0;
      const VesselState s = ended ? env.final_state(k) : env.true_state(k);
      const std::array<float, 2> nc = ended ? env.final_command(k) : std::array<float, 2>{now.n_cmd[0][k], now.n_cmd[1][k]};
      traj[k].push_back(make_row(tc, s, step * h, nc[0], nc[1], actions[2 * k], actions[2 * k + 1]));
      traj[k].back().faults = ended ? env.final_fault_flags(k) : env.fault_flags(k);
      traj[k].back().current_speed = cur[k][0];
      traj[k].back().current_dir = cur[k][1];
      if (oc[k] == 0) continue;
      active[k] = 0;
      --remaining;
      const int ep = idx[k];
      EpisodeMetrics em = compute_metrics(traj[k], static_cast<Outcome>(oc[k]), h, kc.n_max, kc.n_min);
      em.ret = ret[k];
      em.seed = seed;
      const FaultRecord& fr = env.final_fault_record(k);
      for (int f = 0; f < kNumFaultKinds; ++f) {
        em.fault_events[f] = fr.events[f];
        em.fault_steps[f] = fr.steps[f];
      }
      const CollisionRecord& cr = env.final_collisions(k);
      em.collisions = cr.count;
      if (cr.count > 0) {
        em.collision_t = cr.step * h;
        em.collision_speed = cr.speed;
        em.collision_x = cr.x;
        em.collision_y = cr.y;
      }
      if (cfg.randomize.enabled) {
        const ModelFactors& f = drawn[k];
        em.model_drawn = true;
        em.payload_mass_kg = f.payload_mass * mp;
        em.payload_dx_m = f.payload_dx;
        em.payload_dy_m = f.payload_dy;
        em.damping_factor = f.damping;
        em.thrust_left_factor = f.thrust_left;
        em.thrust_right_factor = f.thrust_right;
      }
      res.episodes[ep] = em;
      if (opt.on_episode) opt.on_episode(ep, traj[k], em);
      if (opt.keep_trajectories) res.trajectories[ep] = std::move(traj[k]);
      Trajectory().swap(traj[k]);
    }
  }
  const InputCounters& c = env.counters();
  res.counters.nonfinite_actions += c.nonfinite_actions;
  res.counters.clipped_actions += c.clipped_actions;
  res.counters.diverged += c.diverged;
}

}  // namespace

RunResult run_suite(const TaskConfig& task_cfg, const Suite& suite, Policy& policy, const RunOptions& opt) {
  const TaskConfig cfg = suite_task_config(suite, task_cfg);
  check_suite(suite, cfg);
  const auto t0 = std::chrono::steady_clock::now();
  RunResult res;
  const std::size_t N = suite.episodes.size();
  res.episodes.resize(N);
  if (opt.keep_trajectories) res.trajectories.resize(N);
  // Episodes grouped by seed, in order of first appearance; input order within a group.
  std::vector<std::uint64_t> seeds;
  std::map<std::uint64_t, std::vector<int>> groups;
  for (std::size_t i = 0; i < N; ++i) {
    const std::uint64_t s = suite.episodes[i].seed.value_or(opt.seed);
    auto& g = groups[s];
    if (g.empty()) seeds.push_back(s);
    g.push_back(static_cast<int>(i));
  }
  for (std::uint64_t s : seeds) run_group(cfg, suite, groups[s], s, policy, opt, res);
  res.wall_s = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
  return res;
}

}  // namespace otter::eval
