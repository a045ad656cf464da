// Running statistics for PPO's observation normalisation and reward scaling (Huang et al. 2022,
// "The 37 implementation details of PPO", details 5.4-5.7; same maths as gym's NormalizeObservation
// and NormalizeReward). Statistics are float64; the normalised data the networks see are float32.
#pragma once

#include <cstdint>
#include <optional>
#include <vector>

#include <torch/torch.h>

#include "otter/vec_env.hpp"
#include "otter_rl/checkpoint.hpp"

namespace otter::rl {

// The epsilon under the square root of both normalisers: x / sqrt(var + kNormEps).
constexpr double kNormEps = 1e-8;

// Mean and population variance of a stream of vectors, merged batch by batch with Chan et al.'s
// parallel form of Welford's update. count starts at 1e-4 as in gym, so the first batch dominates.
class RunningMeanStd {
 public:
  explicit RunningMeanStd(int dim = 1);
  // batch: (B, dim) or (B) when dim == 1, any floating dtype. B >= 1.
  void update(const torch::Tensor& batch);
  // Merge a batch given by its moments: n rows, mean and population variance (dim) float64.
  // update(batch) is merge(B, batch.mean(0), batch.var(0)); distributed training merges the
  // moments of the batch over all ranks.
  void merge(double n, const torch::Tensor& batch_mean, const torch::Tensor& batch_var);
  int dim() const { return static_cast<int>(mean_.numel()); }
  const torch::Tensor& mean() const { return mean_; }  // (dim) float64
  const torch::Tensor& var() const { return var_; }    // (dim) float64
  double count() const { return count_; }
  // Replace the statistics by those of the equal mixture of the data and its mirror image
  // x'[i] = sign[i] x[index[i]] (an involution, otter::Mirror): mean' = (m + m~) / 2,
  // var' = (v + v~) / 2 + (m - m~)^2 / 4, with m~[i] = sign[i] m[index[i]] and v~[i] = v[index[i]].
  // The count is kept. Afterwards mean[i] = sign[i] mean[index[i]] and var[i] = var[index[i]].
  void symmetrize(const std::vector<int>& index, const std::vector<float>& sign);

  void save(TensorDict& d, const std::string& prefix) const;  // prefix.{mean,var,count}
  void load(const TensorDict& d, const std::string& prefix);

 private:
  torch::Tensor mean_, var_;
  double count_ = 1e-4;
};

// Observation normaliser: y = clip((x - mean) / sqrt(var + kNormEps), -clip, clip), float32
// (mean and 1 / sqrt(var + kNormEps) computed in float64, then rounded to float32).
// During training, update() is called on every raw observation batch before it is normalised;
// in evaluation the statistics are frozen (just don't call update()).
class ObsNormalizer {
 public:
  ObsNormalizer(int obs_dim, bool enabled, double clip);
  void update(const torch::Tensor& raw);  // (B, obs_dim)
  // The batch as its moments (RunningMeanStd::merge); a no-op when disabled.
  void merge(double n, const torch::Tensor& batch_mean, const torch::Tensor& batch_var);
  // out (B, obs_dim) float32, may alias nothing; raw (B, obs_dim) float32.
  void normalize(const torch::Tensor& raw, torch::Tensor& out) const;
  // Keep the statistics symmetric under `m` (RunningMeanStd::symmetrize after every update, merge
  // and load, and now), so that normalize(S x) = S normalize(x) exactly (ppo.mirror).
  void set_mirror(const otter::Mirror& m);
  torch::Tensor normalize(const torch::Tensor& raw) const;
  bool enabled() const { return enabled_; }
  double clip() const { return clip_; }
  const RunningMeanStd& stats() const { return rms_; }

  void save(TensorDict& d, const std::string& prefix) const { rms_.save(d, prefix); }
  void load(const TensorDict& d, const std::string& prefix);

 private:
  void refresh();
  RunningMeanStd rms_;
  std::optional<otter::Mirror> mirror_;
  bool enabled_;
  double clip_;
  torch::Tensor mean_f_, inv_std_f_;  // float32 copies of the statistics used by normalize()
};

// Reward scaler: divides rewards by the running std of the per-env discounted return
// R_t = gamma R_{t-1} + r_t (R reset to 0 after an episode ends), then clips to +-clip.
// The mean is not subtracted (detail 5.6).
class RewardScaler {
 public:
  RewardScaler(int num_envs, double gamma, bool enabled, double clip);
  // reward, ended (terminated | truncated): num_envs each. out: num_envs float32 (may == reward).
  void scale(const float* reward, const std::uint8_t* terminated, const std::uint8_t* truncated,
             float* out);
  // scale() in three parts, for distributed training: accumulate the returns, merge the
  // moments of all ranks' returns into the statistics, then scale and reset ended episodes.
  // scale() == accumulate; merge(moments of returns()); finish. No-ops when disabled (finish copies).
  void accumulate(const float* reward);
  const torch::Tensor& returns() const { return returns_; }
  void merge(double n, const torch::Tensor& batch_mean, const torch::Tensor& batch_var);
  void finish(const float* reward, const std::uint8_t* terminated, const std::uint8_t* truncated, float* out);
  bool enabled() const { return enabled_; }
  const RunningMeanStd& stats() const { return rms_; }
  void reset_returns() { returns_.zero_(); }  // after the env was reset (all episodes new)

  void save(TensorDict& d, const std::string& prefix) const;  // prefix.{mean,var,count,returns}
  void load(const TensorDict& d, const std::string& prefix);

 private:
  RunningMeanStd rms_;
  torch::Tensor returns_;  // (num_envs) float64, running discounted return
  double gamma_;
  bool enabled_;
  double clip_;
};

}  // namespace otter::rl
