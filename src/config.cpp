// Strict TOML configuration (include/otter/config.hpp).
//
// Every field is listed once, in visit_task() and visit_learner(); that list drives parsing,
// to_toml(), validate() and operator==. Adding a field to a struct in config.hpp means adding one
// line there (the static_asserts on the struct sizes below are the reminder).
#include "otter/config.hpp"

#include <toml++/toml.h>

#include <algorithm>
#include <charconv>
#include <climits>
#include <cmath>
#include <cstdio>
#include <cstring>
#include <fstream>
#include <limits>
#include <map>
#include <set>
#include <sstream>
#include <utility>

namespace otter {
namespace {

// ---- The field list ---------------------------------------------------------------------------

// Per-field value rules checked by validate(). Doubles are always checked for finiteness; ranges
// between fields (min <= max) are in check_ranges().
enum class Rule {
  any,
  positive,    // > 0
  nonneg,      // >= 0
  at_least_1,  // >= 1
  gamma,       // (0, 1]
  unit,        // [0, 1]
  frac,        // [0, 1)
  offset,      // [0, 0.5]
  activation,  // "tanh" or "relu"
  kernel,      // "fused" or "torch"
  layers,      // non-empty list of positive sizes
  algo,        // one of learner_names()
  noise,       // "gaussian" or "param"
  seed,        // 0 ... 2^63 - 1 (TOML integers are signed 64-bit)
};

// v(dotted_key, rule, cs.field...) for every field, in file order. Called with one config
// (parse, emit, validate) or two (==). The key is the field's own name, stringised.
#define OTTER_F(tbl, key, rule) v(#tbl "." #key, Rule::rule, cs.tbl.key...)

template <class V, class... C>
void visit_task(V&& v, C&... cs) {
  v("name", Rule::any, cs.name...);

  OTTER_F(sim, h, positive);
  OTTER_F(sim, substeps, at_least_1);
  OTTER_F(sim, propeller, any);
  OTTER_F(sim, max_steps, at_least_1);

  OTTER_F(world, x_min, any);
  OTTER_F(world, x_max, any);
  OTTER_F(world, y_min, any);
  OTTER_F(world, y_max, any);
  OTTER_F(world, x_d, any);
  OTTER_F(world, y_d, any);
  OTTER_F(world, psi_d_deg, any);

  OTTER_F(init, x0_min, any);
  OTTER_F(init, x0_max, any);
  OTTER_F(init, y0_min, any);
  OTTER_F(init, y0_max, any);
  OTTER_F(init, psi0_span_deg, nonneg);
  OTTER_F(init, u0_min, any);
  OTTER_F(init, u0_max, any);
  OTTER_F(init, psi0_by_side, any);

  OTTER_F(current, enabled, any);
  OTTER_F(current, speed_min, nonneg);
  OTTER_F(current, speed_max, nonneg);
  OTTER_F(current, dir_min_deg, any);
  OTTER_F(current, dir_max_deg, any);
  OTTER_F(current, model, any);
  OTTER_F(current, speed_sigma, nonneg);
  OTTER_F(current, speed_tau_s, positive);
  OTTER_F(current, speed_limit, positive);
  OTTER_F(current, dir_sigma_deg, nonneg);
  OTTER_F(current, dir_tau_s, positive);

  OTTER_F(sensors, enabled, any);
  OTTER_F(sensors, sigma_pos, nonneg);
  OTTER_F(sensors, sigma_psi_deg, nonneg);
  OTTER_F(sensors, sigma_u, nonneg);
  OTTER_F(sensors, sigma_v, nonneg);
  OTTER_F(sensors, sigma_r_deg_s, nonneg);
  OTTER_F(sensors, sigma_current_speed, nonneg);
  OTTER_F(sensors, sigma_current_dir_deg, nonneg);

  OTTER_F(faults, enabled, any);
  OTTER_F(faults, pos_dropout_rate, nonneg);
  OTTER_F(faults, pos_dropout_mean_s, positive);
  OTTER_F(faults, pos_outlier_prob, unit);
  OTTER_F(faults, pos_outlier_size, nonneg);
  OTTER_F(faults, pos_bias_sigma, nonneg);
  OTTER_F(faults, pos_delay_steps, nonneg);
  OTTER_F(faults, psi_freeze_rate, nonneg);
  OTTER_F(faults, psi_freeze_mean_s, positive);
  OTTER_F(faults, dvl_dropout_rate, nonneg);
  OTTER_F(faults, dvl_dropout_mean_s, positive);
  OTTER_F(faults, dvl_dropout, any);

  OTTER_F(obs, measured_current, any);
  OTTER_F(obs, valid_flags, any);
  OTTER_F(obs, pos_scale, positive);
  OTTER_F(obs, u_scale, positive);
  OTTER_F(obs, v_scale, positive);
  OTTER_F(obs, r_scale, positive);
  OTTER_F(obs, e_d_scale, positive);
  OTTER_F(obs, current_speed_scale, positive);
  OTTER_F(obs, current_dir_center_deg, any);
  OTTER_F(obs, current_dir_scale_deg, positive);
  OTTER_F(obs, shaft_speeds, any);
  OTTER_F(obs, dead_reckoning, any);
  OTTER_F(obs, gnss_velocity, any);
  OTTER_F(obs, gnss_velocity_sigma, nonneg);
  OTTER_F(obs, nav_filter_tau_s, nonneg);
  OTTER_F(obs, nav_gate_m, nonneg);
  OTTER_F(obs, nav_latency_comp, any);

  // Amplitudes are >= 0 (the formulas carry the signs); the s_* are Gaussian widths (> 0).
  OTTER_F(reward, C_ed, nonneg);
  OTTER_F(reward, C_edd, nonneg);
  OTTER_F(reward, K, nonneg);
  OTTER_F(reward, C_epsi, nonneg);
  OTTER_F(reward, C_u, nonneg);
  OTTER_F(reward, C_n, nonneg);
  OTTER_F(reward, C_adot, nonneg);
  OTTER_F(reward, s_ed, positive);
  OTTER_F(reward, s_epsi, positive);
  OTTER_F(reward, s_u, positive);
  OTTER_F(reward, alpha, nonneg);
  OTTER_F(reward, beta, nonneg);
  OTTER_F(reward, u_d_far, any);
  OTTER_F(reward, u_d_near, any);
  OTTER_F(reward, e_d_near, nonneg);
  OTTER_F(reward, C_over, nonneg);
  OTTER_F(reward, u_over, nonneg);
  OTTER_F(reward, u_only_approaching, any);
  OTTER_F(reward, dock_bonus, any);
  OTTER_F(reward, fail_penalty, any);
  OTTER_F(reward, time_base_s, nonneg);
  OTTER_F(reward, epsi_to_current, any);
  OTTER_F(reward, epsi_cross_max, nonneg);
  OTTER_F(reward, epsi_target_max_deg, nonneg);

  OTTER_F(dock, e_d_max, positive);
  OTTER_F(dock, x_min, any);
  OTTER_F(dock, u_min, any);
  OTTER_F(dock, u_max, any);
  OTTER_F(dock, e_psi_max_deg, nonneg);
  OTTER_F(dock, collision, any);
  OTTER_F(dock, berth_docks, any);
  OTTER_F(dock, body_half_width, positive);
  OTTER_F(dock, body_depth, positive);

  OTTER_F(randomize, enabled, any);
  OTTER_F(randomize, payload_mass_frac, unit);
  OTTER_F(randomize, payload_x_m, offset);
  OTTER_F(randomize, payload_y_m, offset);
  OTTER_F(randomize, damping_frac, frac);
  OTTER_F(randomize, thrust_frac, frac);
}

// The learner part of a RunConfig.
template <class V, class... C>
void visit_learner(V&& v, C&... cs) {
  OTTER_F(ppo, actor_hidden, layers);
  OTTER_F(ppo, critic_hidden, layers);
  OTTER_F(ppo, activation, activation);
  OTTER_F(ppo, kernel, kernel);
  OTTER_F(ppo, log_std_init, any);
  OTTER_F(ppo, lr, positive);
  OTTER_F(ppo, anneal_lr, any);
  OTTER_F(ppo, adam_eps, positive);
  OTTER_F(ppo, gamma, gamma);
  OTTER_F(ppo, gae_lambda, unit);
  OTTER_F(ppo, time_base_s, nonneg);
  OTTER_F(ppo, steps_per_env, at_least_1);
  OTTER_F(ppo, epochs, at_least_1);
  OTTER_F(ppo, minibatches, at_least_1);
  OTTER_F(ppo, clip_coef, positive);
  OTTER_F(ppo, clip_vloss, any);
  OTTER_F(ppo, vf_coef, nonneg);
  OTTER_F(ppo, ent_coef, nonneg);
  OTTER_F(ppo, max_grad_norm, nonneg);
  OTTER_F(ppo, target_kl, nonneg);
  OTTER_F(ppo, norm_obs, any);
  OTTER_F(ppo, obs_clip, positive);
  OTTER_F(ppo, norm_reward, any);
  OTTER_F(ppo, reward_clip, positive);
  OTTER_F(ppo, bootstrap_truncated, any);
  OTTER_F(ppo, mirror, any);
  OTTER_F(ppo, smooth_coef, nonneg);
  OTTER_F(ppo, smooth_spatial_coef, nonneg);
  OTTER_F(ppo, smooth_spatial_sigma, positive);
  OTTER_F(ppo, asymmetric_critic, any);

  OTTER_F(train, algo, algo);
  OTTER_F(train, envs, nonneg);
  OTTER_F(train, seed, seed);
  OTTER_F(train, threads, nonneg);
  OTTER_F(train, total_steps, nonneg);
  OTTER_F(train, minutes, nonneg);
  OTTER_F(train, checkpoint_every, at_least_1);
  OTTER_F(train, keep_every, nonneg);
  OTTER_F(train, log_every, at_least_1);
  OTTER_F(train, init_from, any);

  // The off-policy learners: [ddpg] has the common keys, [td3] adds its own three.
#define OTTER_OFFPOLICY(tbl)                   \
  OTTER_F(tbl, actor_hidden, layers);          \
  OTTER_F(tbl, critic_hidden, layers);         \
  OTTER_F(tbl, activation, activation);        \
  OTTER_F(tbl, actor_lr, positive);            \
  OTTER_F(tbl, critic_lr, positive);           \
  OTTER_F(tbl, gamma, gamma);                  \
  OTTER_F(tbl, time_base_s, nonneg);           \
  OTTER_F(tbl, tau, gamma);                    \
  OTTER_F(tbl, batch_size, at_least_1);        \
  OTTER_F(tbl, buffer_size, at_least_1);       \
  OTTER_F(tbl, n_step, at_least_1);            \
  OTTER_F(tbl, steps_per_iter, at_least_1);    \
  OTTER_F(tbl, updates_per_step, nonneg);      \
  OTTER_F(tbl, learning_starts, nonneg);       \
  OTTER_F(tbl, noise, noise);                  \
  OTTER_F(tbl, noise_std_min, nonneg);         \
  OTTER_F(tbl, noise_std_max, nonneg);         \
  OTTER_F(tbl, param_noise_init, nonneg);      \
  OTTER_F(tbl, param_noise_target, nonneg);    \
  OTTER_F(tbl, norm_obs, any);                 \
  OTTER_F(tbl, obs_clip, positive);            \
  OTTER_F(tbl, reward_scale, positive);        \
  OTTER_F(tbl, max_grad_norm, nonneg)
  OTTER_OFFPOLICY(ddpg);
  OTTER_OFFPOLICY(td3);
  OTTER_F(td3, policy_delay, at_least_1);
  OTTER_F(td3, policy_noise, nonneg);
  OTTER_F(td3, noise_clip, nonneg);
#undef OTTER_OFFPOLICY
}
#undef OTTER_F

template <class V, class... C>
void visit_run(V&& v, C&... cs) {
  visit_task(v, cs.task...);
  visit_learner(v, cs...);
}

// Reminder to update the lists above when a struct gains a field (sizes for libstdc++ on LP64).
#if defined(__GLIBCXX__) && defined(__LP64__)
static_assert(sizeof(SimConfig) == 24, "update visit_task()");
static_assert(sizeof(WorldConfig) == 7 * 8, "update visit_task()");
static_assert(sizeof(InitConfig) == 8 * 8, "update visit_task()");
static_assert(sizeof(CurrentConfig) == 11 * 8, "update visit_task()");
static_assert(sizeof(SensorConfig) == 8 * 8, "update visit_task()");
static_assert(sizeof(FaultConfig) == 12 * 8, "update visit_task()");
static_assert(sizeof(ObsConfig) == 14 * 8, "update visit_task()");  // 6 bools in padding
static_assert(sizeof(RewardConfig) == 24 * 8, "update visit_task()");
static_assert(sizeof(DockConfig) == 8 * 8, "update visit_task()");
static_assert(sizeof(RandomizeConfig) == 6 * 8, "update visit_task()");
static_assert(sizeof(TaskConfig) == 32 + 24 + 56 + 64 + 88 + 64 + 96 + 112 + 192 + 64 + 48, "update visit_task()");
static_assert(sizeof(PPOConfig) == 304, "update visit_learner()");
static_assert(sizeof(TrainConfig) == 88 + 32, "update visit_learner()");
static_assert(sizeof(OffPolicyConfig) == 280, "update visit_learner()");
#endif

// ---- Small helpers ----------------------------------------------------------------------------

// Shortest text that reads back to exactly the same double, always in TOML float syntax.
std::string format_double(double x) {
  if (std::isnan(x)) return std::signbit(x) ? "-nan" : "nan";
  if (std::isinf(x)) return x < 0 ? "-inf" : "inf";
  char buf[64];
  auto res = std::to_chars(buf, buf + sizeof buf, x);
  std::string s(buf, res.ptr);
  if (s.find_first_of(".e") == std::string::npos) s += ".0";
  return s;
}

std::string quote(const std::string& s) {
  std::string out = "\"";
  for (unsigned char c : s) {
    switch (c) {
      case '"': out += "\\\""; break;
      case '\\': out += "\\\\"; break;
      case '\b': out += "\\b"; break;
      case '\t': out += "\\t"; break;
      case '\n': out += "\\n"; break;
      case '\f': out += "\\f"; break;
      case '\r': out += "\\r"; break;
      default:
        if (c < 0x20 || c == 0x7f) {
          char buf[8];
          std::snprintf(buf, sizeof buf, "\\u%04X", c);
          out += buf;
        } else {
          out += static_cast<char>(c);
        }
    }
  }
  return out + "\"";
}

std::string format_value(double x) { return format_double(x); }
std::string format_value(int x) { return std::to_string(x); }
std::string format_value(std::int64_t x) { return std::to_string(x); }
std::string format_value(std::uint64_t x) { return std::to_string(x); }
std::string format_value(bool x) { return x ? "true" : "false"; }
std::string format_value(const std::string& x) { return quote(x); }
std::string format_value(PropellerModel x) { return quote(to_string(x)); }
std::string format_value(CurrentModel x) { return quote(to_string(x)); }
std::string format_value(CollisionMode x) { return quote(to_string(x)); }
std::string format_value(DvlDropoutMode x) { return quote(to_string(x)); }
std::string format_value(const std::vector<int>& x) {
  std::string s = "[";
  for (std::size_t i = 0; i < x.size(); ++i) s += (i ? ", " : "") + std::to_string(x[i]);
  return s + "]";
}

const char* type_name(const toml::node& n) {
  switch (n.type()) {
    case toml::node_type::table: return "table";
    case toml::node_type::array: return "array";
    case toml::node_type::string: return "string";
    case toml::node_type::integer: return "integer";
    case toml::node_type::floating_point: return "float";
    case toml::node_type::boolean: return "boolean";
    case toml::node_type::date: return "date";
    case toml::node_type::time: return "time";
    case toml::node_type::date_time: return "date-time";
    default: return "nothing";
  }
}

std::string read_file(const std::string& path) {
  std::ifstream in(path, std::ios::binary);
  if (!in) throw ConfigError(path + ": cannot open config file");
  std::ostringstream ss;
  ss << in.rdbuf();
  return ss.str();
}

// Where each key got its value ("file:line"), for validation messages.
using Locations = std::map<std::string, std::string>;

// ---- Reading values from TOML nodes -----------------------------------------------------------

// A value that does not fit its field: the message says what was expected.
struct BadValue {
  std::string message;
};

[[noreturn]] void expected(const char* what, const toml::node& n) {
  throw BadValue{std::string("expected ") + what + ", got " + type_name(n)};
}

std::int64_t read_integer(const toml::node& n) {
  if (auto* i = n.as_integer()) return i->get();
  expected("an integer", n);
}

int to_int(std::int64_t i) {
  if (i < INT_MIN || i > INT_MAX) throw BadValue{"integer " + std::to_string(i) + " out of range"};
  return static_cast<int>(i);
}

void read(const toml::node& n, double& out) {
  if (auto* f = n.as_floating_point()) out = f->get();
  else if (auto* i = n.as_integer()) out = static_cast<double>(i->get());
  else expected("a number", n);
}
void read(const toml::node& n, int& out) { out = to_int(read_integer(n)); }
void read(const toml::node& n, std::int64_t& out) { out = read_integer(n); }
void read(const toml::node& n, std::uint64_t& out) {
  std::int64_t i = read_integer(n);
  if (i < 0) throw BadValue{"must be >= 0 (got " + std::to_string(i) + ")"};
  out = static_cast<std::uint64_t>(i);
}
void read(const toml::node& n, bool& out) {
  if (auto* b = n.as_boolean()) out = b->get();
  else expected("a boolean", n);
}
void read(const toml::node& n, std::string& out) {
  if (auto* s = n.as_string()) out = s->get();
  else expected("a string", n);
}
void read(const toml::node& n, PropellerModel& out) {
  std::string s;
  read(n, s);
  for (PropellerModel p : {PropellerModel::instant, PropellerModel::lag})
    if (s == to_string(p)) { out = p; return; }
  throw BadValue{"expected \"instant\" or \"lag\", got " + quote(s)};
}
void read(const toml::node& n, CurrentModel& out) {
  std::string s;
  read(n, s);
  for (CurrentModel m : {CurrentModel::constant, CurrentModel::gauss_markov})
    if (s == to_string(m)) { out = m; return; }
  throw BadValue{"expected \"constant\" or \"gauss-markov\", got " + quote(s)};
}
void read(const toml::node& n, CollisionMode& out) {
  std::string s;
  read(n, s);
  for (CollisionMode m : {CollisionMode::off, CollisionMode::report, CollisionMode::fail})
    if (s == to_string(m)) { out = m; return; }
  throw BadValue{"expected \"off\", \"report\" or \"fail\", got " + quote(s)};
}
void read(const toml::node& n, DvlDropoutMode& out) {
  std::string s;
  read(n, s);
  for (DvlDropoutMode m : {DvlDropoutMode::hold, DvlDropoutMode::zero})
    if (s == to_string(m)) { out = m; return; }
  throw BadValue{"expected \"hold\" or \"zero\", got " + quote(s)};
}
void read(const toml::node& n, std::vector<int>& out) {
  auto* a = n.as_array();
  if (!a) expected("an array of integers", n);
  std::vector<int> v;
  for (std::size_t i = 0; i < a->size(); ++i) {
    try {
      v.push_back(to_int(read_integer(*a->get(i))));
    } catch (const BadValue& e) {
      throw BadValue{"element " + std::to_string(i) + ": " + e.message};
    }
  }
  out = std::move(v);
}

// One parse of one document onto a config: collects every strictness error (unknown key, wrong
// type) with its line, and records where each key was set.
struct Reader {
  std::string source;
  bool with_lines;  // false for overrides (their "line" is always 1)
  Locations* locations;
  std::vector<std::pair<std::uint32_t, std::string>> errors;

