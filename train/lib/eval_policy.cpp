// CheckpointPolicy: see eval_policy.hpp.
#include "otter_rl/eval_policy.hpp"

#include <vector>

#include "otter/rng.hpp"
#include "otter_rl/checkpoint.hpp"

namespace otter::rl {

namespace {

const torch::Tensor& need(const TensorDict& d, const std::string& key, const std::string& source) {
  auto it = d.find(key);
  if (it == d.end()) throw CheckpointError("checkpoint '" + source + "': missing tensor " + key);
  return it->second;
}

std::vector<int> vec_int(const torch::Tensor& t) {
  auto c = t.to(torch::kInt64).contiguous();
  return std::vector<int>(c.data_ptr<std::int64_t>(), c.data_ptr<std::int64_t>() + c.numel());
}

}  // namespace

std::unique_ptr<CheckpointPolicy> CheckpointPolicy::load(const std::string& path, bool stochastic) {
  std::unique_ptr<CheckpointPolicy> p(new CheckpointPolicy());
  p->path_ = path;
  p->stochastic_ = stochastic;
  p->det_.emplace(DeterministicPolicy::load(path));  // validates the file and its layout
  if (stochastic) {
    const TensorDict d = load_tensors(path);
    NetSpec s;
    s.obs_dim = static_cast<int>(tensor_int(need(d, "meta.obs_dim", path)));
    s.act_dim = static_cast<int>(tensor_int(need(d, "meta.act_dim", path)));
    s.actor_hidden = vec_int(need(d, "meta.actor_hidden", path));
    s.critic_hidden = vec_int(need(d, "meta.critic_hidden", path));
    s.activation = tensor_to_bytes(need(d, "meta.activation", path));
    p->model_ = ActorCritic(s, 0);
    {
      torch::NoGradGuard ng;
      for (auto& np : p->model_->named_parameters()) np.value().copy_(need(d, "model." + np.key(), path));
    }
    p->model_->eval();
    p->norm_ = std::make_unique<ObsNormalizer>(s.obs_dim, tensor_int(need(d, "meta.norm_obs", path)) != 0,
                                               need(d, "meta.obs_clip", path).item<double>());
    p->norm_->load(d, "obs_rms");
    p->std_ = p->model_->log_std.detach().exp().to(torch::kFloat32).contiguous();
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
  const torch::Tensor mean = model_->action_mean(norm_->normalize(o)).contiguous();
  const float* m = mean.data_ptr<float>();
  const float* sd = std_.data_ptr<float>();
  for (int k = 0; k < n; ++k) {
    const rng::Stream s{keys ? keys[k] : static_cast<std::uint64_t>(k)};
    for (int j = 0; j < A; ++j)
      actions[k * A + j] = m[k * A + j] + sd[j] * static_cast<float>(s.normal(static_cast<std::uint64_t>(j)));
  }
}

}  // namespace otter::rl
