// Test helpers that run otter-dock's command-line tools as child processes (POSIX).
#pragma once

#include <sys/wait.h>
#include <unistd.h>

#include <cstdio>
#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <string>
#include <utility>
#include <vector>

namespace otter::test_util {

// Starts `exe args...` with stdout and stderr to `log` and the environment variables `env` set in
// the child. Returns the pid.
inline pid_t spawn_process(const std::string& exe, const std::vector<std::string>& args, const std::filesystem::path& log,
                           const std::vector<std::pair<std::string, std::string>>& env = {}) {
  pid_t pid = ::fork();
  if (pid == 0) {
    FILE* f = std::fopen(log.c_str(), "w");
    if (f) ::dup2(::fileno(f), 2), ::dup2(::fileno(f), 1);
    for (const auto& [k, v] : env) ::setenv(k.c_str(), v.c_str(), 1);
    std::vector<char*> argv{const_cast<char*>(exe.c_str())};
    for (const auto& a : args) argv.push_back(const_cast<char*>(a.c_str()));
    argv.push_back(nullptr);
    ::execv(exe.c_str(), argv.data());
    ::_exit(127);
  }
  return pid;
}

// The child's exit status, or 128 + the signal that ended it.
inline int wait_exit(pid_t pid) {
  int st = 0;
  ::waitpid(pid, &st, 0);
  return WIFEXITED(st) ? WEXITSTATUS(st) : 128 + WTERMSIG(st);
}

// Data rows of a CSV file with a header line (-1 if it cannot be read).
inline int csv_rows(const std::filesystem::path& p) {
  std::ifstream in(p);
  std::string line;
  int n = -1;  // header
  while (std::getline(in, line)) ++n;
  return n;
}

}  // namespace otter::test_util
