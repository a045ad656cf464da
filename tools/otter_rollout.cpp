// otter_rollout: command-line rollouts of the Otter model.
//
//   otter_rollout replay --input REF.csv --current-speed V --current-dir-deg B
//                        --propeller lag|instant --precision double|float --out OUT.csv [--substeps S]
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
#include <string>

#include "otter/config.hpp"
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
// TODO(lead): `otter_rollout env ...` (rollouts of the docking environment). Fill EnvArgs,
// add_env (options) and run_env (work); main() already dispatches to it.
struct EnvArgs {};

CLI::App* add_env(CLI::App& app, EnvArgs& /*a*/) {
  return app.add_subcommand("env", "Roll out the docking environment (not implemented yet)");
}

int run_env(const EnvArgs& /*a*/) {
  std::fprintf(stderr, "otter_rollout env: not implemented yet\n");
  return 2;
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
