// DockingEnv's EnvSnapshot: the complete dynamic state as bytes, for bit-exact resume.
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
  // A value that must be the same in the env that loads the snapshot (e.g. the config).
  void same(std::string s, const char*) { vec(s, false); }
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
};

}  // namespace

template <class Archive>
void DockingEnv::serialize(Archive& ar) {
  std::uint64_t magic = kMagic;
  ar.pod(magic);
  if (magic != kMagic) bad("not a DockingEnv snapshot");
  ar.same(std::to_string(n_) + "x" + std::to_string(obs_dim_), "size");
  ar.same(to_toml(cfg_), "task config");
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
}

std::string DockingEnv::save_state() const {
  Writer w;
  const_cast<DockingEnv*>(this)->serialize(w);  // Writer only reads the members
  return std::move(w.out);
}

void DockingEnv::load_state(const std::string& bytes) {
  Reader check{bytes, false};
  serialize(check);
  if (check.pos != bytes.size()) bad("trailing bytes after the snapshot");
  Reader load{bytes, true};
  serialize(load);
}

}  // namespace otter
