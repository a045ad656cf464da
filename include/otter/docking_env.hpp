// The batched docking environment of docs/docking-task.md (thesis ch. 5–6): N Otters stepped in
// lock-step with the float dynamics, noisy sensors, observation x1/x2, the reward of §7, the
// termination of §8 and same-step autoreset (see vec_env.hpp).
//
// Order of one step (fixed here, for every env): sanitise actions -> map to propeller commands ->
// physics (substeps) -> true-state termination and reward -> episode bookkeeping -> autoreset of
// ended envs -> measurements (sensor noise) -> observations.
//
// Randomness is counter-based, keyed by (seed, env, episode, purpose, step), so env k's trajectory
// is the same for any thread count and any batch size.
//
// Precision: the state is float (dynamics kernel in float); reward terms, measurements and
// observations are computed in float by branch-free vectorised lane code (docking_task.hpp lane
// forms, simd_math.hpp), r_n and the step observation from tables made in double. Success and
// out-of-bounds decisions are exactly those of the double reference functions (task::docked,
// task::out_of_bounds on the float state): float thresholds that decide identically where the
// quantity is a raw state component, and a fall-back to the double functions for the rare vessels
// whose e_d, x~ or e_psi lies within float rounding of its threshold. Sensor noise: Box–Muller in
// float on counter-based 64-bit draws (rng::Stream::normal2f), two normals per draw.
#pragma once

#include <array>
#include <cstdint>
#include <memory>
#include <vector>

#include "otter/batch_state.hpp"
#include "otter/config.hpp"
#include "otter/docking_task.hpp"
#include "otter/dynamics.hpp"
#include "otter/env_snapshot.hpp"
#include "otter/model.hpp"
#include "otter/vec_env.hpp"

namespace otter {

namespace detail {
struct ObsArgs;  // one block's observation inputs (docking_env.cpp)
struct NavArgs;  // one block's navigation filter state (docking_env.cpp)
}

// Reward terms of §7 and the speed limit, one array each (num_envs), written every step, each as
// it enters the sum: reward = r_ed + r_ed_dot + r_epsi + r_u - r_n - r_adot - r_over + terminal.
// reward_term_name() gives the symbol (e.g. "r_ed"), used in every output.
enum RewardTerm : int {
  kRewDistance = 0,  // r_ed: closeness to the dock while approaching
  kRewApproachRate,  // r_ed_dot: <= 0, costs receding
  kRewHeading,       // r_epsi: heading error within e_d_near while approaching
  kRewSurge,         // r_u: surge speed near u_d
  kRewTime,          // r_n: time cost (subtracted)
  kRewThrustRate,    // r_adot: action-rate cost (subtracted)
  kRewOverspeed,     // r_over: speed above u_over (subtracted)
  kRewTerminal,      // g on docking, f on a failure, else 0
  kNumRewardTerms
};
const char* reward_term_name(int term);

// The collisions of one episode with the dock's body (dock.collision = "report" or "fail";
// docs/docking-task.md §8): how many began (steps in collision after a step that was not), and the
// step, speed over ground and true position of the first.
struct CollisionRecord {
  std::int32_t count = 0;
  std::int32_t step = -1;          // control step of the first collision (-1: none)
  float speed = 0, x = 0, y = 0;   // [m/s], [m], [m] at the first
};

// Sensor faults ([faults], docs/docking-task.md §4a): which are active in an observation, as bits
// of DockingEnv::fault_flags(), and the per-episode counts of FaultRecord.
enum FaultKind : int {
  kFaultPosDropout = 0,  // position held (GNSS outage)
  kFaultPosOutlier,      // position off by faults.pos_outlier_size (this measurement only)
  kFaultPsiFrozen,       // heading held (stuck compass)
  kFaultDvlDropout,      // u, v and the measured current held or zeroed (DVL bottom lock lost)
  kNumFaultKinds
};
const char* fault_kind_name(int kind);  // "pos_dropout", "pos_outlier", "psi_frozen", "dvl_dropout"

// The sensor faults of one episode: per kind, how many began (outages and freezes: onsets;
// outliers: wild measurements) and in how many of its observations the kind was active
// (observation 0 included, which never has a fault).
struct FaultRecord {
  std::int32_t events[kNumFaultKinds] = {};
  std::int32_t steps[kNumFaultKinds] = {};
};

class DockingEnv final : public VecEnv, public EnvSnapshot {
 public:
  // threads: OpenMP threads for step() (0 = all cores); a batch uses at most one thread per 128
  // envs (8 blocks), so small batches skip the parallel region. Results never depend on it.
  DockingEnv(const TaskConfig& cfg, int num_envs, std::uint64_t seed = 0, int threads = 0);
  ~DockingEnv() override;

