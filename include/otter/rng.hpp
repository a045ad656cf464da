// Counter-based random numbers: every draw is a pure function of (seed, env, episode, purpose,
// counter), so results never depend on the thread count, the batch size or the order of calls.
//
// The generator is a chain of 64-bit finalisers (SplitMix64 / Stafford "Mix13"): statistically
// good for simulation (not for cryptography), branch-free and cheap.
#pragma once

#include <cmath>
#include <cstdint>

#include "otter/simd_math.hpp"

namespace otter::rng {

// What a stream is for; part of the key so streams never overlap.
enum Purpose : std::uint64_t {
  kInit = 1,        // initial state and current of an episode
  kSensor = 2,      // measurement noise
  kPolicy = 3,      // random actions (tools)
  kCurrent = 4,     // the varying current's process noise (current.model = "gauss-markov")
  kFaults = 5,      // sensor-fault events and the position bias's random walk ([faults])
  kModel = 6,       // the episode's drawn model ([randomize])
  kUser = 100,      // first value free for callers
};

// Stafford's Mix13 finaliser (the output function of SplitMix64).
inline constexpr std::uint64_t mix64(std::uint64_t z) {
  z = (z ^ (z >> 30)) * 0xbf58476d1ce4e5b9ULL;
  z = (z ^ (z >> 27)) * 0x94d049bb133111ebULL;
  return z ^ (z >> 31);
}
// One SplitMix64 step: the golden-ratio increment, then Mix13.
inline constexpr std::uint64_t splitmix64(std::uint64_t x) { return mix64(x + 0x9e3779b97f4a7c15ULL); }

// A 64-bit seed for another generator (the learner's torch generators, network initialisation),
// hashed from (seed, stream, counter): the learner's streams, kept apart from the env's by their
// own stream numbers (otter_rl/trainer.hpp).
inline constexpr std::uint64_t mix_seed(std::uint64_t seed, std::uint64_t stream, std::uint64_t counter) {
  return splitmix64(splitmix64(splitmix64(seed) ^ stream) ^ counter);
}

// A stream key: (seed, env, episode, purpose) hashed once; draws then hash (key, counter).
struct Stream {
  std::uint64_t key;
  static constexpr Stream make(std::uint64_t seed, std::uint64_t env, std::uint64_t episode,
                               std::uint64_t purpose) {
    std::uint64_t k = splitmix64(seed);
    k = mix64(k ^ (env * 0xd1b54a32d192ed03ULL + 0x8cb92ba72f3d8dd7ULL));
    k = mix64(k ^ (episode * 0xaef17502108ef2d9ULL + 0x2545f4914f6cdd1dULL));
    k = mix64(k ^ (purpose * 0xf1357aea2e62a9c5ULL + 0x3c6ef372fe94f82bULL));
    return Stream{k};
  }
  constexpr std::uint64_t bits(std::uint64_t counter) const {
    return mix64(key ^ mix64(counter * 0x9e3779b97f4a7c15ULL + 0x632be59bd9b4e019ULL));
  }
  // Uniform in [0, 1) with 53 random bits.
  double uniform(std::uint64_t counter) const {
    return static_cast<double>(bits(counter) >> 11) * 0x1.0p-53;
  }
  double uniform(std::uint64_t counter, double lo, double hi) const {
    return lo + (hi - lo) * uniform(counter);
  }
  // Standard normal (Box–Muller on draws 2c and 2c + 1); `counter` indexes the normal.
  double normal(std::uint64_t counter) const {
    const double u1 = 1.0 - uniform(2 * counter);  // (0, 1]
    const double u2 = uniform(2 * counter + 1);
    return std::sqrt(-2.0 * std::log(u1)) * std::cos(6.283185307179586476925 * u2);
  }
  // Two independent standard normals in float from the one draw `counter` (Box–Muller on its two
  // 24-bit halves). Branch-free and vectorisable (simd_math.hpp), for batched per-lane use; the
  // tails are cut at 5.77 sigma (probability 8e-9), which leaves the variance exact to 1e-7.
  [[gnu::always_inline]] void normal2f(std::uint64_t counter, float& z0, float& z1) const { normal2f_from_bits(bits(counter), z0, z1); }

  // Two independent uniforms in [0, 1) in float (24 bits each) from the one draw `counter`, the
  // halves normal2f uses. Branch-free and vectorisable; u < p is exactly false for p = 0.
  [[gnu::always_inline]] void uniform2f(std::uint64_t counter, float& u0, float& u1) const {
    const std::uint64_t b = bits(counter);
    u0 = static_cast<float>(static_cast<std::int32_t>(b >> 40)) * 0x1.0p-24f;
    u1 = static_cast<float>(static_cast<std::int32_t>((b >> 8) & 0xffffff)) * 0x1.0p-24f;
  }

  [[gnu::always_inline]] static void normal2f_from_bits(std::uint64_t b, float& z0, float& z1) {
    const float u1 = static_cast<float>(static_cast<std::int32_t>(b >> 40)) * 0x1.0p-24f;  // [0, 1)
    const float u2 = static_cast<float>(static_cast<std::int32_t>((b >> 8) & 0xffffff)) * 0x1.0p-24f;
    const float r = simd::sqrt(-2.0f * simd::log(1.0f - u1));  // 1 - u1 in (0, 1], exact
    float s, c;
    simd::sincos(6.28318530717958647692f * u2, s, c);
    z0 = r * c;
    z1 = r * s;
  }
};

// The project's reproducible random policy (otter_rollout --policy random, the benchmarks, tests):
// the normalised command in [-1, 1) of propeller j (0 left, 1 right) of env `env` at control step
// `step`, from the stream (seed, env, 0, kPolicy), draw 2 step + j.
inline float random_action(std::uint64_t seed, std::uint64_t env, std::uint64_t step, int j) {
  return static_cast<float>(Stream::make(seed, env, 0, kPolicy).uniform(2 * step + static_cast<std::uint64_t>(j), -1.0, 1.0));
}

}  // namespace otter::rng
