// ReplayBuffer: ring indexing and wraparound, n-step targets cut at episode ends and at the newest
// data, truncation bootstraps from the final observation and termination does not, save/load.
#include <gtest/gtest.h>

#include <cmath>
#include <vector>

#include "otter_rl/replay_buffer.hpp"

using namespace otter::rl;

namespace {

// Two envs, obs_dim 1, act_dim 1. Step t writes obs = 100 t + env, action = t, reward = t + 1 +
// 10 env, next_obs = 100 t + 50 + env, final_obs = -(100 t + env) (used where the step ended).
struct Filler {
  ReplayBuffer& b;
  int t = 0;
  void step(std::uint8_t term0 = 0, std::uint8_t trunc0 = 0, std::uint8_t term1 = 0, std::uint8_t trunc1 = 0) {
    const float o[2] = {100.f * t, 100.f * t + 1}, a[2] = {float(t), float(t)}, r[2] = {t + 1.f, t + 11.f};
    const std::uint8_t te[2] = {term0, term1}, tr[2] = {trunc0, trunc1};
    const float n[2] = {100.f * t + 50, 100.f * t + 51}, f[2] = {-100.f * t, -(100.f * t + 1)};
    b.add(o, a, r, te, tr, n, f);
    ++t;
  }
};

ReplaySample sample_one(const ReplayBuffer& b, std::int64_t age, int env, int n, double gamma) {
  ReplaySample s;
  const std::int64_t idx = age * b.num_envs() + env;
  b.sample(&idx, 1, n, gamma, 1.0, s);
  return s;
}

}  // namespace

TEST(ReplayBuffer, RingWrapsAroundAndAgesCountFromTheNewest) {
  ReplayBuffer b(3, 2, 1, 1);
  Filler f{b};
  EXPECT_EQ(b.size(), 0);
  for (int i = 0; i < 5; ++i) f.step();  // steps 0..4 into 3 slots: 3, 4 overwrote 0, 1
  EXPECT_EQ(b.size(), 3);
  EXPECT_EQ(b.transitions(), 6);
  EXPECT_EQ(b.head(), 2);
  EXPECT_EQ(b.slot(0), 1);  // step 4
  EXPECT_EQ(b.slot(2), 2);  // step 2, the oldest kept
  EXPECT_FLOAT_EQ(sample_one(b, 0, 1, 1, 0.9).obs.item<float>(), 401.f);
  EXPECT_FLOAT_EQ(sample_one(b, 2, 0, 1, 0.9).obs.item<float>(), 200.f);
  EXPECT_FLOAT_EQ(sample_one(b, 1, 0, 1, 0.9).actions.item<float>(), 3.f);
  const std::int64_t bad = 6;
  ReplaySample s;
  EXPECT_THROW(b.sample(&bad, 1, 1, 0.9, 1.0, s), std::out_of_range);
}

TEST(ReplayBuffer, NStepTargetsSumDiscountedRewardsAndBootstrapAfterN) {
  ReplayBuffer b(8, 2, 1, 1);
  Filler f{b};
  for (int i = 0; i < 6; ++i) f.step();
  // Env 1 from step 1 (age 4), n = 3: rewards 12, 13, 14, bootstrap from next_obs of step 3.
  const auto s = sample_one(b, 4, 1, 3, 0.5);
  EXPECT_FLOAT_EQ(s.ret.item<float>(), 12.f + 0.5f * 13 + 0.25f * 14);
  EXPECT_FLOAT_EQ(s.discount.item<float>(), 0.125f);
  EXPECT_FLOAT_EQ(s.next_obs.item<float>(), 351.f);
  // Wrapped ring: the window walks across the end of the array.
  ReplayBuffer w(4, 2, 1, 1);
  Filler g{w};
  for (int i = 0; i < 7; ++i) g.step();  // slots hold steps 4, 5, 6, 3 (slot 3 = step 3)
  const auto sw = sample_one(w, 3, 0, 3, 0.5);  // step 3 -> 4 -> 5 crosses slot 3 -> 0
  EXPECT_FLOAT_EQ(sw.obs.item<float>(), 300.f);
  EXPECT_FLOAT_EQ(sw.ret.item<float>(), 4.f + 0.5f * 5 + 0.25f * 6);
  EXPECT_FLOAT_EQ(sw.next_obs.item<float>(), 550.f);
}