  int num_envs() const override { return n_; }
  int obs_dim() const override { return obs_dim_; }
  int act_dim() const override { return 2; }

  void reset(std::uint64_t seed) override;
  void step(const float* actions, std::size_t count) override;

  const float* obs() const override { return obs_.data(); }
  const float* final_obs() const override { return final_obs_.data(); }
  const float* reward() const override { return reward_.data(); }
  const std::uint8_t* terminated() const override { return terminated_.data(); }
  const std::uint8_t* truncated() const override { return truncated_.data(); }
  const std::vector<EpisodeStats>& finished() const override { return finished_; }

  // The observation of the true state (VecEnv::true_obs, for an asymmetric critic): obs()'s layout,
  // computed from the true state and current with no sensor noise, no faults and no navigation
  // filter, validity flags 1, shaft speeds as in obs(). Off (nullptr) until enabled; then reset(),
  // step() and load_state() write it, at the cost of a second, noise-free observation pass.
  void enable_true_obs(bool on) override;
  const float* true_obs() const override { return true_obs_on_ ? true_obs_.data() : nullptr; }
  const float* final_true_obs() const override { return true_obs_on_ ? final_true_obs_.data() : nullptr; }

  // Each reward term of the last step (num_envs floats), see RewardTerm.
  const float* reward_term(int term) const { return terms_[term].data(); }
  // Outcome of the episode that ended in the last step (running if it did not end), num_envs.
  const std::uint8_t* outcome() const { return outcome_.data(); }

  // The reflection about the dock's axis (VecEnv::mirror) when the config is symmetric about it
  // (docking_env.cpp lists the conditions); else nullopt, and *why_not names the first key that
  // breaks the symmetry.
  std::optional<Mirror> mirror(std::string* why_not = nullptr) const override;

  // Evaluation: instead of drawing initial states, start env i's next episodes from `init`
  // (applies at reset() and at every autoreset of env i until cleared). Throws std::out_of_range for
  // a bad env and std::invalid_argument for a non-finite value, a negative current speed or
  // |psi0| > 1e5 rad (where the float angle wrapping stops being accurate).
  void set_fixed_init(int env, const EpisodeInit& init);
  void clear_fixed_init(int env);
  // The initial conditions of env i's current episode.
  const EpisodeInit& episode_init(int env) const { return init_[env]; }

