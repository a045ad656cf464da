// otter::simd::sincos (include/otter/simd_math.hpp) against std::sin / std::cos.
#include <gtest/gtest.h>

#include <cmath>
#include <cstdint>
#include <cstdio>
#include <cstring>
#include <limits>
#include <vector>

#include "otter/simd_math.hpp"

namespace {

constexpr double kPi = 3.14159265358979323846;

// Test points in [-L, L]: a dense uniform grid, the multiples of pi/4 and their neighbours (where
// the reduction switches quadrant), and a few special values.
std::vector<double> points(double L, int n) {
  std::vector<double> x;
  for (int i = 0; i <= n; ++i) x.push_back(-L + 2.0 * L * i / n);
  for (int k = -static_cast<int>(L / (kPi / 4)); k <= static_cast<int>(L / (kPi / 4)); ++k) {
    const double c = k * (kPi / 4);
    x.push_back(c);
    x.push_back(std::nextafter(c, 1e9));
    x.push_back(std::nextafter(c, -1e9));
  }
  for (double v : {0.0, -0.0, 1e-300, -1e-300, 1e-8, -1e-8, 0.5, -0.5, 1.0, -1.0})
    if (std::abs(v) <= L) x.push_back(v);
  return x;
}

struct Err {
  double s = 0, c = 0;
  double at_s = 0, at_c = 0;
};

Err error_double(const std::vector<double>& xs, double lo, double hi) {
  Err e;
  for (double x : xs) {
    if (std::abs(x) < lo || std::abs(x) > hi) continue;
    double s, c;
    otter::simd::sincos(x, s, c);
    const double es = std::abs(s - std::sin(x)), ec = std::abs(c - std::cos(x));
    if (es > e.s) e.s = es, e.at_s = x;
    if (ec > e.c) e.c = ec, e.at_c = x;
  }
  return e;
}

Err error_float(const std::vector<double>& xs, double lo, double hi) {
  Err e;
  for (double xd : xs) {
    const float x = static_cast<float>(xd);
    if (std::abs(x) < lo || std::abs(x) > hi) continue;
    float s, c;
    otter::simd::sincos(x, s, c);
    // Against the true value at the float argument.
    const double es = std::abs(double(s) - std::sin(double(x))), ec = std::abs(double(c) - std::cos(double(x)));
    if (es > e.s) e.s = es, e.at_s = x;
    if (ec > e.c) e.c = ec, e.at_c = x;
  }
  return e;
}

TEST(SimdMath, DoubleAccuracy) {
  const std::vector<double> xs = points(100.0, 2000000);
  const Err in = error_double(xs, 0.0, kPi), out = error_double(xs, kPi, 100.0);
  std::printf("[ info ] double sincos: |x|<=pi max err sin %.3g (x=%.17g) cos %.3g (x=%.17g); "
              "pi<|x|<=100 sin %.3g cos %.3g\n",
              in.s, in.at_s, in.c, in.at_c, out.s, out.c);
  // Measured 1.1e-16 and 2.2e-16 (about 1 ulp of the result); limits leave 2x.
  EXPECT_LE(in.s, 3e-16);
  EXPECT_LE(in.c, 3e-16);
  EXPECT_LE(out.s, 6e-16);
  EXPECT_LE(out.c, 6e-16);
  // The header promises about 1 ulp up to |x| < 1e5 (three-part Cody-Waite reduction).
  std::vector<double> far;
  for (int i = 0; i <= 200000; ++i) far.push_back(100.0 + (1e5 - 100.0) * i / 200000.0 + 1e-3 * (i % 7));
  const Err big = error_double(far, 100.0, 1e5);
  std::printf("[ info ] double sincos: 100<|x|<=1e5 max err sin %.3g cos %.3g\n", big.s, big.c);
  EXPECT_LE(big.s, 6e-16);
  EXPECT_LE(big.c, 6e-16);
  // Relative accuracy near 0 (sin x ~ x): a few ulps.
  for (double x : {1e-300, 1e-100, 1e-20, 1e-8, 1e-3, -1e-5}) {
    double s, c;
    otter::simd::sincos(x, s, c);
    EXPECT_LE(std::abs(s - std::sin(x)), 2 * std::numeric_limits<double>::epsilon() * std::abs(x)) << x;
  }
}

TEST(SimdMath, FloatAccuracy) {
  const std::vector<double> xs = points(100.0, 2000000);
  const Err in = error_float(xs, 0.0, kPi), out = error_float(xs, kPi, 100.0);
  std::printf("[ info ] float sincos: |x|<=pi max err sin %.3g (x=%.9g) cos %.3g (x=%.9g); "
              "pi<|x|<=100 sin %.3g cos %.3g\n",
              in.s, in.at_s, in.c, in.at_c, out.s, out.c);
  // Measured 8e-8 and 9e-8 (under 1 ulp of 1.0f); limits leave 2x.
  EXPECT_LE(in.s, 2e-7);
  EXPECT_LE(in.c, 2e-7);
  EXPECT_LE(out.s, 2.5e-7);
  EXPECT_LE(out.c, 2.5e-7);
}

TEST(SimdMath, ExactAtZeroAndSymmetric) {
  {
    double s = 1, c = 0;
    otter::simd::sincos(0.0, s, c);
    EXPECT_EQ(s, 0.0);
    EXPECT_FALSE(std::signbit(s));
    EXPECT_EQ(c, 1.0);
    otter::simd::sincos(-0.0, s, c);
    EXPECT_EQ(s, 0.0);
    EXPECT_EQ(c, 1.0);
    float sf = 1, cf = 0;
    otter::simd::sincos(0.0f, sf, cf);
    EXPECT_EQ(sf, 0.0f);
    EXPECT_FALSE(std::signbit(sf));
    EXPECT_EQ(cf, 1.0f);
  }
  // sin(-x) = -sin(x), cos(-x) = cos(x), bit for bit.
  const std::vector<double> xs = points(100.0, 200000);
  for (double x : xs) {
    double s1, c1, s2, c2;
    otter::simd::sincos(x, s1, c1);
    otter::simd::sincos(-x, s2, c2);
    ASSERT_EQ(s2, -s1) << x;
    ASSERT_EQ(c2, c1) << x;
    const float xf = static_cast<float>(x);
    float sf1, cf1, sf2, cf2;
    otter::simd::sincos(xf, sf1, cf1);
    otter::simd::sincos(-xf, sf2, cf2);
    ASSERT_EQ(sf2, -sf1) << xf;
    ASSERT_EQ(cf2, cf1) << xf;
  }
  // |sin|, |cos| <= 1 and sin^2 + cos^2 = 1 closely.
  for (double x : xs) {
    double s, c;
    otter::simd::sincos(x, s, c);
    ASSERT_LE(std::abs(s), 1.0);
    ASSERT_LE(std::abs(c), 1.0);
    ASSERT_NEAR(s * s + c * c, 1.0, 1e-15) << x;
  }
}

TEST(SimdMath, NonFiniteInputGivesNaN) {
  for (double x : {std::numeric_limits<double>::quiet_NaN(), std::numeric_limits<double>::infinity(),
                   -std::numeric_limits<double>::infinity()}) {
    double s, c;
    otter::simd::sincos(x, s, c);
    EXPECT_TRUE(std::isnan(s)) << x;
    EXPECT_TRUE(std::isnan(c)) << x;
  }
  for (float x : {std::numeric_limits<float>::quiet_NaN(), std::numeric_limits<float>::infinity()}) {
    float s, c;
    otter::simd::sincos(x, s, c);
    EXPECT_TRUE(std::isnan(s)) << x;
    EXPECT_TRUE(std::isnan(c)) << x;
  }
}

// Huge finite angles (a diverging vessel's heading before the divergence check, or a state set
// from outside): the quadrant's float -> int conversion must stay defined. Without the clamp this
// test aborts in the sanitizer suite (UBSan float-cast-overflow, scripts/sanitize.sh); in other
// builds it checks what still holds. Beyond |x| ~ 1e5 the reduction loses accuracy and beyond the
// clamp (|x| > 1.6e9 float, 7e18 double) the values are meaningless, not even within [-1, 1]; the
// env never relies on them (such a vessel ends as diverged).
TEST(SimdMath, HugeAnglesAreDefined) {
  for (double x : {-1e19, 1e300, -std::numeric_limits<double>::max()}) {
    double s, c, s2, c2;
    otter::simd::sincos(x, s, c);
    otter::simd::sincos(x, s2, c2);
    EXPECT_EQ(std::memcmp(&s, &s2, sizeof s), 0) << x;  // deterministic
    EXPECT_EQ(std::memcmp(&c, &c2, sizeof c), 0) << x;
  }
  for (float x : {4e9f, -1e12f, 1e30f, std::numeric_limits<float>::max(), -std::numeric_limits<float>::max()}) {
    float s, c, s2, c2;
    otter::simd::sincos(x, s, c);
    otter::simd::sincos(x, s2, c2);
    EXPECT_EQ(std::memcmp(&s, &s2, sizeof s), 0) << x;
    EXPECT_EQ(std::memcmp(&c, &c2, sizeof c), 0) << x;
  }
  // Within the documented range (|x| < 1e5) the values are still a point on the unit circle.
  float s1, c1;
  otter::simd::sincos(-1e5f, s1, c1);
  EXPECT_NEAR(s1 * s1 + c1 * c1, 1.0f, 1e-5f);
  double s3, c3;
  otter::simd::sincos(1e15, s3, c3);
  EXPECT_NEAR(s3 * s3 + c3 * c3, 1.0, 1e-6);
}

// The scalar call and the same call in a vectorised loop give the same bits (the kernel relies on
// this: a vessel stepped alone equals the same vessel in a batch).
__attribute__((noinline)) void scalar_sincos(double x, double& s, double& c) { otter::simd::sincos(x, s, c); }
__attribute__((noinline)) void scalar_sincos(float x, float& s, float& c) { otter::simd::sincos(x, s, c); }

template <class T>
void check_vector_equals_scalar() {
  const int n = 1 << 16;
  std::vector<T> x(n), s(n), c(n);
  for (int i = 0; i < n; ++i) x[i] = static_cast<T>(-100.0 + 200.0 * (i + 0.37) / n);
  T* __restrict px = x.data();
  T* __restrict ps = s.data();
  T* __restrict pc = c.data();
#pragma omp simd
  for (int i = 0; i < n; ++i) otter::simd::sincos(px[i], ps[i], pc[i]);
  for (int i = 0; i < n; ++i) {
    T s1, c1;
    scalar_sincos(x[i], s1, c1);
    ASSERT_EQ(std::memcmp(&s1, &s[i], sizeof(T)), 0) << x[i];
    ASSERT_EQ(std::memcmp(&c1, &c[i], sizeof(T)), 0) << x[i];
  }
}

TEST(SimdMath, VectorLaneEqualsScalar) {
  check_vector_equals_scalar<double>();
  check_vector_equals_scalar<float>();
}

}  // namespace
