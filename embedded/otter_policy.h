// otter_policy: a trained otter-dock docking policy on the boat, without LibTorch, Eigen or OpenMP.
// C++17 and its standard library only. No heap allocation, exception or I/O per control tick; the
// library compiles with -fno-exceptions -fno-rtti. Written by otter_export beside the policy file
// (docs/export.md: the file format, the API and how each number is computed).
//
//   otter_policy::Policy policy;
//   otter_policy::Error err;
//   if (policy.load_file("policy/case3_dvl.bin", &err) != otter_policy::Status::ok) {
//     std::fprintf(stderr, "%s\n", err.message);  // names the file and what is wrong with it
//     ...
//   }
//   // every policy.control_period_s() seconds (0.05 s = 20 Hz for the case-3 policies):
//   otter_policy::Measurement m;  // from the boat's sensors; m.step = ticks since the start
//   otter_policy::PropellerCommand cmd;
//   policy.control(m, cmd);       // cmd.left, cmd.right: shaft-speed commands [rad/s]
//
// What a call computes is exactly what the training env and LibTorch compute, in float:
//   observe():    the observation x1 (8) or x2 (10) of docs/docking-task.md §5 from one
//                 measurement, with the env's float formulas (DockingEnv's observe_lanes())
//   act():        a = clip(mean(normalise(obs)), -1, 1), the deterministic actor of
//                 otter_rl::DeterministicPolicy: normalise(x) = clip((x - mean) / sqrt(var + eps),
//                 -obs_clip, obs_clip), then the MLP (tanh or relu hidden layers, linear output)
//                 (a policy trained with ppo.mirror, mirror() true: the mean is the average
//                 (f(z) + P f(S z)) / 2 of the MLP f on z = normalise(obs) and on its mirror image
//                 S z, the reflection about the dock's axis: y~, e_psi, v, r and beta_c negated; P
//                 swaps the two propellers; as otter_rl::ActorCritic with a mirror)
//   propellers(): a in [-1, 1] -> n = a n_max (a >= 0) or -a n_min (a < 0) [rad/s] (§6)
// A policy comes from a binary file (load_file, load_bytes) or from a header of C++ arrays that
// otter_export generates (load_view); both give bit-identical results.
#pragma once

#include <cstddef>
#include <cstdint>
#include <memory>

