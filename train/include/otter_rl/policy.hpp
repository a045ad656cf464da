// Actor and critic networks of PPO for continuous actions (Huang et al. 2022, details 1.2, 2.1-2.4):
// separate MLPs, orthogonal init (hidden gain sqrt(2), actor output 0.01, critic output 1, biases
// 0), Gaussian policy N(mean(obs), exp(log_std)^2) with a state-independent log-std parameter.
//
// Shapes: obs (B, obs_dim) float32 (already normalised); mean (B, act_dim); value (B).
// Parameter names (checkpoints): actor.<i>.weight/bias, critic.<i>.weight/bias, log_std.
//
// With a mirror (NetSpec::mirror, ppo.mirror: a symmetry S of the task, otter::Mirror) both
// networks are made equivariant by averaging over {1, S}: mean(o) = (f(o) + S_a f(S_o o)) / 2 and
// value(o) = (g(o) + g(S_o o)) / 2, and the Gaussian's log-std is policy_log_std() = (log_std +
// log_std[act_index]) / 2, so that pi(a | o) = pi(S_a a | S_o o) exactly. The observations given
// must be normalised by statistics symmetric under S (ObsNormalizer::set_mirror) so that S commutes
// with normalisation. The parameters are the same as without a mirror.
#pragma once

#include <cstdint>
#include <optional>
#include <string>
#include <vector>

#include <torch/torch.h>

#include "otter/vec_env.hpp"

namespace otter::rl {

struct NetSpec {
  int obs_dim = 0, act_dim = 0;
  std::vector<int> actor_hidden{64, 64}, critic_hidden{64, 64};
  std::string activation = "tanh";  // "tanh" | "relu"
  double log_std_init = -0.5;
  std::optional<otter::Mirror> mirror;  // equivariant networks (above); nullopt = plain MLPs
  // Run each MLP with the hand-written kernels of fused_mlp.hpp where they support it (float32 input
  // that needs no gradient, hidden widths multiples of 16), else with LibTorch's modules. Same
  // parameters either way; results agree to float rounding, not bitwise (ppo.kernel).
  bool fused = false;
};

class ActorCriticImpl : public torch::nn::Module {
 public:
  // Weights are drawn from a generator seeded with `init_seed` (no global RNG state is used).
  ActorCriticImpl(const NetSpec& spec, std::uint64_t init_seed);
  torch::Tensor action_mean(const torch::Tensor& obs);  // (B, act_dim)
  torch::Tensor value(const torch::Tensor& obs);        // (B)
  // The log-std of the policy's Gaussian: log_std, or with a mirror its symmetrised form (act_dim).
  torch::Tensor policy_log_std() const;
  const NetSpec& spec() const { return spec_; }
  // Whether the actor / critic run on the fused kernels (NetSpec::fused and a supported shape).
  bool actor_fused() const { return actor_fused_; }
  bool critic_fused() const { return critic_fused_; }

  torch::nn::Sequential actor{nullptr}, critic{nullptr};
  torch::Tensor log_std;  // (act_dim)

 private:
  // S obs for normalised obs rows (B, obs_dim) (defined with a mirror only).
  torch::Tensor mirror_obs(const torch::Tensor& obs) const;
  torch::Tensor run(torch::nn::Sequential& net, bool fused, const torch::Tensor& x);

  NetSpec spec_;
  bool actor_fused_ = false, critic_fused_ = false;
  torch::Tensor obs_index_, obs_sign_, act_index_, act_sign_;  // the mirror as tensors
};
TORCH_MODULE(ActorCritic);

// log N(a | mean, diag(exp(log_std))^2), summed over action dims. a, mean (B, A); log_std (A).
torch::Tensor gaussian_log_prob(const torch::Tensor& a, const torch::Tensor& mean, const torch::Tensor& log_std);
// Entropy of that Gaussian (same for every state): sum(0.5 + 0.5 log(2 pi) + log_std), 0-d.
torch::Tensor gaussian_entropy(const torch::Tensor& log_std);

// An MLP in -> hidden (activation after each) -> out, orthogonal init (hidden gain sqrt(2), output
// out_gain, biases 0) drawn from `gen`. Linear layers at even indices: <i>.weight/bias.
torch::nn::Sequential make_mlp(int in, const std::vector<int>& hidden, int out, const std::string& activation,
                               double out_gain, at::Generator& gen);

// net(x) for an MLP of make_mlp's layout (Linear layers at even indices) with the fused kernels
// (fused_mlp.hpp): a LibTorch autograd function when grad mode is on and a parameter requires
// grad, a plain call otherwise. x (B, in) float32, not requiring grad; the MLP's activation `act`
// ("tanh" or "relu"); hidden widths multiples of 16.
torch::Tensor fused_mlp_forward(torch::nn::Sequential& net, const std::string& act, const torch::Tensor& x);

// Fill `w` (rows x cols) with a (semi-)orthogonal matrix times gain (Saxe et al.), like
// torch.nn.init.orthogonal_ but drawing from `gen`.
void orthogonal_init(torch::Tensor& w, double gain, at::Generator& gen);

}  // namespace otter::rl
