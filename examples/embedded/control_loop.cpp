// control_loop: an example docking control loop for the boat, built on the exported policy and
// nothing else (otter_policy.h and the C++ standard library; no LibTorch, Eigen or OpenMP).
//
//   control_loop POLICY.bin [--realtime] < measurements.txt > commands.txt
//   control_loop_case3_dvl [--realtime] < ...      (the policy compiled in from its header: built
//                                                   with -DOTTER_POLICY_HEADER="case3_dvl.h"
//                                                   -DOTTER_POLICY_NAMESPACE=case3_dvl)
//
// Input: one measurement per control tick and line, whitespace-separated ('#' lines skipped):
//   x y psi u v r [V_c beta_c]      [m, m, rad, m/s, m/s, rad/s, m/s, rad]
// in the frames of otter_policy::Measurement (NED, the dock's coordinates; u, v over ground in
// the body frame; beta_c the direction the current flows towards). V_c and beta_c are required
// by policies that observe the current (x2) and ignored by the others.
// Output: one line per tick, "tick n_left n_right" [rad/s] (first line a '#' header).
// The tick counter, the observation's step entry, starts at 0 with the first measurement.
// --realtime paces the loop at the policy's control period (0.05 s, 20 Hz, for case 3), as the
// boat's loop runs; without it each line is handled as soon as it is read (replaying a log).
// At the end, stderr gets the number of ticks and the time control() took per tick.
//
// On the boat, replace read_measurement() by the sensor driver (GNSS/RTK position, compass
// heading, DVL velocities and current, gyro yaw rate) and write_command() by the propeller
// driver. A tick whose measurement is unusable (a malformed line here, a non-finite value) stops
// both propellers for that tick, reports it and goes on; the exit status is then 1.
#include <chrono>
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <thread>

#include "otter_policy.h"
#ifdef OTTER_POLICY_HEADER
#include OTTER_POLICY_HEADER
#endif

namespace {

// One line of stdin into `m` (not m.step). Returns 1 for a measurement, 0 at the end of input,
// -1 for a line that is not one (message in `why`).
int read_measurement(const otter_policy::Policy& policy, otter_policy::Measurement& m, char* why, std::size_t cap) {
  char line[1024];
  for (;;) {
    if (!std::fgets(line, sizeof line, stdin)) return 0;
    const char* p = line;
    while (*p == ' ' || *p == '\t') ++p;
    if (*p == '#' || *p == '\n' || *p == '\r' || *p == '\0') continue;
    double v[8];
    int n = 0;
    for (; n < 8; ++n) {
      char* end = nullptr;
      v[n] = std::strtod(p, &end);
      if (end == p) break;
      p = end;
    }
    while (*p == ' ' || *p == '\t' || *p == '\r' || *p == '\n') ++p;
    const int need = policy.measured_current() ? 8 : 6;
    if (*p != '\0' || (n != 6 && n != 8) || n < need) {
      std::snprintf(why, cap, "expected %d numbers (x y psi u v r%s), got %d%s", need,
                    need == 8 ? " V_c beta_c" : " [V_c beta_c]", n, *p ? " and text" : "");
      return -1;
    }
    m.x = v[0];
    m.y = v[1];
    m.psi = v[2];
    m.u = v[3];
    m.v = v[4];
    m.r = v[5];
    m.current_speed = n == 8 ? v[6] : 0.0;
    m.current_dir = n == 8 ? v[7] : policy.current_dir_center();
    return 1;
  }
}

void write_command(int tick, const otter_policy::PropellerCommand& cmd) {
  std::printf("%d %.9g %.9g\n", tick, static_cast<double>(cmd.left), static_cast<double>(cmd.right));
}

}  // namespace

int main(int argc, char** argv) {
  bool realtime = false;
  const char* path = nullptr;
  for (int i = 1; i < argc; ++i) {
    if (std::strcmp(argv[i], "--realtime") == 0) realtime = true;
    else if (!path && argv[i][0] != '-') path = argv[i];
    else {
      std::fprintf(stderr, "control_loop: unknown argument '%s'\n", argv[i]);
      return 2;
    }
  }
  otter_policy::Policy policy;
  otter_policy::Error err;
#ifdef OTTER_POLICY_HEADER
  if (path) {
    std::fprintf(stderr, "control_loop: this build has its policy compiled in; no file argument\n");
    return 2;
  }
  const otter_policy::Status loaded = policy.load_view(OTTER_POLICY_NAMESPACE::view(), &err);
#else
  if (!path) {
    std::fprintf(stderr, "usage: control_loop POLICY.bin [--realtime] < measurements > commands\n");
    return 2;
  }
  const otter_policy::Status loaded = policy.load_file(path, &err);
#endif
  if (loaded != otter_policy::Status::ok) {
    std::fprintf(stderr, "control_loop: %s\n", err.message);
    return 1;
  }
  const double h = policy.control_period_s();
  std::printf("# policy '%s' (%s), one tick per %g s; tick n_left n_right [rad/s]\n", policy.config_name(),
              policy.measured_current() ? "x2: measures the current" : "x1", h);

  using clock = std::chrono::steady_clock;
  const auto period = std::chrono::duration_cast<clock::duration>(std::chrono::duration<double>(h));
  auto next = clock::now();
  double total_us = 0, max_us = 0;
  int ticks = 0, bad = 0;
  otter_policy::Measurement m;
  char why[160];
  for (;;) {
    const int got = read_measurement(policy, m, why, sizeof why);
    if (got == 0) break;
    otter_policy::PropellerCommand cmd;  // 0, 0: stopped
    if (got < 0) {
      std::fprintf(stderr, "control_loop: tick %d: %s: propellers stopped\n", ticks, why);
      ++bad;
    } else {
      m.step = ticks;
      const auto t0 = clock::now();
      const otter_policy::Status s = policy.control(m, cmd);
      const double us = std::chrono::duration<double, std::micro>(clock::now() - t0).count();
      total_us += us;
      max_us = us > max_us ? us : max_us;
      if (s != otter_policy::Status::ok) {
        std::fprintf(stderr, "control_loop: tick %d: %s: propellers stopped\n", ticks, otter_policy::status_name(s));
        ++bad;
      }
    }
    write_command(ticks, cmd);
    std::fflush(stdout);
    ++ticks;
    if (realtime) {
      next += period;
      std::this_thread::sleep_until(next);
    }
  }
  std::fprintf(stderr, "control_loop: %d ticks, control() %.2f us per tick on average, %.2f us at most%s\n", ticks,
               ticks ? total_us / ticks : 0.0, max_us, bad ? "; some ticks stopped the propellers" : "");
  return bad ? 1 : 0;
}
