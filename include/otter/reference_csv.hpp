// Trajectory CSV files in the format of shared/reference/otter/README.md, and replay of such a file
// through the batched dynamics (the `otter_rollout replay` tool and tests/test_reference_replay.cpp).
//
// Reading: the first line is a header of comma-separated column names. Columns are found by name;
// the 18 of kTrajectoryColumns are required, any others are ignored, order is free. Every data line
// must have as many fields as the header and every required field must be a finite number (k a
// non-negative integer). Leading/trailing spaces and a trailing '\r' are tolerated; empty lines
// only at the end. At least 2 data rows. Anything else throws TrajectoryCsvError, whose message
// names the file, the line (1-based, header = line 1) and the column.
//
// Writing: the 18 columns of kTrajectoryColumns in that order, header first, values as %.17g
// (round-trips every double exactly).
#pragma once

#include <array>
#include <cstdint>
#include <iosfwd>
#include <stdexcept>
#include <string>
#include <vector>

#include "otter/batch_state.hpp"
#include "otter/config.hpp"
#include "otter/model.hpp"

namespace otter {

// The columns read and written, in output order.
inline constexpr int kNumTrajectoryColumns = 18;
extern const std::array<const char*, kNumTrajectoryColumns> kTrajectoryColumns;
// "k,t,n_cmd_left,...,n_act_right" (no newline).
std::string trajectory_csv_header();

// One sample k: the state at t_k and the command applied over [t_k, t_k+1).
struct TrajectoryRow {
  std::int64_t k = 0;
  double t = 0.0;           // [s]
  double n_cmd[2] = {0, 0};  // left, right [rad/s]
  double eta[6] = {0, 0, 0, 0, 0, 0};
  double nu[6] = {0, 0, 0, 0, 0, 0};
  double n_act[2] = {0, 0};  // propeller state fed to the model at step k [rad/s]

  VesselState state() const;
  void set_state(const VesselState& s);  // eta, nu, n_act
  // Value of column c (index into kTrajectoryColumns; k as a double).
  double column(int c) const;
};

struct Trajectory {
  std::string source;  // file name (for messages)
  std::vector<TrajectoryRow> rows;
};

struct TrajectoryCsvError : std::runtime_error {
  using std::runtime_error::runtime_error;
};

// Throws TrajectoryCsvError (also for a missing or unreadable file).
Trajectory read_trajectory_csv(const std::string& path);
// `source` names the input in messages.
Trajectory parse_trajectory_csv(std::istream& in, const std::string& source);

// Throws TrajectoryCsvError if the file cannot be written.
void write_trajectory_csv(const std::string& path, const Trajectory& traj);
void write_trajectory_csv(std::ostream& out, const Trajectory& traj);

// ---- Replay ----------------------------------------------------------------------------------

// The step h = t[1] - t[0] of a trajectory. Throws TrajectoryCsvError (naming the line) unless
// h > 0, k[i] == i and t[i] - t[i-1] == h to 1e-9 relative on every row.
double trajectory_step(const Trajectory& traj);

struct ReplayOptions {
  double V_c = 0.0;      // current speed [m/s]
  double beta_c = 0.0;   // direction the current flows towards [rad]
  PropellerModel propeller = PropellerModel::lag;
  int substeps = 1;
};

struct ReplayError : std::runtime_error {
  using std::runtime_error::runtime_error;
};

// Steps one vessel through the input's commands with the batched kernel in precision T
// (BatchState<T>, make_kernel_constants<T>, step). The initial state is the input's row 0 (eta,
// nu, n_act, cast to T), the command of row k is held over step k -> k+1, h is
// trajectory_step(input). The result has the input's row count, k and t; row 0 is the initial
// state; n_cmd columns are the input's. With the instant propeller model the n_act column is the
// row's command (as in the reference files). Throws ReplayError naming the step index if the state
// becomes non-finite, TrajectoryCsvError for a bad time column, std::invalid_argument for bad
// options.
template <class T>
Trajectory replay_trajectory(const OtterModel& model, const Trajectory& input, const ReplayOptions& opts);

extern template Trajectory replay_trajectory<float>(const OtterModel&, const Trajectory&, const ReplayOptions&);
extern template Trajectory replay_trajectory<double>(const OtterModel&, const Trajectory&, const ReplayOptions&);

}  // namespace otter
