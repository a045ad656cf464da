// otter_train: train a docking controller with PPO, DDPG or TD3 (--algo, train.algo).
//
//   otter_train --envs 4096                      # case 3, measured current, project defaults
//   otter_train --config configs/case2.toml --set ppo.lr=1e-4 --minutes 30 --seed 3
//   otter_train --resume runs/20240101-120000    # continue exactly where it stopped
//   otter_train --config configs/case1.toml --algo td3   # the off-policy learners (offpolicy.hpp)
//
// A run directory holds config.toml (the resolved config), metrics.csv (one row per iteration,
// see otter_rl::metrics_csv_header) and checkpoints/: latest.pt (every train.checkpoint_every
// iterations, at the end and on SIGINT/SIGTERM) and iter_<N>.pt (every train.keep_every
// iterations, by default every 10th checkpoint, and the last).
// Exit status: 0 finished or interrupted (checkpoint written), 1 bad usage/config, 2 non-finite
// training (the last good checkpoint is kept), 3 other errors, 4 a distributed job failed (a rank
// died, hung or diverged; the last checkpoint is kept).
//
// DISTRIBUTED (PPO only; docs/training.md, "Across processes and machines"): with WORLD_SIZE > 1
// (torchrun's variables MASTER_ADDR, MASTER_PORT, WORLD_SIZE, RANK, LOCAL_RANK, or the flags of
// the same names) this process is one rank of a data-parallel job over c10d Gloo: every rank
// steps its own --envs envs (envs rank*N .. (rank+1)*N-1 of one big env) and the job follows one
// process with WORLD_SIZE*N envs to within float rounding. Rank 0 writes the run directory;
// --resume is read by rank 0 and sent to the others. scripts/train_dist.sh starts local ranks.
//
// THREADS (--threads K, default all cores), measured with bench_ppo at 4096 envs x 64 steps,
// 64x64 tanh nets, on the 2-vCPU dev VM while it was otherwise idle:
//   LibTorch intra-op OpenMP, 1 thread:       update 1.13 s, rollout inference 0.12 s
//   LibTorch intra-op OpenMP, 2 threads:      update 1.37 s, rollout 3-4 s (sleeping OpenMP threads
//                                             take 0.1-1.3 ms to wake on this VM, ~40 regions/step)
//   intra-op 1 + 2 data-parallel workers:     update 0.60 s, rollout 0.09 s (WorkerPool, spinning)
//   env OpenMP threads 1 vs 2 (with workers): 6 ms vs 5-190 ms per iteration (the 2nd OpenMP thread
//                                             competes with the spinning worker)
// => every LibTorch op single-threaded, K learner workers, env on 1 thread: iterate() 0.70 s
//    = ~370k env steps/s end-to-end with K = 2 (217k with K = 1) when the machine is quiet
//    (4 x 4 minibatches; with the 4 x 16 default 0.73 s, 359k: docs/performance.md).
#include <signal.h>
#include <sys/types.h>
#include <unistd.h>

#include <CLI/CLI.hpp>

#include <algorithm>
#include <atomic>
#include <chrono>
#include <cmath>
#include <csignal>
#include <cstdio>
#include <ctime>
#include <filesystem>
#include <fstream>
#include <iostream>
#include <iterator>
#include <limits>
#include <sstream>
#include <string>
#include <vector>

#include "otter/config.hpp"
#include "otter/docking_env.hpp"
#include "otter_rl/checkpoint.hpp"
#include "otter_rl/dist.hpp"
#include "otter_rl/eval_policy.hpp"
#include "otter_rl/offpolicy.hpp"
#include "otter_rl/threads.hpp"
#include "otter_rl/trainer.hpp"

namespace fs = std::filesystem;
using namespace otter;
using namespace otter::rl;

