// DockingEnv's EnvSnapshot: the complete dynamic state as bytes, for bit-exact resume.
#include <cmath>
#include <cstring>
#include <stdexcept>
#include <string>
#include <type_traits>

#include "otter/docking_env.hpp"

namespace otter {

namespace {

constexpr std::uint64_t kMagic = 0x314e5356454e544fULL;  // "OTNEVSN1"

[[noreturn]] void bad(const std::string& why) {
  throw std::invalid_argument("DockingEnv::load_state: " + why);
}

// Appends trivially copyable values and vectors (size first).
struct Writer {
  std::string out;
  template <class T> void pod(T& v) {
    static_assert(std::is_trivially_copyable_v<T>);
    out.append(reinterpret_cast<const char*>(&v), sizeof(T));
  }
  // fixed: the size follows the env's config and size (checked on load).
  template <class V> void vec(V& v, bool /*fixed*/ = true) {
    static_assert(std::is_trivially_copyable_v<typename V::value_type>);
    std::uint64_t n = v.size();
    pod(n);
    out.append(reinterpret_cast<const char*>(v.data()), v.size() * sizeof(typename V::value_type));
  }
  // EpisodeStats has padding (after env, and after outcome): write each record from a zeroed copy,
  // so that the snapshot's bytes depend on the values alone (uninitialised padding made two saves
  // of the same state differ, and sanitizers flag writing it).
  void vec(std::vector<EpisodeStats>& v, bool /*fixed*/ = true) {
    std::uint64_t n = v.size();
    pod(n);
    for (const EpisodeStats& e : v) {
      EpisodeStats z;
      std::memset(static_cast<void*>(&z), 0, sizeof z);
      z.env = e.env;
      z.episode = e.episode;
      z.ret = e.ret;
      z.length = e.length;
      z.success = e.success;
      z.outcome = e.outcome;
      out.append(reinterpret_cast<const char*>(&z), sizeof z);
    }
  }
  // A value that must be the same in the env that loads the snapshot (e.g. the size).
  void same(std::string s, const char*) { vec(s, false); }
  void config(const TaskConfig& c) {
    std::string s = to_toml(c);
    vec(s, false);
  }
};

// Reads what Writer wrote. With apply == false it only checks, so that a bad snapshot leaves the
// env unchanged.
struct Reader {
  const std::string& in;
  bool apply;
  std::size_t pos = 0;

