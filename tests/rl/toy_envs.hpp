// Small VecEnvs for the learner's tests: fast, deterministic (counter-based RNG keyed by
// (seed, env, episode)), with same-step autoreset and EnvSnapshot support, like DockingEnv.
#pragma once

#include <cmath>
#include <cstdint>
#include <cstring>
#include <stdexcept>
#include <string>
#include <vector>

#include "otter/rng.hpp"
#include "otter/vec_env.hpp"
#include "otter_rl/env_snapshot.hpp"

namespace otter::rl::toy {

using rng::splitmix64;
// Uniform in [lo, hi) from (seed, env, episode, k).
inline double uniform(std::uint64_t seed, int env, std::int64_t ep, int k, double lo, double hi) {
  std::uint64_t h = splitmix64(splitmix64(splitmix64(splitmix64(seed) ^ static_cast<std::uint64_t>(env)) ^
                                  static_cast<std::uint64_t>(ep)) ^ static_cast<std::uint64_t>(k));
  return lo + (hi - lo) * static_cast<double>(h >> 11) * (1.0 / 9007199254740992.0);
}

// Base with the buffers, bookkeeping and snapshot shared by the toy tasks. A task implements
// begin(i) (draw the initial state of env i's episode) and advance(i, a, reward, term) (one step).
class ToyEnvBase : public VecEnv, public EnvSnapshot {
 public:
  ToyEnvBase(int n, int obs_dim, int act_dim, int state_dim, int max_steps)
      : n_(n), od_(obs_dim), ad_(act_dim), sd_(state_dim), max_steps_(max_steps),
        obs_(n * obs_dim), final_obs_(n * obs_dim), rew_(n), term_(n), trunc_(n), s_(n * state_dim),
        step_(n), ep_(n), ret_(n) {}
  int num_envs() const override { return n_; }
  int obs_dim() const override { return od_; }
  int act_dim() const override { return ad_; }
  void reset(std::uint64_t seed) override {
    seed_ = seed;
    for (int i = 0; i < n_; ++i) {
      ep_[i] = 0;
      start(i);
    }
    std::fill(rew_.begin(), rew_.end(), 0.f);
    std::fill(term_.begin(), term_.end(), 0);
    std::fill(trunc_.begin(), trunc_.end(), 0);
    fin_.clear();
  }
  void step(const float* a, std::size_t count) override {
    if (count != static_cast<std::size_t>(n_ * ad_)) throw std::invalid_argument("toy env: bad action count");
    fin_.clear();
    for (int i = 0; i < n_; ++i) {
      bool term = false;
      double r = advance(i, a + i * ad_, term);
      rew_[i] = static_cast<float>(r);
      ret_[i] += r;
      ++step_[i];
      const bool trunc = !term && step_[i] >= max_steps_;
      term_[i] = term;
      trunc_[i] = trunc;
      if (term || trunc) {
        write_obs(i, &final_obs_[i * od_]);
        fin_.push_back({i, ep_[i], ret_[i], step_[i], term && success_(i), 0});
        ++ep_[i];
        start(i);
      } else {
        write_obs(i, &obs_[i * od_]);
      }
    }
  }
  const float* obs() const override { return obs_.data(); }
  const float* final_obs() const override { return final_obs_.data(); }
  const float* reward() const override { return rew_.data(); }
  const std::uint8_t* terminated() const override { return term_.data(); }
  const std::uint8_t* truncated() const override { return trunc_.data(); }
  const std::vector<EpisodeStats>& finished() const override { return fin_; }

  std::string save_state() const override {
    std::string b;
    auto put = [&](const void* p, std::size_t n) { b.append(static_cast<const char*>(p), n); };
    put(&seed_, sizeof seed_);
    put(obs_.data(), obs_.size() * 4);
    put(s_.data(), s_.size() * 8);
    put(step_.data(), step_.size() * 4);
    put(ep_.data(), ep_.size() * 8);
    put(ret_.data(), ret_.size() * 8);
    return b;
  }
  void load_state(const std::string& b) override {
    if (b.size() != save_state().size()) throw std::invalid_argument("toy env: snapshot size mismatch");
    const char* p = b.data();
    auto get = [&](void* d, std::size_t n) { std::memcpy(d, p, n); p += n; };
    get(&seed_, sizeof seed_);
    get(obs_.data(), obs_.size() * 4);
    get(s_.data(), s_.size() * 8);
    get(step_.data(), step_.size() * 4);
    get(ep_.data(), ep_.size() * 8);
    get(ret_.data(), ret_.size() * 8);
  }