  Reader(std::string src, bool lines, Locations* locs)
      : source(std::move(src)), with_lines(lines), locations(locs) {}

  std::string where(const toml::source_region& r) const {
    return with_lines && r.begin.line ? source + ":" + std::to_string(r.begin.line) : source;
  }
  void error(const toml::source_region& r, const std::string& msg) {
    errors.emplace_back(r.begin.line, where(r) + ": " + msg);
  }

  // Sets the field named `dotted` from `n`; false if there is no such field.
  bool set(RunConfig& cfg, bool learner, const std::string& dotted, const toml::node& n) {
    bool found = false;
    auto f = [&](const char* key, Rule, auto& field) {
      if (found || dotted != key) return;
      found = true;
      try {
        read(n, field);
        if (locations) (*locations)[dotted] = where(n.source());
      } catch (const BadValue& e) {
        error(n.source(), dotted + ": " + e.message);
      }
    };
    if (learner) visit_run(f, cfg);
    else visit_task(f, cfg.task);
    return found;
  }

  void apply(RunConfig& cfg, bool learner, const toml::table& root) {
    const std::set<std::string> task_tables = table_names(false), all_tables = table_names(true);
    for (auto&& [k, node] : root) {
      const std::string top(k.str());
      const toml::source_region& at = k.source().begin.line ? k.source() : node.source();
      const bool known = (learner ? all_tables : task_tables).count(top) > 0;
      if (known && node.is_table()) {
        for (auto&& [k2, n2] : *node.as_table()) {
          const std::string dotted = top + "." + std::string(k2.str());
          if (!set(cfg, learner, dotted, n2))
            error(k2.source().begin.line ? k2.source() : n2.source(), "unknown key '" + dotted + "'");
        }
      } else if (known) {
        error(at, "'" + top + "' must be a table, got " + type_name(node));
      } else if (set(cfg, learner, top, node)) {
        // a top-level key (name)
      } else if (all_tables.count(top)) {
        error(at, "table [" + top + "] is not allowed in a task config (only the task tables)");
      } else {
        error(at, std::string(node.is_table() ? "unknown table '" : "unknown key '") + top + "'");
      }
    }
  }

