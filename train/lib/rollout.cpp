#include "otter_rl/rollout.hpp"

#include <stdexcept>

namespace otter::rl {

RolloutBuffer::RolloutBuffer(int steps, int num_envs, int obs_dim_, int act_dim_)
    : T(steps), N(num_envs), obs_dim(obs_dim_), act_dim(act_dim_) {
  if (T <= 0 || N <= 0 || obs_dim <= 0 || act_dim <= 0) throw std::invalid_argument("RolloutBuffer: sizes must be > 0");
  const auto f = torch::kFloat32;
  obs = torch::zeros({T + 1, N, obs_dim}, f);
  noise = torch::zeros({T, N, act_dim}, f);
  actions = torch::zeros({T, N, act_dim}, f);
  env_actions = torch::zeros({N, act_dim}, f);
  logprobs = torch::zeros({T, N}, f);
  values = torch::zeros({T + 1, N}, f);
  rewards = torch::zeros({T, N}, f);
  terminated = torch::zeros({T, N}, torch::kUInt8);
  truncated = torch::zeros({T, N}, torch::kUInt8);
  final_values = torch::zeros({T, N}, f);
  advantages = torch::zeros({T, N}, f);
  returns = torch::zeros({T, N}, f);
}

void compute_gae(const torch::Tensor& rewards, const torch::Tensor& values, const torch::Tensor& terminated,
                 const torch::Tensor& truncated, const torch::Tensor& final_values, double gamma, double lambda,
                 bool bootstrap_truncated, torch::Tensor& advantages, torch::Tensor& returns) {
  const auto T = rewards.size(0), N = rewards.size(1);
  auto check = [&](const torch::Tensor& t, std::int64_t rows, torch::Dtype dt, const char* name) {
    if (t.dim() != 2 || t.size(0) != rows || t.size(1) != N || t.scalar_type() != dt || !t.is_contiguous())
      throw std::invalid_argument(std::string("compute_gae: bad tensor '") + name + "'");
  };
  check(rewards, T, torch::kFloat32, "rewards");
  check(values, T + 1, torch::kFloat32, "values");
  check(terminated, T, torch::kUInt8, "terminated");
  check(truncated, T, torch::kUInt8, "truncated");
  check(final_values, T, torch::kFloat32, "final_values");
  check(advantages, T, torch::kFloat32, "advantages");
  check(returns, T, torch::kFloat32, "returns");

  const float g = static_cast<float>(gamma), gl = static_cast<float>(gamma * lambda);
  const float boot = bootstrap_truncated ? 1.0f : 0.0f;
  const float* r = rewards.data_ptr<float>();
  const float* v = values.data_ptr<float>();
  const std::uint8_t* te = terminated.data_ptr<std::uint8_t>();
  const std::uint8_t* tr = truncated.data_ptr<std::uint8_t>();
  const float* fv = final_values.data_ptr<float>();
  float* A = advantages.data_ptr<float>();
  float* R = returns.data_ptr<float>();
  // Backward over time; the inner loop runs over contiguous envs and vectorises.
  for (auto t = T - 1; t >= 0; --t) {
    const auto o = t * N;
    const float* vn = v + o + N;        // V(s_{t+1}); for t = T-1 the bootstrap row values[T]
    const float* an = A + o + N;        // A_{t+1} (unused when t = T-1)
    const bool last = (t == T - 1);
    for (std::int64_t i = 0; i < N; ++i) {
      const float ended = static_cast<float>(te[o + i] | tr[o + i]);
      const float next = (1.0f - ended) * vn[i] + static_cast<float>(tr[o + i] & ~te[o + i] & 1) * boot * fv[o + i];
      const float delta = r[o + i] + g * next - v[o + i];
      const float carry = last ? 0.0f : (1.0f - ended) * an[i];
      A[o + i] = delta + gl * carry;
      R[o + i] = A[o + i] + v[o + i];
    }
  }
}

void compute_gae(RolloutBuffer& b, double gamma, double lambda, bool bootstrap_truncated) {
  compute_gae(b.rewards, b.values, b.terminated, b.truncated, b.final_values, gamma, lambda, bootstrap_truncated,
              b.advantages, b.returns);
}

}  // namespace otter::rl
