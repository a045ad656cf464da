// Branch-free sin/cos that GCC vectorises inside `#pragma omp simd` loops, with the same result in
// a vector lane and in scalar code (so a vessel stepped alone equals the same vessel in a batch).
//
// Double: Cody–Waite reduction by pi/2 in three parts and fdlibm's kernel polynomials on
// [-pi/4, pi/4]; error about 1 ulp for |x| < 1e5 (tests/test_simd_math.cpp measures it).
// Float: the same scheme with Cephes' single-precision polynomials, about 2 ulp.
//
// Also float exp, log, tanh, sqrt and a logistic in the same style (added for the batched docking
// env, src/docking_env.cpp). They exist because, without -ffast-math, GCC does not vectorise calls
// to std::exp/log/tanh, nor std::sqrt (math-errno); these are plain arithmetic and bit operations
// that vectorise inside `#pragma omp simd` loops and give the same bits in a vector lane as in
// scalar code. Accuracy (tests/test_env_math.cpp measures it against double libm): exp, log about
// 1-2 ulp, sqrt within 1 ulp (not always correctly rounded), tanh about 2 ulp.
#pragma once

#include <cstdint>
#include <cstring>
#include <limits>

namespace otter::simd {

namespace detail {
template <class T> struct SinCosConst;

template <> struct SinCosConst<double> {
  static constexpr double two_over_pi = 0.63661977236758134308;
  static constexpr double round_magic = 6755399441055744.0;  // 1.5 * 2^52
  static constexpr double pio2_1 = 1.57079632673412561417e+00;
  static constexpr double pio2_2 = 6.07710050630396597660e-11;
  static constexpr double pio2_3 = 2.02226624871116645580e-21;
  static constexpr double S1 = -1.66666666666666324348e-01, S2 = 8.33333333332248946124e-03,
                          S3 = -1.98412698298579493134e-04, S4 = 2.75573137070700676789e-06,
                          S5 = -2.50507602534068634195e-08, S6 = 1.58969099521155010221e-10;
  static constexpr double C1 = 4.16666666666666019037e-02, C2 = -1.38888888888741095749e-03,
                          C3 = 2.48015872894767294178e-05, C4 = -2.75573143513906633035e-07,
                          C5 = 2.08757232129817482790e-09, C6 = -1.13596475577881948265e-11;
};

template <> struct SinCosConst<float> {
  static constexpr float two_over_pi = 0.636619772367581343f;
  static constexpr float round_magic = 12582912.0f;  // 1.5 * 2^23
  static constexpr float pio2_1 = 1.5703125f;
  static constexpr float pio2_2 = 4.837512969970703125e-4f;
  static constexpr float pio2_3 = 7.54978995489188216e-8f;
};
}  // namespace detail

// sin(x) and cos(x) together. Inline and branch-free (selects are blends after vectorisation).
inline void sincos(double x, double& s, double& c) {
  using K = detail::SinCosConst<double>;
  // k = nearest integer to x * 2/pi (exact for |x| < 2^50), via the 1.5*2^52 rounding trick.
  const double kf = (x * K::two_over_pi + K::round_magic) - K::round_magic;
  // The quadrant from kf limited to +-2^62 (NaN -> 0), so that the conversion is defined for any
  // x: a NaN or infinite angle gives NaN, a huge one meaningless values (not even within [-1, 1]),
  // without undefined behaviour. Bit-identical for |x| < 7e18.
  const double kq = __builtin_isless(kf, 4.6116860184273879e18) ? kf : 0.0;
  const std::int64_t q = static_cast<std::int64_t>(__builtin_isgreater(kq, -4.6116860184273879e18) ? kq : 0.0);
  const double r = ((x - kf * K::pio2_1) - kf * K::pio2_2) - kf * K::pio2_3;
  const double z = r * r;
  const double sp = r + r * z * (K::S1 + z * (K::S2 + z * (K::S3 + z * (K::S4 + z * (K::S5 + z * K::S6)))));
  const double cp =
      1.0 - 0.5 * z + z * z * (K::C1 + z * (K::C2 + z * (K::C3 + z * (K::C4 + z * (K::C5 + z * K::C6)))));
  const bool swap = (q & 1) != 0;
  const double s0 = swap ? cp : sp;
  const double c0 = swap ? sp : cp;
  s = (q & 2) ? -s0 : s0;
  c = ((q + 1) & 2) ? -c0 : c0;
}

// The float sincos, log and sqrt are always inlined: in a big lane loop (the faults' observation)
// GCC otherwise calls them out of line, and a call stops the loop's vectorisation (10x slower).
[[gnu::always_inline]] inline void sincos(float x, float& s, float& c) {
  using K = detail::SinCosConst<float>;
  const float kf = (x * K::two_over_pi + K::round_magic) - K::round_magic;
  // As in the double version: the quadrant from kf limited to +-2^30 (NaN -> 0), so that the
  // conversion is defined for any x. Bit-identical for |x| < 1.6e9.
  const float kq = __builtin_isless(kf, 1073741824.0f) ? kf : 0.0f;
  const std::int32_t q = static_cast<std::int32_t>(__builtin_isgreater(kq, -1073741824.0f) ? kq : 0.0f);
  const float r = ((x - kf * K::pio2_1) - kf * K::pio2_2) - kf * K::pio2_3;
  const float z = r * r;
  const float sp = r + r * z * (-1.6666654611e-1f + z * (8.3321608736e-3f + z * -1.9515295891e-4f));
  const float cp = 1.0f - 0.5f * z +
                   z * z * (4.166664568298827e-2f + z * (-1.388731625493765e-3f + z * 2.443315711809948e-5f));
  const bool swap = (q & 1) != 0;
  const float s0 = swap ? cp : sp;
  const float c0 = swap ? sp : cp;
  s = (q & 2) ? -s0 : s0;
  c = ((q + 1) & 2) ? -c0 : c0;
}

// Quiet float comparisons: the same results as <, <=, >, >= (false when either side is NaN) but
// they never raise FE_INVALID. Use them in lane code: GCC (without -fno-trapping-math) will not
// evaluate an ordered comparison speculatively, so one that ends up under a condition (a nested
// ?:, &&, or code sinking) blocks if-conversion and with it the vectorisation of the whole loop.
inline bool lt(float a, float b) { return __builtin_isless(a, b); }
inline bool le(float a, float b) { return __builtin_islessequal(a, b); }
inline bool gt(float a, float b) { return __builtin_isgreater(a, b); }
inline bool ge(float a, float b) { return __builtin_isgreaterequal(a, b); }

namespace detail {
inline std::int32_t as_int(float x) {
  std::int32_t i;
  std::memcpy(&i, &x, sizeof i);
  return i;
}
inline float as_float(std::int32_t i) {
  float x;
  std::memcpy(&x, &i, sizeof x);
  return x;
}
// Branch-free min/max that keep a NaN in `x` (std::min/max semantics with x first).
inline float clampf(float x, float lo, float hi) {
  x = lt(x, lo) ? lo : x;
  return gt(x, hi) ? hi : x;
}
}  // namespace detail

// e^x for float (Cephes expf scheme): x is clamped to [-87, 88] first, so the result is finite
// and normal for every finite x (e^-87 = 1.6e-38 for anything below, e^88 = 1.65e38 above); NaN
// gives NaN.
inline float exp(float x) {
  x = detail::clampf(x, -87.0f, 88.0f);
  // k = nearest integer to x / ln 2 (1.5 * 2^23 rounding trick), r = x - k ln 2 in two parts.
  float kf = (x * 1.44269504088896341f + 12582912.0f) - 12582912.0f;
  kf = kf != kf ? 0.0f : kf;  // NaN: keep the int conversion defined (the result is NaN anyway)
  const float r = (x - kf * 0.693359375f) - kf * -2.12194440e-4f;
  const float z = r * r;
  const float p =
      ((((((1.9875691500e-4f * r + 1.3981999507e-3f) * r + 8.3334519073e-3f) * r + 4.1665795894e-2f) * r +
         1.6666665459e-1f) * r + 5.0000001201e-1f) * z + r) + 1.0f;
  // 2^k by building the exponent field (k in [-126, 127] after the clamp).
  const std::int32_t k = static_cast<std::int32_t>(kf);
  const float scale = detail::as_float(static_cast<std::int32_t>(static_cast<std::uint32_t>(k + 127) << 23));
  return p * scale;
}

// Natural logarithm for float (Cephes logf scheme). log(+-0) = -inf, log(x < 0) = NaN,
// log(+inf) = +inf, NaN gives NaN; subnormal inputs are scaled first.
[[gnu::always_inline]] inline float log(float x) {
  const std::int32_t ix = detail::as_int(x);
  const bool sub = ix < 0x00800000;  // below FLT_MIN (or <= 0: fixed up at the end)
  const float xs = sub ? x * 8388608.0f : x;  // * 2^23
  const std::int32_t i = detail::as_int(xs);
  std::int32_t e = ((i >> 23) & 0xff) - 126;  // xs = m 2^e, m in [0.5, 1)
  e = sub ? e - 23 : e;
  float m = detail::as_float((i & 0x007fffff) | 0x3f000000);
  const bool lo = lt(m, 0.707106781186547524f);
  e = lo ? e - 1 : e;
  m = lo ? (m + m) - 1.0f : m - 1.0f;  // m in [sqrt(1/2) - 1, sqrt(2) - 1)
  const float z = m * m;
  float y = ((((((((7.0376836292e-2f * m - 1.1514610310e-1f) * m + 1.1676998740e-1f) * m - 1.2420140846e-1f) * m +
                 1.4249322787e-1f) * m - 1.6668057665e-1f) * m + 2.0000714765e-1f) * m - 2.4999993993e-1f) * m +
            3.3333331174e-1f) * m * z;
  const float fe = static_cast<float>(e);
  y += fe * -2.12194440e-4f;
  y += -0.5f * z;
  const float res = (m + y) + fe * 0.693359375f;
  // Special inputs by their bits, blended with integer masks (a float select here defeats GCC's
  // if-conversion and so the vectorisation of callers).
  const std::int32_t sp = (ix & 0x7fffffff) == 0 ? static_cast<std::int32_t>(0xff800000u)  // -inf
                          : ix == 0x7f800000     ? ix                                       // +inf
                                                 : 0x7fc00000;                              // NaN
  const std::int32_t mask = -static_cast<std::int32_t>(ix <= 0 || ix >= 0x7f800000);
  return detail::as_float((detail::as_int(res) & ~mask) | (sp & mask));
}

// Square root for float from the bit-trick reciprocal square root, two Newton steps and one FMA
// correction: within 1 ulp (not always correctly rounded). sqrt(+-0) = +-0, sqrt(+inf) = +inf,
// sqrt(x < 0) = NaN, NaN gives NaN. (std::sqrt is exact, but GCC does not vectorise it under
// -fmath-errno.) Special inputs are blended by their bits, as in log().
[[gnu::always_inline]] inline float sqrt(float x) {
  const std::int32_t ix = detail::as_int(x);
  const bool tiny = ix < 0x0d800000;  // below 2^-100 (or <= 0): keep the initial guess in range
  const float xs = tiny ? x * 1.26765060e30f : x;  // * 2^100
  // In unsigned arithmetic: for x < 0 the signed form overflowed (UB; the result is blended to NaN
  // below either way). For x >= 0 the bits are the same.
  float y = detail::as_float(
      static_cast<std::int32_t>(0x5f3759dfu - (static_cast<std::uint32_t>(detail::as_int(xs)) >> 1)));
  const float hx = 0.5f * xs;
  y = y * (1.5f - hx * y * y);
  y = y * (1.5f - hx * y * y);
  float s = xs * y;
  const float e = xs - s * s;
  s = s + e * (0.5f * y);
  s = tiny ? s * 8.88178420e-16f : s;  // * 2^-50
  const std::int32_t sp = (((ix & 0x7fffffff) == 0) | (ix == 0x7f800000)) ? ix : 0x7fc00000;  // +-0, +inf, NaN
  const std::int32_t mask = -static_cast<std::int32_t>(ix <= 0 || ix >= 0x7f800000);
  return detail::as_float((detail::as_int(s) & ~mask) | (sp & mask));
}

// tanh for float: odd polynomial for |x| < 0.625 (Cephes tanhf), 1 - 2 / (e^(2|x|) + 1) beyond.
inline float tanh(float x) {
  const float ax = lt(x, 0.0f) ? -x : x;
  const float z = x * x;
  const float small =
      x + x * z * ((((-5.70498872745e-3f * z + 2.06390887954e-2f) * z - 5.37397155531e-2f) * z + 1.33314422036e-1f) * z -
                   3.33332819422e-1f);
  const float big_abs = 1.0f - 2.0f / (exp(2.0f * ax) + 1.0f);
  const float big = lt(x, 0.0f) ? -big_abs : big_abs;
  return lt(ax, 0.625f) ? small : big;
}

// The logistic 1 / (1 + e^-x) = (tanh(x / 2) + 1) / 2, without cancellation for x << 0.
inline float logistic(float x) { return 1.0f / (1.0f + exp(-x)); }

}  // namespace otter::simd
