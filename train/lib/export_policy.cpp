// A checkpoint's deterministic actor as an otter_policy::PolicyData: see export_policy.hpp.
#include "otter_rl/export_policy.hpp"

#include <algorithm>
#include <cmath>

#include "otter/config.hpp"
#include "otter/docking_task.hpp"
#include "otter/model.hpp"
#include "otter/rng.hpp"

namespace otter::rl {

otter_policy::PolicyData export_policy(const std::string& checkpoint_path) {
  DeterministicPolicy p = DeterministicPolicy::load(checkpoint_path);
  return export_policy(p, checkpoint_path);
}

otter_policy::PolicyData export_policy(DeterministicPolicy& policy, const std::string& source) {
  if (policy.algo() != "ppo")
    throw CheckpointError("checkpoint '" + source + "': a " + policy.algo() +
                          " actor ends in tanh, which otter_policy's format v1 cannot represent (it clips); only PPO "
                          "checkpoints can be exported");
  const NetSpec& spec = policy.spec();
  ActorCritic& model = policy.model();
  otter_policy::PolicyData d;
  d.obs_dim = static_cast<std::uint32_t>(spec.obs_dim);
  d.act_dim = static_cast<std::uint32_t>(spec.act_dim);
  if (spec.act_dim != otter_policy::kActDim)
    throw CheckpointError("checkpoint '" + source + "': act_dim " + std::to_string(spec.act_dim) +
                          ", the Otter has 2 propellers");
  for (int h : spec.actor_hidden) d.hidden.push_back(static_cast<std::uint32_t>(h));
  if (spec.activation == "tanh") d.activation = otter_policy::Activation::tanh;
  else if (spec.activation == "relu") d.activation = otter_policy::Activation::relu;
  else throw CheckpointError("checkpoint '" + source + "': activation '" + spec.activation + "' cannot be exported");

  // The actor's Linear layers in order (the activations between them hold no parameters).
  torch::NoGradGuard ng;
  for (const auto& child : model->actor->children()) {
    const auto* lin = child->as<torch::nn::Linear>();
    if (!lin) continue;
    const torch::Tensor w = lin->weight.detach().to(torch::kFloat32).contiguous();  // (out, in)
    const torch::Tensor b = lin->bias.detach().to(torch::kFloat32).contiguous();
    const std::int64_t out = w.size(0), in = w.size(1);
    const float* pw = w.data_ptr<float>();
    std::vector<float> wt(static_cast<std::size_t>(in * out));
    for (std::int64_t o = 0; o < out; ++o)
      for (std::int64_t i = 0; i < in; ++i) wt[static_cast<std::size_t>(i * out + o)] = pw[o * in + i];
    d.weight.push_back(std::move(wt));
    d.bias.emplace_back(b.data_ptr<float>(), b.data_ptr<float>() + out);
  }
  if (d.weight.size() != d.hidden.size() + 1)
    throw CheckpointError("checkpoint '" + source + "': the actor has " + std::to_string(d.weight.size()) +
                          " linear layers for " + std::to_string(d.hidden.size()) + " hidden sizes");

  const ObsNormalizer& norm = policy.obs_normalizer();
  d.norm_obs = norm.enabled();
  d.obs_clip = norm.clip();
  d.norm_eps = kNormEps;
  const torch::Tensor mean = norm.stats().mean().to(torch::kFloat64).contiguous();
  const torch::Tensor var = norm.stats().var().to(torch::kFloat64).contiguous();
  d.norm_mean.assign(mean.data_ptr<double>(), mean.data_ptr<double>() + mean.numel());
  d.norm_var.assign(var.data_ptr<double>(), var.data_ptr<double>() + var.numel());

  // The task the policy was trained on: its observation constants, as the env derives them.
  const RunConfig cfg = parse_run_config(policy.config_toml(), source + " (stored config)");
  const task::TaskConstants t = task::TaskConstants::from(cfg.task);
  if (t.obs_dim() != spec.obs_dim)
    throw CheckpointError("checkpoint '" + source + "': the network takes " + std::to_string(spec.obs_dim) +
                          " observations, its stored config '" + cfg.task.name + "' gives " +
                          std::to_string(t.obs_dim()));
  // The embedded library builds x1 / x2 from a Measurement; it has no shaft speeds or sensor
  // validity flags to append.
  if (t.shaft_speeds || t.valid_flags)
    throw CheckpointError("checkpoint '" + source + "': its config '" + cfg.task.name + "' observes " +
                          (t.shaft_speeds ? "the shaft speeds (obs.shaft_speeds = true)"
                                          : "the sensor validity flags (obs.valid_flags = true)") +
                          ", which the embedded policy format (version " +
                          std::to_string(otter_policy::kFormatVersion) + ") does not carry");
  if (spec.mirror) {
    // The embedded library's S is that of x1 / x2 (otter_policy::kMirrorSign, actions swapped).
    const Mirror& mi = *spec.mirror;
    bool same = mi.act_index == std::vector<int>{1, 0} && mi.act_sign == std::vector<float>{1, 1};
    for (int i = 0; i < spec.obs_dim; ++i)
      same = same && mi.obs_index[static_cast<std::size_t>(i)] == i &&
             mi.obs_sign[static_cast<std::size_t>(i)] == otter_policy::kMirrorSign[i];
    if (!same)
      throw CheckpointError("checkpoint '" + source + "': its mirror (meta.mirror.*) is not the reflection about the "
                            "dock's axis that the embedded policy runs");
    d.mirror = true;
  }
  otter_policy::ObsConstants& c = d.obs;
  c.control_period_s = t.h;
  c.max_steps = static_cast<std::uint32_t>(t.max_steps);
  c.measured_current = t.measured_current;
  c.x_d = t.x_d;
  c.y_d = t.y_d;
  c.psi_d = t.psi_d;
  c.inv_pos = t.inv_pos;
  c.inv_u = t.inv_u;
  c.inv_v = t.inv_v;
  c.inv_r = t.inv_r;
  c.inv_e_d = t.inv_e_d;
  c.inv_current_speed = t.inv_Vc;
  c.current_dir_center = t.beta_center;
  c.inv_current_dir = t.inv_beta;
  const OtterModel m = make_model();
  d.action.n_max = m.n_max;
  d.action.n_min = m.n_min;
  d.global_step = policy.global_step();
  d.config_name = cfg.task.name;
  d.source = source;
  return d;
}

std::vector<float> probe_observations(const DeterministicPolicy& policy, int n, std::uint64_t seed) {
  const int D = policy.obs_dim();
  const torch::Tensor mean = policy.obs_normalizer().stats().mean().to(torch::kFloat64).contiguous();
  const torch::Tensor var = policy.obs_normalizer().stats().var().to(torch::kFloat64).contiguous();
  const double* pm = mean.data_ptr<double>();
  const double* pv = var.data_ptr<double>();
  constexpr double kSpread[] = {0.5, 1.0, 3.0, 30.0};
  const rng::Stream s = rng::Stream::make(seed, 0, 0, rng::kUser);
  std::vector<float> obs(static_cast<std::size_t>(n) * D);
  for (int k = 0; k < n; ++k) {
    const double spread = kSpread[k % 4];
    for (int j = 0; j < D; ++j) {
      const std::uint64_t c = static_cast<std::uint64_t>(k) * D + j;
      obs[static_cast<std::size_t>(k) * D + j] =
          static_cast<float>(pm[j] + spread * std::sqrt(pv[j] + kNormEps) * s.normal(c));
    }
  }
  return obs;
}

double max_action_difference(DeterministicPolicy& reference, const otter_policy::Policy& exported, const float* obs,
                             int n) {
  const int D = reference.obs_dim(), A = reference.act_dim();
  std::vector<float> ref(static_cast<std::size_t>(n) * A);
  if (n > 0) reference.act(obs, n, ref.data());
  double worst = 0;
  for (int k = 0; k < n; ++k) {
    float a[otter_policy::kActDim];
    exported.act(obs + static_cast<std::size_t>(k) * D, a);
    for (int j = 0; j < A; ++j) {
      const double diff = std::abs(static_cast<double>(a[j]) - ref[static_cast<std::size_t>(k) * A + j]);
      worst = std::isnan(diff) ? INFINITY : std::max(worst, diff);
    }
  }
  return worst;
}

}  // namespace otter::rl
