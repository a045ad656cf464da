// The reference trajectory CSV reader (tests, otter_rollout replay). Documented error:
// otter::TrajectoryCsvError. Properties: every parsed field is finite; a parsed trajectory
// written back and read again is the same (%.17g round-trips doubles).
#include <cmath>
#include <cstdint>
#include <sstream>
#include <string>

#include "fuzz_util.hpp"
#include "otter/reference_csv.hpp"

extern "C" int LLVMFuzzerTestOneInput(const std::uint8_t* data, std::size_t size) {
  std::istringstream in(std::string(reinterpret_cast<const char*>(data), size));
  otter::Trajectory t;
  try {
    t = otter::parse_trajectory_csv(in, "fuzz.csv");
  } catch (const otter::TrajectoryCsvError& e) {
    otter::fuzz::expect_clear(e);
    return 0;
  }
  for (const auto& r : t.rows)
    for (int c = 0; c < otter::kNumTrajectoryColumns; ++c)
      if (!std::isfinite(r.column(c))) otter::fuzz::finding("a parsed field is not finite");
  std::ostringstream out;
  otter::write_trajectory_csv(out, t);
  std::istringstream back(out.str());
  const otter::Trajectory u = otter::parse_trajectory_csv(back, "written");
  if (u.rows.size() != t.rows.size()) otter::fuzz::finding("write/read changed the row count");
  for (std::size_t i = 0; i < t.rows.size(); ++i)
    for (int c = 0; c < otter::kNumTrajectoryColumns; ++c)
      if (u.rows[i].column(c) != t.rows[i].column(c)) otter::fuzz::finding("write/read changed a value");
  try {
    (void)otter::trajectory_step(t);
  } catch (const otter::TrajectoryCsvError& e) {
    otter::fuzz::expect_clear(e);
  }
  return 0;
}
