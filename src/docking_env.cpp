// The batched docking environment (docs/docking-task.md), see docking_env.hpp for the contract.
#include "otter/docking_env.hpp"

#include <omp.h>

#include <algorithm>
#include <cmath>
#include <stdexcept>
#include <string>

#include "otter/rng.hpp"

namespace otter {

const char* to_string(Outcome o) {
  switch (o) {
    case Outcome::running: return "running";
    case Outcome::docked: return "docked";
    case Outcome::out_of_bounds: return "out_of_bounds";
    case Outcome::step_limit: return "step_limit";
    case Outcome::diverged: return "diverged";
  }
  return "unknown";
}

const char* reward_term_name(int term) {
  static const char* names[kNumRewardTerms] = {"r_ed", "r_ed_dot", "r_epsi", "r_u", "r_n", "r_adot", "terminal"};
  return term >= 0 && term < kNumRewardTerms ? names[term] : "unknown";
}

namespace {
// Draw indices within an episode's init stream.
enum InitDraw : std::uint64_t { kX0 = 0, kY0, kPsi0, kU0, kVc, kBeta };
// Normals per measurement (x, y, psi, u, v, r, V_c, beta_c).
constexpr std::uint64_t kNoisePerStep = 8;
}  // namespace

DockingEnv::DockingEnv(const TaskConfig& cfg, int num_envs, std::uint64_t seed, int threads)
    : cfg_(cfg), model_(make_model()) {
  validate(cfg_);
  if (num_envs < 1) throw std::invalid_argument("DockingEnv: num_envs must be >= 1");
  tc_ = task::TaskConstants::from(cfg_);
  kc_ = make_kernel_constants<float>(model_);
  opts_.h = cfg_.sim.h;
  opts_.substeps = cfg_.sim.substeps;
  opts_.propeller = cfg_.sim.propeller;
  eq_ = hydrostatic_equilibrium(model_);
  n_ = num_envs;
  obs_dim_ = tc_.obs_dim();
  set_threads(threads);

  state_.resize(n_);
  obs_.assign(static_cast<std::size_t>(n_) * obs_dim_, 0.f);
  final_obs_.assign(static_cast<std::size_t>(n_) * obs_dim_, 0.f);
  reward_.assign(n_, 0.f);
  for (auto& t : terms_) t.assign(n_, 0.f);
  terminated_.assign(n_, 0);
  truncated_.assign(n_, 0);
  outcome_.assign(n_, 0);
  steps_.assign(n_, 0);
  episode_.assign(n_, 0);
  ret_.assign(n_, 0.0);
  e_d_prev_.assign(n_, 0.0);
  for (int j = 0; j < 2; ++j) {
    a_cur_[j].assign(n_, 0.f);
    a_prev_[j].assign(n_, 0.f);
  }
  init_.assign(n_, EpisodeInit{});
  has_fixed_init_.assign(n_, 0);
  fixed_init_.assign(n_, EpisodeInit{});
  ended_.assign(n_, EpisodeStats{});
  finished_.reserve(n_);
  reset(seed);
}

DockingEnv::~DockingEnv() = default;

void DockingEnv::set_threads(int threads) {
  threads_ = threads > 0 ? threads : omp_get_max_threads();
}

double DockingEnv::action_to_n(double a) const { return a >= 0 ? a * model_.n_max : -a * model_.n_min; }

void DockingEnv::set_fixed_init(int env, const EpisodeInit& init) {
  if (env < 0 || env >= n_) throw std::out_of_range("DockingEnv::set_fixed_init: env out of range");
  has_fixed_init_[env] = 1;
  fixed_init_[env] = init;
}

void DockingEnv::clear_fixed_init(int env) {
  if (env < 0 || env >= n_) throw std::out_of_range("DockingEnv::clear_fixed_init: env out of range");
  has_fixed_init_[env] = 0;
}

void DockingEnv::set_true_state(int env, const VesselState& s) {
  if (env < 0 || env >= n_) throw std::out_of_range("DockingEnv::set_true_state: env out of range");
  state_.set_vessel(env, s);
}

void DockingEnv::reset(std::uint64_t seed) {
  seed_ = seed;
  counters_ = InputCounters{};
  finished_.clear();
  std::fill(episode_.begin(), episode_.end(), 0);
  std::fill(terminated_.begin(), terminated_.end(), 0);
  std::fill(truncated_.begin(), truncated_.end(), 0);
  std::fill(outcome_.begin(), outcome_.end(), 0);
  std::fill(reward_.begin(), reward_.end(), 0.f);
  for (auto& t : terms_) std::fill(t.begin(), t.end(), 0.f);
  for (int i = 0; i < n_; ++i) {
    begin_episode(i);
    observe(i, obs_.data() + static_cast<std::size_t>(i) * obs_dim_);
  }
}

void DockingEnv::begin_episode(int i) {
  EpisodeInit& in = init_[i];
  if (has_fixed_init_[i]) {
    in = fixed_init_[i];
  } else {
    // §2 initial state, §3 current: uniform, from env i's init stream for this episode.
    const rng::Stream s = rng::Stream::make(seed_, static_cast<std::uint64_t>(i), episode_[i], rng::kInit);
    const InitConfig& c = cfg_.init;
    in.x0 = s.uniform(kX0, c.x0_min, c.x0_max);
    in.y0 = s.uniform(kY0, c.y0_min, c.y0_max);
    const double span = task::deg2rad(c.psi0_span_deg);
    in.psi0 = in.y0 < 0 ? s.uniform(kPsi0, tc_.psi_d - span, tc_.psi_d) : s.uniform(kPsi0, tc_.psi_d, tc_.psi_d + span);
    in.u0 = s.uniform(kU0, c.u0_min, c.u0_max);
    if (cfg_.current.enabled) {
      in.V_c = s.uniform(kVc, cfg_.current.speed_min, cfg_.current.speed_max);
      in.beta_c = task::deg2rad(s.uniform(kBeta, cfg_.current.dir_min_deg, cfg_.current.dir_max_deg));
    } else {
      in.V_c = 0.0;
      in.beta_c = 0.0;
    }
  }
  // Start at the hydrostatic equilibrium in heave, roll and pitch (§1), moving at u0.
  VesselState v;
  v.eta[0] = in.x0;
  v.eta[1] = in.y0;
  v.eta[2] = eq_.z;
  v.eta[3] = eq_.phi;
  v.eta[4] = eq_.theta;
  v.eta[5] = in.psi0;
  v.nu[0] = in.u0;
  double a0 = 0.0;
  if (cfg_.sim.propeller == PropellerModel::lag) {
    // Propellers at the speed that holds u0 in steady surge: 2 T(n) = D11 u0 + m_p g sin(theta).
    const double thrust = model_.D_diag(0) * in.u0 + model_.p.mp * model_.p.g * std::sin(eq_.theta);
    const double n = thrust > 0 ? std::sqrt(thrust / (2.0 * model_.p.k_pos)) : 0.0;
    v.n_act[0] = v.n_act[1] = n;
    a0 = n / model_.n_max;
  }
  state_.set_vessel(i, v);
  state_.set_current(i, in.V_c, in.beta_c);
  state_.n_cmd[0][i] = state_.n_cmd[1][i] = static_cast<float>(v.n_act[0]);
  steps_[i] = 0;
  ret_[i] = 0.0;
  a_prev_[0][i] = a_prev_[1][i] = static_cast<float>(a0);
  const VesselState f = state_.vessel(i);  // as stored (float)
  e_d_prev_[i] = task::errors(tc_, f.eta[0], f.eta[1], f.eta[5]).e_d;
}

void DockingEnv::observe(int i, float* row) const {
  double x = state_.eta[0][i], y = state_.eta[1][i], psi = state_.eta[5][i];
  double u = state_.nu[0][i], v = state_.nu[1][i], r = state_.nu[5][i];
  double Vc = init_[i].V_c, beta = init_[i].beta_c;
  const SensorConfig& s = cfg_.sensors;
  if (s.enabled) {
    // §4 white Gaussian noise, keyed by (seed, env, episode, step).
    const rng::Stream st = rng::Stream::make(seed_, static_cast<std::uint64_t>(i), episode_[i], rng::kSensor);
    const std::uint64_t b = kNoisePerStep * static_cast<std::uint64_t>(steps_[i]);
    x += s.sigma_pos * st.normal(b + 0);
    y += s.sigma_pos * st.normal(b + 1);
    psi += task::deg2rad(s.sigma_psi_deg) * st.normal(b + 2);
    u += s.sigma_u * st.normal(b + 3);
    v += s.sigma_v * st.normal(b + 4);
    r += task::deg2rad(s.sigma_r_deg_s) * st.normal(b + 5);
    if (tc_.measured_current) {
      Vc += s.sigma_current_speed * st.normal(b + 6);
      beta += task::deg2rad(s.sigma_current_dir_deg) * st.normal(b + 7);
    }
  }
  task::observation(tc_, x, y, psi, u, v, r, Vc, beta, steps_[i], row);
}

void DockingEnv::task_step(int i) {
  const int n = ++steps_[i];
  const bool diverged = state_.nonfinite[i] != 0;
  const double x = state_.eta[0][i], y = state_.eta[1][i], psi = state_.eta[5][i], u = state_.nu[0][i];
  Outcome out = Outcome::running;
  task::Reward rw{};
  if (diverged) {
    out = Outcome::diverged;  // no shaping from a broken state; the failure penalty only
    rw.terminal = tc_.fail_penalty;
  } else {
    const task::Errors e = task::errors(tc_, x, y, psi);
    const double da = std::abs(a_cur_[0][i] - a_prev_[0][i]) + std::abs(a_cur_[1][i] - a_prev_[1][i]);
    rw = task::shaping(tc_, e, e_d_prev_[i], u, n, da);
    if (task::docked(tc_, e, u)) {
      out = Outcome::docked;
      rw.terminal = tc_.dock_bonus;
    } else if (task::out_of_bounds(tc_, x, y)) {
      out = Outcome::out_of_bounds;
      rw.terminal = tc_.fail_penalty;
    } else if (n >= tc_.max_steps) {
      out = Outcome::step_limit;
      rw.terminal = tc_.fail_penalty;
    }
    e_d_prev_[i] = e.e_d;
  }
  const double total = rw.total();
  terms_[kRed][i] = static_cast<float>(rw.ed);
  terms_[kRedDot][i] = static_cast<float>(rw.ed_dot);
  terms_[kRepsi][i] = static_cast<float>(rw.epsi);
  terms_[kRu][i] = static_cast<float>(rw.u);
  terms_[kRn][i] = static_cast<float>(rw.n);
  terms_[kRadot][i] = static_cast<float>(rw.adot);
  terms_[kTerminal][i] = static_cast<float>(rw.terminal);
  reward_[i] = static_cast<float>(total);
  ret_[i] += total;
  a_prev_[0][i] = a_cur_[0][i];
  a_prev_[1][i] = a_cur_[1][i];

  outcome_[i] = static_cast<std::uint8_t>(out);
  terminated_[i] = out == Outcome::docked || out == Outcome::out_of_bounds || out == Outcome::diverged;
  truncated_[i] = out == Outcome::step_limit;
  float* row = obs_.data() + static_cast<std::size_t>(i) * obs_dim_;
  if (out == Outcome::running) {
    observe(i, row);
    return;
  }
  float* frow = final_obs_.data() + static_cast<std::size_t>(i) * obs_dim_;
  if (diverged) {
    std::copy(row, row + obs_dim_, frow);  // the last finite observation
  } else {
    observe(i, frow);
  }
  ended_[i] = EpisodeStats{i, episode_[i], ret_[i], n, out};
  ++episode_[i];
  begin_episode(i);
  observe(i, row);
}

void DockingEnv::step(const float* actions, std::size_t count) {
  if (count != static_cast<std::size_t>(n_) * 2) {
    throw std::invalid_argument("DockingEnv::step: expected " + std::to_string(n_) + " x 2 actions, got " +
                                std::to_string(count) + " values");
  }
  if (actions == nullptr) throw std::invalid_argument("DockingEnv::step: null action buffer");
  const int nb = state_.blocks();
  std::int64_t nonfinite = 0, clipped = 0, diverged = 0;
  const float n_max = kc_.n_max, n_min = kc_.n_min;

#pragma omp parallel num_threads(threads_) reduction(+ : nonfinite, clipped, diverged)
  {
    // One pass over a contiguous range of whole blocks per thread: actions -> physics -> task.
    const int t = omp_get_thread_num(), nt = omp_get_num_threads();
    const int b0 = static_cast<int>(static_cast<long long>(nb) * t / nt);
    const int b1 = static_cast<int>(static_cast<long long>(nb) * (t + 1) / nt);
    const int i0 = b0 * kBlock, i1 = std::min(b1 * kBlock, n_);
    for (int i = i0; i < i1; ++i) {
      for (int j = 0; j < 2; ++j) {
        float a = actions[2 * static_cast<std::size_t>(i) + j];
        // §6: non-finite -> 0, out of range -> clipped; both counted.
        if (!std::isfinite(a)) {
          a = 0.f;
          ++nonfinite;
        } else if (a > 1.f || a < -1.f) {
          a = a > 1.f ? 1.f : -1.f;
          ++clipped;
        }
        a_cur_[j][i] = a;
        state_.n_cmd[j][i] = a >= 0.f ? a * n_max : -a * n_min;
      }
    }
    step_blocks(kc_, state_, opts_, b0, b1);
    for (int i = i0; i < i1; ++i) {
      diverged += state_.nonfinite[i];
      task_step(i);
    }
  }
  counters_.nonfinite_actions += nonfinite;
  counters_.clipped_actions += clipped;
  counters_.diverged += diverged;
  finished_.clear();
  for (int i = 0; i < n_; ++i) {
    if (outcome_[i] != 0) finished_.push_back(ended_[i]);
  }
}

}  // namespace otter