  void parse(RunConfig& cfg, bool learner, const std::string& text) {
    toml::table root;
    try {
      root = toml::parse(std::string_view(text), std::string_view(source));
    } catch (const toml::parse_error& e) {
      throw ConfigError(where(e.source()) + ": TOML syntax error: " + std::string(e.description()));
    }
    apply(cfg, learner, root);
    throw_errors();
  }

  void throw_errors() {
    if (errors.empty()) return;
    std::stable_sort(errors.begin(), errors.end(),
                     [](const auto& a, const auto& b) { return a.first < b.first; });
    std::string msg;
    for (auto& e : errors) msg += (msg.empty() ? "" : "\n") + e.second;
    throw ConfigError(msg);
  }

  static std::set<std::string> table_names(bool learner) {
    std::set<std::string> names;
    RunConfig dummy;
    auto f = [&](const char* key, Rule, const auto&) {
      std::string k(key);
      auto dot = k.find('.');
      if (dot != std::string::npos) names.insert(k.substr(0, dot));
    };
    if (learner) visit_run(f, dummy);
    else visit_task(f, dummy.task);
    return names;
  }
};

// ---- Validation -------------------------------------------------------------------------------

bool same(double a, double b) { return std::memcmp(&a, &b, sizeof a) == 0; }
template <class T>
bool same(const T& a, const T& b) { return a == b; }

bool is_learner_table(const std::string& t) {
  const auto& n = learner_names();
  return std::find(n.begin(), n.end(), t) != n.end();
}

struct Checker {
  const Locations* locations = nullptr;
  // false for one --set override: the learner may be chosen by a later one, so the keys of the
  // other learners are checked by the final validate() (by value).
  bool cross_learner = true;

