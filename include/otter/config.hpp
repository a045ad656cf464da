// Configuration of a docking task and of a training run (docs/docking-task.md).
//
// Everything a user may want to change without recompiling lives here: the task (world, initial
// state, currents, sensors, observation scaling, reward, success conditions, step size, propeller
// model) and the learner. Files are TOML (configs/*.toml) and are read strictly: an unknown key, a
// wrong type or an invalid value is an error that names the key and its line. Keys that a file
// leaves out keep the defaults below: the project's case 3 with measured current, the same as
// configs/case3_dvl.toml (the thesis's numbers but for the four choices of docs/training.md).
//
// Angles in files are in degrees (keys end in _deg); the structs keep the same units as the file
// so a resolved config round-trips exactly. Conversions to radians happen where they are used.
#pragma once

#include <cstdint>
#include <stdexcept>
#include <string>
#include <vector>

namespace otter {

enum class PropellerModel { instant, lag };
// [current] model: "constant" (one current per episode, the thesis) or "gauss-markov" (speed and
// direction vary as first-order Gauss-Markov processes about the episode's draw).
enum class CurrentModel { constant, gauss_markov };
// [dock] collision: what the env does with the dock's solid body (docs/docking-task.md §8).
// "off": nothing (no contact test in the step; the thesis). "report": contacts are tested and
// collisions recorded (DockingEnv::contact()), the episode goes on. "fail": a collision also ends
// the episode as a failure (Outcome::collision) with reward.fail_penalty.
enum class CollisionMode { off, report, fail };
// [faults] dvl_dropout: what the DVL's outputs (u, v and the measured current) read during an
// outage: "hold" (the last valid measurement) or "zero" (u = v = V_c = 0, beta_c at the observation's
// centre, so that its observed value is 0).
enum class DvlDropoutMode { hold, zero };

// [sim]: how the physics is stepped.
struct SimConfig {
  double h = 0.05;                 // control period [s] (case 1: 0.02)
  int substeps = 1;                // physics substeps per control period (h / substeps each)
  PropellerModel propeller = PropellerModel::instant;  // "instant" or "lag" (T_n = 0.1 s)
  int max_steps = 3000;            // episode limit n_max [control steps]
};

// [world]: the operating area and the dock (§1).
struct WorldConfig {
  double x_min = -2.0, x_max = 10.0;   // [m] north
  double y_min = -5.0, y_max = 5.0;    // [m] east
  double x_d = 0.0, y_d = 0.0;         // dock position [m]
  double psi_d_deg = 180.0;            // desired heading [deg]
};

// [init]: the uniform initial-state distribution (§2).
struct InitConfig {
  double x0_min = 5.0, x0_max = 9.5;   // [m]
  double y0_min = -4.0, y0_max = 4.0;  // [m]
  // psi0 ~ U[psi_d - span, psi_d] if y0 < 0 else U[psi_d, psi_d + span] [deg] when psi0_by_side
  // (eq. 6.3, the thesis's training draw), else U[psi_d - span, psi_d + span] whatever the side
  // (the range the thesis's case-2 test covers).
  double psi0_span_deg = 30.0;
  double u0_min = 0.8, u0_max = 1.2;   // [m/s]
  bool psi0_by_side = false;
};

// [current]: the ocean current (§3). beta_c is the direction it flows towards. Each episode draws
// V_c and beta_c uniformly; with model = "constant" they hold for the episode (the thesis), with
// "gauss-markov" each varies about its draw as d(x - x0)/dt = -(x - x0) / tau + w (Fossen's
// first-order Gauss-Markov process, mu = 1 / tau), w white noise scaled so that the stationary
// standard deviation is sigma, stepped exactly (statistics independent of h); the speed is held
// in [0, speed_limit].
struct CurrentConfig {
  bool enabled = true;
  double speed_min = 0.0, speed_max = 0.5;        // [m/s]
  double dir_min_deg = 120.0, dir_max_deg = 240.0;  // [deg]
  CurrentModel model = CurrentModel::constant;
  double speed_sigma = 0.1;     // stationary std of V_c about its draw [m/s] (gauss-markov)
  double speed_tau_s = 20.0;    // correlation time of V_c, 1 / mu [s]
  double speed_limit = 1.0;     // V_c saturates at [0, speed_limit] [m/s]
  double dir_sigma_deg = 15.0;  // stationary std of beta_c about its draw [deg]
  double dir_tau_s = 20.0;      // correlation time of beta_c [s]
};

// [sensors]: white Gaussian measurement noise, no bias (§4). enabled = false gives exact
// measurements (case 1).
struct SensorConfig {
  bool enabled = true;
  double sigma_pos = 0.02;              // x, y [m]
  double sigma_psi_deg = 0.1;           // heading [deg]
  double sigma_u = 0.001;               // surge speed [m/s] (DVL)
  double sigma_v = 0.001;               // sway speed [m/s] (DVL)
  double sigma_r_deg_s = 0.1;           // yaw rate [deg/s]
  double sigma_current_speed = 0.001;   // measured current speed [m/s] (DVL)
  double sigma_current_dir_deg = 0.0;   // measured current direction [deg]
};

// [faults]: sensor faults on top of the white noise of [sensors] (docs/docking-task.md §4a). Off by
// default (the thesis). Each kind is a small per-env, per-episode process drawn from the env's
// counter-based stream (seed, env, episode, rng::kFaults), so faults are as reproducible as the
// noise; only the measurements change, never the true state the reward and the outcome use.
// Rates are per second, probabilities per measurement (one measurement per control step h); a
// rate or a probability of 0 turns its kind off. Outages are two-state Markov chains: onset with
// probability 1 - exp(-rate h) per valid step, recovery with 1 - exp(-h / mean_s) per faulty step
// (geometric durations of mean about mean_s; the long-run faulty fraction is about
// rate mean_s / (1 + rate mean_s), independent of h). No fault begins at an episode's step 0.
constexpr int kMaxFaultDelaySteps = 100;  // faults.pos_delay_steps <= this
struct FaultConfig {
  bool enabled = false;
  // GNSS dropout: the position (x, y) holds the last valid measurement during an outage.
  double pos_dropout_rate = 0.02;    // outage onsets per second of valid fix [1/s]
  double pos_dropout_mean_s = 3.0;   // mean outage [s]
  // GNSS outliers: a valid position measurement is, with this probability, off by exactly
  // pos_outlier_size metres in a uniformly random direction (one step; not held by a dropout).
  double pos_outlier_prob = 0.002;   // per measurement [0, 1]
  double pos_outlier_size = 5.0;     // [m]
  // GNSS bias: a random walk per axis, b(t + h) = b(t) + sigma sqrt(h) z, b = 0 at step 0, so that
  // its standard deviation is sigma sqrt(t) whatever h.
  double pos_bias_sigma = 0.02;      // [m / sqrt(s)]
  // Latency: the position measured pos_delay_steps control steps earlier (the first one until the
  // episode has that many), noise, bias and outliers added on delivery.
  int pos_delay_steps = 2;           // [control steps], 0 ... 100
  // Frozen heading (a stuck compass, undetected): psi holds its last value during a freeze.
  double psi_freeze_rate = 0.01;     // [1/s]
  double psi_freeze_mean_s = 5.0;    // [s]
  // DVL loss of bottom lock: u, v and the measured current are held or zeroed (dvl_dropout).
  double dvl_dropout_rate = 0.01;    // [1/s]
  double dvl_dropout_mean_s = 10.0;  // [s]
  DvlDropoutMode dvl_dropout = DvlDropoutMode::hold;
};

// [obs]: observation layout and fixed scaling into about [-1, 1] (§5).
// x1 = [x~/pos_scale, y~/pos_scale, e_psi/pi, u/u_scale, v/v_scale, r/r_scale, e_d/e_d_scale,
//       2 n / n_max - 1]; x2 = x1 + [V_c/current_speed_scale,
//       (beta_c - current_dir_center_deg)/current_dir_scale_deg].
// Then, in this order, each only when its key is true (obs_dim = 8 or 10, + 2 for each):
// valid_flags = true appends two flags: [position valid, DVL valid], each 1 while the sensor
// delivers and 0 during a [faults] dropout (always 1 without faults). Receivers report these (no
// fix, no bottom lock); stuck headings, outliers, bias and latency are not flagged, as real sensors
// do not flag them.
// shaft_speeds = true appends [n_act_left / n_max, n_act_right / n_max] (the actual shaft speeds
// [rad/s] of the propeller state, exact, over the forward limit n_max = 103.93 rad/s, so in about
// [-0.98, 1]). With sim.propeller = "instant" the propeller state is the last applied command.
// dead_reckoning = true: during a [faults] GNSS dropout the observed position is not the held fix
// but the navigation's dead-reckoned estimate, the last one propagated each step with the measured
// velocity over ground rotated by the measured heading, x += h (u cos psi - v sin psi),
// y += h (u sin psi + v cos psi) (what an Otter's INS/DVL navigation does without a fix). It starts
// from the last valid fix (noise and bias included, outliers not) and uses the DVL's held or zeroed
// u, v during a DVL dropout and the frozen psi while the compass is stuck. Changes nothing without
// a GNSS dropout.
// gnss_velocity = true: during a [faults] DVL dropout u and v are not held (or zeroed) but the GNSS
// receiver's velocity over ground (from the carrier's Doppler shift, about 0.05 m/s for a u-blox
// M8 class receiver), as an INS takes it when the DVL loses bottom lock: the true u, v plus white
// noise of gnss_velocity_sigma per component. While the fix is lost too, the last velocity is held
// or zeroed as dvl_dropout says. The measured current still follows dvl_dropout.
// nav_filter_tau_s > 0: the observed position is a navigation filter's estimate, not the raw fix:
// each step the last estimate is propagated with the measured velocity and heading (as
// dead_reckoning does) and pulled towards the fix by k = 1 - exp(-h / nav_filter_tau_s), a
// complementary (constant-gain) GNSS/INS filter; its white-noise standard deviation is
// sqrt(k / (2 - k)) of the fix's. It starts from the episode's first fix; through a [faults] GNSS
// dropout it dead-reckons (whatever dead_reckoning says). 0 (default): the raw fix.
// nav_gate_m > 0 (with the filter): a fix farther than this from the prediction is rejected
// (innovation gating, against [faults] outliers), unless fixes have been rejected for a second in a
// row: then the fix is taken as it is (re-acquisition). 0: no gate.
// nav_latency_comp = true (with the filter): the navigation knows its receiver's latency (a data
// sheet gives it), faults.pos_delay_steps = L with [faults] on (none without), and moves each fix
// forward by h min(n, L) R(psi) [u, v], L steps of the measured velocity, before it uses it.
struct ObsConfig {
  bool measured_current = true;    // x2 (true) or x1 (false)
  bool valid_flags = false;        // append [position valid, DVL valid]
  double pos_scale = 10.0;         // [m]
  double u_scale = 2.0;            // [m/s]
  double v_scale = 1.0;            // [m/s]
  double r_scale = 1.0;            // [rad/s]
  double e_d_scale = 10.0;         // [m]
  double current_speed_scale = 0.5;      // [m/s]
  double current_dir_center_deg = 180.0;  // [deg]
  double current_dir_scale_deg = 60.0;    // [deg]
  bool shaft_speeds = false;       // append n_act / n_max of both propellers (2 entries)
  bool dead_reckoning = false;     // GNSS dropout: propagate the last fix with the measured u, v, psi
  bool gnss_velocity = false;      // DVL dropout: u, v from the GNSS receiver's velocity, not held
  double gnss_velocity_sigma = 0.05;  // that velocity's white noise per component [m/s]
  double nav_filter_tau_s = 0.0;   // position estimate's time constant [s]; 0: the raw fix
  double nav_gate_m = 0.0;         // innovation gate [m]; 0: none
  bool nav_latency_comp = false;   // the filter moves each fix forward over the receiver's latency
};

// [reward]: every term of §7 (table 6.2, 6.10).
struct RewardConfig {
  double C_ed = 2.0, C_edd = 1.0, K = 20.0, C_epsi = 1.5, C_u = 2.0, C_n = 3.0, C_adot = 0.02;
  double s_ed = 2.5, s_epsi = 0.17, s_u = 0.05, alpha = 0.0, beta = 1.5;
  double u_d_far = 1.0;       // desired surge when e_d >= e_d_near [m/s]
  double u_d_near = 0.2;      // desired surge when e_d < e_d_near [m/s]
  double e_d_near = 3.0;      // [m] switch for u_d and the r_epsi condition
  // r_over = C_over max(0, |u| - u_over), subtracted: a speed limit the thesis does not have. Its
  // discounted docking bonus pays for arriving early, and r_u's narrow Gaussian is flat far from
  // u_d, so without a limit the policies race to the dock at full thrust (docs/training.md).
  // C_over is per m/s above u_over (and per time_base_s, like the other amplitudes); 0 = off.
  double C_over = 10.0;       // [1 / (m/s)]
  double u_over = 1.2;        // [m/s], the top of the start speeds u0
  // true: r_u's reward for the desired speed, (C_u + alpha) exp(...), is paid only while approaching
  // (e_d falls, as r_ed and r_epsi), its offset -alpha always. false: every step (the thesis).
  // Paid every step, cruising at u_d away from the dock is a stream of C_u per step that competes
  // with a docking bonus discounted over a long approach; configs/case2.toml sets true, where that
  // was measured (docs/training.md).
  bool u_only_approaching = false;
  double dock_bonus = 850.0;  // g, paid on docking (thesis: 300; above the best shaping stream)
  double fail_penalty = -200.0;  // f, paid on out of bounds or step limit
  // 0: every shaping term is paid per control step, whatever h (the thesis). > 0: the shaping terms
  // are given per time_base_s seconds of simulated time and each is scaled by h / time_base_s,
  // so that one second of behaviour earns the same at every control rate (terminal g, f unscaled).
  double time_base_s = 0.05;  // [s]
  // r_epsi's target heading (beyond the thesis, docs/docking-task.md §7). false: e_psi = 0, the
  // dock's heading (the thesis). true: the heading error closest to 0 at which the current's
  // component across the hull, V_c sin(beta_c - psi), is at most epsi_cross_max, limited to
  // abs(e_psi) <= epsi_target_max_deg (task::heading_target()): in a cross current a slow
  // berthing is possible only pointing down-current (docs/training.md, the berthing window).
  bool epsi_to_current = false;
  double epsi_cross_max = 0.1;        // [m/s]
  double epsi_target_max_deg = 40.0;  // [deg], <= dock.e_psi_max_deg
};

// [dock]: the success conditions of §8, all at once, and the dock's solid body: a rectangle
// behind the dock face x = x_d (x_d - body_depth <= x <= x_d, abs(y - y_d) <= body_half_width)
// that the hull's footprint (L x B about the vessel's position and heading) is tested against.
struct DockConfig {
  double e_d_max = 1.0;          // [m]
  double x_min = 0.0;            // x >= x_min [m]
  double u_min = 0.0, u_max = 0.2;  // [m/s]
  double e_psi_max_deg = 45.0;   // [deg]
  CollisionMode collision = CollisionMode::off;
  // true (with collision = "fail" only): a berthing contact, the hull touching the body within the
  // conditions a contact can meet (task::berthing()), ends the episode as docked at once, as a
  // solid dock stops the vessel there; false: the episode goes on until the conditions of §8 hold.
  bool berth_docks = false;
  double body_half_width = 1.6;  // [m]
  double body_depth = 2.0;       // [m]
};

// [randomize]: model uncertainty (docs/docking-task.md §12). With enabled = true each episode of each
// env draws its own Otter from the nominal one (otter-model.md §2), every factor uniform and
// independent: payload mass m_p (1 + payload_mass_frac U[-1, 1]), payload position r_p + [payload_x_m,
// payload_y_m, 0] U[-1, 1] per axis, the damping D (all six linear terms and the nonlinear yaw term,
// as make_model derives them for the drawn payload) times (1 + damping_frac U[-1, 1]), and each
// propeller's thrust coefficients k_pos, k_neg times its own (1 + thrust_frac U[-1, 1]) (a thrust
// asymmetry). Every derived constant (mass, CG, inertia, M^-1, added mass, draft, restoring,
// cross-flow) follows from the drawn payload. The defaults are the strengths of otter_eval's
// randomized-model suite.
struct RandomizeConfig {
  bool enabled = false;
  double payload_mass_frac = 0.2;  // relative half-range of m_p, in [0, 1]
  double payload_x_m = 0.1;        // half-range of the payload's x offset [m], in [0, 0.5]
  double payload_y_m = 0.05;       // half-range of the payload's y offset [m], in [0, 0.5]
  double damping_frac = 0.2;       // relative half-range of D, in [0, 1)
  double thrust_frac = 0.1;        // relative half-range of each propeller's k_pos, k_neg, in [0, 1)
};

// The whole task.
struct TaskConfig {
  std::string name = "case3_dvl";
  SimConfig sim;
  WorldConfig world;
  InitConfig init;
  CurrentConfig current;
  SensorConfig sensors;
  FaultConfig faults;
  ObsConfig obs;
  RewardConfig reward;
  DockConfig dock;
  RandomizeConfig randomize;
};

// [ppo]: the learner (train/). Defaults are the project's, chosen by measurement.
struct PPOConfig {
  std::vector<int> actor_hidden{64, 64};   // hidden layer widths of the policy MLP (mean of the Gaussian)
  std::vector<int> critic_hidden{64, 64};  // hidden layer widths of the value MLP (a separate network)
  std::string activation = "tanh";     // "tanh" or "relu"
  // How the networks are computed: "fused", the hand-written kernels of train/include/otter_rl/
  // fused_mlp.hpp (hidden widths multiples of 16; other shapes use LibTorch's modules), or "torch",
  // LibTorch's Linear and activation modules (every policy trained before 2026-12-25). The same
  // parameters either way; results differ in float rounding, so a seed's run differs bitwise.
  std::string kernel = "fused";
  double log_std_init = -0.5;          // initial log of the action noise std (per time_base_s, below)
  double lr = 3e-4;                    // Adam learning rate at the start of the run
  bool anneal_lr = true;               // anneal lr linearly to 0 over the budget (train.total_steps / minutes)
  double adam_eps = 1e-5;              // Adam epsilon (CleanRL's 1e-5, not PyTorch's 1e-8)
  // Discount per 0.05 s (time_base_s, below): the thesis's 0.99. With 0.995 the case-2 agent farmed
  // the shaping near the dock (docs/training.md).
  double gamma = 0.99;
  double gae_lambda = 0.95;             // GAE lambda, on the same time base as gamma
  // The learner's time base. 0: gamma, gae_lambda and log_std_init apply per control step, whatever
  // h (the thesis). > 0: they are given for control steps of time_base_s seconds and converted to
  // the task's h: gamma^(h / time_base_s) per step (likewise lambda), so the horizon in seconds is
  // the same at every control rate, and the noise std times sqrt(time_base_s / h), so white action
  // noise moves the vessel as much per second (its integral over a second has the same variance).
  double time_base_s = 0.05;            // [s] (the cases' 20 Hz; 0 = per step)
  int steps_per_env = 64;               // rollout length per iteration
  int epochs = 4;                       // passes over each rollout in the update
  // 16 minibatches of 16384 samples: in wall time, 4 x 16 reached 90 % held-out success about twice
  // as fast as 4 x 4 at the same ~320 k steps/s (tools/learning_curves.sh, docs/performance.md).
  int minibatches = 16;                 // minibatches per epoch (the rollout split evenly, shuffled)
  double clip_coef = 0.2;               // PPO ratio clip epsilon
  bool clip_vloss = false;              // clip the value loss around the old values too
  double vf_coef = 0.5;                 // weight of the value loss in the joint loss
  double ent_coef = 0.0;                // weight of the entropy bonus
  double max_grad_norm = 0.5;           // global gradient-norm clip of each minibatch step
  double target_kl = 0.0;               // end the update early once approx. KL exceeds it (0 = never)
  bool norm_obs = true;                 // normalise observations by running mean and variance
  double obs_clip = 10.0;               // clip normalised observations to +-obs_clip
  bool norm_reward = true;              // scale by running std of the discounted return
  double reward_clip = 10.0;            // clip scaled rewards to +-reward_clip
  bool bootstrap_truncated = true;      // truncated episodes bootstrap from V(final obs)
  // Mirror-equivariant networks (the env's VecEnv::mirror, for the docking task the reflection about
  // the dock's axis): mean(obs) = (f(obs) + S f(S obs)) / 2, V(obs) = (g(obs) + g(S obs)) / 2, the
  // two propellers' log-std tied, the observation statistics symmetrised. A policy then does on one
  // side whatever it learnt on the other (docs/training.md). Costs a second pass of both MLPs.
  bool mirror = false;
  // Temporal smoothness of the policy (CAPS, Mysore et al. 2021, "Regularizing action policies for
  // smooth control"): smooth_coef * mean ||mean(s_t+1) - mean(s_t)||_2 over the rollout's
  // consecutive steps of one episode is added to the loss. r_adot pays for the change of the
  // sampled actions, most of which is exploration noise the mean does not control; this term acts
  // on the deterministic policy's own command rate. Costs one more actor pass. 0 = off.
  double smooth_coef = 0.0;
  // Spatial smoothness (CAPS): smooth_spatial_coef * mean ||mean(s + sigma z) - mean(s)||_2, z
  // standard normal per entry of the normalised observation, sigma = smooth_spatial_sigma: the
  // policy's sensitivity to small perturbations (sensor noise), not to the changes of the state
  // from step to step. One more actor pass. 0 = off.
  double smooth_spatial_coef = 0.0;
  double smooth_spatial_sigma = 0.05;  // [normalised observation units]
  // Asymmetric actor-critic (Pinto et al. 2018): the value network sees the observation of the true
  // state (VecEnv::true_obs: obs's layout with no sensor noise, faults or navigation filter, validity
  // flags 1), normalised with the observations' statistics; the policy sees what it always sees.
  // Training only: the critic is not used at evaluation. Costs a second observation pass per step.
  bool asymmetric_critic = false;
};

// [ddpg] and [td3]: the off-policy learners (train/include/otter_rl/offpolicy.hpp). One struct for
// both; the [ddpg] table has the common keys only (DDPG has one critic, no target smoothing and
// updates its actor every step), [td3] adds policy_delay, policy_noise and noise_clip. Defaults
// are the project's for 2 cores, with train.envs = 0 meaning kOffPolicyEnvs = 128 envs, chosen by
// held-out success against wall time (docs/training.md, "Off-policy learners");
// configs/ddpg_thesis.toml is the thesis's DDPG.
struct OffPolicyConfig {
  // Sizes measured on this 2-core VM (docs/training.md, "Off-policy learners"): TD3's update on
  // a batch of 4096 costs about 20 ms with [64, 64] networks, 52 ms with [128, 128], 167 ms with
  // [256, 256] (2 workers, machine shared), so the networks are PPO's size, not FastTD3's. On
  // case 1, 128 envs with batches of 256 (about 530 updates/s on one core) reached 95 % held-out
  // success in 1.4 min; 512 envs x 1024 in 3.6 min, 4096 envs x 256 in 4.9 min, and FastTD3's
  // 4096 x 4096 not in 12 min.
  std::vector<int> actor_hidden{64, 64};   // actor MLP hidden widths, output tanh
  std::vector<int> critic_hidden{64, 64};  // each Q network's hidden widths; input [obs, action]
  std::string activation = "relu";     // hidden activation, "tanh" or "relu"
  double actor_lr = 3e-4;              // Adam learning rate of the actor (constant)
  double critic_lr = 3e-4;             // Adam learning rate of the critic(s) (constant)
  double gamma = 0.99;                 // discount per time_base_s (as ppo.gamma)
  double time_base_s = 0.05;           // [s] 0: gamma per control step (the thesis)
  double tau = 0.05;                   // target networks: theta' <- tau theta + (1 - tau) theta' (PQL)
  int batch_size = 256;                // transitions per gradient update
  // Replay capacity [transitions], split evenly over the envs: 7812 steps per env at 128 envs,
  // 94 MB for the 10 observation components of case 3 (written into latest.pt).
  std::int64_t buffer_size = 1'000'000;
  int n_step = 5;                      // n-step returns (cut at an episode's end and at the newest data)
  // Vectorised env steps per iteration (the log and checkpoint unit, as ppo's rollout): 512 steps of
  // 128 envs and their 1024 updates take about 2 s on one core, so that latest.pt (with the replay
  // buffer) every train.checkpoint_every = 10 iterations cost 8 % of the wall time (measured); at 64, 44 %.
  int steps_per_iter = 512;
  int updates_per_step = 2;            // gradient updates (critic) per vectorised env step (FastTD3: 2)
  std::int64_t learning_starts = 20'000;  // env steps (all envs) with random actions before updates
  // Exploration: "gaussian": a + N(0, std_i^2), std_i of env i drawn from U[noise_std_min,
  // noise_std_max] at the start of each of its episodes (FastTD3); "param": adaptive parameter-space
  // noise (Plappert et al. 2018; the thesis): one perturbed copy of the actor, weights + N(0,
  // sigma^2), redrawn every iteration, sigma adapted by x1.01 so that the action distance to the
  // unperturbed actor approaches param_noise_target.
  std::string noise = "gaussian";
  double noise_std_min = 0.05, noise_std_max = 0.4;       // gaussian (per time_base_s, as ppo's)
  double param_noise_init = 1.0, param_noise_target = 0.1;  // param
  bool norm_obs = true;                // running observation normalisation (frozen in evaluation)
  double obs_clip = 10.0;              // clip normalised observations to +-obs_clip
  // Rewards times this in the targets: the dock bonus of 850 becomes 8.5, a shaping step about 0.05.
  double reward_scale = 0.01;
  double max_grad_norm = 0.0;          // global gradient-norm clip per network (0 = off)
  int policy_delay = 2;                // td3: actor and targets updated every policy_delay critic updates
  double policy_noise = 0.2;           // td3: target policy smoothing noise std
  double noise_clip = 0.5;             // td3: ... clipped to +-noise_clip
  // DDPG's defaults: the TD3 ones without TD3's three additions (those keys are not in [ddpg]).
  static OffPolicyConfig ddpg() {
    OffPolicyConfig c;
    c.policy_delay = 1;
    c.policy_noise = 0.0;
    c.noise_clip = 0.0;
    return c;
  }
};

// [train]: the run.
struct TrainConfig {
  // The learner: "ppo", "ddpg" or "td3". Only its own table ([ppo], [ddpg] or [td3]) may be set.
  std::string algo = "ppo";
  // Parallel envs; 0 (the default): the learner's own, default_envs(algo): 4096 for ppo (its rollout
  // batch is envs x ppo.steps_per_env), 128 for ddpg and td3 (on 2 cores their gradient updates,
  // not the env steps, are the cost, and fewer envs learn faster in wall time: docs/training.md,
  // "Off-policy learners"). otter_train writes the resolved number (resolve_envs) into its run.
  int envs = 0;
  std::uint64_t seed = 1;           // seeds the env streams, the network init and every iteration's noise
  int threads = 0;                  // learner workers (0 = all cores); the env steps on one thread
  // Budgets: the run stops at the first limit reached; the learning-rate schedule spans the budget
  // (annealed by the larger of the two fractions used). total_steps = 0: no step limit (then
  // minutes must be > 0). minutes = 0: no time limit. minutes counts training wall time summed
  // over resumed runs, so a run limited by time is not bit-reproducible; a step budget is.
  std::int64_t total_steps = 200'000'000;
  double minutes = 0.0;             // [min]
  int checkpoint_every = 10;        // iterations between checkpoints (latest.pt; every 10th also kept as iter_N.pt)
  // Iterations between kept checkpoints iter_N.pt; 0: 10 x checkpoint_every. For learning curves
  // of the off-policy learners, whose latest.pt holds the replay buffer (tens of MB, about a second
  // to write) while their iter_N.pt holds the policy only.
  int keep_every = 0;
  int log_every = 1;                // iterations between progress lines on stderr
  // Warm start (PPO): "" or a PPO checkpoint (a run's .pt or a shipped models/*.pt) whose actor,
  // critic, log_std and normaliser statistics start this run; the optimiser, the iteration count,
  // the schedules and the env start fresh. For curricula: a policy trained on one task file,
  // fine-tuned on a harder one. The networks and obs_dim must match (else CheckpointError).
  std::string init_from;
};

// A whole run: task + learner + run settings. A task file may hold only the task tables.
struct RunConfig {
  TaskConfig task;
  PPOConfig ppo;
  TrainConfig train;
  OffPolicyConfig ddpg = OffPolicyConfig::ddpg();
  OffPolicyConfig td3;
};

// The learners train.algo may name, in the order of messages.
const std::vector<std::string>& learner_names();

// train.envs when it is 0: kPPOEnvs for "ppo", kOffPolicyEnvs for "ddpg" and "td3".
inline constexpr int kPPOEnvs = 4096;
inline constexpr int kOffPolicyEnvs = 128;
int default_envs(const std::string& algo);
// The parallel envs of a run: cfg.train.envs, or default_envs(cfg.train.algo) when it is 0.
int train_envs(const RunConfig& cfg);
// cfg.train.envs = train_envs(cfg): the number itself, as a run records it.
void resolve_envs(RunConfig& cfg);

// Error raised for any bad configuration; what() names the key (dotted, e.g. "reward.C_ed") and,
// where known, the source and line.
struct ConfigError : std::runtime_error {
  using std::runtime_error::runtime_error;
};

// Parse TOML text. `source` names the file in messages. Unknown tables or keys, wrong types and
// invalid values throw ConfigError.
RunConfig parse_run_config(const std::string& toml_text, const std::string& source = "<string>");
RunConfig load_run_config(const std::string& path);
// Several files merged in order (e.g. configs/case1.toml configs/ppo_thesis.toml): each file is
// read strictly onto the result of the previous ones (later files override their keys), then the
// merged config is validated once; errors name the file that last set the key.
RunConfig load_run_config_files(const std::vector<std::string>& paths);
// The task part only (tables [ppo] and [train] are then errors).
TaskConfig parse_task_config(const std::string& toml_text, const std::string& source = "<string>");
TaskConfig load_task_config(const std::string& path);

// Apply one override "table.key=value" (value in TOML syntax, e.g. reward.C_ed=2.5,
// sim.propeller="lag", ppo.actor_hidden=[400,300]). Validates like a file.
void apply_override(RunConfig& cfg, const std::string& assignment);
// Apply several, all or nothing, each key's value checked as it is set and the relations between
// keys (ranges, dock.berth_docks with dock.collision, ...) once all are set, so that their order
// does not matter (otter_train's and otter_eval's --set).
void apply_overrides(RunConfig& cfg, const std::vector<std::string>& assignments);

// The fully resolved config as TOML, every key present. parse_run_config(to_toml(c)) == c.
std::string to_toml(const RunConfig& cfg);
std::string to_toml(const TaskConfig& cfg);

// Throws ConfigError naming the first invalid key (h <= 0, negative sigma, empty range, ...).
void validate(const RunConfig& cfg);
void validate(const TaskConfig& cfg);

// Every field; doubles compare bit for bit (so -0.0 != 0.0 and a NaN equals itself).
bool operator==(const TaskConfig& a, const TaskConfig& b);
bool operator==(const RunConfig& a, const RunConfig& b);
inline bool operator!=(const TaskConfig& a, const TaskConfig& b) { return !(a == b); }
inline bool operator!=(const RunConfig& a, const RunConfig& b) { return !(a == b); }

const char* to_string(PropellerModel p);
const char* to_string(CurrentModel m);   // "constant", "gauss-markov"
const char* to_string(CollisionMode m);  // "off", "report", "fail"
const char* to_string(DvlDropoutMode m); // "hold", "zero"

// The learner's per-control-step discount, GAE lambda and initial log-std for a control period
// h [s] (ppo.time_base_s).
double step_gamma(const PPOConfig& p, double h);
double step_lambda(const PPOConfig& p, double h);
double step_log_std_init(const PPOConfig& p, double h);
// The off-policy learner's per-control-step discount (time_base_s applied as for PPO) and its
// exploration noise std per control step (times sqrt(time_base_s / h), as ppo.log_std_init).
double step_gamma(const OffPolicyConfig& p, double h);
double step_noise_scale(const OffPolicyConfig& p, double h);

// The discounted value of the best stream of shaping rewards the learner can see,
// r_max gamma / (1 - gamma) per control step, with r_max = C_ed + C_epsi + C_u on the task's time
// base (r_ed_dot <= 0, r_n, r_adot >= 0 are costs). Hovering that earns more than
// (1 - gamma) dock_bonus per step is worth more than docking now; a dock_bonus above this stream
// leaves no such way (docs/training.md). Infinite when gamma = 1.
double best_shaping_stream(const RunConfig& c);

}  // namespace otter
