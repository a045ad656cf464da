// otter_soak: an adversarial soak of the batched DockingEnv (scripts/soak.sh, ctest reliability.soak).
//
//   otter_soak [--steps 1e8] [--envs 1024] [--config FILE]... [--seed 1] [--threads 1] [--inject-every 4]
//              [--snapshot-every 97]
//
// For every task config (default: the four configs/case*.toml) and both propeller models (instant,
// lag) it steps one env of --envs vessels for an equal share of --steps env steps with hostile
// actions: about a third of the components NaN, +-inf, +-1e30, +-FLT_MAX, out of [-1, 1],
// subnormal or -0, the rest uniform in [-1, 1]. Every --inject-every steps it overwrites the true
// state of about 1 % of the vessels mid-episode (DockingEnv::set_true_state) with one of: a NaN,
// an infinity, +-1e30 or 1e16 in a random position, attitude or velocity component (each must end as diverged in that step), or
// an extreme but finite state (30 m/s, 50 rad/s, 3 rad of roll, a heading of 1e4 rad, propellers
// at 1e3 rad/s, subnormal components), which may or may not diverge. Every --snapshot-every steps
// a snapshot is saved, loaded and saved again (the bytes must match).
//
// Checked after every step (each failure is a violation, counted and the first few printed):
// observations, rewards and every reward term finite; the final observation of every ended
// episode finite; every vessel given a non-finite or >= 1e15 state ends as diverged; every diverged
// vessel is terminated, reported in finished() and reset (step 0 of its next episode); the env's
// counters equal the counts of what was sent (non-finite components, clipped components, diverged
// vessels). Prints the counts and the env steps per second. Exit status 0 with zero violations,
// 1 otherwise, 2 on bad usage.
#include <CLI/CLI.hpp>

#include <chrono>
#include <cmath>
#include <cstdint>
#include <cstdio>
#include <limits>
#include <string>
#include <vector>

#include "otter/config.hpp"
#include "otter/docking_env.hpp"
#include "otter/rng.hpp"

using namespace otter;

