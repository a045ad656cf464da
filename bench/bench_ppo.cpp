// Throughput of the learner's parts at the default size (4096 envs x 64 steps, 64x64 tanh nets):
//   BM_Inference/W     policy mean + value of 4096 observations (one rollout step's forward
//                      passes), data-parallel over W workers as in the rollout
//   BM_GAE             GAE with truncation bootstrap over the 64 x 4096 batch
//   BM_Epoch/W         one PPO epoch (the default 16 minibatches of 16384), W update workers
//   BM_Update/W        one whole PPO update (the default 4 epochs x 16 minibatches), W update workers
//   BM_Rollout/W       Trainer rollout + GAE with a zero-cost env (inference overhead), W workers
//   BM_Iteration/W/E   a whole Trainer::iterate() on the real DockingEnv (case 3 DVL defaults),
//                      W update workers, E env OpenMP threads
//   BM_ActorOneObservation  DeterministicPolicy::act on one observation (models/case3_dvl.pt):
//                      LibTorch's cost of a control tick, beside bench_policy's exported actor
// items_per_second = env steps per second (BM_Inference: observations per second; BM_Epoch:
// samples per second of one pass). Run: bench_ppo --benchmark_min_time=1
#include <benchmark/benchmark.h>

#include <ATen/CPUGeneratorImpl.h>

#include <cmath>
#include <filesystem>
#include <memory>

#include "otter/docking_env.hpp"
#include "otter_rl/eval_policy.hpp"
#include "otter_rl/threads.hpp"
#include "otter_rl/trainer.hpp"

using namespace otter;
using namespace otter::rl;

namespace {

constexpr int kEnvs = 4096, kObs = 10, kAct = 2;

// Costs nothing to step: fixed pseudo-random observations, reward 0, a few truncations.
class NullEnv final : public VecEnv {
 public:
  NullEnv() : obs_(kEnvs * kObs), fin_obs_(kEnvs * kObs), rew_(kEnvs, 0.f), te_(kEnvs, 0), tr_(kEnvs, 0) {
    for (std::size_t i = 0; i < obs_.size(); ++i) obs_[i] = std::sin(0.37f * static_cast<float>(i));
  }
  int num_envs() const override { return kEnvs; }
  int obs_dim() const override { return kObs; }
  int act_dim() const override { return kAct; }
  void reset(std::uint64_t) override { t_ = 0; }
  void step(const float*, std::size_t) override {
    ++t_;
    fin_.clear();
    for (int i = 0; i < kEnvs; ++i) {
      tr_[i] = (i * 7 + t_) % 3000 == 0;
      if (tr_[i]) fin_.push_back({i, 0, 0.0, 3000, false, 0});
    }
  }
  const float* obs() const override { return obs_.data(); }
  const float* final_obs() const override { return fin_obs_.data(); }
  const float* reward() const override { return rew_.data(); }
  const std::uint8_t* terminated() const override { return te_.data(); }
  const std::uint8_t* truncated() const override { return tr_.data(); }
  const std::vector<EpisodeStats>& finished() const override { return fin_; }

