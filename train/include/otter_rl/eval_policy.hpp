// A checkpoint as an evaluation policy (otter::eval::Policy) for otter_eval.
//
// Deterministic: the trainer's DeterministicPolicy, a = clip(mean(normalise(obs)), -1, 1).
// Stochastic: a = mean(normalise(obs)) + exp(log_std) * eps, eps ~ N(0, 1) drawn counter-based
// from the runner's per-(episode, step) keys (rng::Stream{key}.normal(j) for action j), so a run
// repeats exactly for the same seed; not clipped here (the env clips and counts, as in training).
// The observation normaliser's statistics are frozen.
#pragma once

#include <cstdint>
#include <memory>
#include <optional>
#include <string>

#include <torch/torch.h>

#include "otter/eval.hpp"
#include "otter_rl/policy.hpp"
#include "otter_rl/running_stats.hpp"
#include "otter_rl/trainer.hpp"

namespace otter::rl {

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

}  // namespace otter::rl
