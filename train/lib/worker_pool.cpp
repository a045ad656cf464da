#include "otter_rl/worker_pool.hpp"

#include <immintrin.h>
#include <omp.h>

#include <chrono>
#include <stdexcept>

namespace otter::rl {
namespace {

// Spin until pred() or kSpinMicros have passed; true if pred() became true.
template <class Pred>
bool spin_until(Pred pred) {
  const auto limit = std::chrono::steady_clock::now() + std::chrono::microseconds(WorkerPool::kSpinMicros);
  for (int i = 0;; ++i) {
    if (pred()) return true;
    _mm_pause();
    if ((i & 63) == 63) {
      std::this_thread::yield();  // lets other runnable threads of a busy machine have this core
      if (std::chrono::steady_clock::now() > limit) return false;
    }
  }
}

}  // namespace

WorkerPool::WorkerPool(int workers) : n_(workers), errors_(static_cast<std::size_t>(workers)) {
  if (workers < 1) throw std::invalid_argument("WorkerPool: workers must be >= 1");
  for (int w = 1; w < n_; ++w) threads_.emplace_back([this, w] { loop(w); });
}

WorkerPool::~WorkerPool() {
  {
    std::lock_guard<std::mutex> lk(mu_);
    stop_ = true;
  }
  cv_start_.notify_all();
  for (auto& t : threads_) t.join();
}

void WorkerPool::loop(int w) {
  omp_set_num_threads(1);  // ops inside a task stay on this thread (OpenBLAS-openmp follows it)
  std::uint64_t seen = 0;
  while (true) {
    auto ready = [&] { return stop_.load(std::memory_order_acquire) || generation_.load(std::memory_order_acquire) != seen; };
    if (!spin_until(ready)) {
      std::unique_lock<std::mutex> lk(mu_);
      cv_start_.wait(lk, ready);
    }
    if (stop_) return;
    seen = generation_.load(std::memory_order_acquire);
    try {
      (*task_)(w);
    } catch (...) {
      errors_[static_cast<std::size_t>(w)] = std::current_exception();
    }
    if (pending_.fetch_sub(1, std::memory_order_acq_rel) == 1) {
      std::lock_guard<std::mutex> lk(mu_);  // pairs with the caller's wait on cv_done_
      cv_done_.notify_one();
    }
  }
}

void WorkerPool::run(const std::function<void(int)>& f) {
  for (auto& e : errors_) e = nullptr;
  if (n_ > 1) {
    task_ = &f;
    pending_.store(n_ - 1, std::memory_order_release);
    {
      std::lock_guard<std::mutex> lk(mu_);
      generation_.fetch_add(1, std::memory_order_acq_rel);
    }
    cv_start_.notify_all();
  }
  try {
    f(0);
  } catch (...) {
    errors_[0] = std::current_exception();
  }
  if (n_ > 1) {
    auto done = [&] { return pending_.load(std::memory_order_acquire) == 0; };
    if (!spin_until(done)) {
      std::unique_lock<std::mutex> lk(mu_);
      cv_done_.wait(lk, done);
    }
  }
  for (auto& e : errors_)
    if (e) std::rethrow_exception(e);
}

}  // namespace otter::rl