 private:
  int t_ = 0;
  std::vector<float> obs_, fin_obs_, rew_;
  std::vector<std::uint8_t> te_, tr_;
  std::vector<EpisodeStats> fin_;
};

RunConfig bench_config() {
  RunConfig cfg;
  cfg.train.total_steps = 1'000'000'000;
  return cfg;
}

void BM_Rollout(benchmark::State& st) {
  configure_threads(static_cast<int>(st.range(0)));
  NullEnv env;
  RunConfig cfg = bench_config();
  cfg.ppo.epochs = 1, cfg.ppo.minibatches = 1;  // a token update; only rollout_s is reported
  cfg.train.threads = static_cast<int>(st.range(0));
  Trainer tr(cfg, env);
  double roll_s = 0;
  for (auto _ : st) {
    const auto m = tr.iterate();
    roll_s += m.rollout_s;
    st.SetIterationTime(m.rollout_s);
  }
  st.counters["rollout_s"] = roll_s / static_cast<double>(st.iterations());
  st.SetItemsProcessed(st.iterations() * kEnvs * cfg.ppo.steps_per_env);
}

// The default network of PPOConfig (64x64 tanh).
NetSpec default_spec() { return net_spec(PPOConfig{}, kObs, kAct); }

// A filled rollout buffer of the default size.
RolloutBuffer random_buffer(int T) {
  RolloutBuffer b(T, kEnvs, kObs, kAct);
  b.obs.normal_();
  b.actions.normal_();
  b.logprobs.fill_(-1.5);
  b.values.normal_();
  b.rewards.normal_();
  b.final_values.normal_();
  b.terminated.copy_(torch::rand({T, kEnvs}) < 0.002);
  b.truncated.copy_(torch::rand({T, kEnvs}) < 0.001);
  b.advantages.normal_();
  b.returns.normal_();
  return b;
}

void BM_Inference(benchmark::State& st) {
  const int W = static_cast<int>(st.range(0));
  configure_threads(W);
  const PPOConfig p;
  ActorCritic model(default_spec(), 1);
  PPOUpdater upd(model, p, W);
  torch::NoGradGuard ng;
  const torch::Tensor obs = torch::randn({kEnvs, kObs}), mean = torch::empty({kEnvs, kAct}),
                      value = torch::empty({kEnvs});
  for (auto _ : st) {
    upd.for_each_worker([&](int w, ActorCritic& net) {
      torch::NoGradGuard ng_w;
      const std::int64_t r0 = std::int64_t{kEnvs} * w / W, len = std::int64_t{kEnvs} * (w + 1) / W - r0;
      mean.narrow(0, r0, len).copy_(net->action_mean(obs.narrow(0, r0, len)));
      value.narrow(0, r0, len).copy_(net->value(obs.narrow(0, r0, len)));
    });
    benchmark::DoNotOptimize(mean.data_ptr<float>());
  }
  st.SetItemsProcessed(st.iterations() * kEnvs);
}

void BM_GAE(benchmark::State& st) {
  configure_threads(1);
  const PPOConfig p;
  RolloutBuffer b = random_buffer(p.steps_per_env);
  for (auto _ : st) {
    compute_gae(b, p.gamma, p.gae_lambda, true);
    benchmark::DoNotOptimize(b.advantages.data_ptr<float>());
  }
  st.SetItemsProcessed(st.iterations() * kEnvs * p.steps_per_env);
}

// range(0) = update workers; `epochs` passes of the default minibatches.
void run_update(benchmark::State& st, int epochs) {
  configure_threads(static_cast<int>(st.range(0)));
  RunConfig cfg = bench_config();
  cfg.ppo.epochs = epochs;
  const int T = cfg.ppo.steps_per_env;
  ActorCritic model(default_spec(), 1);
  PPOUpdater upd(model, cfg.ppo, static_cast<int>(st.range(0)));
  RolloutBuffer b = random_buffer(T);
  auto gen = at::make_generator<at::CPUGeneratorImpl>(1);
  upd.update(b, 3e-4, gen);  // warm-up: first touch of the optimiser state and activations
  for (auto _ : st) {
    auto s = upd.update(b, 3e-4, gen);
    benchmark::DoNotOptimize(s);
  }
  st.SetItemsProcessed(st.iterations() * kEnvs * T);
}
void BM_Epoch(benchmark::State& st) { run_update(st, 1); }
void BM_Update(benchmark::State& st) { run_update(st, PPOConfig{}.epochs); }

// range(0) = update workers (train.threads), range(1) = env OpenMP threads.
void BM_Iteration(benchmark::State& st) {
  configure_threads(static_cast<int>(st.range(0)));
  RunConfig cfg = bench_config();
  cfg.train.threads = static_cast<int>(st.range(0));
  DockingEnv env(cfg.task, kEnvs, 1, static_cast<int>(st.range(1)));
  Trainer tr(cfg, env);
  tr.iterate();  // warm-up, as otter_bench --summary
  double env_s = 0, inf_s = 0, gae_s = 0, roll_s = 0, upd_s = 0;
  for (auto _ : st) {
    auto m = tr.iterate();
    env_s += m.env_s, inf_s += m.inference_s, gae_s += m.gae_s, roll_s += m.rollout_s, upd_s += m.update_s;
  }
  const double n = static_cast<double>(st.iterations());
  st.counters["env_s"] = env_s / n;
  st.counters["inference_s"] = inf_s / n;
  st.counters["gae_s"] = gae_s / n;
  st.counters["rollout_s"] = roll_s / n;
  st.counters["update_s"] = upd_s / n;
  st.SetItemsProcessed(st.iterations() * kEnvs * cfg.ppo.steps_per_env);
}

}  // namespace

void BM_ActorOneObservation(benchmark::State& st) {
  const std::string path = std::string(OTTER_SOURCE_DIR) + "/models/case3_dvl.pt";
  if (!std::filesystem::exists(path)) {
    st.SkipWithError("no models/case3_dvl.pt");
    return;
  }
  configure_threads(1);
  DeterministicPolicy p = DeterministicPolicy::load(path);
  float obs[kObs] = {0.8f, 0.2f, 0.05f, 0.5f, 0.0f, 0.0f, 0.82f, -1.0f, 0.6f, 0.1f}, a[kAct];
  for (auto _ : st) {
    p.act(obs, 1, a);
    benchmark::DoNotOptimize(a);
    obs[7] = obs[7] < 1.0f ? obs[7] + 1e-3f : -1.0f;
  }
  st.SetItemsProcessed(st.iterations());
}

BENCHMARK(BM_ActorOneObservation);
BENCHMARK(BM_Inference)->Arg(1)->Arg(2)->UseRealTime();
BENCHMARK(BM_GAE)->Unit(benchmark::kMillisecond)->UseRealTime();
BENCHMARK(BM_Epoch)->Arg(1)->Arg(2)->Unit(benchmark::kMillisecond)->UseRealTime();
BENCHMARK(BM_Rollout)->Arg(1)->Arg(2)->Unit(benchmark::kMillisecond)->UseManualTime();
BENCHMARK(BM_Update)->Arg(1)->Arg(2)->Unit(benchmark::kMillisecond)->UseRealTime();
BENCHMARK(BM_Iteration)->Args({1, 1})->Args({2, 1})->Args({2, 2})->Unit(benchmark::kMillisecond)->UseRealTime();
BENCHMARK_MAIN();
