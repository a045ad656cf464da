// The off-policy replay buffer: see replay_buffer.hpp.
#include "otter_rl/replay_buffer.hpp"

#include <cmath>
#include <cstring>
#include <fstream>
#include <stdexcept>
#include <vector>

namespace otter::rl {

std::int64_t replay_bytes(std::int64_t capacity, int num_envs, int obs_dim, int act_dim) {
  const std::int64_t per = 4 * (2 * static_cast<std::int64_t>(obs_dim) + act_dim + 1) + 2;
  return capacity * num_envs * per;
}

std::int64_t available_memory_bytes() {
  std::ifstream in("/proc/meminfo");
  std::string key;
  std::int64_t kb = 0;
  std::string unit;
  while (in >> key >> kb >> unit)
    if (key == "MemAvailable:") return kb * 1024;
  return -1;
}

ReplayBuffer::ReplayBuffer(std::int64_t capacity, int num_envs, int obs_dim, int act_dim)
    : C_(capacity), N_(num_envs), D_(obs_dim), A_(act_dim) {
  if (C_ <= 0 || N_ <= 0 || D_ <= 0 || A_ <= 0) throw std::invalid_argument("ReplayBuffer: sizes must be > 0");
  const auto f = torch::kFloat32;
  obs = torch::zeros({C_, N_, D_}, f);
  next_obs = torch::zeros({C_, N_, D_}, f);
  actions = torch::zeros({C_, N_, A_}, f);
  rewards = torch::zeros({C_, N_}, f);
  terminated = torch::zeros({C_, N_}, torch::kUInt8);
  truncated = torch::zeros({C_, N_}, torch::kUInt8);
}

void ReplayBuffer::add(const float* o, const float* a, const float* r, const std::uint8_t* te,
                       const std::uint8_t* tr, const float* next, const float* final_obs) {
  const std::size_t row = static_cast<std::size_t>(N_) * D_;
  std::memcpy(obs[pos_].data_ptr<float>(), o, row * sizeof(float));
  float* no = next_obs[pos_].data_ptr<float>();
  std::memcpy(no, next, row * sizeof(float));
  for (int i = 0; i < N_; ++i)  // ended episodes continue from their final observation
    if (te[i] | tr[i]) std::memcpy(no + static_cast<std::size_t>(i) * D_, final_obs + static_cast<std::size_t>(i) * D_, D_ * sizeof(float));
  std::memcpy(actions[pos_].data_ptr<float>(), a, static_cast<std::size_t>(N_) * A_ * sizeof(float));
  std::memcpy(rewards[pos_].data_ptr<float>(), r, N_ * sizeof(float));
  std::memcpy(terminated[pos_].data_ptr<std::uint8_t>(), te, N_);
  std::memcpy(truncated[pos_].data_ptr<std::uint8_t>(), tr, N_);
  pos_ = (pos_ + 1) % C_;
  if (size_ < C_) ++size_;
}

void ReplayBuffer::sample(const std::int64_t* idx, std::int64_t B, int n_step, double gamma, double reward_scale,
                          ReplaySample& out) const {
  if (size_ == 0) throw std::logic_error("ReplayBuffer::sample: the buffer is empty");
  if (!out.obs.defined() || out.obs.size(0) != B) {
    out.obs = torch::empty({B, D_}, torch::kFloat32);
    out.next_obs = torch::empty({B, D_}, torch::kFloat32);
    out.actions = torch::empty({B, A_}, torch::kFloat32);
    out.ret = torch::empty({B}, torch::kFloat32);
    out.discount = torch::empty({B}, torch::kFloat32);
  }
  const float* po = obs.data_ptr<float>();
  const float* pn = next_obs.data_ptr<float>();
  const float* pa = actions.data_ptr<float>();
  const float* pr = rewards.data_ptr<float>();
  const std::uint8_t* pte = terminated.data_ptr<std::uint8_t>();
  const std::uint8_t* ptr = truncated.data_ptr<std::uint8_t>();
  float* oo = out.obs.data_ptr<float>();
  float* on = out.next_obs.data_ptr<float>();
  float* oa = out.actions.data_ptr<float>();
  float* oret = out.ret.data_ptr<float>();
  float* odisc = out.discount.data_ptr<float>();
  const std::int64_t total = size_ * N_;
  for (std::int64_t b = 0; b < B; ++b) {
    const std::int64_t k = idx[b];
    if (k < 0 || k >= total) throw std::out_of_range("ReplayBuffer::sample: index out of range");
    const std::int64_t age = k / N_, env = k % N_;
    const std::int64_t s0 = slot(age);
    const std::int64_t r0 = s0 * N_ + env;
    std::memcpy(oo + b * D_, po + r0 * D_, D_ * sizeof(float));
    std::memcpy(oa + b * A_, pa + r0 * A_, A_ * sizeof(float));
    // Walk forward at most n steps, not past the newest slot (age 0) nor past an episode's end.
    const std::int64_t m_max = std::min<std::int64_t>(n_step, age + 1);
    double g = 0, disc = 1;
    std::int64_t last = r0;
    bool term = false;
    for (std::int64_t m = 0; m < m_max; ++m) {
      const std::int64_t r = ((s0 + m) % C_) * N_ + env;
      g += disc * pr[r];
      disc *= gamma;
      last = r;
      if (pte[r]) { term = true; break; }
      if (ptr[r]) break;
    }
    std::memcpy(on + b * D_, pn + last * D_, D_ * sizeof(float));
    oret[b] = static_cast<float>(g * reward_scale);
    odisc[b] = term ? 0.0f : static_cast<float>(disc);
  }
}

void ReplayBuffer::save(TensorDict& d) const {
  // Oldest first: ages size-1 ... 0.
  std::vector<std::int64_t> slots;
  for (std::int64_t a = size_ - 1; a >= 0; --a) slots.push_back(slot(a));
  auto idx = torch::tensor(slots, torch::kInt64).reshape({size_});
  d["replay.obs"] = obs.index_select(0, idx);
  d["replay.next_obs"] = next_obs.index_select(0, idx);
  d["replay.actions"] = actions.index_select(0, idx);
  d["replay.rewards"] = rewards.index_select(0, idx);
  d["replay.terminated"] = terminated.index_select(0, idx);
  d["replay.truncated"] = truncated.index_select(0, idx);
}

void ReplayBuffer::load(const TensorDict& d, const std::string& source) {
  auto get = [&](const char* name, torch::Dtype dt, const torch::Tensor& like) -> const torch::Tensor& {
    auto it = d.find(name);
    if (it == d.end()) throw CheckpointError("checkpoint '" + source + "': missing tensor(s): " + name);
    const torch::Tensor& t = it->second;
    bool ok = t.scalar_type() == dt && t.dim() == like.dim() && t.size(0) <= C_;
    for (std::int64_t k = 1; ok && k < like.dim(); ++k) ok = t.size(k) == like.size(k);
    if (!ok || t.size(0) != d.at("replay.rewards").size(0))
      throw CheckpointError("checkpoint '" + source + "': tensor '" + name + "' does not fit this run's replay buffer (" +
                            std::to_string(C_) + " slots x " + std::to_string(N_) + " envs)");
    return t;
  };
  if (!d.count("replay.rewards")) throw CheckpointError("checkpoint '" + source + "': missing tensor(s): replay.rewards");
  const auto& r = get("replay.rewards", torch::kFloat32, rewards);
  const std::int64_t n = r.size(0);
  obs.narrow(0, 0, n).copy_(get("replay.obs", torch::kFloat32, obs));
  next_obs.narrow(0, 0, n).copy_(get("replay.next_obs", torch::kFloat32, next_obs));
  actions.narrow(0, 0, n).copy_(get("replay.actions", torch::kFloat32, actions));
  rewards.narrow(0, 0, n).copy_(r);
  terminated.narrow(0, 0, n).copy_(get("replay.terminated", torch::kUInt8, terminated));
  truncated.narrow(0, 0, n).copy_(get("replay.truncated", torch::kUInt8, truncated));
  size_ = n;
  pos_ = n % C_;
}

}  // namespace otter::rl
