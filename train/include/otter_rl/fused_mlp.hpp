// Hand-written forward and backward of a small MLP (issue #17 item 1), for PPO's actor and
// critic: in -> hidden (tanh or relu after each) -> out, the layers as torch.nn.Linear stores them.
//
// Why: at PPO's shapes (minibatch chunks of 8192 rows, widths 10 -> 64 -> 64 -> 2) LibTorch runs
// each Linear, tanh and their gradients as separate ops over whole-chunk arrays, and OpenBLAS's
// AVX2 kernels (the machine's OPENBLAS_CORETYPE) reach 26-30 % of the float peak
// (docs/performance.md, "Roofline"). Here every layer of a tile of rows is computed while the
// tile is in L1, with register-blocked FMA kernels on 16-float vectors (one zmm with AVX-512,
// two ymm with AVX2, scalar loops otherwise: GCC's vector extensions), and the backward pass
// accumulates the weight gradients tile by tile.
//
// Layout: row-major float32. Layer l: W (out x in), b (out). X (R x in_0), Y (R x out_last),
// hidden activations H[l] (R x out_l) after the activation. Hidden widths must be multiples of 16 (see
// supported()); the input and output widths are free.
//
// Determinism: every row of the forward is computed independently of the others; the backward's
// sums over rows run in a fixed order (tiles of kTileRows rows, in row order). The results are a
// function of the inputs only, whatever thread calls. They are not bit-equal to LibTorch's (a
// different summation order): tests/rl/test_fused_mlp.cpp checks them against LibTorch's autograd.
#pragma once

#include <cstdint>
#include <string>
#include <vector>

namespace otter::rl::fused {

constexpr std::int64_t kTileRows = 64;  // rows per tile (forward and backward)

struct Layer {
  const float* W = nullptr;  // (out x in), row-major
  const float* b = nullptr;  // (out)
  int in = 0, out = 0;
};

struct LayerGrad {
  float* dW = nullptr;  // (out x in), overwritten
  float* db = nullptr;  // (out), overwritten
};

// The hidden activation. tanh: Eigen's vectorised rational approximation, as the LibTorch path
// (policy.cpp); relu: max(x, 0) (gradient 0 at 0, as torch's).
enum class Activation { tanh, relu };

// True if these kernels run an MLP with these hidden widths and activation ("tanh" or "relu"): at
// least one hidden layer, every hidden width a positive multiple of 16.
bool supported(const std::vector<int>& hidden, const std::string& activation);

// Y = f(X) for R rows. H: nullptr, or layers.size() - 1 buffers (R x out_l) that receive the
// hidden activations (the backward pass needs them).
void forward(const std::vector<Layer>& layers, Activation act, const float* X, std::int64_t R, float* Y,
             float* const* H);

// The gradients of sum(dY . f(X)) with respect to every W and b, given the forward's X and H.
void backward(const std::vector<Layer>& layers, Activation act, const float* X, const float* const* H,
              const float* dY, std::int64_t R, const std::vector<LayerGrad>& grads);

// Which vector kernels this build uses: "avx512", "avx2" or "generic".
const char* isa();

}  // namespace otter::rl::fused
