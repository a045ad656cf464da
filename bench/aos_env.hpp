// A plain array-of-structs baseline of the FULL docking env step, for the benchmarks only (not used
// by the simulator): the same step as DockingEnv::step (docking_env.hpp, docs/docking-task.md),
// written the straightforward way one would write it without batching. One std::vector of per-env
// structs (vessel state, episode bookkeeping, current, noise key), and one env at a time, scalar,
// through the whole step:
//
//   sanitise the action (non-finite -> 0, clip to [-1, 1], both counted) -> shaft speed (§6)
//   -> `substeps` x aos_step<float> (aos_baseline.hpp, std::sin / std::cos) and the non-finite check
//   -> errors, reward terms, success / out of bounds / step limit with the double reference
//      functions of docking_task.hpp (task::errors, task::shaping, task::docked, task::out_of_bounds)
//   -> episode bookkeeping (return, previous e_d and action, step count)
//   -> on an episode end: final observation, EpisodeStats, a new initial state (autoreset)
//   -> measurement noise (Box–Muller, std::log / std::sqrt / std::cos / std::sin) and
//      task::observation.
//
// Same config, same outputs (obs, final_obs, reward, terminated, truncated as arrays of N, the
// finished episodes in env order, the input counters, each env's reward terms), same amount and kind
// of work per env. How it differs from DockingEnv:
//   * No blocks, no lanes, no `omp simd`: one env goes through every stage before the next env
//     starts; math is libm (std::sin, std::exp, std::tanh, std::pow, ...) instead of simd_math.hpp.
//   * Task math is the double reference code on the float state (DockingEnv: float lane forms, a
//     table for r_n and the step observation, and the double functions only near a threshold). So
//     r_n is std::pow every step, and the reward terms are kept as a task::Reward per env.
//   * Sensor noise uses the same counter-based streams and counters (key (seed, env, episode,
//     kSensor), draw 4 n + k, two normals per 64-bit draw from its two 24-bit halves) but std::
//     float math, so the noise agrees with DockingEnv's to float rounding, not bitwise.
//   * Initial states are drawn from the same init streams as DockingEnv::begin_episode (the draws of
//     bench_common.hpp's initial_state, with the episode index in the key so that autoresets give
//     fresh starts), so both envs start every episode from the same state up to rounding.
//   * Data: the hot per-env fields in one struct (about 190 bytes); the episode's initial conditions
//     and fixed starts, touched only at episode starts, in separate vectors as in DockingEnv.
//   * Threads: with threads > 1 (and at least 128 envs a thread, as DockingEnv) a plain
//     `#pragma omp parallel for schedule(static)` over envs; results do not depend on it.
// Results are therefore close to DockingEnv's (tests/test_aos_env.cpp checks it), not bitwise equal.
#pragma once

#include <omp.h>

#include <algorithm>
#include <cmath>
#include <cstdint>
#include <stdexcept>
#include <string>
#include <vector>

#include "aos_baseline.hpp"
#include "otter/config.hpp"
#include "otter/docking_task.hpp"
#include "otter/dynamics.hpp"
#include "otter/model.hpp"
#include "otter/rng.hpp"
#include "otter/vec_env.hpp"

namespace otter::bench {

class AosDockingEnv {
 public:
  // Everything one env needs, in one struct.
  struct Env {
    VesselT<float> v;                  // true state, propeller command, current (NED components)
    std::int32_t steps = 0;            // control steps of the current episode
    std::int64_t episode = 0;          // episode index (part of the RNG keys)
    double ret = 0.0;                  // return so far
    double e_d_prev = 0.0;             // e_d after the previous step
    float a_prev[2] = {0, 0};          // previous sanitised action
    float Vc = 0, beta = 0;            // the episode's current (observed with noise)
    std::uint64_t noise_key = 0;       // sensor-noise stream of the episode
    task::Reward terms{};              // reward terms of the last step
    Outcome outcome = Outcome::running;  // outcome of the last step
  };

