// Writes the seed corpora of the fuzz targets (fuzz/corpus/<target>/) that are binary or derived:
// an env snapshot of the built-in config (fuzz_env_state) and the payload of a small policy
// checkpoint (fuzz_checkpoint). The text corpora (configs, CSV files) are copied from the tree by
// scripts/fuzz.sh. Usage: otter_fuzz_seeds OUT_DIR
#include <cstdio>
#include <filesystem>
#include <fstream>
#include <string>
#include <vector>

#include "otter/config.hpp"
#include "otter/docking_env.hpp"
#include "otter_rl/checkpoint.hpp"
#include "otter_rl/eval_policy.hpp"
#include "otter_rl/policy.hpp"
#include "otter_rl/running_stats.hpp"

namespace {
void write(const std::filesystem::path& p, const std::string& bytes) {
  std::filesystem::create_directories(p.parent_path());
  std::ofstream(p, std::ios::binary) << bytes;
  std::printf("%s (%zu bytes)\n", p.c_str(), bytes.size());
}
}  // namespace

int main(int argc, char** argv) {
  if (argc != 2) {
    std::fprintf(stderr, "usage: otter_fuzz_seeds OUT_DIR\n");
    return 2;
  }
  const std::filesystem::path out(argv[1]);
  otter::DockingEnv env(otter::TaskConfig{}, 4, 1, 1);
  write(out / "fuzz_env_state" / "fresh.bin", env.save_state());
  const std::vector<float> a(8, 0.3f);
  for (int i = 0; i < 50; ++i) env.step(a.data(), a.size());
  write(out / "fuzz_env_state" / "stepped.bin", env.save_state());

  // A policy-only checkpoint of a tiny network (hidden [3]) for the built-in config.
  otter::RunConfig cfg;
  cfg.ppo.actor_hidden = {3};
  cfg.ppo.critic_hidden = {3};
  otter::rl::NetSpec spec;
  spec.obs_dim = env.obs_dim();
  spec.act_dim = 2;
  spec.actor_hidden = cfg.ppo.actor_hidden;
  spec.critic_hidden = cfg.ppo.critic_hidden;
  otter::rl::ActorCritic model(spec, 1);
  otter::rl::ObsNormalizer norm(spec.obs_dim, true, cfg.ppo.obs_clip);
  otter::rl::TensorDict d;
  otter::rl::save_policy(d, model, cfg.ppo);
  norm.save(d, "obs_rms");
  d["meta.config_toml"] = otter::rl::bytes_to_tensor(otter::to_toml(cfg));
  d["progress.global_step"] = otter::rl::int_tensor(0);
  std::string bytes = otter::rl::encode_tensors(d);
  bytes.resize(bytes.size() - 24);  // the payload: the fuzz target seals it again
  write(out / "fuzz_checkpoint" / "tiny_policy.payload", bytes);
  return 0;
}
