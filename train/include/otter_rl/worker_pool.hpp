// A tiny fork-join pool for coarse-grained data parallelism (one task per worker per call).
//
// Why not OpenMP: on this 2-vCPU VM a sleeping thread takes 0.1-1.3 ms to wake up, so the ~100
// fine-grained OpenMP regions of one minibatch (or the ~40 of one rollout step) cost more than
// they gain. Here a call hands each worker one large share, and idle workers spin for up to
// kSpinMicros before they block, so calls that follow each other closely (rollout steps,
// minibatches) do not pay the wake-up.
#pragma once

#include <atomic>
#include <condition_variable>
#include <cstdint>
#include <exception>
#include <functional>
#include <mutex>
#include <thread>
#include <vector>

namespace otter::rl {

class WorkerPool {
 public:
  static constexpr int kSpinMicros = 3000;

  explicit WorkerPool(int workers);  // workers >= 1; worker 0 is the calling thread
  ~WorkerPool();
  WorkerPool(const WorkerPool&) = delete;
  WorkerPool& operator=(const WorkerPool&) = delete;

  int size() const { return n_; }
  // Run f(w) for w = 0..size()-1 concurrently (f(0) on the caller) and wait for all. The first
  // exception thrown by any f(w) is rethrown here after all have finished. Not reentrant.
  void run(const std::function<void(int)>& f);

 private:
  void loop(int w);
  int n_;
  std::vector<std::thread> threads_;
  std::mutex mu_;
  std::condition_variable cv_start_, cv_done_;
  const std::function<void(int)>* task_ = nullptr;
  std::atomic<std::uint64_t> generation_{0};
  std::atomic<int> pending_{0};
  std::atomic<bool> stop_{false};
  std::vector<std::exception_ptr> errors_;
};

}  // namespace otter::rl