  AosDockingEnv(const TaskConfig& cfg, int num_envs, std::uint64_t seed = 0, int threads = 1)
      : cfg_(cfg), model_(make_model()) {
    validate(cfg_);
    if (num_envs < 1) throw std::invalid_argument("AosDockingEnv: num_envs must be >= 1");
    tc_ = task::TaskConstants::from(cfg_);
    kc_ = make_kernel_constants<float>(model_);
    eq_ = hydrostatic_equilibrium(model_);
    n_ = num_envs;
    D_ = tc_.obs_dim();
    threads_ = threads > 0 ? threads : omp_get_max_threads();
    substeps_ = std::max(1, cfg_.sim.substeps);
    h_sub_ = static_cast<float>(cfg_.sim.h / substeps_);
    instant_ = cfg_.sim.propeller == PropellerModel::instant;
    const SensorConfig& s = cfg_.sensors;
    noise_ = s.enabled;
    sigma_[0] = s.sigma_pos;
    sigma_[1] = s.sigma_pos;
    sigma_[2] = task::deg2rad(s.sigma_psi_deg);
    sigma_[3] = s.sigma_u;
    sigma_[4] = s.sigma_v;
    sigma_[5] = task::deg2rad(s.sigma_r_deg_s);
    sigma_[6] = s.sigma_current_speed;
    sigma_[7] = task::deg2rad(s.sigma_current_dir_deg);
    envs_.resize(n_);
    init_.assign(n_, EpisodeInit{});
    has_fixed_init_.assign(n_, 0);
    fixed_init_.assign(n_, EpisodeInit{});
    const std::size_t N = static_cast<std::size_t>(n_);
    obs_.assign(N * D_, 0.f);
    final_obs_.assign(N * D_, 0.f);
    reward_.assign(N, 0.f);
    terminated_.assign(N, 0);
    truncated_.assign(N, 0);
    ended_by_thread_.resize(threads_);
    finished_.reserve(N);
    reset(seed);
  }

  int num_envs() const { return n_; }
  int obs_dim() const { return D_; }
  int act_dim() const { return 2; }

  void reset(std::uint64_t seed) {
    seed_ = seed;
    counters_ = InputCounters{};
    finished_.clear();
    std::fill(reward_.begin(), reward_.end(), 0.f);
    std::fill(terminated_.begin(), terminated_.end(), 0);
    std::fill(truncated_.begin(), truncated_.end(), 0);
    for (int i = 0; i < n_; ++i) {
      envs_[i].episode = 0;
      envs_[i].terms = task::Reward{};
      envs_[i].outcome = Outcome::running;
      begin_episode(i);
      observe(i, obs_.data() + static_cast<std::size_t>(i) * D_);
    }
  }

  void step(const float* actions, std::size_t count) {
    if (count != static_cast<std::size_t>(n_) * 2) {
      throw std::invalid_argument("AosDockingEnv::step: expected " + std::to_string(n_) + " x 2 actions, got " +
                                  std::to_string(count) + " values");
    }
    if (actions == nullptr) throw std::invalid_argument("AosDockingEnv::step: null action buffer");
    for (auto& v : ended_by_thread_) v.clear();
    std::int64_t nf = 0, cl = 0, dv = 0;
    const int use = std::max(1, std::min(threads_, n_ / 128));
    if (use == 1) {
      for (int i = 0; i < n_; ++i) step_env(i, actions + 2 * static_cast<std::size_t>(i), nf, cl, dv, ended_by_thread_[0]);
    } else {
#pragma omp parallel for num_threads(use) schedule(static) reduction(+ : nf, cl, dv)
      for (int i = 0; i < n_; ++i)
        step_env(i, actions + 2 * static_cast<std::size_t>(i), nf, cl, dv, ended_by_thread_[omp_get_thread_num()]);
    }
    counters_.nonfinite_actions += nf;
    counters_.clipped_actions += cl;
    counters_.diverged += dv;
    // Static schedule: threads own increasing env ranges, so this keeps env order.
    finished_.clear();
    for (const auto& v : ended_by_thread_) finished_.insert(finished_.end(), v.begin(), v.end());
  }

  const float* obs() const { return obs_.data(); }
  const float* final_obs() const { return final_obs_.data(); }
  const float* reward() const { return reward_.data(); }
  const std::uint8_t* terminated() const { return terminated_.data(); }
  const std::uint8_t* truncated() const { return truncated_.data(); }
  const std::vector<EpisodeStats>& finished() const { return finished_; }
  const InputCounters& counters() const { return counters_; }
  const Env& env(int i) const { return envs_.at(i); }
  const EpisodeInit& episode_init(int i) const { return init_.at(i); }

  // As DockingEnv: env i's next episodes (from reset() or the next autoreset) start from `init`.
  void set_fixed_init(int i, const EpisodeInit& init) {
    has_fixed_init_.at(i) = 1;
    fixed_init_.at(i) = init;
  }
  void clear_fixed_init(int i) { has_fixed_init_.at(i) = 0; }

