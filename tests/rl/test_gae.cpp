// GAE with terminations and truncations against a plain reference written differently: a forward
// sum over the rest of each episode, A_t = sum_l (gamma lambda)^l delta_{t+l}.
#include <gtest/gtest.h>

#include <random>

#include "otter_rl/rollout.hpp"

using namespace otter::rl;

namespace {

struct Case {
  int T, N;
  torch::Tensor r, v, te, tr, fv;
};

Case random_case(int T, int N, unsigned seed) {
  std::mt19937 rng(seed);
  std::uniform_real_distribution<float> U(-2.f, 2.f);
  std::uniform_real_distribution<float> P(0.f, 1.f);
  Case c{T, N, torch::empty({T, N}), torch::empty({T + 1, N}), torch::zeros({T, N}, torch::kUInt8),
         torch::zeros({T, N}, torch::kUInt8), torch::zeros({T, N})};
  for (int t = 0; t < T; ++t)
    for (int i = 0; i < N; ++i) {
      c.r[t][i] = U(rng);
      c.v[t][i] = U(rng);
      const float p = P(rng);
      if (p < 0.12f) c.te[t][i] = 1;
      else if (p < 0.24f) c.tr[t][i] = 1;
      else if (p < 0.27f) c.te[t][i] = 1, c.tr[t][i] = 1;  // both: termination wins
      c.fv[t][i] = U(rng);  // garbage where not truncated: must be ignored
    }
  for (int i = 0; i < N; ++i) c.v[T][i] = U(rng);
  return c;
}

// Reference: per env, forward sums; float64.
void reference(const Case& c, double g, double lam, bool boot, torch::Tensor& A, torch::Tensor& R) {
  A = torch::zeros({c.T, c.N}, torch::kFloat64);
  R = torch::zeros({c.T, c.N}, torch::kFloat64);
  auto r = c.r.to(torch::kFloat64), v = c.v.to(torch::kFloat64), fv = c.fv.to(torch::kFloat64);
  auto delta = [&](int t, int i) {
    const bool te = c.te[t][i].item<int>(), tr = c.tr[t][i].item<int>();
    double next;
    if (te) next = 0;
    else if (tr) next = boot ? fv[t][i].item<double>() : 0.0;
    else next = v[t + 1][i].item<double>();
    return r[t][i].item<double>() + g * next - v[t][i].item<double>();
  };
  for (int i = 0; i < c.N; ++i)
    for (int t = 0; t < c.T; ++t) {
      double sum = 0, w = 1;
      for (int k = t; k < c.T; ++k) {
        sum += w * delta(k, i);
        if (c.te[k][i].item<int>() || c.tr[k][i].item<int>()) break;  // episode over
        w *= g * lam;
      }
      A[t][i] = sum;
      R[t][i] = sum + v[t][i].item<double>();
    }
}

}  // namespace

TEST(Gae, MatchesReferenceWithDonesAndTruncations) {
  for (unsigned seed : {1u, 2u, 3u}) {
    for (bool boot : {true, false}) {
      for (auto [g, lam] : {std::pair{0.99, 0.95}, std::pair{0.9, 1.0}, std::pair{0.995, 0.0}}) {
        Case c = random_case(23, 7, seed);
        auto A = torch::empty({c.T, c.N}), R = torch::empty({c.T, c.N});
        compute_gae(c.r, c.v, c.te, c.tr, c.fv, g, lam, boot, A, R);
        torch::Tensor Ar, Rr;
        reference(c, g, lam, boot, Ar, Rr);
        EXPECT_TRUE(torch::allclose(A.to(torch::kFloat64), Ar, 1e-5, 1e-4))
            << "seed " << seed << " boot " << boot << " gamma " << g << " lambda " << lam;
        EXPECT_TRUE(torch::allclose(R.to(torch::kFloat64), Rr, 1e-5, 1e-4));
      }
    }
  }
}

TEST(Gae, HandComputedSmallCase) {
  // One env, 3 steps, truncated at step 1 with V(final) = 10, then running.
  auto r = torch::tensor({{1.f}, {2.f}, {3.f}});
  auto v = torch::tensor({{0.5f}, {1.f}, {2.f}, {4.f}});
  auto te = torch::zeros({3, 1}, torch::kUInt8);
  auto tr = torch::zeros({3, 1}, torch::kUInt8);
  tr[1][0] = 1;
  auto fv = torch::zeros({3, 1});
  fv[1][0] = 10.f;
  auto A = torch::empty({3, 1}), R = torch::empty({3, 1});
  const double g = 0.5, l = 0.5;
  compute_gae(r, v, te, tr, fv, g, l, true, A, R);
  const double d2 = 3 + g * 4 - 2;   // 3
  const double d1 = 2 + g * 10 - 1;  // 6, bootstrapped from V(final_obs)
  const double d0 = 1 + g * 1 - 0.5; // 1
  EXPECT_FLOAT_EQ(A[2][0].item<float>(), d2);
  EXPECT_FLOAT_EQ(A[1][0].item<float>(), d1);  // the chain is cut at the truncation
  EXPECT_FLOAT_EQ(A[0][0].item<float>(), d0 + g * l * d1);
  EXPECT_FLOAT_EQ(R[0][0].item<float>(), d0 + g * l * d1 + 0.5);
  compute_gae(r, v, te, tr, fv, g, l, false, A, R);
  EXPECT_FLOAT_EQ(A[1][0].item<float>(), 2 - 1);  // no bootstrap: like a termination
}

TEST(Gae, RejectsWrongShapes) {
  auto r = torch::zeros({4, 2}), v = torch::zeros({4, 2});  // values must be (T+1, N)
  auto d = torch::zeros({4, 2}, torch::kUInt8), A = torch::zeros({4, 2}), R = torch::zeros({4, 2});
  EXPECT_THROW(compute_gae(r, v, d, d, r, 0.99, 0.95, true, A, R), std::invalid_argument);
}
