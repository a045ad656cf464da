// The TOML config loader with --set overrides. Input: TOML text, then optionally NUL-separated
// overrides ("table.key=value"). Documented error: otter::ConfigError. Properties: a config that
// loads and validates prints as TOML that parses back to the same config (to_toml's contract).
#include <cstdint>
#include <string>
#include <vector>

#include "fuzz_util.hpp"
#include "otter/config.hpp"

extern "C" int LLVMFuzzerTestOneInput(const std::uint8_t* data, std::size_t size) {
  const std::string in(reinterpret_cast<const char*>(data), size);
  std::vector<std::string> parts;
  std::size_t start = 0;
  for (;;) {
    const std::size_t nul = in.find('\0', start);
    parts.push_back(in.substr(start, nul == std::string::npos ? std::string::npos : nul - start));
    if (nul == std::string::npos) break;
    start = nul + 1;
  }
  otter::RunConfig cfg;
  try {
    cfg = otter::parse_run_config(parts[0], "fuzz.toml");
    for (std::size_t i = 1; i < parts.size(); ++i) otter::apply_override(cfg, parts[i]);
    otter::validate(cfg);
  } catch (const otter::ConfigError& e) {
    otter::fuzz::expect_clear(e);
    return 0;
  }
  const std::string text = otter::to_toml(cfg);
  otter::RunConfig again;
  try {
    again = otter::parse_run_config(text, "to_toml");
  } catch (const otter::ConfigError& e) {
    otter::fuzz::finding(std::string("to_toml wrote a config that does not parse back: ") + e.what() + "\n" + text);
  }
  if (!(again == cfg)) otter::fuzz::finding("to_toml round trip changed the config:\n" + text);
  return 0;
}
