#include "otter_rl/running_stats.hpp"

#include <algorithm>
#include <cmath>
#include <limits>
#include <stdexcept>
#include <string>

namespace otter::rl {

RunningMeanStd::RunningMeanStd(int dim)
    : mean_(torch::zeros({dim}, torch::kFloat64)), var_(torch::ones({dim}, torch::kFloat64)) {}

void RunningMeanStd::update(const torch::Tensor& batch) {
  auto b = batch.to(torch::kFloat64).reshape({-1, dim()});
  const double n = static_cast<double>(b.size(0));
  if (n == 0) return;
  merge(n, b.mean(0), b.var(0, /*unbiased=*/false));
}

void RunningMeanStd::merge(double n, const torch::Tensor& bm, const torch::Tensor& bv) {
  if (n == 0) return;
  // Chan et al.: merge (mean_, var_, count_) with (bm, bv, n).
  const double tot = count_ + n;
  auto delta = bm - mean_;
  auto m2 = var_ * count_ + bv * n + delta * delta * (count_ * n / tot);
  mean_ = mean_ + delta * (n / tot);
  var_ = m2 / tot;
  count_ = tot;
}

void RunningMeanStd::save(TensorDict& d, const std::string& prefix) const {
  d[prefix + ".mean"] = mean_.clone();
  d[prefix + ".var"] = var_.clone();
  d[prefix + ".count"] = torch::tensor(count_, torch::kFloat64);
}

void RunningMeanStd::load(const TensorDict& d, const std::string& prefix) {
  mean_ = d.at(prefix + ".mean").to(torch::kFloat64).clone();
  var_ = d.at(prefix + ".var").to(torch::kFloat64).clone();
  count_ = d.at(prefix + ".count").item<double>();
}

void RunningMeanStd::symmetrize(const std::vector<int>& index, const std::vector<float>& sign) {
  if (static_cast<int>(index.size()) != dim() || static_cast<int>(sign.size()) != dim())
    throw std::invalid_argument("RunningMeanStd::symmetrize: the mirror has " + std::to_string(index.size()) +
                                " entries, the statistics " + std::to_string(dim()));
  auto idx = torch::tensor(std::vector<std::int64_t>(index.begin(), index.end()), torch::kInt64);
  auto sg = torch::tensor(std::vector<double>(sign.begin(), sign.end()), torch::kFloat64);
  auto m_tilde = mean_.index_select(0, idx) * sg;
  auto v_tilde = var_.index_select(0, idx);
  auto dm = mean_ - m_tilde;
  auto mean = 0.5 * (mean_ + m_tilde);
  var_ = 0.5 * (var_ + v_tilde) + 0.25 * dm * dm;
  mean_ = mean;
}

ObsNormalizer::ObsNormalizer(int obs_dim, bool enabled, double clip)
    : rms_(obs_dim), enabled_(enabled), clip_(clip) {
  refresh();
}

void ObsNormalizer::set_mirror(const otter::Mirror& m) {
  const std::string p = otter::mirror_problem(m, rms_.dim(), static_cast<int>(m.act_index.size()));
  if (!p.empty()) throw std::invalid_argument("ObsNormalizer::set_mirror: " + p);
  mirror_ = m;
  refresh();
}

void ObsNormalizer::refresh() {
  if (mirror_) rms_.symmetrize(mirror_->obs_index, mirror_->obs_sign);
  mean_f_ = rms_.mean().to(torch::kFloat32);
  inv_std_f_ = (rms_.var() + kNormEps).rsqrt().to(torch::kFloat32);
}

void ObsNormalizer::update(const torch::Tensor& raw) {
  if (!enabled_) return;
  rms_.update(raw);
  refresh();
}

void ObsNormalizer::merge(double n, const torch::Tensor& batch_mean, const torch::Tensor& batch_var) {
  if (!enabled_) return;
  rms_.merge(n, batch_mean, batch_var);
  refresh();
}

void ObsNormalizer::normalize(const torch::Tensor& raw, torch::Tensor& out) const {
  if (!enabled_) {
    out.copy_(raw);
    return;
  }
  torch::sub_out(out, raw, mean_f_);
  // The bound as a float: a clip beyond float's range (a foreign checkpoint's meta.obs_clip) is no
  // clip, where LibTorch would throw converting it for the float tensor.
  const double c = std::min(clip_, static_cast<double>(std::numeric_limits<float>::max()));
  out.mul_(inv_std_f_).clamp_(-c, c);
}

torch::Tensor ObsNormalizer::normalize(const torch::Tensor& raw) const {
  auto out = torch::empty_like(raw, torch::kFloat32);
  normalize(raw, out);
  return out;
}

void ObsNormalizer::load(const TensorDict& d, const std::string& prefix) {
  rms_.load(d, prefix);
  refresh();
}

RewardScaler::RewardScaler(int num_envs, double gamma, bool enabled, double clip)
    : rms_(1), returns_(torch::zeros({num_envs}, torch::kFloat64)), gamma_(gamma), enabled_(enabled), clip_(clip) {}

void RewardScaler::scale(const float* reward, const std::uint8_t* terminated, const std::uint8_t* truncated,
                         float* out) {
  accumulate(reward);
  if (enabled_) rms_.update(returns_);
  finish(reward, terminated, truncated, out);
}

void RewardScaler::accumulate(const float* reward) {
  if (!enabled_) return;
  const int n = static_cast<int>(returns_.numel());
  double* R = returns_.data_ptr<double>();
  for (int i = 0; i < n; ++i) R[i] = R[i] * gamma_ + reward[i];
}

void RewardScaler::merge(double n, const torch::Tensor& batch_mean, const torch::Tensor& batch_var) {
  if (enabled_) rms_.merge(n, batch_mean, batch_var);
}

void RewardScaler::finish(const float* reward, const std::uint8_t* terminated, const std::uint8_t* truncated,
                          float* out) {
  const int n = static_cast<int>(returns_.numel());
  if (!enabled_) {
    if (out != reward) std::copy(reward, reward + n, out);
    return;
  }
  double* R = returns_.data_ptr<double>();
  const double inv = 1.0 / std::sqrt(rms_.var().item<double>() + kNormEps);
  for (int i = 0; i < n; ++i) {
    out[i] = static_cast<float>(std::clamp(reward[i] * inv, -clip_, clip_));
    if (terminated[i] | truncated[i]) R[i] = 0.0;  // the env has already started a new episode
  }
}

void RewardScaler::save(TensorDict& d, const std::string& prefix) const {
  rms_.save(d, prefix);
  d[prefix + ".returns"] = returns_.clone();
}

void RewardScaler::load(const TensorDict& d, const std::string& prefix) {
  rms_.load(d, prefix);
  auto r = d.at(prefix + ".returns").to(torch::kFloat64);
  if (r.numel() != returns_.numel())
    throw CheckpointError("tensor '" + prefix + ".returns' has " + std::to_string(r.numel()) +
                          " envs, this run has " + std::to_string(returns_.numel()));
  returns_.copy_(r);
}

}  // namespace otter::rl
