// CheckpointPolicy: see eval_policy.hpp.
#include "otter_rl/eval_policy.hpp"

#include <vector>

#include "otter/rng.hpp"

namespace otter::rl {

std::unique_ptr<CheckpointPolicy> CheckpointPolicy::load(const std::string& path, bool stochastic) {
  std::unique_ptr<CheckpointPolicy> p(new CheckpointPolicy());
  p->path_ = path;
  p->stochastic_ = stochastic;
  p->det_.emplace(DeterministicPolicy::load(path));  // validates the file and its layout
  if (stochastic) {
    // The deterministic policy already holds the network and the frozen normaliser.
    p->std_ = p->det_->model()->log_std.detach().exp().to(torch::kFloat32).contiguous();
  }
  return p;
}

void CheckpointPolicy::act(const float* obs, int n, float* actions, const std::uint64_t* keys) {
  if (n <= 0) return;
  if (!stochastic_) {
    det_->act(obs, n, actions);
    return;
  }
  torch::NoGradGuard ng;
  const int d = det_->obs_dim(), A = det_->act_dim();
  auto o = torch::from_blob(const_cast<float*>(obs), {n, d}, torch::kFloat32);
  const torch::Tensor mean = det_->model()->action_mean(det_->obs_normalizer().normalize(o)).contiguous();
  const float* m = mean.data_ptr<float>();
  const float* sd = std_.data_ptr<float>();
  for (int k = 0; k < n; ++k) {
    const rng::Stream s{keys ? keys[k] : static_cast<std::uint64_t>(k)};
    for (int j = 0; j < A; ++j)
      actions[k * A + j] = m[k * A + j] + sd[j] * static_cast<float>(s.normal(static_cast<std::uint64_t>(j)));
  }
}

}  // namespace otter::rl