namespace {

std::uint64_t hash(std::uint64_t a, std::uint64_t b, std::uint64_t c) { return rng::mix_seed(a, b, c); }

struct Totals {
  std::int64_t env_steps = 0, violations = 0, nonfinite_sent = 0, clipped_sent = 0, injected = 0,
               injected_fatal = 0, diverged = 0, episodes = 0, docked = 0, snapshots = 0;
};

struct Soak {
  Totals t;
  int printed = 0;
  void violation(const std::string& what) {
    ++t.violations;
    if (printed++ < 20) std::fprintf(stderr, "otter_soak: VIOLATION: %s\n", what.c_str());
  }
};

// A hostile action component from 64 random bits; counts what the env must count.
float hostile_action(std::uint64_t r, std::int64_t& nonfinite, std::int64_t& clipped) {
  const float inf = std::numeric_limits<float>::infinity();
  const float u = static_cast<float>(r >> 40) * 0x1.0p-24f;  // [0, 1)
  switch (r & 31) {
    case 0: case 1: ++nonfinite; return std::numeric_limits<float>::quiet_NaN();
    case 2: ++nonfinite; return inf;
    case 3: ++nonfinite; return -inf;
    case 4: ++clipped; return 1e30f;
    case 5: ++clipped; return -1e30f;
    case 6: ++clipped; return std::numeric_limits<float>::max();
    case 7: ++clipped; return -std::numeric_limits<float>::max();
    case 8: case 9: {
      const float a = 1.0f + 4.0f * u + 1e-6f;  // (1, 5]
      ++clipped;
      return (r & 64) ? a : -a;
    }
    case 10: return std::numeric_limits<float>::denorm_min();
    case 11: return -0.0f;
    default: return 2.0f * u - 1.0f;
  }
}

// An adversarial state for a vessel; `fatal` says whether it must end as diverged this step.
VesselState hostile_state(VesselState v, std::uint64_t r, bool& fatal) {
  double* comp[14];
  for (int k = 0; k < 6; ++k) comp[k] = &v.eta[k], comp[6 + k] = &v.nu[k];
  comp[12] = &v.n_act[0];
  comp[13] = &v.n_act[1];
  // A broken position, attitude or velocity carries itself into the next state, so it must be
  // caught there (a propeller state is overwritten by the command in the instant model, so broken
  // propeller states are among the non-fatal kinds).
  const int c = static_cast<int>((r >> 8) % 12);
  const double sign = (r & (1u << 20)) ? -1.0 : 1.0;
  fatal = true;
  switch (r % 8) {
    case 0: *comp[c] = std::numeric_limits<double>::quiet_NaN(); break;
    case 1: *comp[c] = sign * std::numeric_limits<double>::infinity(); break;
    case 2: *comp[c] = sign * 1e30; break;
    case 3: *comp[c] = sign * 1e16; break;
    case 4:  // fast and spinning
      fatal = false;
      v.nu[0] = sign * 30.0, v.nu[1] = 10.0, v.nu[5] = sign * 50.0;
      break;
    case 5:  // rolled over, wound-up heading
      fatal = false;
      v.eta[3] = 3.0, v.eta[4] = -1.5, v.eta[5] = sign * 1e4;
      break;
    case 6:  // propellers far beyond their limits
      fatal = false;
      v.n_act[0] = sign * 1e3, v.n_act[1] = -sign * 1e3;
      break;
    default:  // subnormal everything
      fatal = false;
      for (double* p : comp) *p = std::numeric_limits<double>::denorm_min();
      break;
  }
  return v;
}

void soak_one(Soak& s, const TaskConfig& cfg, const std::string& label, int n, std::int64_t steps, std::uint64_t seed,
              int threads, int inject_every, int snapshot_every, int combo) {
  DockingEnv env(cfg, n, seed, threads);
  const int D = env.obs_dim();
  std::vector<float> act(2 * static_cast<std::size_t>(n));
  std::vector<std::uint8_t> fatal(n);
  std::vector<std::int64_t> ep_before(n);
  std::int64_t diverged = 0, nonfinite = 0, clipped = 0;
  for (std::int64_t k = 0; k < steps; ++k) {
    for (int i = 0; i < 2 * n; ++i) act[i] = hostile_action(hash(seed + combo, static_cast<std::uint64_t>(k), i), nonfinite, clipped);
    std::fill(fatal.begin(), fatal.end(), 0);
    if (inject_every > 0 && k % inject_every == 0) {
      for (int i = 0; i < n; ++i) {
        const std::uint64_t r = hash(seed + 1000 + combo, static_cast<std::uint64_t>(k), i);
        if (r % 100 != 0) continue;
        bool f = false;
        env.set_true_state(i, hostile_state(env.true_state(i), r >> 7, f));
        fatal[i] = f;
        ++s.t.injected;
        s.t.injected_fatal += f;
      }
    }
    for (int i = 0; i < n; ++i) ep_before[i] = env.episode_index(i);
    env.step(act.data(), act.size());
    s.t.env_steps += n;

    const float* obs = env.obs();
    for (std::size_t j = 0; j < static_cast<std::size_t>(n) * D; ++j)
      if (!std::isfinite(obs[j])) {
        s.violation(label + ": non-finite observation of env " + std::to_string(j / D) + " at step " + std::to_string(k));
        break;
      }
    for (int i = 0; i < n; ++i) {
      if (!std::isfinite(env.reward()[i]))
        s.violation(label + ": non-finite reward of env " + std::to_string(i) + " at step " + std::to_string(k));
      for (int t = 0; t < kNumRewardTerms; ++t)
        if (!std::isfinite(env.reward_term(t)[i]))
          s.violation(label + ": non-finite " + reward_term_name(t) + " of env " + std::to_string(i));
      const bool ended = env.terminated()[i] || env.truncated()[i];
      if (ended) {
        for (int j = 0; j < D; ++j)
          if (!std::isfinite(env.final_obs()[static_cast<std::size_t>(i) * D + j])) {
            s.violation(label + ": non-finite final observation of env " + std::to_string(i));
            break;
          }
      }
      const bool div = env.outcome()[i] == static_cast<std::uint8_t>(Outcome::diverged);
      if (fatal[i] && !div)
        s.violation(label + ": env " + std::to_string(i) + " given a broken state at step " + std::to_string(k) +
                    " did not end as diverged (outcome " + to_string(static_cast<Outcome>(env.outcome()[i])) + ")");
      if (div) {
        ++diverged;
        if (!env.terminated()[i]) s.violation(label + ": diverged env " + std::to_string(i) + " not terminated");
        if (env.episode_step(i) != 0 || env.episode_index(i) != ep_before[i] + 1)
          s.violation(label + ": diverged env " + std::to_string(i) + " was not reset");
      }
    }
    std::int64_t div_reported = 0;
    for (const EpisodeStats& e : env.finished()) {
      ++s.t.episodes;
      s.t.docked += e.success;
      div_reported += outcome_of(e) == Outcome::diverged;
      if (!std::isfinite(e.ret)) s.violation(label + ": non-finite episode return of env " + std::to_string(e.env));
    }
    std::int64_t div_now = 0;
    for (int i = 0; i < n; ++i) div_now += env.outcome()[i] == static_cast<std::uint8_t>(Outcome::diverged);
    if (div_reported != div_now) s.violation(label + ": finished() reports " + std::to_string(div_reported) +
                                             " diverged episodes, outcome() " + std::to_string(div_now));
    if (snapshot_every > 0 && k % snapshot_every == snapshot_every - 1) {
      const std::string a = env.save_state();
      env.load_state(a);
      if (env.save_state() != a) s.violation(label + ": a snapshot saved after loading itself differs");
      ++s.t.snapshots;
    }
  }
  const InputCounters& c = env.counters();
  if (c.diverged != diverged)
    s.violation(label + ": env counted " + std::to_string(c.diverged) + " diverged vessels, the soak saw " + std::to_string(diverged));
  if (c.nonfinite_actions != nonfinite)
    s.violation(label + ": env counted " + std::to_string(c.nonfinite_actions) + " non-finite action components, sent " +
                std::to_string(nonfinite));
  if (c.clipped_actions != clipped)
    s.violation(label + ": env counted " + std::to_string(c.clipped_actions) + " clipped action components, sent " +
                std::to_string(clipped));
  s.t.diverged += diverged;
  s.t.nonfinite_sent += nonfinite;
  s.t.clipped_sent += clipped;
}

}  // namespace

