// Branch-free sin/cos that GCC vectorises inside `#pragma omp simd` loops, with the same result in
// a vector lane and in scalar code (so a vessel stepped alone equals the same vessel in a batch).
//
// Double: Cody–Waite reduction by pi/2 in three parts and fdlibm's kernel polynomials on
// [-pi/4, pi/4]; error about 1 ulp for |x| < 1e5 (tests/test_simd_math.cpp measures it).
// Float: the same scheme with Cephes' single-precision polynomials, about 2 ulp.
#pragma once

#include <cstdint>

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
  const std::int64_t q = static_cast<std::int64_t>(kf);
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

inline void sincos(float x, float& s, float& c) {
  using K = detail::SinCosConst<float>;
  const float kf = (x * K::two_over_pi + K::round_magic) - K::round_magic;
  const std::int32_t q = static_cast<std::int32_t>(kf);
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

}  // namespace otter::simd