 protected:
  virtual void begin(int i) = 0;
  virtual double advance(int i, const float* a, bool& terminated) = 0;
  virtual void write_obs(int i, float* row) const = 0;
  virtual bool success_(int i) const { return true; }
  double* state(int i) { return &s_[i * sd_]; }
  const double* state(int i) const { return &s_[i * sd_]; }
  double rnd(int i, int k, double lo, double hi) const { return uniform(seed_, i, ep_[i], k, lo, hi); }
  int episode_step(int i) const { return step_[i]; }
  void set_episode_step(int i, int s) { step_[i] = s; }
  std::int64_t episode(int i) const { return ep_[i]; }

 private:
  void start(int i) {
    step_[i] = 0;
    ret_[i] = 0;
    begin(i);
    write_obs(i, &obs_[i * od_]);
  }
  int n_, od_, ad_, sd_, max_steps_;
  std::uint64_t seed_ = 0;
  std::vector<float> obs_, final_obs_, rew_;
  std::vector<std::uint8_t> term_, trunc_;
  std::vector<double> s_;
  std::vector<int> step_;
  std::vector<std::int64_t> ep_;
  std::vector<double> ret_;
  std::vector<EpisodeStats> fin_;
};

// 1-D point mass (double integrator) to the origin: x'' = a, a in [-1, 1], dt = 0.1 s, walls at
// |x| = 2 (the mass stops there). Start x ~ U[-1, 1] m, v ~ U[-0.5, 0.5] m/s. Reward -|x| per
// step; docked (terminated) when |x| < 0.1 and |v| < 0.2; 100-step limit. obs = [x, v].
// A random policy scores about -40 to -80, a good one about -3.
class PointMass final : public ToyEnvBase {
 public:
  explicit PointMass(int n) : ToyEnvBase(n, 2, 1, 2, 100) {}

 protected:
  void begin(int i) override {
    state(i)[0] = rnd(i, 0, -1.0, 1.0);
    state(i)[1] = rnd(i, 1, -0.5, 0.5);
  }
  double advance(int i, const float* a, bool& term) override {
    double* s = state(i);
    const double u = std::isfinite(a[0]) ? std::fmax(-1.0, std::fmin(1.0, a[0])) : 0.0;
    s[1] += 0.1 * u;
    s[0] += 0.1 * s[1];
    if (std::fabs(s[0]) > 2.0) {
      s[0] = std::copysign(2.0, s[0]);
      s[1] = 0.0;
    }
    term = std::fabs(s[0]) < 0.1 && std::fabs(s[1]) < 0.2;
    return -std::fabs(s[0]);
  }
  void write_obs(int i, float* row) const override {
    row[0] = static_cast<float>(state(i)[0]);
    row[1] = static_cast<float>(state(i)[1]);
  }
};

// Infinite-horizon task cut by a time limit: reward 1 every step, never terminates, truncated
// after `limit` steps. obs = [a random feature in [-1, 1] fixed per episode]. The true value of
// every state is 1 / (1 - gamma). Env i's first episode starts `i % limit` steps in, so
// truncations are spread over time.
class ConstantReward final : public ToyEnvBase {
 public:
  ConstantReward(int n, int limit) : ToyEnvBase(n, 1, 1, 1, limit), limit_(limit) {}
  void reset(std::uint64_t seed) override {
    ToyEnvBase::reset(seed);
    for (int i = 0; i < num_envs(); ++i) set_episode_step(i, i % limit_);
  }

 protected:
  void begin(int i) override { state(i)[0] = rnd(i, 0, -1.0, 1.0); }
  double advance(int, const float*, bool& term) override {
    term = false;
    return 1.0;
  }
  void write_obs(int i, float* row) const override { row[0] = static_cast<float>(state(i)[0]); }

 private:
  int limit_;
};

}  // namespace otter::rl::toy
