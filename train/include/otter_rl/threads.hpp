// Thread settings for this 2-vCPU VM. Measured (bench/bench_ppo.cpp, report in otter_train.cpp):
// a sleeping OpenMP worker takes 0.1-1.3 ms to wake up here, so LibTorch's fine-grained intra-op
// parallelism (one OpenMP region per op, ~100 per minibatch) makes 2 threads 3-30x SLOWER than 1.
// The learner therefore runs every LibTorch op single-threaded (intra-op 1, inter-op 1, OpenMP and
// thus OpenBLAS-openmp 1 in the calling thread) and uses the cores by coarse-grained data
// parallelism instead: PPOUpdater splits each minibatch over K worker threads (WorkerPool).
#pragma once

#include <string>

namespace otter::rl {

// OpenMP threads of the DockingEnv during training (otter_train, otter_bench): 1. The env costs
// about 1 % of an iteration at 4096 envs, and a second OpenMP thread would compete with the
// learner's spinning worker (measured in otter_train.cpp's THREADS note).
inline constexpr int kTrainingEnvThreads = 1;

// K <= 0: all cores.
int resolve_threads(int threads);
// Applies the settings above and returns resolve_threads(threads), the number of update workers
// (and env threads, if the caller wants them). Safe to call more than once (the inter-op setting
// can only be applied before the first parallel work; later calls keep it). Also calls
// tune_allocator() once.
int configure_threads(int threads);

// glibc malloc: serve blocks up to 32 MiB (its maximum) from the heap and never trim it, so the
// 16 MiB activations of a 65536-row minibatch reuse memory instead of being mmap'ed and
// page-faulted afresh for every op. Measured on this VM: a 64x64 critic forward+backward on
// 65536 rows takes 300-650 ms with ~25k page faults per call, 42 ms without.
void tune_allocator();

// One line: "torch intra-op K, inter-op 1, OpenMP max M, ATen parallel backend ...".
std::string thread_info();

}  // namespace otter::rl