 private:
  // One control step of env i, start to finish.
  void step_env(int i, const float* act, std::int64_t& nf, std::int64_t& cl, std::int64_t& dv,
                std::vector<EpisodeStats>& ended) {
    Env& e = envs_[i];

    // §6 action: non-finite -> 0, out of range -> clipped (both counted), then the shaft speed.
    float a[2];
    for (int j = 0; j < 2; ++j) {
      float x = act[j];
      if (!std::isfinite(x)) {
        x = 0.f;
        ++nf;
      } else if (std::abs(x) > 1.f) {
        x = x > 0.f ? 1.f : -1.f;
        ++cl;
      }
      a[j] = x;
      e.v.n_cmd[j] = x >= 0.f ? x * kc_.n_max : -x * kc_.n_min;
    }

    // Physics, with the non-finite (or absurdly large) state check after every substep.
    bool bad = false;
    for (int s = 0; s < substeps_; ++s) {
      aos_step<float>(kc_, e.v, h_sub_, instant_);
      float mag = std::abs(e.v.n[0]) + std::abs(e.v.n[1]);
      for (int k = 0; k < 6; ++k) mag += std::abs(e.v.eta[k]) + std::abs(e.v.nu[k]);
      bad |= !(mag < 1e30f);
    }
    dv += bad;

    // §7, §8 on the true state, with the double reference functions.
    const std::int32_t n = e.steps + 1;
    const double x = e.v.eta[0], y = e.v.eta[1], psi = e.v.eta[5], u = e.v.nu[0];
    const task::Errors er = task::errors(tc_, x, y, psi);
    const double da = std::abs(static_cast<double>(a[0]) - e.a_prev[0]) + std::abs(static_cast<double>(a[1]) - e.a_prev[1]);
    task::Reward rw = task::shaping(tc_, er, e.e_d_prev, u, n, da);
    Outcome out = Outcome::running;
    if (bad) out = Outcome::diverged;
    else if (task::docked(tc_, er, u)) out = Outcome::docked;
    else if (task::out_of_bounds(tc_, x, y)) out = Outcome::out_of_bounds;
    else if (n >= tc_.max_steps) out = Outcome::step_limit;
    if (bad) rw = task::Reward{};  // no shaping from a broken state, the failure penalty only
    rw.terminal = out == Outcome::running ? 0.0 : (out == Outcome::docked ? tc_.dock_bonus : tc_.fail_penalty);
    const double total = rw.total();
    e.terms = rw;
    reward_[i] = static_cast<float>(total);
    e.ret += total;
    if (!bad) e.e_d_prev = er.e_d;
    e.a_prev[0] = a[0];
    e.a_prev[1] = a[1];
    e.steps = n;
    e.outcome = out;
    terminated_[i] = out == Outcome::docked || out == Outcome::out_of_bounds || out == Outcome::diverged;
    truncated_[i] = out == Outcome::step_limit;

    float* row = obs_.data() + static_cast<std::size_t>(i) * D_;
    if (out == Outcome::running) {
      observe(i, row);
      return;
    }
    // Episode end: final observation (a diverged env's is its last finite one), stats, autoreset,
    // and the new episode's first observation.
    float* frow = final_obs_.data() + static_cast<std::size_t>(i) * D_;
    if (out == Outcome::diverged) std::copy_n(row, D_, frow);
    else observe(i, frow);
    ended.push_back(EpisodeStats{i, e.episode, e.ret, e.steps, out == Outcome::docked, static_cast<std::uint8_t>(out)});
    ++e.episode;
    begin_episode(i);
    observe(i, row);
  }

