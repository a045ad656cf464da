// otter_rollout: command-line rollouts of the Otter model.
//
//   otter_rollout replay --input REF.csv --current-speed V --current-dir-deg B
//                        --propeller lag|instant --precision double|float --out OUT.csv [--substeps S]
//   otter_rollout env [--config FILE] --envs N --steps T --seed S --threads K --policy random|zero
//                     --out FILE.csv
//
// replay: steps one vessel with the batched kernel through the commands of a trajectory CSV
// (format of shared/reference/otter/README.md), starting from its row 0, and writes the
// trajectory (k,t,n_cmd_left,n_cmd_right,x,...,r,n_act_left,n_act_right; %.17g), one row per
// input row. Exit status 0 on success, 1 on any error (message on stderr), CLI11's code for usage
// errors.
//
// Each subcommand is a pair: add_<name>(app) registers its options into an args struct,
// run_<name>(args) does the work and returns the exit status.
#include <CLI/CLI.hpp>

#include <cmath>
#include <cstdio>
#include <exception>
#include <stdexcept>
#include <string>
#include <vector>

#include "otter/config.hpp"
#include "otter/docking_env.hpp"
#include "otter/rng.hpp"
#include "otter/model.hpp"
#include "otter/reference_csv.hpp"

namespace {

constexpr double kPi = 3.14159265358979323846;

// ---- replay ----------------------------------------------------------------------------------

struct ReplayArgs {
  std::string input, out;
  double current_speed = 0.0;
  double current_dir_deg = 0.0;
  std::string propeller = "lag";
  std::string precision = "double";
  int substeps = 1;
};

CLI::App* add_replay(CLI::App& app, ReplayArgs& a) {
  CLI::App* sub = app.add_subcommand("replay", "Replay the commands of a trajectory CSV from its initial state");
  sub->add_option("--input", a.input, "Trajectory CSV (reference format; row 0 = initial state)")->required();
  sub->add_option("--current-speed", a.current_speed, "Ocean current speed V_c [m/s]")->required();
  sub->add_option("--current-dir-deg", a.current_dir_deg,
                  "Direction the current flows towards, beta_c [deg from north, clockwise]")
      ->required();
  sub->add_option("--propeller", a.propeller, "Propeller model")
      ->required()
      ->check(CLI::IsMember({"lag", "instant"}));
  sub->add_option("--precision", a.precision, "Kernel precision")
      ->required()
      ->check(CLI::IsMember({"double", "float"}));
  sub->add_option("--out", a.out, "Output CSV")->required();
  sub->add_option("--substeps", a.substeps, "Physics substeps per row step (default 1)")
      ->check(CLI::Range(1, 1000000));
  return sub;
}

int run_replay(const ReplayArgs& a) {
  if (!std::isfinite(a.current_speed) || a.current_speed < 0.0)
    throw std::invalid_argument("--current-speed must be a finite number >= 0");
  if (!std::isfinite(a.current_dir_deg)) throw std::invalid_argument("--current-dir-deg must be finite");

  const otter::Trajectory input = otter::read_trajectory_csv(a.input);
  otter::ReplayOptions opts;
  opts.V_c = a.current_speed;
  opts.beta_c = a.current_dir_deg * (kPi / 180.0);  // as the reference: beta_c * D2R
  opts.propeller = a.propeller == "instant" ? otter::PropellerModel::instant : otter::PropellerModel::lag;
  opts.substeps = a.substeps;

  const otter::OtterModel model = otter::make_model();
  const otter::Trajectory out = a.precision == "float" ? otter::replay_trajectory<float>(model, input, opts)
                                                       : otter::replay_trajectory<double>(model, input, opts);
  otter::write_trajectory_csv(a.out, out);
  return 0;
}

// ---- env -------------------------------------------------------------------------------------
// env: steps N docking envs for T steps with zero actions or uniformly random ones (each env's
// own counter-based stream, keyed by (seed, env, step)), and writes one row per env per step:
// step,env,obs_0..obs_{d-1},reward,terminated,truncated (%.17g, flags 0/1). Step 0 is the reset
// observation (reward 0, flags 0). The output is byte-identical for any --threads, and env k's
// rows do not depend on --envs.
struct EnvArgs {
  std::string config, out, policy = "random";
  int envs = 16, steps = 100, threads = 0;
  std::uint64_t seed = 0;
};

CLI::App* add_env(CLI::App& app, EnvArgs& a) {
  CLI::App* sub = app.add_subcommand("env", "Roll out the docking environment with random or zero actions");
  sub->add_option("--config", a.config, "Task config TOML (default: built-in case 3, measured current)");
  sub->add_option("--envs", a.envs, "Number of envs N")->check(CLI::Range(1, 1 << 24));
  sub->add_option("--steps", a.steps, "Steps T")->check(CLI::Range(0, 1 << 30));
  sub->add_option("--seed", a.seed, "Seed");
  sub->add_option("--threads", a.threads, "OpenMP threads (0 = all cores)")->check(CLI::Range(0, 1024));
  sub->add_option("--policy", a.policy, "Actions")->check(CLI::IsMember({"random", "zero"}));
  sub->add_option("--out", a.out, "Output CSV")->required();
  return sub;
}

int run_env(const EnvArgs& a) {
  const otter::TaskConfig cfg = a.config.empty() ? otter::TaskConfig{} : otter::load_task_config(a.config);
  otter::DockingEnv env(cfg, a.envs, a.seed, a.threads);
  std::FILE* f = std::fopen(a.out.c_str(), "wb");
  if (!f) throw std::runtime_error("cannot write '" + a.out + "'");
  const int d = env.obs_dim();
  std::string line = "step,env";
  for (int j = 0; j < d; ++j) line += ",obs_" + std::to_string(j);
  line += ",reward,terminated,truncated\n";
  std::fputs(line.c_str(), f);
  char buf[64];
  auto write_rows = [&](int step, bool with_result) {
    for (int i = 0; i < a.envs; ++i) {
      line = std::to_string(step) + "," + std::to_string(i);
      const float* row = env.obs() + static_cast<std::size_t>(i) * d;
      for (int j = 0; j < d; ++j) {
        std::snprintf(buf, sizeof buf, ",%.17g", static_cast<double>(row[j]));
        line += buf;
      }
      std::snprintf(buf, sizeof buf, ",%.17g,%d,%d\n", with_result ? static_cast<double>(env.reward()[i]) : 0.0,
                    with_result ? env.terminated()[i] : 0, with_result ? env.truncated()[i] : 0);
      line += buf;
      std::fputs(line.c_str(), f);
    }
  };
  write_rows(0, false);
  std::vector<float> actions(2 * static_cast<std::size_t>(a.envs), 0.f);
  for (int k = 0; k < a.steps; ++k) {
    if (a.policy == "random") {
      for (int i = 0; i < a.envs; ++i) {
        actions[2 * i] = otter::rng::random_action(a.seed, static_cast<std::uint64_t>(i), static_cast<std::uint64_t>(k), 0);
        actions[2 * i + 1] = otter::rng::random_action(a.seed, static_cast<std::uint64_t>(i), static_cast<std::uint64_t>(k), 1);
      }
    }
    env.step(actions.data(), actions.size());
    write_rows(k + 1, true);
  }
  if (std::fclose(f) != 0) throw std::runtime_error("error writing '" + a.out + "'");
  return 0;
}

}  // namespace

int main(int argc, char** argv) {
  CLI::App app{"Otter USV rollouts"};
  app.require_subcommand(1);

  ReplayArgs replay_args;
  CLI::App* replay = add_replay(app, replay_args);
  EnvArgs env_args;
  CLI::App* env = add_env(app, env_args);

  try {
    app.parse(argc, argv);
  } catch (const CLI::ParseError& e) {
    return app.exit(e);
  }

  try {
    if (replay->parsed()) return run_replay(replay_args);
    if (env->parsed()) return run_env(env_args);
  } catch (const std::exception& e) {
    std::fprintf(stderr, "otter_rollout: error: %s\n", e.what());
    return 1;
  }
  return 1;  // unreachable: require_subcommand(1)
}