  // True state (for evaluation, plots and tests). Read-only.
  const BatchState<float>& state() const { return state_; }
  VesselState true_state(int env) const { return state_.vessel(env); }
  // The true state and the propeller commands n_cmd (left, right) [rad/s] at the end of the
  // episode that ended in the last step, where outcome() is not running; like final_obs(), the
  // state and commands of the new episode are already in state().
  const VesselState& final_state(int env) const { return final_state_[env]; }
  const std::array<float, 2>& final_command(int env) const { return final_command_[env]; }
  // Collisions with the dock's body (dock.collision != "off", else always empty): of env i's
  // running episode, and of the episode that ended in the last step (like final_state()).
  const CollisionRecord& collisions(int env) const { return coll_[env]; }
  const CollisionRecord& final_collisions(int env) const { return final_coll_[env]; }
  // The current acting on env i now (true values; with current.model = "gauss-markov" they vary
  // every step): speed [m/s] and the direction it flows towards [rad].
  float current_speed(int env) const { return Vc_[env]; }
  float current_dir(int env) const { return beta_[env]; }
  // Sensor faults ([faults].enabled, else always 0 / empty): the faults active in env i's current
  // observation (bit k: FaultKind k), and the running episode's counts; final_*: of the episode
  // that ended in the last step, in its final observation (like final_obs()).
  std::uint32_t fault_flags(int env) const { return faults_ ? static_cast<std::uint32_t>(f_flags_[env]) : 0u; }
  std::uint32_t final_fault_flags(int env) const { return faults_ ? final_f_flags_[env] : 0u; }
  const FaultRecord& fault_record(int env) const { return faults_ ? f_rec_[env] : kNoFaults; }
  const FaultRecord& final_fault_record(int env) const { return faults_ ? final_f_rec_[env] : kNoFaults; }
  // The position bias of env i's current observation [m] (faults on; tests and plots).
  float fault_bias_x(int env) const { return faults_ ? f_bias_[0][env] : 0.f; }
  float fault_bias_y(int env) const { return faults_ ? f_bias_[1][env] : 0.f; }
  // Overwrite env i's true state mid-episode (tests and tools; e.g. to inject a fault). The next
  // step() continues from it; the current observation row is not rewritten.
  void set_true_state(int env, const VesselState& s);
  int episode_step(int env) const { return steps_[env]; }
  std::int64_t episode_index(int env) const { return episode_[env]; }
  const InputCounters& counters() const { return counters_; }
  const TaskConfig& config() const { return cfg_; }
  // The nominal model (every env's, unless [randomize] is on).
  const OtterModel& model() const { return model_; }
  // randomize.enabled: the factors env i's running episode drew (nominal factors when off), and
  // the model they make (perturbed_model of the nominal parameters; the thrust factors are per
  // propeller on top of its k_pos, k_neg). Drawn at every episode start from the stream (seed,
  // global env index, episode, rng::kModel): draws 0..5 are U[-1, 1] for the payload mass, x, y,
  // damping, left and right thrust.
  const ModelFactors& model_factors(int env) const { return factors_[env]; }
  OtterModel episode_model(int env) const { return perturbed_model(model_.p, factors_[env]); }
  int threads() const { return threads_; }
  void set_threads(int threads);
  // Data-parallel training: env i draws the streams of env `offset + i` of one big env (its
  // initial states and sensor noise are keyed by that index), so that rank r of a job with N envs
  // per rank steps envs r*N .. (r+1)*N-1 of the single-process run. Applies from the next reset()
  // (and is not part of save_state(): set it before load_state()). Default 0.
  void set_env_index_offset(std::uint64_t offset) { env_offset_ = offset; }
  std::uint64_t env_index_offset() const { return env_offset_; }

  // EnvSnapshot: the complete dynamic state (true states, episode bookkeeping, RNG keys, output
  // buffers), so that training resumes bit-exactly. load_state checks size, config and layout.
  std::string save_state() const override;
  void load_state(const std::string& bytes) override;

  // Map a normalised action in [-1, 1] to a shaft speed [rad/s] (§6): piecewise linear,
  // 0 -> 0, +1 -> n_max, -1 -> n_min.
  double action_to_n(double a) const;

