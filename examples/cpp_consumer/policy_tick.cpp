// One control tick of an exported policy through the installed package's OtterDock::policy
// (otter_policy.h alone: no LibTorch, Eigen or OpenMP).
//
//   policy_tick POLICY.bin
//
// Prints the propeller commands for a boat 8 m north of the dock heading south at 1 m/s; exit
// status 0 when the policy loads and the commands are finite.
#include <cmath>
#include <cstdio>

#include "otter_policy.h"

int main(int argc, char** argv) {
  if (argc != 2) {
    std::fprintf(stderr, "usage: policy_tick POLICY.bin\n");
    return 2;
  }
  otter_policy::Policy policy;
  otter_policy::Error err;
  if (policy.load_file(argv[1], &err) != otter_policy::Status::ok) {
    std::fprintf(stderr, "policy_tick: %s\n", err.message);
    return 1;
  }
  otter_policy::Measurement m;
  m.x = 8.0;
  m.psi = 3.14159265358979;
  m.u = 1.0;
  m.current_dir = policy.current_dir_center();
  otter_policy::PropellerCommand cmd;
  if (policy.control(m, cmd) != otter_policy::Status::ok) return 1;
  std::printf("policy '%s': n_left %.3f rad/s, n_right %.3f rad/s\n", policy.config_name(), cmd.left, cmd.right);
  return std::isfinite(cmd.left) && std::isfinite(cmd.right) ? 0 : 1;
}
