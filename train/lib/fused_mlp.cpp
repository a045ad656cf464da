#include "otter_rl/fused_mlp.hpp"

#include <Eigen/Core>

#include <algorithm>
#include <cstring>
#include <stdexcept>
#include <type_traits>

// The project compiles with -ffp-contract=fast (otter_options): a * b + c on vectors is one FMA.

namespace otter::rl::fused {
namespace {

// 16 floats: one zmm register with AVX-512, two ymm with AVX2 (GCC's vector extensions). Without
// AVX-512, GCC notes that passing such a vector by value has another ABI: irrelevant here, every
// function that does is internal and inlined.
#pragma GCC diagnostic ignored "-Wpsabi"
typedef float v16 __attribute__((vector_size(64)));
typedef float v16u __attribute__((vector_size(64), aligned(4), __may_alias__));  // unaligned access

inline v16 ld(const float* p) { return *reinterpret_cast<const v16u*>(p); }
inline void st(float* p, v16 v) { *reinterpret_cast<v16u*>(p) = v; }
typedef float v8 __attribute__((vector_size(32)));
typedef float v4 __attribute__((vector_size(16)));
inline float hsum(v16 v) {  // a tree: 16 -> 8 -> 4 -> 1 (a scalar loop costs a quarter of the forward)
  const v8 a = __builtin_shufflevector(v, v, 0, 1, 2, 3, 4, 5, 6, 7) +
               __builtin_shufflevector(v, v, 8, 9, 10, 11, 12, 13, 14, 15);
  const v4 b = __builtin_shufflevector(a, a, 0, 1, 2, 3) + __builtin_shufflevector(a, a, 4, 5, 6, 7);
  return (b[0] + b[2]) + (b[1] + b[3]);
}

// Register blocking: rows x 16-float column vectors held in accumulators (AVX-512: 32 zmm;
// AVX2: 16 ymm, and each v16 is two of them).
#if defined(__AVX512F__)
constexpr int kRB = 4, kCB = 4;
#else
constexpr int kRB = 2, kCB = 2;
#endif

// Y[r][c] = bias[c] + sum_k A[r][k] M[k][c] for a block of RB rows and CB vectors of columns.
template <int RB, int CB>
inline void affine_block(const float* A, std::int64_t lda, int K, const float* M, std::int64_t ldm, const float* bias,
                         float* Y, std::int64_t ldy) {
  v16 acc[RB][CB];
  for (int c = 0; c < CB; ++c) {
    const v16 b0 = bias ? ld(bias + 16 * c) : v16{};
    for (int r = 0; r < RB; ++r) acc[r][c] = b0;
  }
  for (int k = 0; k < K; ++k) {
    v16 m[CB];
    for (int c = 0; c < CB; ++c) m[c] = ld(M + k * ldm + 16 * c);
    for (int r = 0; r < RB; ++r) {
      const float a = A[r * lda + k];
      for (int c = 0; c < CB; ++c) acc[r][c] += a * m[c];
    }
  }
  for (int r = 0; r < RB; ++r)
    for (int c = 0; c < CB; ++c) st(Y + r * ldy + 16 * c, acc[r][c]);
}

// f(c0, std::integral_constant<int, CB>{}) for each block of CB <= kCB 16-float vectors of Hc
// columns, c0 its first column (Hc % 16 == 0).
template <class F>
inline void for_column_blocks(int Hc, F&& f) {
  for (int c0 = 0; c0 < Hc; c0 += 16 * kCB) {
    switch (std::min(kCB, (Hc - c0) / 16)) {
      case 1: f(c0, std::integral_constant<int, 1>{}); break;
      case 2: f(c0, std::integral_constant<int, 2>{}); break;
      case 3: if constexpr (kCB >= 3) f(c0, std::integral_constant<int, 3>{}); break;
      default: if constexpr (kCB >= 4) f(c0, std::integral_constant<int, 4>{}); break;
    }
  }
}

template <int RB>
inline void affine_rows(const float* A, std::int64_t lda, int K, const float* M, int Hc, const float* bias, float* Y) {
  for_column_blocks(Hc, [&](int c0, auto cb) {
    affine_block<RB, decltype(cb)::value>(A, lda, K, M + c0, Hc, bias ? bias + c0 : nullptr, Y + c0, Hc);
  });
}

// Y (n x Hc, row stride Hc) = bias + A (n x K, stride lda) M (K x Hc, row-major); Hc % 16 == 0.
void affine(const float* A, std::int64_t lda, std::int64_t n, int K, const float* M, int Hc, const float* bias,
            float* Y) {
  std::int64_t r = 0;
  for (; r + kRB <= n; r += kRB) affine_rows<kRB>(A + r * lda, lda, K, M, Hc, bias, Y + r * Hc);
  for (; r < n; ++r) affine_rows<1>(A + r * lda, lda, K, M, Hc, bias, Y + r * Hc);
}

// Y (n x out) = b + A (n x K, stride K) W^T, W (out x K) with K % 16 == 0 and a small out.
void affine_dot(const float* A, std::int64_t n, int K, const float* W, const float* b, int out, float* Y) {
  for (std::int64_t r = 0; r < n; ++r) {
    const float* a = A + r * K;
    for (int o = 0; o < out; ++o) {
      const float* w = W + static_cast<std::int64_t>(o) * K;
      v16 s{};
      for (int c = 0; c < K; c += 16) s += ld(a + c) * ld(w + c);
      Y[r * out + o] = b[o] + hsum(s);
    }
  }
}

// C[k][c] += sum_r A[r][k] G[r][c] for a block of KB rows of C and CB vectors of its columns.
template <int KB, int CB>
inline void acc_block(const float* A, std::int64_t lda, const float* G, std::int64_t ldg, std::int64_t n, float* C,
                      std::int64_t ldc) {
  v16 acc[KB][CB];
  for (int k = 0; k < KB; ++k)
    for (int c = 0; c < CB; ++c) acc[k][c] = v16{};
  for (std::int64_t r = 0; r < n; ++r) {
    v16 g[CB];
    for (int c = 0; c < CB; ++c) g[c] = ld(G + r * ldg + 16 * c);
    for (int k = 0; k < KB; ++k) {
      const float a = A[r * lda + k];
      for (int c = 0; c < CB; ++c) acc[k][c] += a * g[c];
    }
  }
  for (int k = 0; k < KB; ++k)
    for (int c = 0; c < CB; ++c) st(C + k * ldc + 16 * c, ld(C + k * ldc + 16 * c) + acc[k][c]);
}

template <int KB>
inline void acc_rows(const float* A, std::int64_t lda, const float* G, int Hc, std::int64_t n, float* C) {
  for_column_blocks(Hc, [&](int c0, auto cb) { acc_block<KB, decltype(cb)::value>(A, lda, G + c0, Hc, n, C + c0, Hc); });
}

// C (K x Hc) += A^T G: A (n x K, stride lda), G (n x Hc, stride Hc), Hc % 16 == 0.
void acc_tn(const float* A, std::int64_t lda, int K, const float* G, int Hc, std::int64_t n, float* C) {
  int k = 0;
  for (; k + kRB <= K; k += kRB) acc_rows<kRB>(A + k, lda, G, Hc, n, C + static_cast<std::int64_t>(k) * Hc);
  for (; k < K; ++k) acc_rows<1>(A + k, lda, G, Hc, n, C + static_cast<std::int64_t>(k) * Hc);
}

// db (m) += column sums of D (n x m).
void acc_colsum(const float* D, std::int64_t n, int m, float* db) {
  for (std::int64_t r = 0; r < n; ++r)
    for (int c = 0; c < m; ++c) db[c] += D[r * m + c];
}

void activate(Activation act, float* p, std::int64_t n) {
  Eigen::Map<Eigen::ArrayXf> a(p, n);
  if (act == Activation::tanh) a = a.tanh();
  else a = a.max(0.0f);
}

// D *= f'(z), written with the activation's output h = f(z): tanh 1 - h^2, relu [h > 0].
void activate_backward(Activation act, float* d, const float* h, std::int64_t n) {
  Eigen::Map<Eigen::ArrayXf> D(d, n);
  Eigen::Map<const Eigen::ArrayXf> Hh(h, n);
  if (act == Activation::tanh) D *= 1.0f - Hh * Hh;
  else D = (Hh > 0.0f).select(D, 0.0f);
}

std::vector<float> transposed(const float* W, int out, int in) {  // (out x in) -> (in x out)
  std::vector<float> t(static_cast<std::size_t>(out) * in);
  for (int o = 0; o < out; ++o)
    for (int i = 0; i < in; ++i) t[static_cast<std::size_t>(i) * out + o] = W[static_cast<std::size_t>(o) * in + i];
  return t;
}

void check(const std::vector<Layer>& layers) {
  if (layers.size() < 2) throw std::invalid_argument("fused MLP: needs at least one hidden layer");
  for (std::size_t l = 0; l < layers.size(); ++l) {
    const Layer& L = layers[l];
    if (L.in <= 0 || L.out <= 0 || !L.W || !L.b) throw std::invalid_argument("fused MLP: bad layer");
    if (l > 0 && L.in != layers[l - 1].out) throw std::invalid_argument("fused MLP: layer widths do not chain");
    if (l + 1 < layers.size() && L.out % 16 != 0) throw std::invalid_argument("fused MLP: hidden width not a multiple of 16");
  }
}

int max_hidden(const std::vector<Layer>& layers) {
  int m = 0;
  for (std::size_t l = 0; l + 1 < layers.size(); ++l) m = std::max(m, layers[l].out);
  return m;
}

}  // namespace

bool supported(const std::vector<int>& hidden, const std::string& activation) {
  if ((activation != "tanh" && activation != "relu") || hidden.empty()) return false;
  for (int h : hidden)
    if (h <= 0 || h % 16 != 0) return false;
  return true;
}

const char* isa() {
#if defined(__AVX512F__)
  return "avx512";
#elif defined(__AVX2__)
  return "avx2";
#else
  return "generic";
#endif
}

void forward(const std::vector<Layer>& layers, Activation act, const float* X, std::int64_t R, float* Y,
             float* const* H) {
  check(layers);
  const std::size_t L = layers.size();
  const Layer& last = layers[L - 1];
  const bool last_vec = last.out % 16 == 0;
  // Weights as (in x out) for the row kernels.
  std::vector<std::vector<float>> Wt(L);
  for (std::size_t l = 0; l < L; ++l)
    if (l + 1 < L || last_vec) Wt[l] = transposed(layers[l].W, layers[l].out, layers[l].in);
  const int hmax = max_hidden(layers);
  std::vector<float> scratch(H ? 0 : 2 * static_cast<std::size_t>(kTileRows) * hmax);

  for (std::int64_t r0 = 0; r0 < R; r0 += kTileRows) {
    const std::int64_t n = std::min(kTileRows, R - r0);
    const float* in = X + r0 * layers[0].in;
    std::int64_t ld = layers[0].in;
    for (std::size_t l = 0; l + 1 < L; ++l) {
      const int out = layers[l].out;
      float* h = H ? H[l] + r0 * out : scratch.data() + (l % 2) * kTileRows * hmax;
      affine(in, ld, n, layers[l].in, Wt[l].data(), out, layers[l].b, h);
      activate(act, h, n * out);
      in = h;
      ld = out;
    }
    float* y = Y + r0 * last.out;
    if (last_vec) affine(in, ld, n, last.in, Wt[L - 1].data(), last.out, last.b, y);
    else affine_dot(in, n, last.in, last.W, last.b, last.out, y);
  }
}

void backward(const std::vector<Layer>& layers, Activation act, const float* X, const float* const* H,
              const float* dY, std::int64_t R, const std::vector<LayerGrad>& grads) {
  check(layers);
  const std::size_t L = layers.size();
  if (grads.size() != L || !H) throw std::invalid_argument("fused MLP backward: one gradient per layer and H needed");
  // A layer's weight gradient is accumulated as dW (out x in) += dZ^T A when in % 16 == 0, else
  // as dW^T (in x out) += A^T dZ (out is then a hidden width), transposed at the end.
  std::vector<std::vector<float>> dWt(L);
  for (std::size_t l = 0; l < L; ++l) {
    const Layer& Ly = layers[l];
    std::fill(grads[l].dW, grads[l].dW + static_cast<std::int64_t>(Ly.out) * Ly.in, 0.0f);
    std::fill(grads[l].db, grads[l].db + Ly.out, 0.0f);
    if (Ly.in % 16 != 0) dWt[l].assign(static_cast<std::size_t>(Ly.in) * Ly.out, 0.0f);
  }
  const int hmax = max_hidden(layers);
  std::vector<float> scratch(2 * static_cast<std::size_t>(kTileRows) * hmax);

  for (std::int64_t r0 = 0; r0 < R; r0 += kTileRows) {
    const std::int64_t n = std::min(kTileRows, R - r0);
    const float* dz = dY + r0 * layers[L - 1].out;  // gradient at layer l's output (pre-activation)
    for (std::size_t l = L; l-- > 0;) {
      const Layer& Ly = layers[l];
      const float* a = l == 0 ? X + r0 * Ly.in : H[l - 1] + r0 * Ly.in;  // the layer's input rows
      if (Ly.in % 16 == 0) acc_tn(dz, Ly.out, Ly.out, a, Ly.in, n, grads[l].dW);
      else acc_tn(a, Ly.in, Ly.in, dz, Ly.out, n, dWt[l].data());
      acc_colsum(dz, n, Ly.out, grads[l].db);
      if (l == 0) break;
      // Into layer l's input: dA = dZ W (n x in), then through the activation: dZ_prev = dA f'.
      float* da = scratch.data() + (l % 2) * kTileRows * hmax;
      affine(dz, Ly.out, n, Ly.out, Ly.W, Ly.in, nullptr, da);
      activate_backward(act, da, a, n * Ly.in);
      dz = da;
    }
  }
  for (std::size_t l = 0; l < L; ++l) {
    if (dWt[l].empty()) continue;
    const Layer& Ly = layers[l];
    for (int o = 0; o < Ly.out; ++o)
      for (int i = 0; i < Ly.in; ++i)
        grads[l].dW[static_cast<std::size_t>(o) * Ly.in + i] = dWt[l][static_cast<std::size_t>(i) * Ly.out + o];
  }
}

}  // namespace otter::rl::fused
