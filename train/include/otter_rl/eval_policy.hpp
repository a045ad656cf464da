// A trained policy outside the trainer: the policy's part of a checkpoint (written by the trainer,
// read here), the deterministic actor, and a checkpoint as an evaluation policy for otter_eval.
//
// The policy's part of a checkpoint:
//   meta.format_version, meta.obs_dim, meta.act_dim, meta.actor_hidden, meta.critic_hidden,
//   meta.activation (bytes), meta.norm_obs, meta.obs_clip   the network and normaliser settings
//   model.<param>          actor.*, critic.*, log_std (float32)
//   obs_rms.{mean, var, count}   the observation normaliser (written by ObsNormalizer::save)
//   meta.config_toml       the run's resolved config (bytes; written by the trainer)
//
// CheckpointPolicy, deterministic: DeterministicPolicy, a = clip(mean(normalise(obs)), -1, 1).
// Stochastic: a = mean(normalise(obs)) + exp(log_std) * eps, eps ~ N(0, 1) drawn counter-based
// from the runner's per-(episode, step) keys (rng::Stream{key}.normal(j) for action j), so a run
// repeats exactly for the same seed; not clipped here (the env clips and counts, as in training).
// The observation normaliser's statistics are frozen.
#pragma once

#include <cstdint>
#include <memory>
#include <optional>
#include <string>
#include <vector>

#include <torch/torch.h>

#include "otter/config.hpp"
#include "otter/eval.hpp"
#include "otter_rl/checkpoint.hpp"
#include "otter_rl/policy.hpp"
#include "otter_rl/running_stats.hpp"

namespace otter::rl {

// The checkpoint formats this build writes and reads: 1, PPO (above); 2, an off-policy learner
// (offpolicy.hpp): the same meta.* entries plus meta.algo ("ddpg" or "td3"), the actor's Linear
// layers as model.actor.<i> followed by tanh, critics that take [obs, action].
constexpr std::int64_t kCheckpointFormatVersion = 1;
constexpr std::int64_t kOffPolicyFormatVersion = 2;

// Write the network's meta.* and model.* entries into `d` (the normaliser writes its own).
void save_policy(TensorDict& d, const ActorCritic& model, const PPOConfig& p);
// Copy d's model.* entries into `model`'s parameters (layout already checked).
void load_policy_params(ActorCritic& model, const TensorDict& d);
// d[key], or CheckpointError naming `source` and the missing key.
const torch::Tensor& require_tensor(const TensorDict& d, const std::string& key, const std::string& source);
// CheckpointError unless d was written in one of the formats above; returns its learner ("ppo",
// "ddpg" or "td3").
std::string check_format_version(const TensorDict& d, const std::string& source);
// The off-policy learner's meta.* entries (format 2): those of save_policy for its actor and
// critic widths, plus meta.algo.
void save_off_policy_meta(TensorDict& d, const RunConfig& cfg, int obs_dim, int act_dim);

// A trained policy for evaluation: the actor and the frozen observation normaliser of a checkpoint.
class DeterministicPolicy {
 public:
  // Throws CheckpointError (missing, corrupt or foreign file, wrong layout, meta.* entries of the
  // wrong type or out of range, non-finite weights or normaliser statistics).
  static DeterministicPolicy load(const std::string& checkpoint_path);
  // The same from a decoded checkpoint; `source` names it in messages.
  static DeterministicPolicy from_tensors(const TensorDict& d, const std::string& source);
  // obs: batch x obs_dim raw observations (as the env gives them); writes batch x act_dim actions
  // clip(mean(normalise(obs)), -1, 1), or tanh(actor(normalise(obs))) for ddpg/td3.
  void act(const float* obs, int batch, float* actions);
  int obs_dim() const { return spec_.obs_dim; }
  int act_dim() const { return spec_.act_dim; }
  const std::string& config_toml() const { return config_toml_; }  // the run's resolved config
  std::int64_t global_step() const { return global_step_; }
  // The loaded networks (incl. log_std, for stochastic evaluation) and the frozen normaliser.
  ActorCritic& model() { return model_; }
  const ObsNormalizer& obs_normalizer() const { return norm_; }
  const NetSpec& spec() const { return spec_; }
  // The learner that wrote it: "ppo", or "ddpg"/"td3" (actor output through tanh; model()'s critic
  // and log_std are then not the checkpoint's and unused).
  const std::string& algo() const { return algo_; }

 private:
  DeterministicPolicy(const NetSpec& spec, bool norm_obs, double obs_clip);
  NetSpec spec_;
  std::string algo_ = "ppo";
  ActorCritic model_;
  ObsNormalizer norm_;
  std::string config_toml_;
  std::int64_t global_step_ = 0;
};

// The resolved config TOML stored in a checkpoint (to rebuild the env and Trainer for --resume).
std::string checkpoint_config_toml(const std::string& checkpoint_path);

class CheckpointPolicy final : public otter::eval::Policy {
 public:
  // Throws CheckpointError (missing, corrupt or foreign file, wrong layout).
  static std::unique_ptr<CheckpointPolicy> load(const std::string& path, bool stochastic = false);

  std::string name() const override { return path_; }
  void act(const float* obs, int n, float* actions, const std::uint64_t* keys) override;
  int obs_dim() const override { return det_->obs_dim(); }

  bool stochastic() const { return stochastic_; }
  const std::string& config_toml() const { return det_->config_toml(); }  // the run's resolved config
  std::int64_t global_step() const { return det_->global_step(); }

 private:
  CheckpointPolicy() = default;
  std::string path_;
  bool stochastic_ = false;
  std::optional<DeterministicPolicy> det_;
  // Stochastic mode only.
  torch::Tensor std_;  // exp(log_std), (act_dim) float32
};

// A run's config from `base` (a checkpoint's stored config, or the built-in defaults): replaced by
// `configs` merged in order when given, then the `sets` overrides ("table.key=value"); validated.
// Throws ConfigError.
RunConfig resolve_config(RunConfig base, const std::vector<std::string>& configs,
                         const std::vector<std::string>& sets);

// What otter_eval and the Python module evaluate: `policy` is "scripted" (the line-of-sight
// baseline, otter/eval/policy.hpp) or a checkpoint path. The config is the checkpoint's stored one,
// or `configs` merged in order when given (required for "scripted" unless the built-in defaults
// will do), then the `sets` overrides ("table.key=value"); validated. info gets the policy fields
// and the config's name and resolved TOML. Throws CheckpointError or ConfigError.
struct EvalSetup {
  std::unique_ptr<otter::eval::Policy> policy;
  RunConfig cfg;
  otter::eval::RunInfo info;
};
EvalSetup prepare_evaluation(const std::string& policy, const std::vector<std::string>& configs,
                             const std::vector<std::string>& sets, bool stochastic);

}  // namespace otter::rl
