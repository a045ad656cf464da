// The policy's part of a checkpoint, DeterministicPolicy and CheckpointPolicy: see eval_policy.hpp.
#include "otter_rl/eval_policy.hpp"

#include <cmath>
#include <limits>
#include <utility>
#include <vector>

#include "otter/rng.hpp"

namespace otter::rl {
namespace {

torch::Tensor int_vec(const std::vector<int>& v) {
  std::vector<std::int64_t> w(v.begin(), v.end());
  return torch::tensor(w, torch::kInt64).reshape({static_cast<std::int64_t>(w.size())});
}
std::vector<int> vec_int(const torch::Tensor& t) {
  auto c = t.to(torch::kInt64).contiguous();
  return std::vector<int>(c.data_ptr<std::int64_t>(), c.data_ptr<std::int64_t>() + c.numel());
}

// The meta.* entries, checked: CheckpointError naming the key unless of the right type and range.
constexpr std::int64_t kMaxWidth = 1 << 16;  // obs/act dims and hidden widths (far above any real net)
constexpr std::size_t kMaxLayers = 16;
constexpr std::int64_t kMaxWeights = 50'000'000;  // actor + critic (200 MB of float32)

std::int64_t meta_int(const TensorDict& d, const std::string& key, const std::string& source, std::int64_t lo,
                      std::int64_t hi) {
  const torch::Tensor& t = require_tensor(d, key, source);
  if (t.numel() != 1 || !c10::isIntegralType(t.scalar_type(), /*includeBool=*/false))
    throw CheckpointError("checkpoint '" + source + "': " + key + " must be one integer, got " +
                          std::string(c10::toString(t.scalar_type())) + " of " + std::to_string(t.numel()) + " elements");
  const std::int64_t v = t.reshape({}).to(torch::kInt64).item<std::int64_t>();
  if (v < lo || v > hi)
    throw CheckpointError("checkpoint '" + source + "': " + key + " = " + std::to_string(v) + " is outside [" +
                          std::to_string(lo) + ", " + std::to_string(hi) + "]");
  return v;
}

double meta_double(const TensorDict& d, const std::string& key, const std::string& source) {
  const torch::Tensor& t = require_tensor(d, key, source);
  if (t.numel() != 1 || !c10::isFloatingType(t.scalar_type()))
    throw CheckpointError("checkpoint '" + source + "': " + key + " must be one floating-point number");
  const double v = t.reshape({}).to(torch::kFloat64).item<double>();
  if (!std::isfinite(v)) throw CheckpointError("checkpoint '" + source + "': " + key + " is not finite");
  return v;
}

std::string meta_bytes(const TensorDict& d, const std::string& key, const std::string& source) {
  const torch::Tensor& t = require_tensor(d, key, source);
  if (t.scalar_type() != torch::kUInt8 || t.dim() != 1)
    throw CheckpointError("checkpoint '" + source + "': " + key + " must be a 1-d uint8 tensor (text)");
  return tensor_to_bytes(t);
}

std::vector<int> meta_widths(const TensorDict& d, const std::string& key, const std::string& source) {
  const torch::Tensor& t = require_tensor(d, key, source);
  if (t.dim() != 1 || static_cast<std::size_t>(t.numel()) > kMaxLayers ||
      !c10::isIntegralType(t.scalar_type(), /*includeBool=*/false))
    throw CheckpointError("checkpoint '" + source + "': " + key + " must be a 1-d integer tensor of at most " +
                          std::to_string(kMaxLayers) + " layer widths");
  std::vector<int> w = vec_int(t);
  for (int x : w)
    if (x < 1 || x > kMaxWidth)
      throw CheckpointError("checkpoint '" + source + "': " + key + " has a layer width " + std::to_string(x) +
                            " outside [1, " + std::to_string(kMaxWidth) + "]");
  return w;
}

// meta.mirror.{obs,act}_{index,sign}: the network's mirror (ppo.mirror), if the checkpoint has one.
std::optional<Mirror> meta_mirror(const TensorDict& d, const std::string& source, int obs_dim, int act_dim) {
  if (!d.count("meta.mirror.obs_index")) return std::nullopt;
  Mirror m;
  auto index = [&](const char* key, int dim) {
    const torch::Tensor& t = require_tensor(d, key, source);
    if (t.dim() != 1 || t.numel() != dim || t.scalar_type() != torch::kInt64)
      throw CheckpointError("checkpoint '" + source + "': " + key + " must be " + std::to_string(dim) + " int64 values");
    auto c = t.contiguous();
    std::vector<int> v;
    for (std::int64_t i = 0; i < dim; ++i) {
      const std::int64_t x = c.data_ptr<std::int64_t>()[i];
      v.push_back(x < 0 || x >= dim ? -1 : static_cast<int>(x));
    }
    return v;
  };
  auto sign = [&](const char* key, int dim) {
    const torch::Tensor& t = require_tensor(d, key, source);
    if (t.dim() != 1 || t.numel() != dim || t.scalar_type() != torch::kFloat32)
      throw CheckpointError("checkpoint '" + source + "': " + key + " must be " + std::to_string(dim) + " float32 values");
    auto c = t.contiguous();
    return std::vector<float>(c.data_ptr<float>(), c.data_ptr<float>() + dim);
  };
  m.obs_index = index("meta.mirror.obs_index", obs_dim);
  m.obs_sign = sign("meta.mirror.obs_sign", obs_dim);
  m.act_index = index("meta.mirror.act_index", act_dim);
  m.act_sign = sign("meta.mirror.act_sign", act_dim);
  const std::string p = mirror_problem(m, obs_dim, act_dim);
  if (!p.empty()) throw CheckpointError("checkpoint '" + source + "': meta.mirror.* is not a mirror: " + p);
  return m;
}

}  // namespace

void save_policy(TensorDict& d, const ActorCritic& model, const PPOConfig& p) {
  const NetSpec& s = model->spec();
  d["meta.format_version"] = int_tensor(kCheckpointFormatVersion);
  d["meta.obs_dim"] = int_tensor(s.obs_dim);
  d["meta.act_dim"] = int_tensor(s.act_dim);
  d["meta.actor_hidden"] = int_vec(s.actor_hidden);
  d["meta.critic_hidden"] = int_vec(s.critic_hidden);
  d["meta.activation"] = bytes_to_tensor(s.activation);
  d["meta.norm_obs"] = int_tensor(p.norm_obs ? 1 : 0);
  d["meta.obs_clip"] = torch::tensor(p.obs_clip, torch::kFloat64);
  if (s.mirror) {
    d["meta.mirror.obs_index"] = int_vec(s.mirror->obs_index);
    d["meta.mirror.obs_sign"] = torch::tensor(s.mirror->obs_sign, torch::kFloat32);
    d["meta.mirror.act_index"] = int_vec(s.mirror->act_index);
    d["meta.mirror.act_sign"] = torch::tensor(s.mirror->act_sign, torch::kFloat32);
  }
  for (const auto& np : model->named_parameters()) d["model." + np.key()] = np.value().detach().clone();
}

void load_policy_params(ActorCritic& model, const TensorDict& d) {
  torch::NoGradGuard ng;
  for (auto& np : model->named_parameters()) np.value().copy_(d.at("model." + np.key()));
}

const torch::Tensor& require_tensor(const TensorDict& d, const std::string& key, const std::string& source) {
  auto it = d.find(key);
  if (it == d.end()) throw CheckpointError("checkpoint '" + source + "': missing tensor(s): " + key);
  return it->second;
}

std::string check_format_version(const TensorDict& d, const std::string& source) {
  const auto v = meta_int(d, "meta.format_version", source, std::numeric_limits<std::int64_t>::min(),
                          std::numeric_limits<std::int64_t>::max());
  if (v == kCheckpointFormatVersion) return "ppo";
  if (v != kOffPolicyFormatVersion)
    throw CheckpointError("checkpoint '" + source + "' has format version " + std::to_string(v) +
                          ", this build reads " + std::to_string(kCheckpointFormatVersion) + " (ppo) and " +
                          std::to_string(kOffPolicyFormatVersion) + " (ddpg, td3)");
  const std::string algo = meta_bytes(d, "meta.algo", source);
  if (algo != "ddpg" && algo != "td3")
    throw CheckpointError("checkpoint '" + source + "': meta.algo is \"" + algo + "\", expected \"ddpg\" or \"td3\"");
  return algo;
}

void save_off_policy_meta(TensorDict& d, const RunConfig& cfg, int obs_dim, int act_dim) {
  const OffPolicyConfig& p = cfg.train.algo == "ddpg" ? cfg.ddpg : cfg.td3;
  d["meta.format_version"] = int_tensor(kOffPolicyFormatVersion);
  d["meta.algo"] = bytes_to_tensor(cfg.train.algo);
  d["meta.obs_dim"] = int_tensor(obs_dim);
  d["meta.act_dim"] = int_tensor(act_dim);
  d["meta.actor_hidden"] = int_vec(p.actor_hidden);
  d["meta.critic_hidden"] = int_vec(p.critic_hidden);
  d["meta.activation"] = bytes_to_tensor(p.activation);
  d["meta.norm_obs"] = int_tensor(p.norm_obs ? 1 : 0);
  d["meta.obs_clip"] = torch::tensor(p.obs_clip, torch::kFloat64);
}

DeterministicPolicy::DeterministicPolicy(const NetSpec& spec, bool norm_obs, double obs_clip)
    : spec_(spec), model_(spec, 0), norm_(spec.obs_dim, norm_obs, obs_clip) {
  if (spec.mirror) norm_.set_mirror(*spec.mirror);
}

DeterministicPolicy DeterministicPolicy::load(const std::string& path) { return from_tensors(load_tensors(path), path); }

DeterministicPolicy DeterministicPolicy::from_tensors(const TensorDict& d, const std::string& path) {
  const std::string algo = check_format_version(d, path);
  NetSpec s;
  s.obs_dim = static_cast<int>(meta_int(d, "meta.obs_dim", path, 1, kMaxWidth));
  s.act_dim = static_cast<int>(meta_int(d, "meta.act_dim", path, 1, kMaxWidth));
  s.actor_hidden = meta_widths(d, "meta.actor_hidden", path);
  s.critic_hidden = meta_widths(d, "meta.critic_hidden", path);
  s.activation = meta_bytes(d, "meta.activation", path);
  if (s.activation != "tanh" && s.activation != "relu")
    throw CheckpointError("checkpoint '" + path + "': meta.activation is \"" + s.activation +
                          "\", expected \"tanh\" or \"relu\"");
  // A foreign or corrupt file could name a network of any size: refuse more than any checkpoint's
  // real tensors could hold before building it.
  const auto weights = [&](const std::vector<int>& hidden, std::int64_t out) {
    std::int64_t n = 0, prev = s.obs_dim;
    for (int h : hidden) n += (prev + 1) * h, prev = h;
    return n + (prev + 1) * out;
  };
  const std::int64_t n_weights = weights(s.actor_hidden, s.act_dim) + weights(s.critic_hidden, 1);
  if (n_weights > kMaxWeights)
    throw CheckpointError("checkpoint '" + path + "': its meta.* entries describe networks of " +
                          std::to_string(n_weights) + " weights, more than " + std::to_string(kMaxWeights));
  s.mirror = meta_mirror(d, path, s.obs_dim, s.act_dim);
  if (s.mirror && algo != "ppo")
    throw CheckpointError("checkpoint '" + path + "': meta.mirror.* in a " + algo + " checkpoint (only PPO's networks have a mirror)");
  const double obs_clip = meta_double(d, "meta.obs_clip", path);
  if (!(obs_clip > 0))
    throw CheckpointError("checkpoint '" + path + "': meta.obs_clip must be > 0, got " + std::to_string(obs_clip));
  DeterministicPolicy p(s, meta_int(d, "meta.norm_obs", path, 0, 1) != 0, obs_clip);
  p.algo_ = algo;
  // Same layout check as training, restricted to what evaluation needs (an off-policy
  // checkpoint's critics take [obs, action]: only its actor is used here).
  DictSpec expected;
  TensorDict mine;
  for (const auto& np : p.model_->named_parameters())
    if (algo == "ppo" || np.key().rfind("actor.", 0) == 0) mine["model." + np.key()] = np.value();
  p.norm_.save(mine, "obs_rms");
  TensorDict got;
  for (const auto& [k, v] : mine) {
    expected[k] = TensorSpec{v.scalar_type(), v.sizes().vec()};
    auto it = d.find(k);
    if (it != d.end()) got[k] = it->second;
  }
  check_layout(got, expected, path);
  for (const auto& [k, v] : got)
    if (!torch::isfinite(v).all().item<bool>())
      throw CheckpointError("checkpoint '" + path + "': tensor '" + k + "' has non-finite values");
  if ((got.at("obs_rms.var") < 0).any().item<bool>() || (got.at("obs_rms.count") < 0).any().item<bool>())
    throw CheckpointError("checkpoint '" + path + "': the observation normaliser has a negative variance or count");
  {
    torch::NoGradGuard ng;
    for (auto& np : p.model_->named_parameters())
      if (got.count("model." + np.key())) np.value().copy_(got.at("model." + np.key()));
  }
  p.norm_.load(d, "obs_rms");
  p.config_toml_ = meta_bytes(d, "meta.config_toml", path);
  p.global_step_ = meta_int(d, "progress.global_step", path, 0, std::numeric_limits<std::int64_t>::max());
  p.model_->eval();
  return p;
}

void DeterministicPolicy::act(const float* obs, int batch, float* actions) {
  torch::NoGradGuard ng;
  auto o = torch::from_blob(const_cast<float*>(obs), {batch, spec_.obs_dim}, torch::kFloat32);
  auto out = torch::from_blob(actions, {batch, spec_.act_dim}, torch::kFloat32);
  if (algo_ == "ppo") torch::clamp_out(out, model_->action_mean(norm_.normalize(o)), -1.0, 1.0);
  else out.copy_(torch::tanh(model_->action_mean(norm_.normalize(o))));
}

std::string checkpoint_config_toml(const std::string& path) {
  const TensorDict d = load_tensors(path);
  return tensor_to_bytes(require_tensor(d, "meta.config_toml", path));
}

std::unique_ptr<CheckpointPolicy> CheckpointPolicy::load(const std::string& path, bool stochastic) {
  std::unique_ptr<CheckpointPolicy> p(new CheckpointPolicy());
  p->path_ = path;
  p->stochastic_ = stochastic;
  p->det_.emplace(DeterministicPolicy::load(path));  // validates the file and its layout
  if (stochastic && p->det_->algo() != "ppo")
    throw CheckpointError("checkpoint '" + path + "' holds a deterministic " + p->det_->algo() +
                          " actor: stochastic evaluation needs a PPO checkpoint's Gaussian policy");
  if (stochastic) {
    // The deterministic policy already holds the network and the frozen normaliser.
    p->std_ = p->det_->model()->policy_log_std().detach().exp().to(torch::kFloat32).contiguous();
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

RunConfig resolve_config(RunConfig base, const std::vector<std::string>& configs,
                         const std::vector<std::string>& sets) {
  if (!configs.empty()) base = load_run_config_files(configs);
  apply_overrides(base, sets);
  validate(base);
  return base;
}

EvalSetup prepare_evaluation(const std::string& policy, const std::vector<std::string>& configs,
                             const std::vector<std::string>& sets, bool stochastic) {
  EvalSetup e;
  e.info.policy = policy;
  if (policy == "scripted") {
    e.info.policy_kind = "scripted";
  } else {
    auto cp = CheckpointPolicy::load(policy, stochastic);
    e.cfg = parse_run_config(cp->config_toml(), policy + " (stored config)");
    e.info.policy_kind = "checkpoint";
    e.info.policy_global_step = cp->global_step();
    e.policy = std::move(cp);
  }
  e.cfg = resolve_config(std::move(e.cfg), configs, sets);
  if (!e.policy) e.policy = std::make_unique<otter::eval::ScriptedPolicy>(e.cfg.task);
  e.info.deterministic = !stochastic || policy == "scripted";
  e.info.config_toml = to_toml(e.cfg.task);
  e.info.config_name = e.cfg.task.name;
  return e;
}

}  // namespace otter::rl