int main(int argc, char** argv) {
  CLI::App app{"Adversarial soak of the batched docking env: hostile actions and states, every config, lag on and off."};
  double steps_d = 1e8;
  int envs = 1024, threads = 1, inject_every = 4, snapshot_every = 97;
  std::uint64_t seed = 1;
  std::vector<std::string> configs;
  app.add_option("--steps", steps_d, "env steps in all (split evenly over configs x propeller models)")->check(CLI::Range(1.0, 1e15));
  app.add_option("--envs", envs, "vessels per env")->check(CLI::Range(1, 1 << 20));
  app.add_option("--config", configs, "task config (repeatable; default the four configs/case*.toml)")->check(CLI::ExistingFile);
  app.add_option("--seed", seed, "seed of the envs and of the hostile inputs");
  app.add_option("--threads", threads, "env OpenMP threads (0 = all cores)")->check(CLI::NonNegativeNumber);
  app.add_option("--inject-every", inject_every, "steps between state injections (0 = none)")->check(CLI::NonNegativeNumber);
  app.add_option("--snapshot-every", snapshot_every, "steps between snapshot round trips (0 = none)")
      ->check(CLI::NonNegativeNumber);
  CLI11_PARSE(app, argc, argv);
  if (configs.empty()) {
    for (const char* c : {"case1", "case2", "case3_unknown", "case3_dvl"})
      configs.push_back(std::string(OTTER_SOURCE_DIR) + "/configs/" + c + ".toml");
  }
  Soak s;
  const auto t0 = std::chrono::steady_clock::now();
  const std::int64_t total = static_cast<std::int64_t>(steps_d);
  const int combos = static_cast<int>(configs.size()) * 2;
  const std::int64_t per_combo = std::max<std::int64_t>(1, (total / combos + envs - 1) / envs);  // batch steps
  int combo = 0;
  try {
    for (const std::string& path : configs) {
      for (PropellerModel p : {PropellerModel::instant, PropellerModel::lag}) {
        TaskConfig cfg = load_task_config(path);
        cfg.sim.propeller = p;
        const std::string label = path.substr(path.find_last_of('/') + 1) + " " + to_string(p);
        const Totals before = s.t;
        const auto c0 = std::chrono::steady_clock::now();
        soak_one(s, cfg, label, envs, per_combo, seed, threads, inject_every, snapshot_every, combo++);
        const double sec = std::chrono::duration<double>(std::chrono::steady_clock::now() - c0).count();
        std::printf("%-26s %11lld env steps  %9lld diverged  %6lld injected  %4lld violations  %.2e steps/s\n",
                    label.c_str(), static_cast<long long>(s.t.env_steps - before.env_steps),
                    static_cast<long long>(s.t.diverged - before.diverged),
                    static_cast<long long>(s.t.injected - before.injected),
                    static_cast<long long>(s.t.violations - before.violations), (s.t.env_steps - before.env_steps) / sec);
        std::fflush(stdout);
      }
    }
  } catch (const std::exception& e) {
    std::fprintf(stderr, "otter_soak: error: %s\n", e.what());
    return 1;
  }
  const double sec = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
  const Totals& t = s.t;
  std::printf("otter_soak: %lld env steps in %.1f s (%.3g steps/s), %d cases x 2 propeller models, %d envs\n"
              "  sent %lld non-finite and %lld out-of-range action components (counted by the env: equal)\n"
              "  injected %lld states (%lld fatal); %lld diverged vessels, each terminated, reported and reset\n"
              "  %lld episodes (%lld docked), %lld snapshot round trips\n"
              "  violations: %lld\n",
              static_cast<long long>(t.env_steps), sec, t.env_steps / sec, combos / 2, envs,
              static_cast<long long>(t.nonfinite_sent), static_cast<long long>(t.clipped_sent),
              static_cast<long long>(t.injected), static_cast<long long>(t.injected_fatal),
              static_cast<long long>(t.diverged), static_cast<long long>(t.episodes), static_cast<long long>(t.docked),
              static_cast<long long>(t.snapshots), static_cast<long long>(t.violations));
  return t.violations == 0 ? 0 : 1;
}
