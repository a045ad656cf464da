// metrics.csv rows: one field per header column, NaN as an empty field.
#include <gtest/gtest.h>

#include <cmath>
#include <limits>
#include <string>

#include "otter_rl/metrics.hpp"

namespace {

using otter::rl::IterationMetrics;

std::size_t fields(const std::string& line) {
  std::size_t n = 1;
  for (char c : line) n += c == ',';
  return n;
}

TEST(Metrics, RowHasOneFieldPerHeaderColumn) {
  IterationMetrics m;
  m.iteration = 3;
  m.global_step = 786432;
  m.success_rate = 0.25;
  EXPECT_EQ(fields(otter::rl::metrics_csv_row(m)), fields(otter::rl::metrics_csv_header()));
  const std::string row = otter::rl::metrics_csv_row(m);
  EXPECT_EQ(row.rfind("3,786432,", 0), 0u) << row;
  EXPECT_NE(row.find(",0.25,"), std::string::npos) << row;
}

TEST(Metrics, NaNIsAnEmptyField) {
  IterationMetrics m;
  m.mean_return = std::numeric_limits<double>::quiet_NaN();  // no episode finished
  m.episodes = 0;
  const std::string row = otter::rl::metrics_csv_row(m);
  EXPECT_EQ(row.find("nan"), std::string::npos) << row;
  EXPECT_NE(row.find(",0,,"), std::string::npos) << row;  // episodes = 0, then an empty mean_return
}

}  // namespace
