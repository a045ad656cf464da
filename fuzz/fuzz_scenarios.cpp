// The scenario CSV reader (otter_eval --scenarios). Documented error: otter::eval::EvalError.
// Property: every episode of a file that passes check_suite lies in the operating area.
#include <cmath>
#include <cstdint>
#include <string>

#include "fuzz_util.hpp"
#include "otter/eval/suite.hpp"

extern "C" int LLVMFuzzerTestOneInput(const std::uint8_t* data, std::size_t size) {
  const std::string text(reinterpret_cast<const char*>(data), size);
  static const otter::TaskConfig task{};  // the built-in defaults (case 3, measured current)
  try {
    const otter::eval::Suite s = otter::eval::parse_scenarios_csv(text, "fuzz.csv");
    otter::eval::check_suite(s, task);
    for (const auto& ep : s.episodes) {
      const auto& i = ep.init;
      if (!(i.x0 >= task.world.x_min && i.x0 <= task.world.x_max && i.y0 >= task.world.y_min &&
            i.y0 <= task.world.y_max && std::isfinite(i.psi0) && std::isfinite(i.u0)))
        otter::fuzz::finding("check_suite passed a start outside the operating area or not finite");
    }
  } catch (const otter::eval::EvalError& e) {
    otter::fuzz::expect_clear(e);
  }
  return 0;
}