namespace {

std::atomic<int> g_signal{0};

extern "C" void on_signal(int sig) {
  g_signal = sig;
  // A second Ctrl-C kills at once.
  std::signal(sig, SIG_DFL);
}

std::string timestamp() {
  std::time_t t = std::time(nullptr);
  char buf[32];
  std::strftime(buf, sizeof buf, "%Y%m%d-%H%M%S", std::localtime(&t));
  return buf;
}

std::string human(double v) {
  char buf[32];
  if (std::fabs(v) >= 1e9) std::snprintf(buf, sizeof buf, "%.2fG", v / 1e9);
  else if (std::fabs(v) >= 1e6) std::snprintf(buf, sizeof buf, "%.2fM", v / 1e6);
  else if (std::fabs(v) >= 1e3) std::snprintf(buf, sizeof buf, "%.1fk", v / 1e3);
  else std::snprintf(buf, sizeof buf, "%.0f", v);
  return buf;
}

std::string clock_str(double s) {
  if (!std::isfinite(s) || s < 0) return "--:--";
  const long t = std::lround(s);
  char buf[32];
  if (t >= 3600) std::snprintf(buf, sizeof buf, "%ld:%02ld:%02ld", t / 3600, (t / 60) % 60, t % 60);
  else std::snprintf(buf, sizeof buf, "%02ld:%02ld", t / 60, t % 60);
  return buf;
}

// Which limit ends the run, as said at its start.
std::string budget_text(const TrainConfig& t, bool off_policy) {
  const std::string steps = human(static_cast<double>(t.total_steps)) + " env steps";
  char mins[32];
  std::snprintf(mins, sizeof mins, "%g min", t.minutes);
  // The off-policy learners keep their learning rates constant.
  const std::string lr = off_policy ? "" : " (learning rate annealed over the first)";
  if (t.total_steps > 0 && t.minutes > 0)
    return "stops at " + steps + " or " + mins + " of training, whichever comes first" + lr;
  if (t.total_steps > 0) return "stops at " + steps + (off_policy ? "" : " (learning rate annealed over them)");
  return std::string("stops after ") + mins + " of training (time budget" +
         (off_policy ? "" : "; learning rate annealed over it") + "; not bit-reproducible)";
}

std::string iteration_line(const IterationMetrics& m, double progress, double eta_s, bool off_policy) {
  char buf[320], learner[96];
  if (off_policy)  // the critic's TD loss, the actor's -Q, gradient updates this iteration
    std::snprintf(learner, sizeof learner, "q_loss %.4g | pi_loss %.4g | %d upd", m.update.v_loss, m.update.pg_loss,
                  m.update.minibatches_done);
  else if (m.update.smooth_loss > 0 || m.update.smooth_spatial_loss > 0)  // ppo.smooth_*: the terms, unweighted
    std::snprintf(learner, sizeof learner, "kl %.4f | ev %5.2f | smooth %.4f / %.4f", m.update.approx_kl,
                  m.update.explained_variance, m.update.smooth_loss, m.update.smooth_spatial_loss);
  else
    std::snprintf(learner, sizeof learner, "kl %.4f | ev %5.2f", m.update.approx_kl, m.update.explained_variance);
  auto opt = [](double v, const char* f) {
    if (std::isnan(v)) return std::string("-");
    char b[32];
    std::snprintf(b, sizeof b, f, v);
    return std::string(b);
  };
  std::snprintf(buf, sizeof buf, "it %5ld | %8s steps | %6s sps | ret %8s | success %6s (%ld ep) | len %6s | %s | %s | %5.1f%% left %s",
                static_cast<long>(m.iteration), human(static_cast<double>(m.global_step)).c_str(), human(m.sps).c_str(),
                opt(m.mean_return, "%.1f").c_str(), opt(100 * m.success_rate, "%.1f%%").c_str(),
                static_cast<long>(m.episodes), opt(m.mean_length, "%.0f").c_str(), learner, clock_str(m.wall_s).c_str(), 100 * std::min(progress, 1.0), clock_str(eta_s).c_str());
  return buf;
}

// Keep the whole rows of iterations <= last (a resumed run rewrites what came after its
// checkpoint). A process killed while appending leaves a partial last row (no newline, possibly a
// prefix that still parses, "12,3" of "12,393216,..."): only newline-terminated rows with the
// header's number of fields and a numeric iteration count.
void rewrite_metrics(const fs::path& path, std::int64_t last) {
  std::string text;
  {
    std::ifstream in(path, std::ios::binary);
    text.assign(std::istreambuf_iterator<char>(in), std::istreambuf_iterator<char>());
  }
  const std::string header = metrics_csv_header();
  const auto fields = std::count(header.begin(), header.end(), ',');
  std::string out = header + "\n";
  std::size_t pos = text.find('\n');  // skip the header line
  while (pos != std::string::npos && pos + 1 < text.size()) {
    const std::size_t end = text.find('\n', pos + 1);
    if (end == std::string::npos) break;  // a partial row: dropped
    const std::string line = text.substr(pos + 1, end - pos - 1);
    pos = end;
    if (line.empty() || std::count(line.begin(), line.end(), ',') != fields) continue;
    const std::string it = line.substr(0, line.find(','));
    if (it.empty() || it.find_first_not_of("0123456789") != std::string::npos || it.size() > 18) continue;
    if (std::stoll(it) <= last) out += line + "\n";
  }
  write_file_atomic(path.string(), out);
}

// Remove the temporary files of atomic writes (".<name>.tmp.<pid>", write_file_atomic) that a
// killed process left in `dir`, unless their writer is still alive. Returns how many it removed.
int remove_stale_temp_files(const fs::path& dir) {
  int removed = 0;
  std::error_code ec;
  if (!fs::is_directory(dir, ec)) return 0;
  for (const auto& entry : fs::directory_iterator(dir, ec)) {
    const std::string name = entry.path().filename().string();
    const std::size_t at = name.rfind(".tmp.");
    if (name.empty() || name[0] != '.' || at == std::string::npos || !entry.is_regular_file(ec)) continue;
    const std::string pid = name.substr(at + 5);
    if (pid.empty() || pid.find_first_not_of("0123456789") != std::string::npos || pid.size() > 18) continue;
    // A pid above INT_MAX names no process (pid_max is at most 2^22 on Linux): its writer is dead.
    const long long p = std::stoll(pid);
    if (p != static_cast<long long>(::getpid()) && p <= std::numeric_limits<int>::max() &&
        ::kill(static_cast<pid_t>(p), 0) == 0)
      continue;  // a live writer
    if (fs::remove(entry.path(), ec)) {
      std::fprintf(stderr, "otter_train: removed %s (left by a killed write)\n", entry.path().string().c_str());
      ++removed;
    }
  }
  return removed;
}

struct Options {
  int envs = -1;
  std::vector<std::string> configs, sets;
  std::int64_t total_steps = -1;
  double minutes = -1;
  std::int64_t seed = -1;
  int threads = -1;
  std::string run_dir, resume, algo, init_from;
  // Distributed (flags override torchrun's environment variables).
  std::string master_addr, ifname;
  int master_port = -1, world_size = -1, rank = -1, local_rank = -1;
  double dist_timeout = -1;
  std::string dist_sampling = "exact";
};

// A checkpoint's bytes: latest.pt holds everything to resume (an off-policy learner's replay
// buffer too); the kept iter_N.pt files of an off-policy run hold the policy and optimiser only.
std::string checkpoint_bytes(const Trainer& tr, bool) { return encode_tensors(tr.state_dict()); }
std::string checkpoint_bytes(const OffPolicyTrainer& tr, bool resumable) { return encode_tensors(tr.state_dict(resumable)); }
int steps_per_iteration(const Trainer& tr) { return tr.config().ppo.steps_per_env; }
int steps_per_iteration(const OffPolicyTrainer& tr) { return off_policy_config(tr.config()).steps_per_iter; }

// The training loop, the same for every learner: iterate, log, checkpoint, stop on the budget or
// a signal. Returns the exit status.
// comm: null for a single process; else this rank's job (PPO only). Rank 0 writes every file;
// resume_dict: the checkpoint as rank 0 read and sent it (distributed resume).
template <class Learner>
int train_loop(Learner& tr, const RunConfig& cfg, const fs::path& run_dir, const std::string& resume_from, int threads,
               Comm* comm = nullptr, const TensorDict* resume_dict = nullptr) {
  constexpr bool off_policy = std::is_same_v<Learner, OffPolicyTrainer>;
  const int rank = comm ? comm->rank() : 0, world = comm ? comm->size() : 1;
  const bool writer = rank == 0;
  // Before the run directory exists: a checkpoint that does not fit leaves nothing behind.
  if (resume_from.empty() && !cfg.train.init_from.empty()) {
    if constexpr (std::is_same_v<Learner, Trainer>) {
      const int added = tr.warm_start(cfg.train.init_from);
      if (!comm || comm->rank() == 0) {
        std::fprintf(stderr, "warm start from %s (networks and normaliser statistics; fresh optimiser and schedule)\n",
                     cfg.train.init_from.c_str());
        if (added > 0)
          std::fprintf(stderr, "warm start: %d observation rows added after the checkpoint's, with zero weights\n", added);
      }
    }
  }
  if (writer) {
    fs::create_directories(run_dir / "checkpoints");
    remove_stale_temp_files(run_dir);
    remove_stale_temp_files(run_dir / "checkpoints");
  }
  const fs::path latest = run_dir / "checkpoints" / "latest.pt", metrics = run_dir / "metrics.csv";
  if (!resume_from.empty()) {
    const bool exact = resume_dict ? tr.load_state_dict(*resume_dict, resume_from) : tr.load_checkpoint(resume_from);
    if (writer)
      std::fprintf(stderr, "resumed %s at iteration %ld (%s steps)%s\n", resume_from.c_str(), static_cast<long>(tr.iteration()),
                   human(static_cast<double>(tr.global_step())).c_str(),
                   exact ? "" : "; the env has no state snapshot, so its episodes restart (not bit-identical to an uninterrupted run)");
    if (writer) rewrite_metrics(metrics, tr.iteration());
  } else if (writer) {
    write_file_atomic(metrics.string(), metrics_csv_header() + "\n");
  }
  if (writer) write_file_atomic((run_dir / "config.toml").string(), to_toml(cfg));
  const std::string envs_text = world > 1 ? std::to_string(world) + " ranks x " + std::to_string(cfg.train.envs) + " envs (" +
                                                std::to_string(static_cast<long long>(world) * cfg.train.envs) + " in all)"
                                          : std::to_string(cfg.train.envs) + " envs";
  if (!writer)
    std::fprintf(stderr, "otter_train: rank %d of %d, envs %lld .. %lld of the job, learner workers %d; rank 0 writes %s\n", rank,
                 world, static_cast<long long>(rank) * cfg.train.envs, static_cast<long long>(rank + 1) * cfg.train.envs - 1,
                 threads, run_dir.string().c_str());
  else
  std::fprintf(stderr, "otter_train: %s, task %s, %s x %d steps per iteration, %s, seed %lu, %s\n  run dir %s\n",
               cfg.train.algo.c_str(), cfg.task.name.c_str(), envs_text.c_str(), steps_per_iteration(tr),
               budget_text(cfg.train, off_policy).c_str(), static_cast<unsigned long>(cfg.train.seed),
               ("learner workers " + std::to_string(threads) + ", env threads " + std::to_string(kTrainingEnvThreads) + ", " + thread_info()).c_str(),
               run_dir.string().c_str());
  if constexpr (!off_policy) {
    if (writer && world > 1)
      std::fprintf(stderr, "  distributed: %d ranks over Gloo; per iteration %d collectives (+1 stop check), of them %d gradient "
                   "allreduces of %lld bytes each\n", world, tr.collectives_per_iteration(),
                   cfg.ppo.epochs * std::max(1, cfg.ppo.minibatches), static_cast<long long>(tr.gradient_allreduce_bytes()));
  }
  if (const double stream = best_shaping_stream(cfg); writer && !(cfg.task.reward.dock_bonus > stream))
    std::fprintf(stderr,
                 "otter_train: note: reward.dock_bonus = %g is below the best shaping stream r_max gamma / (1 - gamma) = %.0f:"
                 " the agent can be paid more for staying near the dock than for docking (docs/training.md)\n",
                 cfg.task.reward.dock_bonus, stream);
  std::signal(SIGINT, on_signal);
  std::signal(SIGTERM, on_signal);
  const bool tty = writer && ::isatty(STDERR_FILENO);
  std::ofstream csv;
  if (writer) csv.open(metrics, std::ios::app);
  const auto t_start = std::chrono::steady_clock::now();
  const std::int64_t step0 = tr.global_step();
  const int every = std::max(1, cfg.train.checkpoint_every);
  const int keep = cfg.train.keep_every > 0 ? cfg.train.keep_every : 10 * every;
  std::int64_t last_saved = tr.iteration();  // the iteration latest.pt holds
  // iter_N.pt before latest.pt: a kill between the two then leaves latest.pt at the previous
  // checkpoint, and the resumed run writes iter_N.pt again (the other order lost iter_N.pt for
  // good: latest.pt was already past it). scripts/kill_test.sh checks both.
  auto save = [&](bool permanent, bool to_latest) {
    // An off-policy iter_N.pt is the policy alone; only latest.pt needs the replay buffer.
    const std::string bytes = to_latest || !off_policy ? checkpoint_bytes(tr, true) : std::string();  // distributed: collective
    if (writer && permanent) {
      char name[32];
      std::snprintf(name, sizeof name, "iter_%06ld.pt", static_cast<long>(tr.iteration()));
      write_file_atomic((run_dir / "checkpoints" / name).string(), off_policy ? checkpoint_bytes(tr, false) : bytes);
    }
    if (!to_latest) return;
    if (writer) write_file_atomic(latest.string(), bytes);
    last_saved = tr.iteration();
  };
  auto save_due = [&] {
    const bool to_latest = tr.iteration() % every == 0, permanent = tr.iteration() % keep == 0;
    if (to_latest || permanent) save(permanent, to_latest);
  };
  std::string stop_reason;
  bool interrupted = false;
  try {
  while (true) {
    if (tr.finished()) {
      const bool by_steps = cfg.train.total_steps > 0 && tr.global_step() >= cfg.train.total_steps;
      stop_reason = by_steps ? "reached train.total_steps" : "reached train.minutes";
      break;
    }
    // Distributed: a signal on any rank stops every rank after the same iteration.
    interrupted = comm ? any_rank(*comm, g_signal != 0, "stop check") : g_signal != 0;
    if (interrupted) {
      stop_reason = g_signal == SIGINT ? "interrupted by SIGINT" : g_signal == SIGTERM ? "interrupted by SIGTERM"
                                                                                        : "interrupted (a signal on another rank)";
      break;
    }
    IterationMetrics m;
    try {
      m = tr.iterate();
    } catch (const NonFiniteError& e) {
      if (tty) std::fputs("\n", stderr);
      std::fprintf(stderr, "otter_train: %sstopping, %s\n  last good checkpoint: %s (iteration %ld)\n",
                   world > 1 ? ("rank " + std::to_string(rank) + ": ").c_str() : "", e.what(), latest.string().c_str(),
                   static_cast<long>(last_saved));
      return 2;
    }
    if (!writer) {
      save_due();
      continue;
    }
    csv << metrics_csv_row(m) << '\n' << std::flush;
    const double run_s = std::chrono::duration<double>(std::chrono::steady_clock::now() - t_start).count();
    // Progress towards the budget and the time left: steps at this process's mean speed, or the
    // time budget, whichever ends the run first.
    const double speed = static_cast<double>(tr.global_step() - step0) / std::max(run_s, 1e-9);
    double eta = std::numeric_limits<double>::infinity();
    if (cfg.train.total_steps > 0)
      eta = static_cast<double>(cfg.train.total_steps - tr.global_step()) / std::max(speed, 1e-9);
    if (cfg.train.minutes > 0) eta = std::min(eta, 60 * cfg.train.minutes - tr.wall_s());
    eta = std::max(eta, 0.0);
    const double frac = std::min(1.0, std::max(0.0, tr.progress()));
    if (tty) std::fputs("\r\033[K", stderr);
    if (m.iteration % std::max(1, cfg.train.log_every) == 0)
      std::fprintf(stderr, "%s\n", iteration_line(m, frac, eta, off_policy).c_str());
    save_due();
    if (tty) {
      const int width = 30, fill = static_cast<int>(frac * width);
      std::fprintf(stderr, "[%s%s] %5.1f%% %s steps, %s sps, ETA %s", std::string(fill, '#').c_str(),
                   std::string(width - fill, '.').c_str(), 100 * frac, human(static_cast<double>(tr.global_step())).c_str(),
                   human(speed).c_str(), clock_str(eta).c_str());
    }
  }
  if (tty) std::fputs("\r\033[K", stderr);
  // The final policy is always kept as iter_N.pt too (what reproduce.sh ships of an off-policy run).
  const bool latest_due = last_saved != tr.iteration() || tr.iteration() == 0 || interrupted || (!comm && g_signal);
  if (latest_due || tr.iteration() % keep != 0) save(true, latest_due);
  } catch (const DistError& e) {
    if (tty) std::fputs("\n", stderr);
    std::fprintf(stderr, "otter_train: distributed job failed: %s\n  last checkpoint: %s (iteration %ld); restart the job with "
                 "--resume %s\n", e.what(), latest.string().c_str(), static_cast<long>(last_saved), run_dir.string().c_str());
    return 4;
  }
  if (!writer) return 0;
  std::fprintf(stderr, "otter_train: %s at iteration %ld (%s steps); checkpoint %s\n", stop_reason.c_str(),
               static_cast<long>(tr.iteration()), human(static_cast<double>(tr.global_step())).c_str(), latest.string().c_str());
  if (interrupted || (!comm && g_signal)) std::fprintf(stderr, "  continue with: otter_train --resume %s\n", run_dir.string().c_str());
  return 0;
}

}  // namespace

