// Small file helpers shared by tests.
#pragma once

#include <sys/wait.h>
#include <unistd.h>

#include <cstdio>
#include <filesystem>
#include <fstream>
#include <sstream>
#include <string>

namespace otter::test_util {

// A fresh, empty directory <tmp>/<prefix>_<name>_<pid>.
inline std::filesystem::path fresh_temp_dir(const std::string& prefix, const std::string& name) {
  auto d = std::filesystem::temp_directory_path() / (prefix + "_" + name + "_" + std::to_string(::getpid()));
  std::filesystem::remove_all(d);
  std::filesystem::create_directories(d);
  return d;
}

// A shell command's exit status (-1 if it did not run or exit) and its stdout, with its stderr too
// unless `with_stderr` is false (then `cmd` may redirect stderr itself).
struct Cmd {
  int status;
  std::string output;
};
inline Cmd run_shell(const std::string& cmd, bool with_stderr = true) {
  Cmd r{-1, ""};
  FILE* p = ::popen((with_stderr ? cmd + " 2>&1" : cmd).c_str(), "r");
  if (!p) return r;
  char buf[4096];
  while (std::fgets(buf, sizeof buf, p)) r.output += buf;
  const int st = ::pclose(p);
  r.status = WIFEXITED(st) ? WEXITSTATUS(st) : -1;
  return r;
}

// The whole file as a string (empty if it cannot be read).
inline std::string slurp(const std::filesystem::path& p) {
  std::ifstream f(p, std::ios::binary);
  std::stringstream ss;
  ss << f.rdbuf();
  return ss.str();
}

// The Otter reference trajectories the tests replay: the full set in
// OTTER_SHARED_DIR/reference/otter (28 files of 60 s) when that folder exists, else the in-tree
// subset in OTTER_TEST_DATA_DIR/reference/otter (6 of them cut to their first 20 s; its README.md).
struct ReferenceSet {
  std::string dir;
  bool full;     // the shared full set, not the in-tree subset
  double t_end;  // s, t of the last row of every file
  static constexpr double kFullTEnd = 60.0, kSubsetTEnd = 20.0;
  std::string describe() const {
    return (full ? "full set, " : "in-tree subset (no full set at " + full_dir() + "), ") + dir;
  }
  static std::string full_dir() { return std::string(OTTER_SHARED_DIR) + "/reference/otter"; }
  static std::string subset_dir() { return std::string(OTTER_TEST_DATA_DIR) + "/reference/otter"; }
};
inline const ReferenceSet& reference_set() {
  static const ReferenceSet s = std::filesystem::is_directory(ReferenceSet::full_dir())
                                    ? ReferenceSet{ReferenceSet::full_dir(), true, ReferenceSet::kFullTEnd}
                                    : ReferenceSet{ReferenceSet::subset_dir(), false, ReferenceSet::kSubsetTEnd};
  return s;
}

}  // namespace otter::test_util