 private:
  struct Scratch;                          // per-thread block scratch (docking_env.cpp)
  void begin_episode(int env);             // draw/apply the initial state of env's next episode
  // Measure (sensor noise, faults) and scale the observation of the kBlock envs of block `b`, as
  // rows obs_dim x kBlock (structure of arrays) in `out`. With faults on, the fault processes of
  // the lanes in `update` advance to this observation (each lane exactly once per observation:
  // a block observed again after autoresets passes only the new episodes' lanes).
  void observe_block(int b, float* out, std::uint32_t update);
  void observe_faults_block(int b, const detail::ObsArgs& a, float* out, std::uint32_t update);
  detail::ObsArgs obs_args(int b) const;  // block b's true state, current, step counts and noise keys
  // enable_true_obs(): block b's true-state observation (rows obs_dim x kBlock) in `out`; the same
  // written into true_obs_ for the lanes in `lanes` (soa: block scratch), and for all blocks;
  // the last two do nothing while off.
  void observe_true_block(int b, float* out) const;
  void observe_true_rows(int b, float* soa, std::uint32_t lanes);
  void observe_true_all();
  void shaft_speed_rows(int b, float* out) const;  // obs.shaft_speeds rows of block b, if on
  detail::NavArgs nav_args(int b, const std::int32_t* upd);
  // One step of blocks [b0, b1): the phases below in order, block by block.
  void step_blocks_range(int b0, int b1, const float* actions, Scratch& s);
  // Phase 1 (§6): non-finite actions -> 0, out of range -> clipped (both counted), the normalised
  // actions kept for r_adot, and the propeller commands n_cmd written into the state.
  void sanitize_actions_block(int b, const float* actions, Scratch& s);
  // Phase 3 (§7, §8): errors, reward terms, returns and the provisional outcome of every lane on the
  // true state; flags the lanes that ended or lie near a success threshold. Nonzero if any did.
  template <bool Fail> std::int32_t task_block(int b, Scratch& s);
  // Phase 3a (dock.collision != "off"): the hull against the dock's body (§8) in lanes, s.coll,
  // and the episodes' collision records.
  void collide_block(int b, Scratch& s);
  // Phase 3b (current.model = "gauss-markov"): the current of the next step (§3), in lanes.
  void current_block(int b);
  // Last phase: outcome, terminated and truncated of the block's envs.
  void publish_block(int b, const Scratch& s);
  void finish_block_scalar(int b, Scratch& s);  // near-boundary outcomes, episode ends, autoreset
  void write_rows(const float* soa, int b, std::uint32_t lanes, float* dst) const;
  // Visits every member that save_state/load_state carry (docking_env_snapshot.cpp).
  template <class Archive> void serialize(Archive& ar);
  std::string snapshot_problem() const;  // "" if the loaded values are valid (load_state)

  TaskConfig cfg_;
  task::TaskConstants tc_;
  task::TaskConstantsF tf_;
  OtterModel model_;
  KernelConstants<float> kc_;
  StepOptions opts_;
  Equilibrium eq_{};
  int n_ = 0, padded_ = 0, obs_dim_ = 0, threads_ = 1;
  std::uint64_t seed_ = 0;
  std::uint64_t env_offset_ = 0;             // set_env_index_offset()
  bool noise_ = true;
  float sigma_[8] = {};                      // x, y, psi, u, v, r, V_c, beta_c (SI, radians)