TEST(ReplayBuffer, TheNewestDataCutsTheWindowShort) {
  ReplayBuffer b(8, 2, 1, 1);
  Filler f{b};
  for (int i = 0; i < 3; ++i) f.step();
  // Step 1 of env 0 with n = 5: only steps 1 and 2 exist, so a 2-step target.
  const auto s = sample_one(b, 1, 0, 5, 0.5);
  EXPECT_FLOAT_EQ(s.ret.item<float>(), 2.f + 0.5f * 3);
  EXPECT_FLOAT_EQ(s.discount.item<float>(), 0.25f);
  EXPECT_FLOAT_EQ(s.next_obs.item<float>(), 250.f);
}

TEST(ReplayBuffer, TruncationBootstrapsFromTheFinalObservationTerminationDoesNot) {
  ReplayBuffer b(8, 2, 1, 1);
  Filler f{b};
  f.step();
  f.step(/*term0=*/0, /*trunc0=*/1, /*term1=*/1, /*trunc1=*/0);  // step 1 ends both episodes
  f.step();
  f.step();
  // Env 0 truncated at step 1: from step 0 with n = 3, rewards 1, 2, then the final obs of step 1.
  const auto tr = sample_one(b, 3, 0, 3, 0.5);
  EXPECT_FLOAT_EQ(tr.ret.item<float>(), 1.f + 0.5f * 2);
  EXPECT_FLOAT_EQ(tr.discount.item<float>(), 0.25f);
  EXPECT_FLOAT_EQ(tr.next_obs.item<float>(), -100.f);  // final_obs, not the next episode's first
  // Env 1 terminated at step 1: no bootstrap.
  const auto te = sample_one(b, 3, 1, 3, 0.5);
  EXPECT_FLOAT_EQ(te.ret.item<float>(), 11.f + 0.5f * 12);
  EXPECT_FLOAT_EQ(te.discount.item<float>(), 0.f);
  // The step after an end starts a new episode: its window does not reach back.
  const auto nx = sample_one(b, 1, 0, 3, 0.5);
  EXPECT_FLOAT_EQ(nx.obs.item<float>(), 200.f);
  EXPECT_FLOAT_EQ(nx.ret.item<float>(), 3.f + 0.5f * 4);
}

TEST(ReplayBuffer, SaveLoadKeepsEveryTransitionAndTheOrder) {
  ReplayBuffer b(4, 2, 1, 1);
  Filler f{b};
  for (int i = 0; i < 6; ++i) f.step(0, i == 4);
  TensorDict d;
  b.save(d);
  ReplayBuffer c(4, 2, 1, 1);
  c.load(d, "test");
  EXPECT_EQ(c.size(), b.size());
  std::vector<std::int64_t> idx;
  for (std::int64_t k = 0; k < b.transitions(); ++k) idx.push_back(k);
  ReplaySample sb, sc;
  b.sample(idx.data(), static_cast<std::int64_t>(idx.size()), 3, 0.9, 0.1, sb);
  c.sample(idx.data(), static_cast<std::int64_t>(idx.size()), 3, 0.9, 0.1, sc);
  EXPECT_TRUE(torch::equal(sb.obs, sc.obs));
  EXPECT_TRUE(torch::equal(sb.ret, sc.ret));
  EXPECT_TRUE(torch::equal(sb.discount, sc.discount));
  EXPECT_TRUE(torch::equal(sb.next_obs, sc.next_obs));
  ReplayBuffer small(2, 2, 1, 1);
  EXPECT_THROW(small.load(d, "test"), CheckpointError);
}

TEST(ReplayBuffer, BytesCountEveryArray) {
  // (2 obs + act + reward) float32 + 2 flags per transition.
  EXPECT_EQ(replay_bytes(10, 3, 4, 2), 10 * 3 * (4 * (8 + 2 + 1) + 2));
  EXPECT_GT(available_memory_bytes(), 0);
}