  [[noreturn]] void fail(const std::string& key, const std::string& msg,
                         const std::string& other_key = {}) const {
    std::string where;
    if (locations) {
      auto it = locations->find(key);
      if (it == locations->end() && !other_key.empty()) it = locations->find(other_key);
      if (it != locations->end()) where = it->second + ": ";
    }
    throw ConfigError(where + key + ": " + msg);
  }

  void number(const char* key, Rule rule, double x, const std::string& shown) const {
    const char* need = nullptr;
    switch (rule) {
      case Rule::positive: if (!(x > 0)) need = "must be > 0"; break;
      case Rule::nonneg: if (!(x >= 0)) need = "must be >= 0"; break;
      case Rule::at_least_1: if (!(x >= 1)) need = "must be >= 1"; break;
      case Rule::gamma: if (!(x > 0 && x <= 1)) need = "must be in (0, 1]"; break;
      case Rule::unit: if (!(x >= 0 && x <= 1)) need = "must be in [0, 1]"; break;
      case Rule::frac: if (!(x >= 0 && x < 1)) need = "must be in [0, 1)"; break;
      case Rule::offset: if (!(x >= 0 && x <= 0.5)) need = "must be in [0, 0.5] [m]"; break;
      default: break;
    }
    if (need) fail(key, std::string(need) + " (got " + shown + ")");
  }