  const char* take(std::size_t n) {
    if (n > in.size() - pos) bad("snapshot truncated");
    const char* p = in.data() + pos;
    pos += n;
    return p;
  }
  template <class T> void pod(T& v) {
    const char* p = take(sizeof(T));
    if (apply) std::memcpy(&v, p, sizeof(T));
  }
  template <class V> void vec(V& v, bool fixed = true) {
    using E = typename V::value_type;
    std::uint64_t n = 0;
    std::memcpy(&n, take(sizeof n), sizeof n);
    if (fixed && n != v.size()) {
      bad("snapshot is of another env (an array of " + std::to_string(n) + " where this env has " +
          std::to_string(v.size()) + ")");
    }
    if (n > (in.size() - pos) / sizeof(E)) bad("snapshot truncated");
    const char* p = take(n * sizeof(E));
    if (apply) {
      v.resize(n);
      std::memcpy(static_cast<void*>(v.data()), p, n * sizeof(E));
    }
  }
  void same(std::string s, const char* what) {
    std::string got;
    const bool a = apply;
    apply = true;
    vec(got, false);
    apply = a;
    if (got != s) bad(std::string("snapshot has another ") + what);
  }
  // The task config compares by value, so that a snapshot written before a key was added (its
  // TOML without the key, which then has its default) still loads.
  void config(const TaskConfig& c) {
    std::string got;
    const bool a = apply;
    apply = true;
    vec(got, false);
    apply = a;
    bool ok = false;
    try {
      ok = parse_task_config(got, "snapshot") == c;
    } catch (const ConfigError&) {
    }
    if (!ok) bad("snapshot has another task config");
  }
};

}  // namespace

template <class Archive>
void DockingEnv::serialize(Archive& ar) {
  std::uint64_t magic = kMagic;
  ar.pod(magic);
  if (magic != kMagic) bad("not a DockingEnv snapshot");
  ar.same(std::to_string(n_) + "x" + std::to_string(obs_dim_), "size");
  ar.config(cfg_);
  ar.pod(seed_);
  for (auto& a : state_.eta) ar.vec(a);
  for (auto& a : state_.nu) ar.vec(a);
  for (auto& a : state_.n_act) ar.vec(a);
  for (auto& a : state_.n_cmd) ar.vec(a);
  ar.vec(state_.cur_n);
  ar.vec(state_.cur_e);
  ar.vec(state_.nonfinite);
  ar.vec(obs_);
  ar.vec(final_obs_);
  ar.vec(reward_);
  for (auto& t : terms_) ar.vec(t);
  ar.vec(terminated_);
  ar.vec(truncated_);
  ar.vec(outcome_);
  ar.vec(finished_, false);
  ar.vec(steps_);
  ar.vec(episode_);
  ar.vec(ret_);
  ar.vec(e_d_prev_);
  for (auto& a : a_cur_) ar.vec(a);
  for (auto& a : a_prev_) ar.vec(a);
  ar.vec(noise_key_);
  ar.vec(Vc_);
  ar.vec(beta_);
  ar.vec(init_);
  ar.vec(has_fixed_init_);
  ar.vec(fixed_init_);
  ar.vec(ended_);
  ar.vec(final_state_);
  ar.vec(final_command_);
  ar.pod(counters_);
  // The features' own state, only where the config has them on (so that the snapshots of the
  // thesis's cases keep their layout).
  if (collision_ != CollisionMode::off) {
    ar.vec(in_collision_);
    ar.vec(coll_);
    ar.vec(final_coll_);
  }
  if (varying_current_) {
    ar.vec(Vc0_);
    ar.vec(beta0_);
    ar.vec(current_key_);
  }
  if (randomize_) {
    ar.vec(factors_);
    ar.vec(lanes_.v);
  }
  if (nav_) {
    for (auto& a : nav_pos_) ar.vec(a);
    ar.vec(nav_rej_);
  }
  if (faults_) {
    ar.vec(f_key_);
    ar.vec(f_flags_);
    for (auto& a : f_hold_) ar.vec(a);
    for (auto& a : f_bias_) ar.vec(a);
    ar.vec(f_ring_);
    ar.vec(f_rec_);
    ar.vec(final_f_rec_);
    ar.vec(final_f_flags_);
  }
}

std::string DockingEnv::save_state() const {
  Writer w;
  const_cast<DockingEnv*>(this)->serialize(w);  // Writer only reads the members
  return std::move(w.out);
}

namespace {
template <class V> bool all_finite(const V& v) {
  for (const auto& x : v)
    if (!std::isfinite(x)) return false;
  return true;
}
bool finite_init(const EpisodeInit& e) {
  return std::isfinite(e.x0) && std::isfinite(e.y0) && std::isfinite(e.psi0) && std::isfinite(e.u0) &&
         std::isfinite(e.V_c) && std::isfinite(e.beta_c);
}
}  // namespace

// The values a step relies on, beyond the layout checked by serialize(): "" if they are valid,
// else what is wrong. The true state itself may hold anything (a non-finite or huge state ends its
// episode as diverged in the next step, as after set_true_state).
std::string DockingEnv::snapshot_problem() const {
  const int ms = tc_.max_steps;
  for (int i = 0; i < padded_; ++i) {
    if (steps_[i] < 0 || steps_[i] > ms)
      return "episode step " + std::to_string(steps_[i]) + " of env " + std::to_string(i) + " outside [0, " +
             std::to_string(ms) + "]";
    if (terminated_[i] > 1 || truncated_[i] > 1) return "a terminated/truncated flag other than 0 or 1";
    if (outcome_[i] > static_cast<std::uint8_t>(kLastOutcome)) return "an unknown outcome code";
    if (in_collision_[i] > 1) return "a collision flag other than 0 or 1";
    if (!std::isfinite(Vc0_[i]) || !std::isfinite(beta0_[i])) return "a non-finite current draw";
    // The varying current's draw and direction, as set_fixed_init() takes them (float angle wrapping).
    if (varying_current_ && (std::fabs(beta0_[i]) > 1e5f || std::fabs(beta_[i]) > 1e5f || std::fabs(Vc0_[i]) > 1e5f))
      return "a current draw or direction beyond 1e5";
    if (!std::isfinite(ret_[i])) return "a non-finite episode return";
    for (int k = 0; k < 2; ++k)
      if (!std::isfinite(a_cur_[k][i]) || !std::isfinite(a_prev_[k][i])) return "a non-finite previous action";
    if (!std::isfinite(Vc_[i]) || !std::isfinite(beta_[i])) return "a non-finite current";
  }
  for (int i = 0; i < n_; ++i) {
    if (episode_[i] < 0) return "a negative episode index";
    if (has_fixed_init_[i] > 1) return "a fixed-init flag other than 0 or 1";
    if (!finite_init(init_[i]) || !finite_init(fixed_init_[i])) return "non-finite initial conditions";
  }
  if (!all_finite(reward_)) return "a non-finite reward";
  for (const auto& t : terms_)
    if (!all_finite(t)) return "a non-finite reward term";
  if (!all_finite(obs_) || !all_finite(final_obs_)) return "a non-finite observation";
  if (!all_finite(e_d_prev_)) return "a non-finite previous distance";
  for (const auto* list : {&finished_, &ended_}) {
    for (const EpisodeStats& e : *list) {
      if (list == &finished_ && (e.env < 0 || e.env >= n_)) return "a finished episode of an env out of range";
      // The success flag came in as a byte: a bool of any other value than 0 or 1 is UB to read.
      std::uint8_t success = 0;
      static_assert(sizeof(e.success) == 1);
      std::memcpy(&success, &e.success, 1);
      if (e.episode < 0 || e.length < 0 || e.length > ms || !std::isfinite(e.ret) || success > 1 ||
          e.outcome > static_cast<std::uint8_t>(kLastOutcome))
        return "an impossible finished-episode record";
    }
  }
  for (const auto* list : {&coll_, &final_coll_}) {
    for (const CollisionRecord& r : *list) {
      if (r.count < 0 || r.step < -1 || r.step > ms || (r.count > 0) != (r.step >= 0) || !std::isfinite(r.speed) ||
          r.speed < 0 || !std::isfinite(r.x) || !std::isfinite(r.y))
        return "an impossible collision record";
    }
  }
  if (randomize_) {
    for (const ModelFactors& f : factors_) {
      const double v[] = {f.payload_mass, f.payload_dx, f.payload_dy, f.damping, f.thrust_left, f.thrust_right};
      for (double x : v)
        if (!std::isfinite(x)) return "a non-finite model factor";
      if (f.payload_mass < 0 || f.damping <= 0 || f.thrust_left <= 0 || f.thrust_right <= 0)
        return "an impossible model factor";
    }
    if (!all_finite(lanes_.v)) return "a non-finite per-env model constant";
  }
  if (nav_) {
    for (int i = 0; i < padded_; ++i) {
      if (!std::isfinite(nav_pos_[0][i]) || !std::isfinite(nav_pos_[1][i])) return "a non-finite navigation estimate";
      if (nav_rej_[i] < 0 || nav_rej_[i] > nav_rej_max_) return "an impossible navigation rejection count";
    }
  }
  if (faults_) {
    // A held or biased measurement is observed as it is: it must be finite (a fault never makes a
    // non-finite observation). The delay line may hold anything: a slot is read only after this
    // episode wrote it, and a non-finite true state ends its episode as diverged anyway.
    for (int i = 0; i < padded_; ++i) {
      if (f_flags_[i] < 0 || f_flags_[i] >= (1 << kNumFaultKinds)) return "an unknown sensor-fault flag";
      for (const auto& a : f_hold_)
        if (!std::isfinite(a[i])) return "a non-finite held measurement";
      for (const auto& a : f_bias_)
        if (!std::isfinite(a[i])) return "a non-finite position bias";
    }
    for (const auto* list : {&f_rec_, &final_f_rec_})
      for (const FaultRecord& r : *list)
        for (int k = 0; k < kNumFaultKinds; ++k)
          if (r.events[k] < 0 || r.steps[k] < 0 || r.events[k] > ms + 1 || r.steps[k] > ms + 1)
            return "an impossible sensor-fault record";
    for (std::uint32_t f : final_f_flags_)
      if (f >= (1u << kNumFaultKinds)) return "an unknown sensor-fault flag";
  }
  if (counters_.nonfinite_actions < 0 || counters_.clipped_actions < 0 || counters_.diverged < 0)
    return "a negative input counter";
  return {};
}

void DockingEnv::load_state(const std::string& bytes) {
  Reader check{bytes, false};
  serialize(check);
  if (check.pos != bytes.size()) bad("trailing bytes after the snapshot");
  // Load, check the values, and put the previous state back if they are impossible (so that a bad
  // snapshot leaves the env unchanged).
  const std::string previous = save_state();
  Reader load{bytes, true};
  serialize(load);
  const std::string problem = snapshot_problem();
  if (!problem.empty()) {
    Reader restore{previous, true};
    serialize(restore);
    bad(problem);
  }
  observe_true_all();  // a function of the loaded state (not in the snapshot)
}

}  // namespace otter
