// Trajectory CSV reader/writer and replay through the batched kernel (include/otter/reference_csv.hpp).
#include "otter/reference_csv.hpp"

#include <charconv>
#include <cmath>
#include <cstdio>
#include <fstream>
#include <istream>
#include <ostream>
#include <sstream>
#include <string_view>
#include <system_error>

#include "otter/dynamics.hpp"

namespace otter {

const std::array<const char*, kNumTrajectoryColumns> kTrajectoryColumns = {
    "k", "t", "n_cmd_left", "n_cmd_right", "x", "y", "z", "phi", "theta", "psi",
    "u", "v", "w",          "p",           "q", "r", "n_act_left", "n_act_right"};

std::string trajectory_csv_header() {
  std::string h;
  for (int c = 0; c < kNumTrajectoryColumns; ++c) {
    if (c) h += ',';
    h += kTrajectoryColumns[c];
  }
  return h;
}

VesselState TrajectoryRow::state() const {
  VesselState s;
  for (int i = 0; i < 6; ++i) {
    s.eta[i] = eta[i];
    s.nu[i] = nu[i];
  }
  s.n_act[0] = n_act[0];
  s.n_act[1] = n_act[1];
  return s;
}

void TrajectoryRow::set_state(const VesselState& s) {
  for (int i = 0; i < 6; ++i) {
    eta[i] = s.eta[i];
    nu[i] = s.nu[i];
  }
  n_act[0] = s.n_act[0];
  n_act[1] = s.n_act[1];
}

namespace {

// Pointer to the storage of column c of a row (k excluded). R is TrajectoryRow or const TrajectoryRow.
template <class R>
auto column_ptr(R& r, int c) -> decltype(&r.t) {
  switch (c) {
    case 1: return &r.t;
    case 2: return &r.n_cmd[0];
    case 3: return &r.n_cmd[1];
    case 16: return &r.n_act[0];
    case 17: return &r.n_act[1];
    default:
      if (c >= 4 && c < 10) return &r.eta[c - 4];
      if (c >= 10 && c < 16) return &r.nu[c - 10];
      return nullptr;
  }
}

std::string_view trim(std::string_view s) {
  std::size_t b = 0, e = s.size();
  while (b < e && (s[b] == ' ' || s[b] == '\t')) ++b;
  while (e > b && (s[e - 1] == ' ' || s[e - 1] == '\t' || s[e - 1] == '\r')) --e;
  return s.substr(b, e - b);
}

std::vector<std::string_view> split_commas(std::string_view line) {
  std::vector<std::string_view> out;
  std::size_t start = 0;
  for (;;) {
    const std::size_t comma = line.find(',', start);
    if (comma == std::string_view::npos) {
      out.push_back(trim(line.substr(start)));
      return out;
    }
    out.push_back(trim(line.substr(start, comma - start)));
    start = comma + 1;
  }
}

[[noreturn]] void fail(const std::string& source, std::size_t line, const std::string& what) {
  throw TrajectoryCsvError(source + ":" + std::to_string(line) + ": " + what);
}

// A finite double, the whole field (an optional leading '+' is accepted). Locale-independent.
bool parse_double(std::string_view f, double& v) {
  if (!f.empty() && f[0] == '+') f.remove_prefix(1);
  if (f.empty() || f[0] == '+') return false;
  const auto res = std::from_chars(f.data(), f.data() + f.size(), v);
  return res.ec == std::errc() && res.ptr == f.data() + f.size() && std::isfinite(v);
}

}  // namespace

double TrajectoryRow::column(int c) const {
  if (c == 0) return static_cast<double>(k);
  return *column_ptr(*this, c);
}

Trajectory parse_trajectory_csv(std::istream& in, const std::string& source) {
  std::vector<std::string> lines;
  for (std::string l; std::getline(in, l);) {
    if (!l.empty() && l.back() == '\r') l.pop_back();
    lines.push_back(std::move(l));
  }
  if (in.bad()) throw TrajectoryCsvError(source + ": read error");
  while (!lines.empty() && trim(lines.back()).empty()) lines.pop_back();
  if (lines.empty()) throw TrajectoryCsvError(source + ":1: empty file (no header line)");

  // Header: map each required column to its field index.
  const std::vector<std::string_view> header = split_commas(lines[0]);
  int index[kNumTrajectoryColumns];
  for (int c = 0; c < kNumTrajectoryColumns; ++c) {
    index[c] = -1;
    for (std::size_t j = 0; j < header.size(); ++j) {
      if (header[j] != kTrajectoryColumns[c]) continue;
      if (index[c] >= 0)
        fail(source, 1, std::string("column '") + kTrajectoryColumns[c] + "' appears twice in the header");
      index[c] = static_cast<int>(j);
    }
    if (index[c] < 0) fail(source, 1, std::string("missing required column '") + kTrajectoryColumns[c] + "'");
  }

  Trajectory traj;
  traj.source = source;
  traj.rows.reserve(lines.size() - 1);
  for (std::size_t li = 1; li < lines.size(); ++li) {
    const std::size_t line_no = li + 1;
    if (trim(lines[li]).empty()) fail(source, line_no, "empty line inside the data");
    const std::vector<std::string_view> f = split_commas(lines[li]);
    if (f.size() != header.size())
      fail(source, line_no,
           "expected " + std::to_string(header.size()) + " fields (as in the header), found " +
               std::to_string(f.size()));
    TrajectoryRow row;
    for (int c = 0; c < kNumTrajectoryColumns; ++c) {
      const std::string_view field = f[index[c]];
      double v = 0.0;
      const std::string where = std::string("column '") + kTrajectoryColumns[c] + "' (field " +
                                std::to_string(index[c] + 1) + ")";
      if (!parse_double(field, v)) fail(source, line_no, where + ": not a finite number: '" + std::string(field) + "'");
      if (c == 0) {
        if (!(v >= 0.0 && v <= 9007199254740992.0 && v == std::floor(v)))
          fail(source, line_no, where + ": not a non-negative integer: '" + std::string(field) + "'");
        row.k = static_cast<std::int64_t>(v);
      } else {
        *column_ptr(row, c) = v;
      }
    }
    traj.rows.push_back(row);
  }
  if (traj.rows.size() < 2)
    fail(source, lines.size(),
         "need at least 2 data rows, found " + std::to_string(traj.rows.size()));
  return traj;
}

Trajectory read_trajectory_csv(const std::string& path) {
  std::ifstream in(path, std::ios::binary);
  if (!in) throw TrajectoryCsvError(path + ": cannot open file for reading");
  return parse_trajectory_csv(in, path);
}

void write_trajectory_csv(std::ostream& out, const Trajectory& traj) {
  out << trajectory_csv_header() << '\n';
  char buf[64];
  std::string line;
  for (const TrajectoryRow& r : traj.rows) {
    line.clear();
    for (int c = 0; c < kNumTrajectoryColumns; ++c) {
      if (c) line += ',';
      if (c == 0) {
        std::snprintf(buf, sizeof buf, "%lld", static_cast<long long>(r.k));
      } else {
        std::snprintf(buf, sizeof buf, "%.17g", r.column(c));
      }
      line += buf;
    }
    line += '\n';
    out << line;
  }
}

void write_trajectory_csv(const std::string& path, const Trajectory& traj) {
  std::ofstream out(path, std::ios::binary | std::ios::trunc);
  if (!out) throw TrajectoryCsvError(path + ": cannot open file for writing");
  write_trajectory_csv(out, traj);
  out.flush();
  if (!out) throw TrajectoryCsvError(path + ": write failed");
}

// ---- Replay ----------------------------------------------------------------------------------

double trajectory_step(const Trajectory& traj) {
  const std::string& src = traj.source;
  if (traj.rows.size() < 2) throw TrajectoryCsvError(src + ": need at least 2 rows to find the step");
  const double h = traj.rows[1].t - traj.rows[0].t;
  if (!(h > 0.0) || !std::isfinite(h))
    fail(src, 3, "column 't': step t[1] - t[0] = " + std::to_string(h) + " is not positive");
  for (std::size_t i = 0; i < traj.rows.size(); ++i) {
    const std::size_t line_no = i + 2;
    if (traj.rows[i].k != static_cast<std::int64_t>(i))
      fail(src, line_no, "column 'k': expected " + std::to_string(i) + ", found " + std::to_string(traj.rows[i].k));
    if (i == 0) continue;
    const double dt = traj.rows[i].t - traj.rows[i - 1].t;
    if (!(std::fabs(dt - h) <= 1e-9 * h)) {
      char buf[160];
      std::snprintf(buf, sizeof buf, "column 't': step %.17g differs from t[1] - t[0] = %.17g (not constant)", dt, h);
      fail(src, line_no, buf);
    }
  }
  return h;
}

template <class T>
Trajectory replay_trajectory(const OtterModel& model, const Trajectory& input, const ReplayOptions& opts) {
  if (opts.substeps < 1) throw std::invalid_argument("replay: substeps must be >= 1");
  if (!std::isfinite(opts.V_c) || !std::isfinite(opts.beta_c))
    throw std::invalid_argument("replay: current speed and direction must be finite");
  const double h = trajectory_step(input);
  const std::size_t n = input.rows.size();
  const bool instant = opts.propeller == PropellerModel::instant;

  const KernelConstants<T> kc = make_kernel_constants<T>(model);
  BatchState<T> st(1);
  st.set_vessel(0, input.rows[0].state());
  st.set_current(0, opts.V_c, opts.beta_c);
  StepOptions so;
  so.h = h;
  so.substeps = opts.substeps;
  so.propeller = opts.propeller;

  Trajectory out;
  out.source = input.source;
  out.rows.resize(n);
  auto record = [&](std::size_t k) {
    TrajectoryRow& r = out.rows[k];
    r.k = input.rows[k].k;
    r.t = input.rows[k].t;
    r.n_cmd[0] = input.rows[k].n_cmd[0];
    r.n_cmd[1] = input.rows[k].n_cmd[1];
    r.set_state(st.vessel(0));
    if (instant) {
      r.n_act[0] = r.n_cmd[0];
      r.n_act[1] = r.n_cmd[1];
    }
  };
  record(0);
  {
    const TrajectoryRow& r0 = out.rows[0];
    bool finite = true;
    for (int c = 4; c < kNumTrajectoryColumns; ++c) finite = finite && std::isfinite(r0.column(c));
    if (!finite)
      throw ReplayError(input.source + ": the initial state (row k = 0) is non-finite in " +
                        (sizeof(T) == 4 ? "float" : "double"));
  }
  for (std::size_t k = 0; k + 1 < n; ++k) {
    st.n_cmd[0][0] = static_cast<T>(input.rows[k].n_cmd[0]);
    st.n_cmd[1][0] = static_cast<T>(input.rows[k].n_cmd[1]);
    const int flagged = step(kc, st, so, 1);
    const VesselState s = st.vessel(0);
    bool finite = flagged == 0 && st.nonfinite[0] == 0;
    for (int i = 0; i < 6; ++i) finite = finite && std::isfinite(s.eta[i]) && std::isfinite(s.nu[i]);
    finite = finite && std::isfinite(s.n_act[0]) && std::isfinite(s.n_act[1]);
    if (!finite) {
      char buf[200];
      std::snprintf(buf, sizeof buf,
                    "%s: state became non-finite in step %zu (t = %.17g s -> %.17g s, row k = %zu)",
                    input.source.c_str(), k, input.rows[k].t, input.rows[k + 1].t, k + 1);
      throw ReplayError(buf);
    }
    record(k + 1);
  }
  return out;
}

template Trajectory replay_trajectory<float>(const OtterModel&, const Trajectory&, const ReplayOptions&);
template Trajectory replay_trajectory<double>(const OtterModel&, const Trajectory&, const ReplayOptions&);

}  // namespace otter
