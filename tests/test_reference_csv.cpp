// The trajectory CSV reader/writer (include/otter/reference_csv.hpp): columns by name, strict
// errors naming file, line and column, %.17g round trip, and replay's input checks.
#include <gtest/gtest.h>
#include <unistd.h>

#include <cmath>
#include <cstdio>
#include <cstring>
#include <fstream>
#include <limits>
#include <sstream>
#include <string>

#include "otter/model.hpp"
#include "otter/reference_csv.hpp"
#include "test_util.hpp"

namespace {

const std::string kHeader = "k,t,n_cmd_left,n_cmd_right,x,y,z,phi,theta,psi,u,v,w,p,q,r,n_act_left,n_act_right";

otter::Trajectory parse(const std::string& text, const std::string& source = "mem.csv") {
  std::istringstream in(text);
  return otter::parse_trajectory_csv(in, source);
}

// The message of the TrajectoryCsvError that parsing `text` throws ("" if none).
std::string error_of(const std::string& text) {
  try {
    parse(text, "bad.csv");
  } catch (const otter::TrajectoryCsvError& e) {
    return e.what();
  }
  return "";
}

#define EXPECT_HAS(haystack, needle) \
  EXPECT_NE(std::string(haystack).find(needle), std::string::npos) << "'" << (haystack) << "' lacks '" << (needle) << "'"

TEST(ReferenceCsv, HeaderAndColumns) {
  EXPECT_EQ(otter::trajectory_csv_header(), kHeader);
  ASSERT_EQ(otter::kNumTrajectoryColumns, 18);
  EXPECT_STREQ(otter::kTrajectoryColumns[4], "x");
  EXPECT_STREQ(otter::kTrajectoryColumns[17], "n_act_right");
}

TEST(ReferenceCsv, ReadsColumnsByNameIgnoringExtras) {
  // Reordered columns, an extra column, spaces, CRLF, a trailing blank line.
  std::string text = "extra, n_act_right,n_act_left,r,q,p,w,v,u,psi,theta,phi,z,y,x,n_cmd_right,n_cmd_left,t,k\r\n";
  text += "7, 18,17,16,15,14,13,12,11,10,9,8,7,6,5,4,3,0.5,0\r\n";
  text += "-1,1.8e1,+17,-16.5,0,0,0,0,0,0,0,0,0,0,0,0,0,0.75,1\r\n";
  text += "\r\n";
  const otter::Trajectory t = parse(text);
  ASSERT_EQ(t.rows.size(), 2u);
  EXPECT_EQ(t.source, "mem.csv");
  const otter::TrajectoryRow& r = t.rows[0];
  EXPECT_EQ(r.k, 0);
  EXPECT_EQ(r.t, 0.5);
  EXPECT_EQ(r.n_cmd[0], 3);
  EXPECT_EQ(r.n_cmd[1], 4);
  const double eta[6] = {5, 6, 7, 8, 9, 10}, nu[6] = {11, 12, 13, 14, 15, 16};
  for (int i = 0; i < 6; ++i) {
    EXPECT_EQ(r.eta[i], eta[i]);
    EXPECT_EQ(r.nu[i], nu[i]);
  }
  EXPECT_EQ(r.n_act[0], 17);
  EXPECT_EQ(r.n_act[1], 18);
  EXPECT_EQ(t.rows[1].k, 1);
  EXPECT_EQ(t.rows[1].nu[5], -16.5);
  EXPECT_EQ(t.rows[1].n_act[0], 17);
  EXPECT_EQ(t.rows[1].n_act[1], 18);
  // column(c) follows kTrajectoryColumns.
  for (int c = 0; c < otter::kNumTrajectoryColumns; ++c) EXPECT_EQ(r.column(c), c == 0 ? 0.0 : c == 1 ? 0.5 : c + 1.0);
  const otter::VesselState s = r.state();
  EXPECT_EQ(s.eta[5], 10);
  EXPECT_EQ(s.nu[0], 11);
  EXPECT_EQ(s.n_act[1], 18);
}

// From the full set, or the in-tree subset (the same file cut to 20 s).
TEST(ReferenceCsv, ReadsAReferenceFile) {
  const otter::test_util::ReferenceSet& set = otter::test_util::reference_set();
  std::printf("[ info ] reference data: %s\n", set.describe().c_str());
  RecordProperty("reference_set", set.full ? "full" : "subset");
  const otter::Trajectory t = otter::read_trajectory_csv(set.dir + "/f_init_state_prop-instant_h0.05.csv");
  const std::size_t rows = set.full ? 1201 : 401;
  ASSERT_EQ(t.rows.size(), rows);
  // Row 0 and 1 as printed in the file.
  EXPECT_EQ(t.rows[0].eta[0], 9.0);
  EXPECT_EQ(t.rows[0].eta[1], -3.0);
  EXPECT_EQ(t.rows[0].eta[5], 3.1415926535897931);
  EXPECT_EQ(t.rows[0].nu[0], 1.0);
  EXPECT_EQ(t.rows[0].n_act[0], 40.0);
  EXPECT_EQ(t.rows[1].t, 0.050000000000000003);
  EXPECT_EQ(t.rows[1].eta[0], 8.9512270724605276);
  EXPECT_EQ(t.rows[1].eta[2], 0.0045431892066850835);
  EXPECT_EQ(t.rows[1].nu[4], 0.00033558024895717078);
  EXPECT_EQ(t.rows[rows - 1].k, static_cast<std::int64_t>(rows - 1));
  EXPECT_NEAR(t.rows[rows - 1].t, set.t_end, 1e-9);
  EXPECT_DOUBLE_EQ(otter::trajectory_step(t), 0.05);
}

TEST(ReferenceCsv, MissingFile) {
  try {
    otter::read_trajectory_csv("/nonexistent/dir/file.csv");
    FAIL() << "no exception";
  } catch (const otter::TrajectoryCsvError& e) {
    EXPECT_HAS(e.what(), "/nonexistent/dir/file.csv");
  }
}

TEST(ReferenceCsv, MissingColumn) {
  const std::string header = "k,t,n_cmd_left,n_cmd_right,x,y,z,phi,theta,u,v,w,p,q,r,n_act_left,n_act_right";
  const std::string msg = error_of(header + "\n0,0,0,0,0,0,0,0,0,0,0,0,0,0,0,0,0\n1,1,0,0,0,0,0,0,0,0,0,0,0,0,0,0,0\n");
  EXPECT_HAS(msg, "bad.csv:1:");
  EXPECT_HAS(msg, "'psi'");
  // A duplicated required column is ambiguous.
  EXPECT_HAS(error_of(kHeader + ",x\n"), "'x'");
}

TEST(ReferenceCsv, NotANumber) {
  const std::string row0 = "0,0,0,0,0,0,0,0,0,0,0,0,0,0,0,0,0,0\n";
  std::string msg = error_of(kHeader + "\n" + row0 + "1,0.02,0,0,0,0,0,0,0,0,abc,0,0,0,0,0,0,0\n");
  EXPECT_HAS(msg, "bad.csv:3:");
  EXPECT_HAS(msg, "'u'");
  EXPECT_HAS(msg, "abc");
  // Empty field, trailing garbage, NaN and infinity are all rejected.
  for (const char* bad : {"", "1.5x", "1..2", "nan", "inf", "-inf", "1e400", "0x10", "++1", "1 2"}) {
    msg = error_of(kHeader + "\n" + row0 + "1,0.02,0,0,0,0,0,0,0,0,0,0,0,0,0," + bad + ",0,0\n");
    EXPECT_HAS(msg, "bad.csv:3:");
    EXPECT_HAS(msg, "'r'");
  }
  // k must be a non-negative integer.
  EXPECT_HAS(error_of(kHeader + "\n" + row0 + "1.5,0.02,0,0,0,0,0,0,0,0,0,0,0,0,0,0,0,0\n"), "'k'");
  EXPECT_HAS(error_of(kHeader + "\n" + row0 + "-1,0.02,0,0,0,0,0,0,0,0,0,0,0,0,0,0,0,0\n"), "'k'");
}

TEST(ReferenceCsv, WrongFieldCount) {
  const std::string row0 = "0,0,0,0,0,0,0,0,0,0,0,0,0,0,0,0,0,0\n";
  std::string msg = error_of(kHeader + "\n" + row0 + row0 + "1,0.02,0,0,0,0,0,0,0,0,0,0,0,0,0,0,0\n");
  EXPECT_HAS(msg, "bad.csv:4:");
  EXPECT_HAS(msg, "18");
  EXPECT_HAS(msg, "17");
  msg = error_of(kHeader + "\n" + "0,0,0,0,0,0,0,0,0,0,0,0,0,0,0,0,0,0,0\n" + row0);
  EXPECT_HAS(msg, "bad.csv:2:");
  // An empty line inside the data.
  EXPECT_HAS(error_of(kHeader + "\n" + row0 + "\n" + row0), "bad.csv:3:");
}

TEST(ReferenceCsv, TooFewRows) {
  EXPECT_HAS(error_of(""), "bad.csv:1:");
  EXPECT_HAS(error_of(kHeader + "\n"), "bad.csv");
  const std::string msg = error_of(kHeader + "\n0,0,0,0,0,0,0,0,0,0,0,0,0,0,0,0,0,0\n");
  EXPECT_HAS(msg, "bad.csv:2:");
  EXPECT_HAS(msg, "at least 2");
}

TEST(ReferenceCsv, WriteRoundTripsBitForBit) {
  otter::Trajectory t;
  const double vals[] = {0.1, -0.0, 1e-300, 3.1415926535897931, -2.5e17, 1.0 / 3.0, 123456789.123456789,
                         std::numeric_limits<double>::denorm_min(), std::numeric_limits<double>::max()};
  for (int i = 0; i < 4; ++i) {
    otter::TrajectoryRow r;
    r.k = i;
    r.t = 0.02 * i;
    for (int c = 2; c < otter::kNumTrajectoryColumns; ++c) {
      const double v = vals[(i * 7 + c) % 9];
      if (c == 2 || c == 3) r.n_cmd[c - 2] = v;
      else if (c < 10) r.eta[c - 4] = v;
      else if (c < 16) r.nu[c - 10] = v;
      else r.n_act[c - 16] = v;
    }
    t.rows.push_back(r);
  }
  std::ostringstream out;
  otter::write_trajectory_csv(out, t);
  const std::string text = out.str();
  EXPECT_EQ(text.substr(0, text.find('\n')), kHeader);
  // %.17g.
  EXPECT_HAS(text, "\n1,0.02,");
  EXPECT_HAS(text, "0.10000000000000001");
  const otter::Trajectory back = parse(text);
  ASSERT_EQ(back.rows.size(), t.rows.size());
  for (std::size_t i = 0; i < t.rows.size(); ++i) {
    EXPECT_EQ(back.rows[i].k, t.rows[i].k);
    for (int c = 1; c < otter::kNumTrajectoryColumns; ++c) {
      const double a = back.rows[i].column(c), b = t.rows[i].column(c);
      EXPECT_EQ(std::memcmp(&a, &b, sizeof a), 0) << "row " << i << " column " << c << ": " << a << " vs " << b;
    }
  }
  // To a file, and an unwritable path.
  const std::string path = ::testing::TempDir() + "otter_csv_roundtrip_" + std::to_string(::getpid()) + ".csv";
  otter::write_trajectory_csv(path, t);
  EXPECT_EQ(otter::read_trajectory_csv(path).rows.size(), 4u);
  std::remove(path.c_str());
  EXPECT_THROW(otter::write_trajectory_csv("/nonexistent/dir/x.csv", t), otter::TrajectoryCsvError);
}

TEST(ReferenceCsv, TrajectoryStep) {
  std::string text = kHeader + "\n";
  for (int i = 0; i < 5; ++i) text += std::to_string(i) + "," + std::to_string(0.05 * i) + ",0,0,0,0,0,0,0,0,0,0,0,0,0,0,0,0\n";
  EXPECT_DOUBLE_EQ(otter::trajectory_step(parse(text)), 0.05);
  // Not constant: row k = 3 (line 5) jumps.
  otter::Trajectory t = parse(text, "steps.csv");
  t.rows[3].t += 0.001;
  try {
    otter::trajectory_step(t);
    FAIL() << "no exception";
  } catch (const otter::TrajectoryCsvError& e) {
    EXPECT_HAS(e.what(), "steps.csv:5:");
    EXPECT_HAS(e.what(), "'t'");
  }
  // k not 0, 1, 2, ...
  t = parse(text, "steps.csv");
  t.rows[2].k = 7;
  EXPECT_THROW(otter::trajectory_step(t), otter::TrajectoryCsvError);
  // Non-positive step.
  t = parse(text, "steps.csv");
  t.rows[1].t = 0.0;
  EXPECT_THROW(otter::trajectory_step(t), otter::TrajectoryCsvError);
}

TEST(ReferenceCsv, ReplayReportsTheStepThatBlewUp) {
  const otter::OtterModel md = otter::make_model();
  otter::Trajectory t;
  t.source = "blow.csv";
  for (int i = 0; i < 6; ++i) {
    otter::TrajectoryRow r;
    r.k = i;
    r.t = 0.05 * i;
    r.n_cmd[0] = r.n_cmd[1] = 50;
    t.rows.push_back(r);
  }
  otter::ReplayOptions opts;
  // A sane run first.
  EXPECT_NO_THROW(otter::replay_trajectory<double>(md, t, opts));
  // Huge initial surge speed: drag u^2 overflows in the first step.
  t.rows[0].nu[0] = 1e200;
  try {
    otter::replay_trajectory<double>(md, t, opts);
    FAIL() << "no exception";
  } catch (const otter::ReplayError& e) {
    EXPECT_HAS(e.what(), "blow.csv");
    EXPECT_HAS(e.what(), "step 0");
  }
  // Only representable in double: float rejects the initial state itself.
  EXPECT_THROW(otter::replay_trajectory<float>(md, t, opts), otter::ReplayError);
  // Bad options.
  t.rows[0].nu[0] = 0;
  opts.substeps = 0;
  EXPECT_THROW(otter::replay_trajectory<double>(md, t, opts), std::invalid_argument);
  opts.substeps = 1;
  opts.V_c = std::nan("");
  EXPECT_THROW(otter::replay_trajectory<double>(md, t, opts), std::invalid_argument);
}

}  // namespace
