// The fused MLP kernels (train/lib/fused_mlp.cpp) compiled for other targets than the build's
// -march=native: CMake builds this file with that source for AVX2 (-march=haswell, the kernels'
// two-ymm path) and for plain x86-64 (SSE2, the generic path), each as its own executable, and
// checks the forward and every gradient against a plain double-precision reference here. No
// LibTorch: tests/rl/test_fused_mlp.cpp checks the native build against LibTorch's autograd.
// OTTER_EXPECT_ISA names the path the build must have taken.
#include <gtest/gtest.h>

#include <cmath>
#include <random>
#include <string>
#include <vector>

#include "otter_rl/fused_mlp.hpp"

using namespace otter::rl;

namespace {

bool cpu_runs_this_build() {
#if defined(__AVX2__)
  return __builtin_cpu_supports("avx2") && __builtin_cpu_supports("fma");
#else
  return true;
#endif
}

struct Net {
  std::vector<std::vector<float>> W, b;
  std::vector<fused::Layer> layers;
};

Net make_net(const std::vector<int>& widths, std::mt19937& rng) {
  std::normal_distribution<float> n(0.0f, 1.0f);
  Net net;
  for (std::size_t l = 0; l + 1 < widths.size(); ++l) {
    const int in = widths[l], out = widths[l + 1];
    std::vector<float> W(static_cast<std::size_t>(in) * out), b(out);
    for (auto& w : W) w = n(rng) / std::sqrt(static_cast<float>(in));
    for (auto& x : b) x = 0.3f * n(rng);
    net.W.push_back(W);
    net.b.push_back(b);
  }
  for (std::size_t l = 0; l < net.W.size(); ++l)
    net.layers.push_back({net.W[l].data(), net.b[l].data(), widths[l], widths[l + 1]});
  return net;
}

double act(double z, fused::Activation a) { return a == fused::Activation::tanh ? std::tanh(z) : std::max(z, 0.0); }
double act_grad(double h, fused::Activation a) { return a == fused::Activation::tanh ? 1.0 - h * h : (h > 0 ? 1.0 : 0.0); }

// Forward and backward of one row in double; the weight gradients summed into dW, db.
void reference_row(const Net& net, fused::Activation a, const float* x, const float* dy, std::vector<double>& y,
                   std::vector<std::vector<double>>& dW, std::vector<std::vector<double>>& db) {
  const std::size_t L = net.layers.size();
  std::vector<std::vector<double>> h(L + 1);
  h[0].assign(x, x + net.layers[0].in);
  for (std::size_t l = 0; l < L; ++l) {
    const auto& Ly = net.layers[l];
    h[l + 1].resize(Ly.out);
    for (int o = 0; o < Ly.out; ++o) {
      double z = Ly.b[o];
      for (int i = 0; i < Ly.in; ++i) z += static_cast<double>(Ly.W[o * Ly.in + i]) * h[l][i];
      h[l + 1][o] = l + 1 < L ? act(z, a) : z;
    }
  }
  y = h[L];
  std::vector<double> g(dy, dy + net.layers[L - 1].out);
  for (std::size_t l = L; l-- > 0;) {
    const auto& Ly = net.layers[l];
    std::vector<double> gin(Ly.in, 0.0);
    for (int o = 0; o < Ly.out; ++o) {
      db[l][o] += g[o];
      for (int i = 0; i < Ly.in; ++i) {
        dW[l][o * Ly.in + i] += g[o] * h[l][i];
        gin[i] += g[o] * Ly.W[o * Ly.in + i];
      }
    }
    if (l > 0)
      for (int i = 0; i < Ly.in; ++i) gin[i] *= act_grad(h[l][i], a);
    g = gin;
  }
}

void check(const std::vector<int>& widths, std::int64_t R, fused::Activation a) {
  std::mt19937 rng(17);
  Net net = make_net(widths, rng);
  std::normal_distribution<float> n(0.0f, 1.0f);
  const int in = widths.front(), out = widths.back();
  std::vector<float> X(R * in), dY(R * out), Y(R * out);
  for (auto& v : X) v = 1.5f * n(rng);
  for (auto& v : dY) v = n(rng);
  std::vector<std::vector<float>> H;
  std::vector<float*> hp;
  for (std::size_t l = 1; l + 1 < widths.size(); ++l) H.emplace_back(R * widths[l]);
  for (auto& h : H) hp.push_back(h.data());
  fused::forward(net.layers, a, X.data(), R, Y.data(), hp.data());
  std::vector<std::vector<float>> dW, db;
  std::vector<fused::LayerGrad> grads;
  for (const auto& Ly : net.layers) {
    dW.emplace_back(static_cast<std::size_t>(Ly.in) * Ly.out);
    db.emplace_back(Ly.out);
  }
  for (std::size_t l = 0; l < dW.size(); ++l) grads.push_back({dW[l].data(), db[l].data()});
  std::vector<const float*> hc(hp.begin(), hp.end());
  fused::backward(net.layers, a, X.data(), hc.data(), dY.data(), R, grads);

  std::vector<std::vector<double>> rW, rb;
  for (const auto& Ly : net.layers) {
    rW.emplace_back(static_cast<std::size_t>(Ly.in) * Ly.out, 0.0);
    rb.emplace_back(Ly.out, 0.0);
  }
  std::vector<double> y;
  double worst_y = 0;
  for (std::int64_t r = 0; r < R; ++r) {
    reference_row(net, a, &X[r * in], &dY[r * out], y, rW, rb);
    for (int o = 0; o < out; ++o) worst_y = std::max(worst_y, std::abs(Y[r * out + o] - y[o]) / (1e-5 + 1e-5 * std::abs(y[o])));
  }
  EXPECT_LE(worst_y, 1.0) << "forward";
  for (std::size_t l = 0; l < rW.size(); ++l) {
    double scale = 0;
    for (double v : rW[l]) scale = std::max(scale, std::abs(v));
    for (std::size_t i = 0; i < rW[l].size(); ++i)
      ASSERT_NEAR(dW[l][i], rW[l][i], 1e-5 * scale + 1e-5 * std::abs(rW[l][i])) << "layer " << l << " dW " << i;
    for (std::size_t i = 0; i < rb[l].size(); ++i)
      ASSERT_NEAR(db[l][i], rb[l][i], 1e-5 * scale + 1e-5 * std::abs(rb[l][i])) << "layer " << l << " db " << i;
  }
}

TEST(FusedMlpIsa, BuiltForTheExpectedPath) { EXPECT_EQ(std::string(fused::isa()), OTTER_EXPECT_ISA); }

TEST(FusedMlpIsa, MatchesTheDoubleReference) {
  if (!cpu_runs_this_build()) GTEST_SKIP() << "this CPU lacks AVX2/FMA";
  check({10, 64, 64, 2}, 1000, fused::Activation::tanh);  // PPO's actor, rows not a tile multiple
  check({10, 64, 64, 1}, 70, fused::Activation::tanh);    // the critic
  check({7, 48, 32, 80, 3}, 131, fused::Activation::tanh);
  check({10, 128, 16}, 67, fused::Activation::relu);  // an output width of 16: the vector path
  check({5, 16, 2}, 3, fused::Activation::relu);       // fewer rows than a register block
}

}  // namespace