  void operator()(const char* key, Rule rule, double x) const {
    if (!std::isfinite(x)) fail(key, "must be finite (got " + format_double(x) + ")");
    number(key, rule, x, format_double(x));
  }
  void operator()(const char* key, Rule rule, int x) const { number(key, rule, x, std::to_string(x)); }
  void operator()(const char* key, Rule rule, std::int64_t x) const {
    number(key, rule, static_cast<double>(x), std::to_string(x));
  }
  void operator()(const char* key, Rule rule, std::uint64_t x) const {
    if (rule == Rule::seed && x > static_cast<std::uint64_t>(INT64_MAX))
      fail(key, "must be <= 2^63 - 1 (TOML integers are signed 64-bit), got " + std::to_string(x));
  }
  void operator()(const char*, Rule, bool) const {}
  void operator()(const char* key, Rule rule, const std::string& s) const {
    if (rule == Rule::activation && s != "tanh" && s != "relu")
      fail(key, "expected \"tanh\" or \"relu\", got " + quote(s));
    if (rule == Rule::kernel && s != "fused" && s != "torch")
      fail(key, "expected \"fused\" or \"torch\", got " + quote(s));
    if (rule == Rule::noise && s != "gaussian" && s != "param")
      fail(key, "expected \"gaussian\" or \"param\", got " + quote(s));
    if (rule == Rule::algo) {
      const auto& names = learner_names();
      if (std::find(names.begin(), names.end(), s) == names.end()) {
        std::string list;
        for (const auto& n : names) list += (list.empty() ? "" : ", ") + quote(n);
        fail(key, "unknown learner " + quote(s) + "; valid: " + list);
      }
    }
  }
  void operator()(const char* key, Rule, PropellerModel p) const {
    if (p != PropellerModel::instant && p != PropellerModel::lag)
      fail(key, "invalid propeller model " + std::to_string(static_cast<int>(p)));
  }
  void operator()(const char* key, Rule, CurrentModel m) const {
    if (m != CurrentModel::constant && m != CurrentModel::gauss_markov)
      fail(key, "invalid current model " + std::to_string(static_cast<int>(m)));
  }
  void operator()(const char* key, Rule, CollisionMode m) const {
    if (m != CollisionMode::off && m != CollisionMode::report && m != CollisionMode::fail)
      fail(key, "invalid collision mode " + std::to_string(static_cast<int>(m)));
  }
  void operator()(const char* key, Rule, DvlDropoutMode m) const {
    if (m != DvlDropoutMode::hold && m != DvlDropoutMode::zero)
      fail(key, "invalid DVL dropout mode " + std::to_string(static_cast<int>(m)));
  }
  void operator()(const char* key, Rule rule, const std::vector<int>& v) const {
    if (rule != Rule::layers) return;
    if (v.empty()) fail(key, "must list at least one hidden layer size");
    for (std::size_t i = 0; i < v.size(); ++i)
      if (v[i] <= 0) fail(key, "element " + std::to_string(i) + " must be > 0 (got " + std::to_string(v[i]) + ")");
  }