int main(int argc, char** argv) {
  CLI::App app{"Train an Otter docking controller with PPO, DDPG or TD3 (LibTorch, CPU)."};
  Options o;
  app.add_option("--envs", o.envs, "number of parallel envs (default: train.envs; when 0 or unset, 4096 for ppo and 128 for ddpg and td3)")->check(CLI::PositiveNumber);
  app.add_option("--config", o.configs, "TOML config file (repeatable, merged in order), e.g. configs/case2.toml");
  app.add_option("--set", o.sets, "override one key, TOML value syntax: --set ppo.lr=1e-4 (repeatable)");
  app.add_option("--total-steps", o.total_steps, "stop after this many env steps (train.total_steps)")->check(CLI::PositiveNumber);
  app.add_option("--minutes", o.minutes,
                 "time budget: stop after this many minutes of training, summed over resumes (train.minutes); without "
                 "--total-steps it lifts the step limit, so the learning-rate schedule spans the minutes")
      ->check(CLI::NonNegativeNumber);
  app.add_option("--seed", o.seed, "run seed (train.seed)")->check(CLI::NonNegativeNumber);
  app.add_option("--threads", o.threads, "learner worker threads (train.threads; 0 = all cores)")->check(CLI::NonNegativeNumber);
  app.add_option("--algo", o.algo, "learner: ppo, ddpg or td3 (train.algo; default ppo)");
  app.add_option("--run-dir", o.run_dir, "run directory (default runs/<timestamp>)");
  app.add_option("--init-from", o.init_from,
                 "warm start (PPO): start from the networks and normaliser of this checkpoint, e.g. models/case3_dvl.pt, "
                 "with a fresh optimiser and schedule (train.init_from)");
  app.add_option("--resume", o.resume, "continue the run in this directory from checkpoints/latest.pt");
  auto* dist = app.add_option_group("distributed", "one rank of a data-parallel job (PPO; the flags override torchrun's variables)");
  dist->add_option("--master-addr", o.master_addr, "address of rank 0's rendezvous store (MASTER_ADDR; default 127.0.0.1)");
  dist->add_option("--master-port", o.master_port, "its port (MASTER_PORT; default 29500)")->check(CLI::Range(1, 65535));
  dist->add_option("--world-size", o.world_size, "number of ranks (WORLD_SIZE; default 1: a single process)")->check(CLI::PositiveNumber);
  dist->add_option("--rank", o.rank, "this process's rank, 0 .. world size - 1 (RANK)")->check(CLI::NonNegativeNumber);
  dist->add_option("--local-rank", o.local_rank, "its rank on this host (LOCAL_RANK; informational)")->check(CLI::NonNegativeNumber);
  dist->add_option("--dist-timeout", o.dist_timeout,
                   "seconds a rendezvous or collective may wait for the other ranks before the job stops with an error "
                   "naming the rank (OTTER_DIST_TIMEOUT; default 60)")
      ->check(CLI::PositiveNumber);
  dist->add_option("--dist-sampling", o.dist_sampling,
                   "exact: the job draws the noise and minibatches of one process with all ranks' envs (follows it to float "
                   "rounding; O(ranks) work per rank); rank: each rank draws its own (scales; default exact)")
      ->check(CLI::IsMember({"exact", "rank"}));
  dist->add_option("--dist-ifname", o.ifname, "network interface for Gloo (GLOO_SOCKET_IFNAME; default: by host name)");
  CLI11_PARSE(app, argc, argv);

  DistConfig dcfg;
  try {
    dcfg = dist_config_from_env();
    if (!o.master_addr.empty()) dcfg.master_addr = o.master_addr;
    if (o.master_port > 0) dcfg.master_port = o.master_port;
    if (o.world_size > 0) dcfg.world_size = o.world_size;
    if (o.rank >= 0) dcfg.rank = o.rank;
    if (o.local_rank >= 0) dcfg.local_rank = o.local_rank;
    if (o.dist_timeout > 0) dcfg.timeout_s = o.dist_timeout;
    if (!o.ifname.empty()) dcfg.ifname = o.ifname;
    validate(dcfg);
  } catch (const std::exception& e) {
    std::fprintf(stderr, "otter_train: %s\n", e.what());
    return 1;
  }
  std::unique_ptr<Comm> comm;
  if (dcfg.enabled()) {
    try {
      comm = make_comm(dcfg);
    } catch (const std::exception& e) {
      std::fprintf(stderr, "otter_train: %s\n", e.what());
      return 4;
    }
  }
  const int rank = dcfg.enabled() ? dcfg.rank : 0;
  TensorDict resume_dict;  // distributed resume: the checkpoint rank 0 read

  RunConfig cfg;
  fs::path run_dir;
  std::string resume_from;
  try {
    if (!o.resume.empty()) {
      if (!o.configs.empty() || !o.sets.empty() || o.seed >= 0 || !o.run_dir.empty() || !o.algo.empty() ||
          !o.init_from.empty())
        throw ConfigError("--resume continues a run with its own config: --config, --set, --seed, --algo, --run-dir and "
                          "--init-from are not allowed");
      run_dir = o.resume;
      resume_from = (run_dir / "checkpoints" / "latest.pt").string();
      if (comm) {
        // Rank 0 reads the checkpoint (the others need no shared file system) and sends it.
        std::string bytes, err;
        if (rank == 0) {
          try {
            std::ifstream in(resume_from, std::ios::binary);
            if (!in) throw CheckpointError("cannot open checkpoint '" + resume_from + "'");
            bytes.assign(std::istreambuf_iterator<char>(in), std::istreambuf_iterator<char>());
            decode_tensors(bytes, resume_from);  // a bad file is rank 0's error, not the others'
          } catch (const std::exception& e) {
            err = e.what();
            bytes.clear();
          }
        }
        bytes = broadcast_bytes(*comm, bytes, 0, "resume checkpoint");
        if (bytes.empty()) throw ConfigError(rank == 0 ? err : "rank 0 could not read " + resume_from + " (see its log)");
        resume_dict = decode_tensors(bytes, resume_from);
        cfg = parse_run_config(tensor_to_bytes(resume_dict.at("meta.config_toml")), resume_from);
      } else {
        cfg = parse_run_config(checkpoint_config_toml(resume_from), resume_from);
      }
      resolve_envs(cfg);  // a checkpoint written by another trainer may leave train.envs = 0 (the learner's own)
      if (o.envs > 0 && o.envs != cfg.train.envs)
        throw ConfigError("--envs " + std::to_string(o.envs) + " differs from the run's train.envs = " + std::to_string(cfg.train.envs));
    } else {
      if (!o.configs.empty()) cfg = load_run_config_files(o.configs);
      if (!o.algo.empty()) cfg.train.algo = o.algo;  // before the overrides, which may set its keys
      if (!o.init_from.empty()) cfg.train.init_from = o.init_from;
      apply_overrides(cfg, o.sets);
      if (o.envs > 0) cfg.train.envs = o.envs;
      resolve_envs(cfg);  // the learner's default when neither a file, --set nor --envs gave one
      if (o.seed >= 0) cfg.train.seed = static_cast<std::uint64_t>(o.seed);
      run_dir = o.run_dir.empty() ? fs::path("runs") / timestamp() : fs::path(o.run_dir);
      if (comm) run_dir = broadcast_bytes(*comm, run_dir.string(), 0, "run directory");  // rank 0's timestamp
      if (rank == 0 && fs::exists(run_dir / "checkpoints" / "latest.pt"))
        throw ConfigError("run directory " + run_dir.string() + " already holds a run; use --resume " + run_dir.string() +
                          " or another --run-dir");
    }
    // Stop criteria and threads may change on resume (note: total_steps also sets the LR schedule).
    if (o.total_steps > 0) cfg.train.total_steps = o.total_steps;
    if (o.minutes >= 0) cfg.train.minutes = o.minutes;
    // A time budget alone spans the whole schedule (no hidden step limit ends it first).
    if (o.minutes > 0 && o.total_steps <= 0) cfg.train.total_steps = 0;
    if (o.threads >= 0) cfg.train.threads = o.threads;
    validate(cfg);
    if (comm && cfg.train.algo != "ppo")
      throw ConfigError("distributed training (WORLD_SIZE > 1) is PPO only; train.algo = " + cfg.train.algo);
  } catch (const DistError& e) {
    std::fprintf(stderr, "otter_train: %s\n", e.what());
    return 4;
  } catch (const std::exception& e) {
    std::fprintf(stderr, "otter_train: %s%s\n", comm ? ("rank " + std::to_string(rank) + ": ").c_str() : "", e.what());
    // The others learn it in the start check below (or time out if this rank could not get there).
    if (comm) {
      try {
        any_rank(*comm, true, "start check");
      } catch (const std::exception&) {
      }
    }
    return 1;
  }
  if (comm) {
    try {
      if (any_rank(*comm, false, "start check")) {
        std::fprintf(stderr, "otter_train: rank %d: another rank refused its config or run directory (see its log)\n", rank);
        return 1;
      }
    } catch (const std::exception& e) {
      std::fprintf(stderr, "otter_train: %s\n", e.what());
      return 4;
    }
  }

  try {
    const int threads = configure_threads(cfg.train.threads);
    // The env steps on 1 OpenMP thread (kTrainingEnvThreads; see THREADS above).
    DockingEnv env(cfg.task, cfg.train.envs, cfg.train.seed, kTrainingEnvThreads);
    if (cfg.train.algo == "ppo") {
      if (comm) {
        // This rank's envs are envs rank*N .. (rank+1)*N-1 of one big env.
        env.set_env_index_offset(static_cast<std::uint64_t>(rank) * static_cast<std::uint64_t>(cfg.train.envs));
        Trainer tr(cfg, env, comm.get(), o.dist_sampling == "rank");
        return train_loop(tr, cfg, run_dir, resume_from, threads, comm.get(), resume_from.empty() ? nullptr : &resume_dict);
      }
      Trainer tr(cfg, env);
      return train_loop(tr, cfg, run_dir, resume_from, threads);
    }
    std::unique_ptr<OffPolicyTrainer> tr;
    try {
      tr = std::make_unique<OffPolicyTrainer>(cfg, env);
    } catch (const ConfigError& e) {  // a replay buffer that does not fit
      std::fprintf(stderr, "otter_train: %s\n", e.what());
      return 1;
    }
    return train_loop(*tr, cfg, run_dir, resume_from, threads);
  } catch (const DistError& e) {
    std::fprintf(stderr, "\notter_train: distributed job failed: %s\n", e.what());
    return 4;
  } catch (const std::exception& e) {
    std::fprintf(stderr, "\notter_train: %s%s\n", comm ? ("rank " + std::to_string(rank) + ": ").c_str() : "", e.what());
    return 3;
  }
}
