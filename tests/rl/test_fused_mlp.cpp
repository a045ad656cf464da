// The fused MLP kernels (train/include/otter_rl/fused_mlp.hpp) against LibTorch: outputs and every
// parameter's gradient, for the shapes PPO uses and for odd ones (input widths that are not
// multiples of 16, row counts that are not multiples of the tile, one to three hidden layers,
// output widths 1, 2, 3 and 16), tanh and relu; the dispatch of ActorCritic (ppo.kernel) and the
// determinism of the kernels whatever thread calls them.
#include <gtest/gtest.h>

#include <thread>

#include <ATen/CPUGeneratorImpl.h>
#include <torch/torch.h>

#include "otter_rl/fused_mlp.hpp"
#include "otter_rl/policy.hpp"

using namespace otter::rl;

namespace {

struct Shape {
  int in;
  std::vector<int> hidden;
  int out;
  std::int64_t rows;
  std::string act;
};

std::string name(const Shape& s) {
  std::string n = s.act + "_" + std::to_string(s.in);
  for (int h : s.hidden) n += "x" + std::to_string(h);
  return n + "x" + std::to_string(s.out) + "_rows" + std::to_string(s.rows);
}

torch::nn::Sequential net_for(const Shape& s, std::uint64_t seed) {
  auto gen = at::make_generator<at::CPUGeneratorImpl>(seed);
  auto net = make_mlp(s.in, s.hidden, s.out, s.act, 0.5, gen);
  // Non-zero biases, so that their gradients and their place in the forward are tested too.
  torch::NoGradGuard ng;
  for (auto& p : net->named_parameters())
    if (p.key().find("bias") != std::string::npos) p.value().copy_(at::normal(0.0, 0.3, p.value().sizes(), gen));
  return net;
}

// Max |a - b| / (tol_abs + tol_rel |b|) over elements: <= 1 passes.
double worst(const torch::Tensor& a, const torch::Tensor& b, double tol_abs, double tol_rel) {
  auto ad = a.to(torch::kFloat64), bd = b.to(torch::kFloat64);
  return ((ad - bd).abs() / (tol_abs + tol_rel * bd.abs())).max().item<double>();
}

class FusedMlpVsTorch : public ::testing::TestWithParam<Shape> {};

TEST_P(FusedMlpVsTorch, OutputAndGradientsMatchLibTorch) {
  const Shape s = GetParam();
  auto net = net_for(s, 7);
  auto gen = at::make_generator<at::CPUGeneratorImpl>(11);
  auto x = at::normal(0.0, 1.5, {s.rows, s.in}, gen).to(torch::kFloat32);
  auto w = at::normal(0.0, 1.0, {s.rows, s.out}, gen).to(torch::kFloat32);  // the loss's weights

  // Reference in float64: the same parameters, LibTorch's exact tanh / relu.
  std::vector<torch::Tensor> p64;
  for (auto& p : net->parameters()) p64.push_back(p.detach().to(torch::kFloat64).requires_grad_(true));
  auto h = x.to(torch::kFloat64);
  for (std::size_t i = 0; i < p64.size(); i += 2) {
    h = torch::linear(h, p64[i], p64[i + 1]);
    if (i + 2 < p64.size()) h = s.act == "tanh" ? torch::tanh(h) : torch::relu(h);
  }
  (h * w.to(torch::kFloat64)).sum().backward();

  // LibTorch in float32 (the modules PPO ran before the fused kernels).
  net->zero_grad();
  auto y_torch = net->forward(x);
  (y_torch * w).sum().backward();
  std::vector<torch::Tensor> g_torch;
  for (auto& p : net->parameters()) g_torch.push_back(p.grad().clone());

  net->zero_grad();
  auto y = fused_mlp_forward(net, s.act, x);
  ASSERT_TRUE(y.requires_grad());
  (y * w).sum().backward();
  auto ps = net->parameters();

  // The fused output against float64 and against float32 LibTorch: float rounding only.
  EXPECT_LE(worst(y, h.detach(), 1e-5, 1e-5), 1.0) << name(s);
  EXPECT_LE(worst(y, y_torch.detach(), 1e-5, 1e-5), 1.0) << name(s);
  // Gradients sum over the rows: relative to their scale.
  for (std::size_t i = 0; i < ps.size(); ++i) {
    ASSERT_TRUE(ps[i].grad().defined());
    const double scale = p64[i].grad().abs().max().item<double>();
    EXPECT_LE(worst(ps[i].grad(), p64[i].grad(), 1e-5 * scale, 1e-5), 1.0) << name(s) << " parameter " << i;
    EXPECT_LE(worst(ps[i].grad(), g_torch[i], 1e-5 * scale, 1e-4), 1.0) << name(s) << " parameter " << i;
  }
  // Without grad mode: the same values as the autograd path, bit for bit.
  torch::NoGradGuard ng;
  EXPECT_TRUE(torch::equal(fused_mlp_forward(net, s.act, x), y.detach())) << name(s);
}

INSTANTIATE_TEST_SUITE_P(
    Shapes, FusedMlpVsTorch,
    ::testing::Values(Shape{10, {64, 64}, 2, 8192, "tanh"},  // PPO's actor chunk
                      Shape{10, {64, 64}, 1, 4096, "tanh"},  // critic, one rollout step
                      Shape{8, {64, 64}, 2, 1000, "tanh"},   // x1 observation, rows not a tile multiple
                      Shape{7, {16}, 3, 67, "tanh"},         // one hidden layer
                      Shape{13, {48, 32, 80}, 2, 130, "tanh"},
                      Shape{10, {128, 64}, 16, 257, "tanh"},  // an output width of 16: the vector path
                      Shape{10, {64, 64}, 2, 3, "tanh"},      // fewer rows than one register block
                      Shape{10, {256, 256}, 2, 300, "relu"},  // ppo_thesis.toml's relu, wide
                      Shape{5, {32, 16}, 1, 129, "relu"}),
    [](const ::testing::TestParamInfo<Shape>& i) { return name(i.param); });

TEST(FusedMlp, SupportedShapes) {
  EXPECT_TRUE(fused::supported({64, 64}, "tanh"));
  EXPECT_TRUE(fused::supported({16}, "relu"));
  EXPECT_FALSE(fused::supported({64, 60}, "tanh"));  // not a multiple of 16
  EXPECT_FALSE(fused::supported({}, "tanh"));        // no hidden layer
  EXPECT_FALSE(fused::supported({64, 64}, "elu"));
  const std::string isa = fused::isa();
  EXPECT_TRUE(isa == "avx512" || isa == "avx2" || isa == "generic") << isa;
}

TEST(FusedMlp, RefusesAnInputThatNeedsItsGradient) {
  Shape s{10, {64, 64}, 2, 8, "tanh"};
  auto net = net_for(s, 1);
  auto x = torch::randn({8, 10}).requires_grad_(true);
  EXPECT_THROW(fused_mlp_forward(net, "tanh", x), std::invalid_argument);
}

// Rows are independent in the forward, and the backward's sums run in one fixed order: the same
// bits from any thread, and each row's output does not depend on the rows beside it.
TEST(FusedMlp, DeterministicAndRowIndependent) {
  Shape s{10, {64, 64}, 2, 1000, "tanh"};
  auto net = net_for(s, 3);
  auto x = torch::randn({s.rows, s.in});
  auto w = torch::randn({s.rows, s.out});
  auto grads = [&] {
    net->zero_grad();
    (fused_mlp_forward(net, "tanh", x) * w).sum().backward();
    std::vector<torch::Tensor> g;
    for (auto& p : net->parameters()) g.push_back(p.grad().clone());
    return g;
  };
  const auto g0 = grads();
  std::vector<torch::Tensor> g1;
  std::thread t([&] { g1 = grads(); });
  t.join();
  for (std::size_t i = 0; i < g0.size(); ++i) EXPECT_TRUE(torch::equal(g0[i], g1[i])) << i;

  torch::NoGradGuard ng;
  auto all = fused_mlp_forward(net, "tanh", x);
  auto part = fused_mlp_forward(net, "tanh", x.narrow(0, 37, 101));  // another tile alignment
  EXPECT_TRUE(torch::equal(all.narrow(0, 37, 101), part));
}

// ActorCritic runs the fused kernels when NetSpec::fused is set and the shape allows, and its
// action mean and value then agree with the LibTorch modules' to float rounding.
TEST(FusedMlp, ActorCriticDispatch) {
  NetSpec spec;
  spec.obs_dim = 10;
  spec.act_dim = 2;
  ActorCritic plain(spec, 5);
  spec.fused = true;
  ActorCritic fusedac(spec, 5);  // the same seed: the same parameters
  EXPECT_FALSE(plain->actor_fused());
  EXPECT_TRUE(fusedac->actor_fused());
  EXPECT_TRUE(fusedac->critic_fused());
  auto obs = torch::randn({300, 10});
  torch::NoGradGuard ng;
  EXPECT_LE(worst(fusedac->action_mean(obs), plain->action_mean(obs), 1e-6, 1e-5), 1.0);
  EXPECT_LE(worst(fusedac->value(obs), plain->value(obs), 1e-5, 1e-5), 1.0);

  spec.critic_hidden = {64, 60};  // unsupported: that network falls back to LibTorch
  ActorCritic mixed(spec, 5);
  EXPECT_TRUE(mixed->actor_fused());
  EXPECT_FALSE(mixed->critic_fused());
  EXPECT_EQ(mixed->value(obs).sizes(), (std::vector<std::int64_t>{300}));
}

}  // namespace