  enum class Cmp { le, lt, ge, gt };
  static Cmp flip(Cmp c) { return c == Cmp::le ? Cmp::ge : c == Cmp::lt ? Cmp::gt : c == Cmp::ge ? Cmp::le : Cmp::lt; }
  bool from_file(const char* key) const { return locations && locations->count(key); }

  // Requires `a cmp b`. The message leads with the key the user set (if only one was).
  void order(const char* key, double a, Cmp cmp, const char* other, double b) const {
    const bool ok = cmp == Cmp::le ? a <= b : cmp == Cmp::lt ? a < b : cmp == Cmp::ge ? a >= b : a > b;
    if (ok) return;
    if (!from_file(key) && from_file(other)) {
      std::swap(key, other);
      std::swap(a, b);
      cmp = flip(cmp);
    }
    const char* op = cmp == Cmp::le ? "<=" : cmp == Cmp::lt ? "<" : cmp == Cmp::ge ? ">=" : ">";
    fail(key, std::string("must be ") + op + " " + other + " (got " + format_double(a) + " vs " +
                  format_double(b) + ")", other);
  }

  // Relations between fields: non-empty ranges, the dock and the start area inside the world.
  void ranges(const TaskConfig& c) const {
#define OTTER_R(a, cmp, b) order(#a, c.a, Cmp::cmp, #b, c.b)
    OTTER_R(world.x_min, lt, world.x_max);
    OTTER_R(world.y_min, lt, world.y_max);
    OTTER_R(world.x_d, ge, world.x_min);
    OTTER_R(world.x_d, le, world.x_max);
    OTTER_R(world.y_d, ge, world.y_min);
    OTTER_R(world.y_d, le, world.y_max);
    OTTER_R(init.x0_min, le, init.x0_max);
    OTTER_R(init.y0_min, le, init.y0_max);
    OTTER_R(init.u0_min, le, init.u0_max);
    OTTER_R(init.x0_min, ge, world.x_min);
    OTTER_R(init.x0_max, le, world.x_max);
    OTTER_R(init.y0_min, ge, world.y_min);
    OTTER_R(init.y0_max, le, world.y_max);
    OTTER_R(current.speed_min, le, current.speed_max);
    OTTER_R(current.dir_min_deg, le, current.dir_max_deg);
    OTTER_R(dock.u_min, le, dock.u_max);
    // Only the "fail" mode ends episodes at a contact ("report" must leave every outcome as "off").
    if (c.dock.berth_docks && c.dock.collision != CollisionMode::fail)
      fail("dock.berth_docks", "true needs dock.collision = \"fail\" (got \"" + std::string(to_string(c.dock.collision)) + "\")",
           "dock.collision");
    // r_epsi's target heading stays inside the heading condition of a berthing.
    if (c.reward.epsi_to_current) OTTER_R(reward.epsi_target_max_deg, le, dock.e_psi_max_deg);
    // The varying current starts at its draw, which must lie within its saturation.
    if (c.current.model == CurrentModel::gauss_markov) OTTER_R(current.speed_max, le, current.speed_limit);
    // The delay line is a ring buffer per env of pos_delay_steps + 1 positions.
    if (c.faults.pos_delay_steps > kMaxFaultDelaySteps)
      fail("faults.pos_delay_steps", "must be <= " + std::to_string(kMaxFaultDelaySteps) + " (got " +
                                         std::to_string(c.faults.pos_delay_steps) + ")");
#undef OTTER_R
  }

