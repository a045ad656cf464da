// otter_export: a checkpoint's deterministic actor for the boat, runnable without LibTorch.
//
//   otter_export --policy CKPT --out DIR [--format bin|header|both] [--name NAME] [--no-sources]
//                [--check N]
//
// Writes into DIR (created if missing; files replaced atomically):
//   NAME.bin                         the binary policy file (--format bin or both)
//   NAME.h                           the same as C++ arrays (--format header or both)
//   otter_policy.h, otter_policy.cpp the dependency-free inference library (unless --no-sources)
// NAME defaults to the checkpoint's file name without extension, made a C++ identifier
// (models/case3_dvl.pt -> case3_dvl). Then it loads the written policy back with otter_policy
// and compares its actions with the checkpoint's LibTorch actor on N observations (default 4096,
// from the normaliser's range to far outside its clip); a difference above 1e-5 is an error.
// The format and the API: docs/export.md.
//
// Exit status: 0 success, 1 error (message on stderr), CLI11's code for usage errors.
#include <CLI/CLI.hpp>

#include <cstdio>
#include <exception>
#include <filesystem>
#include <string>
#include <vector>

#include "otter_policy.h"
#include "otter_policy_writer.h"
#include "otter_rl/checkpoint.hpp"
#include "otter_rl/eval_policy.hpp"
#include "otter_rl/export_policy.hpp"
#include "otter_rl/threads.hpp"

namespace otter::rl {
extern const char* const kOtterPolicyHeader;  // the library's sources (build/generated/, by CMake)
extern const char* const kOtterPolicySource;
}  // namespace otter::rl

namespace {

namespace fs = std::filesystem;
using namespace otter;

constexpr double kTolerance = 1e-5;

struct Args {
  std::string policy, out, format = "both", name;
  bool no_sources = false;
  int check = 4096;
};

std::string kib(std::size_t bytes) {
  char buf[32];
  std::snprintf(buf, sizeof buf, "%.1f KiB", static_cast<double>(bytes) / 1024.0);
  return buf;
}

int run(const Args& a) {
  rl::configure_threads(1);
  rl::DeterministicPolicy ref = rl::DeterministicPolicy::load(a.policy);  // CheckpointError names the file
  const otter_policy::PolicyData data = rl::export_policy(ref, a.policy);
  const std::string name = otter_policy::identifier(a.name.empty() ? fs::path(a.policy).stem().string() : a.name);
  if (!a.name.empty() && name != a.name)
    throw std::invalid_argument("--name '" + a.name + "' is not a C++ identifier (try '" + name + "')");
  if (name == "otter_policy" && !a.no_sources && a.format != "bin")
    throw std::invalid_argument("the name 'otter_policy' is the library's own header: choose another --name");

  // Check what will be written before writing it: the binary's bytes, loaded as the boat loads them.
  const std::vector<unsigned char> bytes = otter_policy::encode_binary(data);
  otter_policy::Policy exported;
  otter_policy::Error err;
  if (exported.load_bytes(bytes.data(), bytes.size(), &err, a.policy.c_str()) != otter_policy::Status::ok)
    throw std::runtime_error(std::string("the exported policy does not load: ") + err.message);
  double worst = 0;
  if (a.check > 0) {
    const std::vector<float> obs = rl::probe_observations(ref, a.check, 1);
    worst = rl::max_action_difference(ref, exported, obs.data(), a.check);
    if (!(worst <= kTolerance))
      throw std::runtime_error("the exported actor differs from the checkpoint's by " + std::to_string(worst) +
                               " (more than 1e-5)");
  }

  const fs::path dir(a.out);
  std::error_code ec;
  fs::create_directories(dir, ec);
  if (ec) throw std::runtime_error("cannot create output directory '" + a.out + "': " + ec.message());
  std::vector<std::string> wrote;
  if (a.format == "bin" || a.format == "both") {
    const fs::path p = dir / (name + ".bin");
    rl::write_file_atomic(p.string(), std::string(bytes.begin(), bytes.end()));
    wrote.push_back(p.string() + " (" + kib(bytes.size()) + ")");
  }
  if (a.format == "header" || a.format == "both") {
    const fs::path p = dir / (name + ".h");
    const std::string text = otter_policy::header_source(data, name, name + ".h");
    rl::write_file_atomic(p.string(), text);
    wrote.push_back(p.string() + " (" + kib(text.size()) + ")");
  }
  if (!a.no_sources) {
    rl::write_file_atomic((dir / "otter_policy.h").string(), rl::kOtterPolicyHeader);
    rl::write_file_atomic((dir / "otter_policy.cpp").string(), rl::kOtterPolicySource);
    wrote.push_back((dir / "otter_policy.{h,cpp}").string());
  }

  std::string hidden;
  for (std::size_t l = 0; l < data.hidden.size(); ++l) hidden += (l ? "x" : "") + std::to_string(data.hidden[l]);
  std::printf("otter_export: %s: config '%s', %lld env steps; actor %u -> %s %s -> 2, observation %s, "
              "one tick per %g s\n",
              a.policy.c_str(), data.config_name.c_str(), static_cast<long long>(data.global_step), data.obs_dim,
              hidden.c_str(), data.activation == otter_policy::Activation::tanh ? "tanh" : "relu",
              data.obs.measured_current ? "x2 (measured current)" : "x1", data.obs.control_period_s);
  for (const auto& w : wrote) std::printf("wrote %s\n", w.c_str());
  if (a.check > 0)
    std::printf("check: largest |action - LibTorch action| %.3g over %d observations (limit 1e-5)\n", worst, a.check);
  return 0;
}

}  // namespace

int main(int argc, char** argv) {
  CLI::App app{"Export a checkpoint's deterministic actor for otter_policy, which runs without LibTorch "
               "(docs/export.md)"};
  Args a;
  app.add_option("--policy", a.policy, "Checkpoint file (.pt), e.g. models/case3_dvl.pt")->required();
  app.add_option("--out", a.out, "Output directory (created if missing)")->required();
  app.add_option("--format", a.format, "bin, header or both (default both)")
      ->check(CLI::IsMember({"bin", "header", "both"}));
  app.add_option("--name", a.name, "File stem and header namespace (default: the checkpoint's stem)");
  app.add_flag("--no-sources", a.no_sources, "Do not write otter_policy.{h,cpp} into the output directory");
  app.add_option("--check", a.check, "Observations to compare with LibTorch after export (0 = none; default 4096)")
      ->check(CLI::NonNegativeNumber);
  try {
    app.parse(argc, argv);
  } catch (const CLI::ParseError& e) {
    return app.exit(e);
  }
  try {
    return run(a);
  } catch (const std::exception& e) {
    std::fprintf(stderr, "otter_export: error: %s\n", e.what());
    return 1;
  }
}