  BatchState<float> state_;
  // Per-env arrays are padded to whole blocks (padded_ entries) so that every kernel runs whole
  // blocks; padded lanes are stepped like the others and never reported.
  AlignedVector<float> obs_, final_obs_, reward_;
  bool true_obs_on_ = false;                      // enable_true_obs()
  AlignedVector<float> true_obs_, final_true_obs_;  // padded_ x obs_dim_ while on, else empty
  std::array<AlignedVector<float>, kNumRewardTerms> terms_;
  AlignedVector<std::uint8_t> terminated_, truncated_, outcome_;
  std::vector<EpisodeStats> finished_;
  // Per-env episode bookkeeping.
  AlignedVector<std::int32_t> steps_;
  std::vector<std::int64_t> episode_;
  AlignedVector<double> ret_;
  AlignedVector<float> e_d_prev_;
  AlignedVector<float> a_cur_[2], a_prev_[2];   // sanitised normalised actions
  AlignedVector<std::uint64_t> noise_key_;      // sensor-noise stream key of the current episode
  AlignedVector<float> Vc_, beta_;              // the current acting now (observed with noise)
  // Whether the last step was in collision (per env, padded), the running and the last ended
  // episode's records (per env). Always sized, so that collisions() and final_collisions() may be
  // read in any mode; with dock.collision = "off" they stay empty records.
  CollisionMode collision_ = CollisionMode::off;
  AlignedVector<std::uint8_t> in_collision_;
  std::vector<CollisionRecord> coll_, final_coll_;
  // current.model = "gauss-markov": the episode's draw each process reverts to, the process-noise
  // stream key (padded), and the step constants (phi_V, noise_V, phi_beta, noise_beta, limit).
  bool varying_current_ = false;
  AlignedVector<float> Vc0_, beta0_;
  AlignedVector<std::uint64_t> current_key_;
  float gm_[5] = {};
  // randomize.enabled: each env's drawn factors (per env) and the kernel constants they make (per
  // padded lane; padded lanes hold the nominal model). Sized 0 when off.
  bool randomize_ = false;
  std::vector<ModelFactors> factors_;
  ModelLanes<float> lanes_;
  // [faults].enabled: the fault stream key of the episode, the active faults (FaultKind bits) of
  // the current observation, the last valid measurements the outages hold (x, y, psi, u, v, V_c,
  // beta_c), the position bias (x, y), all padded; the position delay line (pos_delay_steps + 1
  // slots of x then y, slot-major: f_ring_[(k * slots + s) * padded + i]); the per-episode records.
  // Sized 0 when off. f_p_: per-step probabilities (dropout on/off, outlier, freeze on/off, DVL
  // on/off), outlier size [m], bias step sigma sqrt(h) [m], beta_c read in a zeroed DVL [rad].
  bool faults_ = false, dvl_zero_ = false;
  int f_delay_ = 0;
  AlignedVector<std::uint64_t> f_key_;
  AlignedVector<std::int32_t> f_flags_;
  std::array<AlignedVector<float>, 7> f_hold_;
  std::array<AlignedVector<float>, 2> f_bias_;
  AlignedVector<float> f_ring_;
  std::vector<FaultRecord> f_rec_, final_f_rec_;
  std::vector<std::uint32_t> final_f_flags_;
  float f_p_[10] = {};
  static const FaultRecord kNoFaults;
  // obs.nav_filter_tau_s > 0: the navigation filter's position estimate (x, y) [m] and its count of
  // fixes rejected in a row by the gate, padded; sized 0 when off. nav_k_: the filter's gain,
  // nav_gate2_: the gate squared [m^2] (0: none), nav_rej_max_: rejections before re-acquisition.
  bool nav_ = false;
  float nav_k_ = 1.f, nav_gate2_ = 0.f;
  std::int32_t nav_rej_max_ = 0;
  std::array<AlignedVector<float>, 2> nav_pos_;
  AlignedVector<std::int32_t> nav_rej_;
  AlignedVector<float> rn_table_, step_obs_table_;  // r_n and 2 n / n_max - 1 for n = 0..n_max
  std::vector<EpisodeInit> init_;
  std::vector<std::uint8_t> has_fixed_init_;
  std::vector<EpisodeInit> fixed_init_;
  std::vector<EpisodeStats> ended_;             // per env, valid where outcome_ != running
  std::vector<VesselState> final_state_;        // per env, valid where outcome_ != running
  std::vector<std::array<float, 2>> final_command_;
  std::vector<std::vector<int>> ended_by_thread_;  // envs that ended in the last step, per thread
  InputCounters counters_;
};

// The docking outcome of a finished episode (EpisodeStats::outcome holds an otter::Outcome).
inline Outcome outcome_of(const EpisodeStats& s) { return static_cast<Outcome>(s.outcome); }

}  // namespace otter