  void task(const TaskConfig& c) const {
    visit_task(*this, c);
    ranges(c);
  }
  void run(const RunConfig& c) const {
    task(c.task);
    visit_learner(*this, c);
    // Every minibatch needs at least one sample of the train.envs x ppo.steps_per_env batch.
    order("ppo.minibatches", c.ppo.minibatches, Cmp::le, "train.envs * ppo.steps_per_env",
          static_cast<double>(train_envs(c)) * c.ppo.steps_per_env);
    if (!c.train.init_from.empty() && c.train.algo != "ppo")
      fail("train.init_from", "a warm start is implemented for the ppo learner only (train.algo = " + quote(c.train.algo) + ")",
           "train.algo");
    if (c.train.total_steps == 0 && !(c.train.minutes > 0))
      fail("train.total_steps", "0 (no step limit) needs a time limit, train.minutes > 0", "train.minutes");
    for (const OffPolicyConfig* o : {&c.ddpg, &c.td3}) {
      const std::string t = o == &c.ddpg ? "ddpg" : "td3";
      order((t + ".noise_std_min").c_str(), o->noise_std_min, Cmp::le, (t + ".noise_std_max").c_str(), o->noise_std_max);
    }
    if (cross_learner) other_learners(c);
  }

  // Keys of a learner other than train.algo: an error naming every one, set in a file (with its
  // line) or, where the source is unknown (a programmatic config), differing from the default.
  void other_learners(const RunConfig& c) const {
    const RunConfig defaults;
    std::vector<std::string> bad;
    auto f = [&](const char* key, Rule, const auto& a, const auto& b) {
      const std::string k(key), table = k.substr(0, k.find('.'));
      if (table == c.train.algo || !is_learner_table(table)) return;
      const bool from = from_file(key);
      if (!from && same(a, b)) return;
      bad.push_back((from ? locations->at(k) + ": " : std::string()) + k + ": a " + table +
                    " setting, but train.algo = " + quote(c.train.algo) + " (only [" + c.train.algo + "] applies)");
    };
    visit_learner(f, c, defaults);
    if (bad.empty()) return;
    std::string msg;
    for (const auto& b : bad) msg += (msg.empty() ? "" : "\n") + b;
    throw ConfigError(msg);
  }
};

// ---- Output and equality ----------------------------------------------------------------------

struct Emitter {
  std::string out, table;
  std::string algo;  // when set, the other learners' tables are left out (validate() keeps them default)
  template <class T>
  void operator()(const char* dotted, Rule, const T& x) {
    std::string key(dotted);
    auto dot = key.find('.');
    if (dot != std::string::npos) {
      std::string t = key.substr(0, dot);
      if (!algo.empty() && t != algo && is_learner_table(t)) return;
      if (t != table) {
        out += (out.empty() ? "[" : "\n[") + t + "]\n";
        table = t;
      }
      key = key.substr(dot + 1);
    }
    out += key + " = " + format_value(x) + "\n";
  }
};

struct Equal {
  bool eq = true;
  template <class T>
  void operator()(const char*, Rule, const T& a, const T& b) { eq = eq && same(a, b); }
};

std::string trim(const std::string& s) {
  const char* ws = " \t\r\n";
  auto b = s.find_first_not_of(ws);
  if (b == std::string::npos) return {};
  return s.substr(b, s.find_last_not_of(ws) - b + 1);
}

}  // namespace

// ---- Public API -------------------------------------------------------------------------------

const std::vector<std::string>& learner_names() {
  static const std::vector<std::string> names{"ppo", "ddpg", "td3"};
  return names;
}

int default_envs(const std::string& algo) { return algo == "ppo" ? kPPOEnvs : kOffPolicyEnvs; }
int train_envs(const RunConfig& cfg) { return cfg.train.envs > 0 ? cfg.train.envs : default_envs(cfg.train.algo); }
void resolve_envs(RunConfig& cfg) { cfg.train.envs = train_envs(cfg); }

const char* to_string(PropellerModel p) {
  switch (p) {
    case PropellerModel::instant: return "instant";
    case PropellerModel::lag: return "lag";
  }
  return "invalid";
}

const char* to_string(CurrentModel m) {
  switch (m) {
    case CurrentModel::constant: return "constant";
    case CurrentModel::gauss_markov: return "gauss-markov";
  }
  return "invalid";
}

const char* to_string(DvlDropoutMode m) {
  switch (m) {
    case DvlDropoutMode::hold: return "hold";
    case DvlDropoutMode::zero: return "zero";
  }
  return "invalid";
}

const char* to_string(CollisionMode m) {
  switch (m) {
    case CollisionMode::off: return "off";
    case CollisionMode::report: return "report";
    case CollisionMode::fail: return "fail";
  }
  return "invalid";
}

RunConfig parse_run_config(const std::string& toml_text, const std::string& source) {
  RunConfig cfg;
  Locations locs;
  Reader{source, true, &locs}.parse(cfg, true, toml_text);
  Checker{&locs}.run(cfg);
  return cfg;
}

RunConfig load_run_config(const std::string& path) { return parse_run_config(read_file(path), path); }

RunConfig load_run_config_files(const std::vector<std::string>& paths) {
  RunConfig cfg;
  Locations locs;
  for (const std::string& p : paths) Reader{p, true, &locs}.parse(cfg, true, read_file(p));
  Checker{&locs}.run(cfg);
  return cfg;
}

TaskConfig parse_task_config(const std::string& toml_text, const std::string& source) {
  RunConfig cfg;
  Locations locs;
  Reader{source, true, &locs}.parse(cfg, false, toml_text);
  Checker{&locs}.task(cfg.task);
  return cfg.task;
}

TaskConfig load_task_config(const std::string& path) { return parse_task_config(read_file(path), path); }

namespace {
// Sets one `table.key=value` override into cfg, recording where each key came from in locs; throws
// at a malformed assignment, an unknown key or a bad value (no relation between keys checked).
void set_override(RunConfig& cfg, Locations& locs, const std::string& assignment) {
  const std::string src = "override '" + assignment + "'";
  const auto eq = assignment.find('=');
  if (eq == std::string::npos) throw ConfigError(src + ": expected table.key=value");
  const std::string key = trim(assignment.substr(0, eq));
  const std::string value = trim(assignment.substr(eq + 1));
  if (value.empty()) throw ConfigError(src + ": " + key + ": missing value");

  toml::table doc;
  try {
    doc = toml::parse("v = " + value + "\n", std::string_view(src));
  } catch (const toml::parse_error& e) {
    throw ConfigError(src + ": " + key + ": bad TOML value: " + std::string(e.description()));
  }
  if (doc.size() != 1 || !doc.contains("v")) throw ConfigError(src + ": expected a single value");

  Reader reader{src, false, &locs};
  if (!reader.set(cfg, true, key, *doc.get("v"))) throw ConfigError(src + ": unknown key '" + key + "'");
  reader.throw_errors();
}
}  // namespace

void apply_override(RunConfig& cfg, const std::string& assignment) { apply_overrides(cfg, {assignment}); }

void apply_overrides(RunConfig& cfg, const std::vector<std::string>& assignments) {
  RunConfig next = cfg;  // the overrides apply all or nothing
  Locations locs;
  for (const std::string& a : assignments) set_override(next, locs, a);
  // Relations between keys are checked once all are set, so that their order does not matter.
  Checker{&locs, /*cross_learner=*/false}.run(next);
  cfg = std::move(next);
}

std::string to_toml(const TaskConfig& cfg) {
  Emitter e;
  visit_task(e, cfg);
  return e.out;
}

std::string to_toml(const RunConfig& cfg) {
  Emitter e;
  e.algo = cfg.train.algo;
  visit_run(e, cfg);
  return e.out;
}

void validate(const RunConfig& cfg) { Checker{}.run(cfg); }
void validate(const TaskConfig& cfg) { Checker{}.task(cfg); }

bool operator==(const TaskConfig& a, const TaskConfig& b) {
  Equal e;
  visit_task(e, a, b);
  return e.eq;
}

bool operator==(const RunConfig& a, const RunConfig& b) {
  Equal e;
  visit_run(e, a, b);
  return e.eq;
}

double step_gamma(const PPOConfig& p, double h) {
  return p.time_base_s > 0 ? std::pow(p.gamma, h / p.time_base_s) : p.gamma;
}
double step_lambda(const PPOConfig& p, double h) {
  return p.time_base_s > 0 ? std::pow(p.gae_lambda, h / p.time_base_s) : p.gae_lambda;
}
double best_shaping_stream(const RunConfig& c) {
  const RewardConfig& r = c.task.reward;
  const double k = r.time_base_s > 0 ? c.task.sim.h / r.time_base_s : 1.0;  // as TaskConstants::from
  const double r_max = k * (r.C_ed + r.C_epsi + r.C_u);
  const double h = c.task.sim.h;
  const double g = c.train.algo == "ddpg" ? step_gamma(c.ddpg, h) : c.train.algo == "td3" ? step_gamma(c.td3, h) : step_gamma(c.ppo, h);
  return g < 1 ? r_max * g / (1 - g) : std::numeric_limits<double>::infinity();
}

double step_gamma(const OffPolicyConfig& p, double h) {
  return p.time_base_s > 0 ? std::pow(p.gamma, h / p.time_base_s) : p.gamma;
}
double step_noise_scale(const OffPolicyConfig& p, double h) {
  return p.time_base_s > 0 ? std::sqrt(p.time_base_s / h) : 1.0;
}

double step_log_std_init(const PPOConfig& p, double h) {
  return p.time_base_s > 0 ? p.log_std_init + 0.5 * std::log(p.time_base_s / h) : p.log_std_init;
}

}  // namespace otter
