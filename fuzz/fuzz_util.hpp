// Shared by the fuzz targets (fuzz/fuzz_*.cpp). Each target defines LLVMFuzzerTestOneInput: built
// with clang's -fsanitize=fuzzer by scripts/fuzz.sh, or with fuzz/replay_main.cpp as a plain
// program that runs the committed corpus and regression inputs under ctest (fuzz.replay.*).
//
// What counts as a finding: a crash or sanitizer report, an exception other than the input's
// documented error type (those escape LLVMFuzzerTestOneInput and abort), a documented error with
// an empty message, or a broken property (finding()).
#pragma once

#include <cstdio>
#include <cstdlib>
#include <exception>
#include <string>

namespace otter::fuzz {

[[noreturn]] inline void finding(const std::string& what) {
  std::fprintf(stderr, "fuzz finding: %s\n", what.c_str());
  std::abort();
}

// A documented error must say what is wrong.
inline void expect_clear(const std::exception& e) {
  if (e.what() == nullptr || e.what()[0] == '\0') finding("an error with an empty message");
}

}  // namespace otter::fuzz