  // §2, §3 initial state of env i's next episode (the init stream draws of DockingEnv).
  void begin_episode(int i) {
    Env& e = envs_[i];
    EpisodeInit& in = init_[i];
    if (has_fixed_init_[i]) {
      in = fixed_init_[i];
    } else {
      in = task::draw_init(tc_, rng::Stream::make(seed_, static_cast<std::uint64_t>(i), e.episode, rng::kInit));
    }
    VesselT<float> v;
    v.eta[0] = static_cast<float>(in.x0);
    v.eta[1] = static_cast<float>(in.y0);
    v.eta[2] = static_cast<float>(eq_.z);
    v.eta[3] = static_cast<float>(eq_.phi);
    v.eta[4] = static_cast<float>(eq_.theta);
    v.eta[5] = static_cast<float>(in.psi0);
    v.nu[0] = static_cast<float>(in.u0);
    double a0 = 0.0;
    if (!instant_) {
      // Propellers at the speed that holds u0 in steady surge.
      const double thrust = model_.D_diag(0) * in.u0 + model_.p.mp * model_.p.g * std::sin(eq_.theta);
      const double nn = thrust > 0 ? std::sqrt(thrust / (2.0 * model_.p.k_pos)) : 0.0;
      v.n[0] = v.n[1] = static_cast<float>(nn);
      a0 = nn / model_.n_max;
    }
    v.n_cmd[0] = v.n_cmd[1] = v.n[0];
    v.cur_n = static_cast<float>(in.V_c * std::cos(in.beta_c));
    v.cur_e = static_cast<float>(in.V_c * std::sin(in.beta_c));
    e.v = v;
    e.steps = 0;
    e.ret = 0.0;
    e.a_prev[0] = e.a_prev[1] = static_cast<float>(a0);
    e.Vc = static_cast<float>(in.V_c);
    e.beta = static_cast<float>(in.beta_c);
    e.noise_key = rng::Stream::make(seed_, static_cast<std::uint64_t>(i), e.episode, rng::kSensor).key;
    e.e_d_prev = task::errors(tc_, v.eta[0], v.eta[1], v.eta[5]).e_d;
  }

  // Two standard normals from one 64-bit draw (Box–Muller on its two 24-bit halves, as DockingEnv).
  static void normal_pair(std::uint64_t b, float& z0, float& z1) {
    const float u1 = static_cast<float>(static_cast<std::int32_t>(b >> 40)) * 0x1.0p-24f;  // [0, 1)
    const float u2 = static_cast<float>(static_cast<std::int32_t>((b >> 8) & 0xffffff)) * 0x1.0p-24f;
    const float r = std::sqrt(-2.0f * std::log(1.0f - u1));
    const float ang = 6.28318530717958647692f * u2;
    z0 = r * std::cos(ang);
    z1 = r * std::sin(ang);
  }

  // §4 measurement of env i's state at its current step, §5 observation into `out`.
  void observe(int i, float* out) const {
    const Env& e = envs_[i];
    double x = e.v.eta[0], y = e.v.eta[1], psi = e.v.eta[5], u = e.v.nu[0], v = e.v.nu[1], r = e.v.nu[5];
    double Vc = e.Vc, beta = e.beta;
    if (noise_) {
      const rng::Stream st{e.noise_key};
      const std::uint64_t c = 4 * static_cast<std::uint64_t>(static_cast<std::uint32_t>(e.steps));
      float z0, z1;
      normal_pair(st.bits(c + 0), z0, z1);
      x += sigma_[0] * z0;
      y += sigma_[1] * z1;
      normal_pair(st.bits(c + 1), z0, z1);
      psi += sigma_[2] * z0;
      u += sigma_[3] * z1;
      normal_pair(st.bits(c + 2), z0, z1);
      v += sigma_[4] * z0;
      r += sigma_[5] * z1;
      if (tc_.measured_current) {
        normal_pair(st.bits(c + 3), z0, z1);
        Vc += sigma_[6] * z0;
        beta += sigma_[7] * z1;
      }
    }
    task::observation(tc_, x, y, psi, u, v, r, Vc, beta, e.steps, out);
  }

  TaskConfig cfg_;
  OtterModel model_;
  task::TaskConstants tc_;
  KernelConstants<float> kc_;
  Equilibrium eq_{};
  int n_ = 0, D_ = 0, threads_ = 1, substeps_ = 1;
  float h_sub_ = 0.f;
  bool instant_ = true, noise_ = true;
  double sigma_[8] = {};  // x, y, psi, u, v, r, V_c, beta_c (SI, radians)
  std::uint64_t seed_ = 0;

  std::vector<Env> envs_;
  // Cold per-env data (touched at episode starts only), apart as in DockingEnv.
  std::vector<EpisodeInit> init_;
  std::vector<std::uint8_t> has_fixed_init_;
  std::vector<EpisodeInit> fixed_init_;
  std::vector<float> obs_, final_obs_, reward_;
  std::vector<std::uint8_t> terminated_, truncated_;
  std::vector<EpisodeStats> finished_;
  std::vector<std::vector<EpisodeStats>> ended_by_thread_;
  InputCounters counters_;
};

}  // namespace otter::bench
