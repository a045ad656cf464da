// Mutable state of N Otters in structure-of-arrays form: one contiguous, 64-byte aligned array per
// state component over all vessels (model spec §1). Arrays are padded to a whole number of SIMD
// blocks (kBlock vessels); padded lanes hold a vessel at rest and are never reported.
#pragma once

#include <cstddef>
#include <cstdint>
#include <cstdlib>
#include <new>
#include <vector>

namespace otter {

// Vessels per kernel block. Every vessel is stepped by the same vector code path whatever N and
// the thread count are, so results are bitwise reproducible.
inline constexpr int kBlock = 16;

template <class T, std::size_t Align = 64>
struct AlignedAllocator {
  using value_type = T;
  AlignedAllocator() = default;
  template <class U> AlignedAllocator(const AlignedAllocator<U, Align>&) {}
  template <class U> struct rebind { using other = AlignedAllocator<U, Align>; };
  T* allocate(std::size_t n) {
    std::size_t bytes = ((n * sizeof(T) + Align - 1) / Align) * Align;
    void* p = std::aligned_alloc(Align, bytes == 0 ? Align : bytes);
    if (!p) throw std::bad_alloc();
    return static_cast<T*>(p);
  }
  void deallocate(T* p, std::size_t) noexcept { std::free(p); }
  bool operator==(const AlignedAllocator&) const { return true; }
  bool operator!=(const AlignedAllocator&) const { return false; }
};

template <class T> using AlignedVector = std::vector<T, AlignedAllocator<T>>;

inline int padded_size(int n) { return ((n + kBlock - 1) / kBlock) * kBlock; }

// Scalar view of one vessel (for tests, tools and resets; not used in the hot path).
struct VesselState {
  double eta[6] = {0, 0, 0, 0, 0, 0};  // x, y, z [m]; phi, theta, psi [rad]
  double nu[6] = {0, 0, 0, 0, 0, 0};   // u, v, w [m/s]; p, q, r [rad/s] (BODY, over ground)
  double n_act[2] = {0, 0};            // propeller state left, right [rad/s]
};

template <class T>
struct BatchState {
  explicit BatchState(int n = 0) { resize(n); }

  void resize(int n);
  int size() const { return n_; }
  int padded() const { return cap_; }
  int blocks() const { return cap_ / kBlock; }

  // eta[k][i]: k = 0..5 -> x, y, z [m], phi, theta, psi [rad] of vessel i (NED, zyx Euler).
  AlignedVector<T> eta[6];
  // nu[k][i]: k = 0..5 -> u, v, w [m/s], p, q, r [rad/s] (BODY, absolute velocity).
  AlignedVector<T> nu[6];
  // Propeller state (shaft speed) left/right [rad/s]; with the instant model it holds the last
  // applied command.
  AlignedVector<T> n_act[2];
  // Inputs held over the next step: propeller commands left/right [rad/s].
  AlignedVector<T> n_cmd[2];
  // Ocean current as NED velocity components (north, east) [m/s]: V_c (cos beta_c, sin beta_c).
  AlignedVector<T> cur_n, cur_e;
  // 1 when the vessel's state became non-finite (or absurdly large) in the last step.
  AlignedVector<std::uint8_t> nonfinite;

  // Sets vessel i's current from speed [m/s] and the direction it flows towards [rad].
  void set_current(int i, double V_c, double beta_c);
  void set_vessel(int i, const VesselState& s);
  VesselState vessel(int i) const;

 private:
  int n_ = 0, cap_ = 0;
};

extern template struct BatchState<float>;
extern template struct BatchState<double>;

}  // namespace otter
