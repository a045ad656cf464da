// Small helpers shared by the evaluator's units (private to src/eval).
#pragma once

#include <cstdio>
#include <limits>
#include <string>

#include "otter/docking_task.hpp"

namespace otter::eval::detail {

inline constexpr double kNaN = std::numeric_limits<double>::quiet_NaN();
inline constexpr double kPi = task::kPi;

inline double deg(double rad) { return rad * (180.0 / kPi); }
inline double rad(double d) { return task::deg2rad(d); }

inline std::string fmt(const char* f, double v) {
  char buf[64];
  std::snprintf(buf, sizeof buf, f, v);
  return buf;
}

}  // namespace otter::eval::detail
