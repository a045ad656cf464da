// Throughput of the learner's parts at the default size (4096 envs x 64 steps, 64x64 tanh nets):
//   BM_Rollout/W       Trainer rollout + GAE with a zero-cost env (inference overhead), W workers
//   BM_Update/W        one PPO update (4 epochs x 4 minibatches of 65536), W update workers
//   BM_Iteration/W/E   a whole Trainer::iterate() on the real DockingEnv (case 3 DVL defaults),
//                      W update workers, E env OpenMP threads
// items_per_second = env steps per second. Run: bench_ppo --benchmark_min_time=1
#include <benchmark/benchmark.h>

#include <ATen/CPUGeneratorImpl.h>

#include <cmath>
#include <memory>

#include "otter/docking_env.hpp"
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
      if (tr_[i]) fin_.push_back({i, 0, 0.0, 3000, Outcome::step_limit});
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

void BM_Update(benchmark::State& st) {
  configure_threads(static_cast<int>(st.range(0)));
  RunConfig cfg = bench_config();
  const int T = cfg.ppo.steps_per_env;
  NetSpec spec;
  spec.obs_dim = kObs;
  spec.act_dim = kAct;
  ActorCritic model(spec, 1);
  PPOUpdater upd(model, cfg.ppo, static_cast<int>(st.range(0)));
  RolloutBuffer b(T, kEnvs, kObs, kAct);
  b.obs.normal_();
  b.actions.normal_();
  b.logprobs.fill_(-1.5);
  b.advantages.normal_();
  b.returns.normal_();
  auto gen = at::make_generator<at::CPUGeneratorImpl>(1);
  for (auto _ : st) {
    auto s = upd.update(b, 3e-4, gen);
    benchmark::DoNotOptimize(s);
  }
  st.SetItemsProcessed(st.iterations() * kEnvs * T);
}

// range(0) = update workers (train.threads), range(1) = env OpenMP threads.
void BM_Iteration(benchmark::State& st) {
  configure_threads(static_cast<int>(st.range(0)));
  RunConfig cfg = bench_config();
  cfg.train.threads = static_cast<int>(st.range(0));
  DockingEnv env(cfg.task, kEnvs, 1, static_cast<int>(st.range(1)));
  Trainer tr(cfg, env);
  double env_s = 0, roll_s = 0, upd_s = 0;
  for (auto _ : st) {
    auto m = tr.iterate();
    env_s += m.env_s, roll_s += m.rollout_s, upd_s += m.update_s;
  }
  const double n = static_cast<double>(st.iterations());
  st.counters["env_s"] = env_s / n;
  st.counters["rollout_s"] = roll_s / n;
  st.counters["update_s"] = upd_s / n;
  st.SetItemsProcessed(st.iterations() * kEnvs * cfg.ppo.steps_per_env);
}

}  // namespace

BENCHMARK(BM_Rollout)->Arg(1)->Arg(2)->Unit(benchmark::kMillisecond)->UseManualTime();
BENCHMARK(BM_Update)->Arg(1)->Arg(2)->Unit(benchmark::kMillisecond)->UseRealTime();
BENCHMARK(BM_Iteration)->Args({1, 1})->Args({2, 1})->Args({2, 2})->Unit(benchmark::kMillisecond)->UseRealTime();
BENCHMARK_MAIN();
