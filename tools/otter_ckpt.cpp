// otter_ckpt: check that training checkpoints load as `otter_train --resume` loads them, and print
// a digest of what a resumed run continues from (scripts/kill_test.sh compares them bitwise).
//
//   otter_ckpt CKPT...            one line per file: "<file> ok iteration <i> steps <n> digest <hex>"
//   otter_ckpt --quiet CKPT...    nothing on success
//
// A data-parallel job's checkpoint (scripts/train_dist.sh) is checked rank by rank, each part as that
// rank's --resume loads it; its line ends "(job of W ranks, ...)".
// A file that does not load (checksum, archive, layout, config, seed or env snapshot) prints
// "<file> UNLOADABLE: <why>" on stderr. Exit status: 0 every file loaded, 1 any did not, 2 usage.
//
// The digest is FNV-1a-64 over every tensor's name, dtype, shape and bytes, in name order, except
// progress.wall_s (the training wall time, which differs between runs by nature): the parameters,
// optimiser moments, normaliser statistics, progress counters, config and env snapshot.
#include <CLI/CLI.hpp>

#include <cstdint>
#include <cstdio>
#include <string>
#include <vector>

#include "otter/config.hpp"
#include "otter/docking_env.hpp"
#include "otter_rl/checkpoint.hpp"
#include "otter_rl/threads.hpp"
#include "otter_rl/trainer.hpp"

namespace {

struct Fnv {
  std::uint64_t h = 0xcbf29ce484222325ULL;
  void add(const void* p, std::size_t n) {
    const auto* b = static_cast<const unsigned char*>(p);
    for (std::size_t i = 0; i < n; ++i) h = (h ^ b[i]) * 0x100000001b3ULL;
  }
  void add(const std::string& s) {
    const std::uint64_t n = s.size();
    add(&n, sizeof n);
    add(s.data(), s.size());
  }
};

std::uint64_t digest(const otter::rl::TensorDict& d) {
  Fnv f;
  for (const auto& [name, t] : d) {
    if (name == "progress.wall_s") continue;
    f.add(name);
    const torch::Tensor c = t.contiguous();
    const std::string dtype(c.dtype().name());
    f.add(dtype);
    for (const std::int64_t s : c.sizes()) f.add(&s, sizeof s);
    f.add(c.data_ptr(), c.numel() * c.element_size());
  }
  return f.h;
}

}  // namespace

int main(int argc, char** argv) {
  CLI::App app{"Check that otter_train checkpoints load for --resume and print a digest of each."};
  std::vector<std::string> files;
  bool quiet = false;
  app.add_option("checkpoints", files, "checkpoint files (latest.pt, iter_N.pt)")->required();
  app.add_flag("--quiet", quiet, "print nothing for files that load");
  try {
    app.parse(argc, argv);
  } catch (const CLI::ParseError& e) {
    return app.exit(e) == 0 ? 0 : 2;  // --help: 0; bad usage: 2 (as documented above)
  }

  otter::rl::configure_threads(1);
  int bad = 0;
  for (const std::string& path : files) {
    try {
      const otter::rl::TensorDict d = otter::rl::load_tensors(path);
      auto it = d.find("meta.config_toml");
      if (it == d.end()) throw otter::rl::CheckpointError("checkpoint '" + path + "' has no meta.config_toml");
      otter::RunConfig cfg = otter::parse_run_config(otter::rl::tensor_to_bytes(it->second), path);
      cfg.train.threads = 1;  // one learner worker to load (the worker count is not in the checks)
      // A data-parallel job's checkpoint (otter_rl/dist.hpp) holds rank 0's state and every other
      // rank's env snapshot and running returns: check each rank's part as that rank loads it.
      const auto ws = d.find("dist.world_size");
      const std::int64_t ranks = ws == d.end() ? 1 : otter::rl::tensor_int(ws->second);
      if (ranks < 1) throw otter::rl::CheckpointError("checkpoint '" + path + "': dist.world_size < 1");
      long iteration = 0, steps = 0;
      for (std::int64_t r = 0; r < ranks; ++r) {
        otter::rl::TensorDict part;
        for (const auto& [k, v] : d)
          if (ranks == 1 || k.rfind("dist.", 0) != 0) part[k] = v;
        const std::string source = ranks == 1 ? path : path + " (rank " + std::to_string(r) + " of " + std::to_string(ranks) + ")";
        if (r > 0) {
          const std::string key = "dist.rank_" + std::to_string(r);
          auto pr = d.find(key);
          if (pr == d.end()) throw otter::rl::CheckpointError("checkpoint '" + path + "' has no " + key);
          const otter::rl::TensorDict own = otter::rl::decode_tensors(otter::rl::tensor_to_bytes(pr->second), source);
          for (const char* k : {"env.state", "ret_rms.returns"}) {
            auto o = own.find(k);
            if (o == own.end()) throw otter::rl::CheckpointError("checkpoint '" + source + "': " + key + " has no " + k);
            part[k] = o->second;
          }
        }
        // Exactly what --resume does: an env and a learner of the checkpoint's config, then the
        // load (layout, seed, optimiser, normalisers and the env snapshot with its value checks).
        otter::DockingEnv env(cfg.task, otter::train_envs(cfg), cfg.train.seed, 1);
        env.set_env_index_offset(static_cast<std::uint64_t>(r) * static_cast<std::uint64_t>(otter::train_envs(cfg)));
        otter::rl::Trainer tr(cfg, env);
        if (!tr.load_state_dict(part, source))
          throw otter::rl::CheckpointError("checkpoint '" + source + "' has no env snapshot");
        iteration = static_cast<long>(tr.iteration());
        steps = static_cast<long>(tr.global_step());
      }
      if (!quiet)
        std::printf("%s ok iteration %ld steps %ld digest %016llx%s\n", path.c_str(), iteration, steps,
                    static_cast<unsigned long long>(digest(d)),
                    ranks > 1 ? (" (job of " + std::to_string(ranks) + " ranks, every rank's part loads)").c_str() : "");
    } catch (const std::exception& e) {
      std::fprintf(stderr, "%s UNLOADABLE: %s\n", path.c_str(), e.what());
      ++bad;
    }
  }
  return bad ? 1 : 0;
}