namespace otter_policy {

// The binary format this library reads and writes (docs/export.md).
constexpr std::uint32_t kFormatVersion = 1;
constexpr char kMagic[8] = {'O', 'T', 'T', 'E', 'R', 'P', 'O', 'L'};

// Limits of a loadable policy.
constexpr int kMaxObsDim = 10;        // x1: 8, x2: 10
constexpr int kActDim = 2;            // left, right propeller
constexpr int kMaxHiddenLayers = 8;
constexpr int kMaxWidth = 512;        // per hidden layer; act() keeps two such rows on the stack
constexpr int kMaxNameLength = 63;    // config name (longer names are cut)
constexpr int kMaxSourceLength = 255; // the checkpoint path recorded in the file (longer: cut)

// The mirror S of x1 and x2 (the reflection about the dock's axis; otter::DockingEnv::mirror):
// (S z)[i] = kMirrorSign[i] z[i] over x~, y~, e_psi, u, v, r, e_d, n, V_c, beta_c (no entry of
// x1 or x2 is swapped); the two actions are swapped.
constexpr float kMirrorSign[kMaxObsDim] = {1, -1, -1, 1, -1, -1, 1, 1, 1, -1};

enum class Status : int {
  ok = 0,
  io_error,         // cannot open or read the file
  bad_magic,        // not an otter policy file
  bad_version,      // another format version
  bad_size,         // truncated, or trailing bytes, or a size field that does not fit
  bad_checksum,     // corrupted contents
  bad_layout,       // dimensions or values that make no policy (named in the message)
  out_of_memory,    // at load only
  not_loaded,       // act()/control() on a Policy that holds no policy
  nonfinite_input,  // a NaN or infinite observation or measurement: the actions are 0
};
const char* status_name(Status s);  // "ok", "io_error", ...

// What went wrong, for people: status plus a message naming the file and the field.
struct Error {
  Status status = Status::ok;
  char message[320] = {};
};

enum class Activation : std::uint32_t { tanh = 0, relu = 1 };

// One measurement of the boat at a control tick (docs/docking-task.md §1, §4, §5). Frames: NED
// with the dock's coordinates (the task's world.x_d, world.y_d, psi_d: for the shipped policies the
// dock at (0, 0) facing north, arriving heading south, 180°).
struct Measurement {
  double x = 0, y = 0;      // position of the body origin, north and east [m]
  double psi = 0;           // heading (yaw) [rad], clockwise from north; any wrap (e.g. [0, 2 pi))
  double u = 0, v = 0;      // surge and sway speed over ground in the body frame [m/s] (DVL)
  double r = 0;             // yaw rate [rad/s]
  double current_speed = 0; // V_c [m/s]; read by x2 policies only (measured_current())
  double current_dir = 0;   // beta_c [rad]: the direction the water flows TOWARDS, clockwise from
                            // north; x2 only. With no current measured, pass V_c = 0 and
                            // beta_c = current_dir_center() (the env's convention, reads as 0)
  std::int32_t step = 0;    // control ticks since the manoeuvre started: 0 at the first (§5)
};

// Shaft-speed commands of the two stern propellers [rad/s] (positive: forward thrust).
struct PropellerCommand {
  float left = 0, right = 0;
};

// The observation constants of the task the policy was trained on (docs/docking-task.md §5), in
// the env's units: radians, and the reciprocals of the configured scales.
struct ObsConstants {
  double control_period_s = 0;  // h [s]: the policy expects one tick per h
  std::uint32_t max_steps = 0;  // n_max: the step entry is 2 n / n_max - 1, n clamped to [0, n_max]
  bool measured_current = false;  // x2 (10 entries) or x1 (8)
  double x_d = 0, y_d = 0;      // dock [m]
  double psi_d = 0;             // desired heading [rad]
  double inv_pos = 0, inv_u = 0, inv_v = 0, inv_r = 0, inv_e_d = 0;  // 1 / obs.*_scale
  double inv_current_speed = 0;  // 1 / obs.current_speed_scale [s/m]
  double current_dir_center = 0; // obs.current_dir_center_deg [rad]
  double inv_current_dir = 0;    // 1 / obs.current_dir_scale_deg [1/rad]
};

// The propeller limits the actions map to [rad/s] (otter-model.md §3): +1 -> n_max, -1 -> n_min.
struct ActionMap {
  double n_max = 0;  // > 0
  double n_min = 0;  // < 0
};

// Everything a policy is, as non-owning pointers: what a generated header's view() returns and
// what a parsed binary file becomes. Layer l (0 .. num_hidden) maps width(l) inputs to
// width(l + 1) outputs, with width(0) = obs_dim, width(l) = hidden[l - 1], width(num_hidden + 1)
// = act_dim; its weights are input-major: weight[l][i * out + o] multiplies input i into output o
// (the transpose of LibTorch's Linear weight).
struct PolicyView {
  std::uint32_t obs_dim = 0, act_dim = 0, num_hidden = 0;
  std::uint32_t hidden[kMaxHiddenLayers] = {};
  Activation activation = Activation::tanh;
  bool norm_obs = false;        // false: the observation goes into the network as it is
  bool mirror = false;          // mirror-equivariant actor (above); needs statistics symmetric under S
  double obs_clip = 0;          // normalised observations are clipped to +-obs_clip
  double norm_eps = 0;          // the epsilon under the square root (1e-8)
  const double* norm_mean = nullptr;  // obs_dim running means
  const double* norm_var = nullptr;   // obs_dim running (population) variances
  const float* weight[kMaxHiddenLayers + 1] = {};
  const float* bias[kMaxHiddenLayers + 1] = {};
  ObsConstants obs;
  ActionMap action;
  std::int64_t global_step = 0;       // env steps the policy was trained for (provenance)
  const char* config_name = "";       // the training config's name (provenance)
  const char* source = "";            // the checkpoint it was exported from (provenance)
};

class Policy {
 public:
  Policy() = default;
  Policy(Policy&& o) noexcept;             // o is left empty (not loaded)
  Policy& operator=(Policy&& o) noexcept;  // likewise
  Policy(const Policy&) = delete;
  Policy& operator=(const Policy&) = delete;

