#include "otter_rl/threads.hpp"

#include <malloc.h>
#include <omp.h>

#include <ATen/Parallel.h>
#include <torch/torch.h>

#include <sstream>
#include <thread>

namespace otter::rl {

void tune_allocator() {
  mallopt(M_MMAP_THRESHOLD, 32 << 20);
  mallopt(M_TRIM_THRESHOLD, 1 << 30);
  mallopt(M_TOP_PAD, 64 << 20);
}

int resolve_threads(int threads) {
  return threads > 0 ? threads : static_cast<int>(std::max(1u, std::thread::hardware_concurrency()));
}

int configure_threads(int threads) {
  static const bool tuned = (tune_allocator(), true);
  (void)tuned;
  static bool interop_set = false;
  if (!interop_set) {
    interop_set = true;
    try {
      at::set_num_interop_threads(1);
    } catch (const c10::Error&) {
      // Already started by earlier torch work: keep it.
    }
  }
  torch::set_num_threads(1);  // also omp_set_num_threads(1) in this thread
  omp_set_num_threads(1);
  return resolve_threads(threads);
}

std::string thread_info() {
  std::ostringstream os;
  os << "torch intra-op " << at::get_num_threads() << ", inter-op " << at::get_num_interop_threads()
     << ", OpenMP max " << omp_get_max_threads();
  return os.str();
}

}  // namespace otter::rl