  // Load a binary policy file: magic, format version, size, checksum and every dimension and
  // value are checked. On failure the Policy is left empty and `err` (may be null) says why.
  Status load_file(const char* path, Error* err);
  // The same from bytes in memory (copied); `source` names them in messages.
  Status load_bytes(const void* data, std::size_t size, Error* err, const char* source = "<memory>");
  // Use a view (a generated header's arrays): checked like a file; its weight arrays are used in
  // place (they must outlive the Policy), the rest is copied. No heap allocation.
  Status load_view(const PolicyView& view, Error* err);

  bool loaded() const { return d_.loaded; }

  // ---- The control tick (noexcept, no allocation) ----
  // obs: obs_dim() floats as observe() builds them; actions: act_dim() = 2 floats in [-1, 1].
  // A non-finite observation gives actions 0 (propellers stopped, as the env treats a non-finite
  // action) and Status::nonfinite_input.
  Status act(const float* obs, float* actions) const noexcept;
  // The observation of one measurement, obs_dim() floats (0 floats when not loaded).
  void observe(const Measurement& m, float* obs) const noexcept;
  // Actions in [-1, 1] -> shaft-speed commands [rad/s]; non-finite -> 0, outside -> clipped.
  PropellerCommand propellers(const float* actions) const noexcept;
  // observe + act + propellers. obs_out (obs_dim floats) and actions_out (2) may be null.
  // A non-finite measurement gives commands 0 and Status::nonfinite_input.
  Status control(const Measurement& m, PropellerCommand& cmd, float* obs_out = nullptr,
                 float* actions_out = nullptr) const noexcept;

  // ---- What the policy is ----
  int obs_dim() const { return static_cast<int>(d_.obs_dim); }
  int act_dim() const { return kActDim; }
  int num_hidden() const { return static_cast<int>(d_.num_hidden); }
  int hidden(int l) const { return static_cast<int>(d_.width[l + 1]); }  // l in [0, num_hidden)
  Activation activation() const { return d_.activation; }
  bool norm_obs() const { return d_.norm_obs; }
  bool mirror() const { return d_.mirror; }
  bool measured_current() const { return d_.obs.measured_current; }
  double control_period_s() const { return d_.obs.control_period_s; }
  int max_steps() const { return static_cast<int>(d_.obs.max_steps); }
  double current_dir_center() const { return d_.obs.current_dir_center; }  // [rad]
  double n_max() const { return d_.action.n_max; }
  double n_min() const { return d_.action.n_min; }
  std::int64_t global_step() const { return d_.global_step; }
  const char* config_name() const { return d_.config_name; }
  const char* source() const { return d_.source; }

 private:
  Status install(const PolicyView& v, Error* err);
  // The MLP on one normalised observation z (obs_dim floats): act_dim outputs into `out`.
  void mlp(const float* z, float* out) const noexcept;

  struct Data {
    bool loaded = false;
    std::uint32_t obs_dim = 0, num_hidden = 0;
    std::uint32_t width[kMaxHiddenLayers + 2] = {};
    Activation activation = Activation::tanh;
    bool norm_obs = false, mirror = false;
    float clip = 0;
    float mean[kMaxObsDim] = {}, inv_std[kMaxObsDim] = {};  // float32, as LibTorch normalises
    const float* weight[kMaxHiddenLayers + 1] = {};
    const float* bias[kMaxHiddenLayers + 1] = {};
    ObsConstants obs;
    ActionMap action;
    // The env's float constants (task::TaskConstantsF), for observe() and propellers().
    float x_d = 0, y_d = 0, psi_d = 0, inv_pos = 0, inv_u = 0, inv_v = 0, inv_r = 0, inv_e_d = 0;
    float inv_Vc = 0, beta_center = 0, inv_beta = 0, n_max = 0, n_min = 0;
    std::int64_t global_step = 0;
    char config_name[kMaxNameLength + 1] = {};
    char source[kMaxSourceLength + 1] = {};
  };
  Data d_;
  std::unique_ptr<float[]> storage_;  // the weights of a binary file (null for a view)
};

// FNV-1a-64 of `size` bytes: the checksum at the end of a binary file.
std::uint64_t fnv1a64(const void* data, std::size_t size);

}  // namespace otter_policy
