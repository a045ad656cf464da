// Scenario CSV files: one episode per row (see otter/eval/suite.hpp for the format).
#include "otter/eval/suite.hpp"

#include <cctype>
#include <cmath>
#include <cstdint>
#include <cstdlib>
#include <fstream>
#include <map>
#include <sstream>
#include <string>
#include <vector>

#include "util.hpp"

namespace otter::eval {

using namespace detail;

namespace {

std::string trim(const std::string& s) {
  std::size_t a = 0, b = s.size();
  while (a < b && std::isspace(static_cast<unsigned char>(s[a]))) ++a;
  while (b > a && std::isspace(static_cast<unsigned char>(s[b - 1]))) --b;
  return s.substr(a, b - a);
}

std::vector<std::string> split_commas(const std::string& line) {
  std::vector<std::string> out;
  std::string cur;
  for (char c : line) {
    if (c == ',') {
      out.push_back(cur);
      cur.clear();
    } else {
      cur += c;
    }
  }
  out.push_back(cur);
  return out;
}

}  // namespace

Suite parse_scenarios_csv(const std::string& text, const std::string& source) {
  static const char* kRequired[6] = {"x0", "y0", "psi0_deg", "u0", "current_speed", "current_dir_deg"};
  Suite suite;
  suite.name = "scenarios";
  suite.description = "scenarios from " + source;
  auto fail = [&](int line, int col, const std::string& msg) -> EvalError {
    return EvalError(source + ":" + std::to_string(line) + ":" + std::to_string(col) + ": " + msg);
  };
  std::istringstream in(text);
  std::string raw;
  int line_no = 0;
  std::vector<int> field_of;  // field index -> 0..5 required, 6 = seed
  std::vector<std::string> header;
  bool have_header = false;
  while (std::getline(in, raw)) {
    ++line_no;
    if (!raw.empty() && raw.back() == '\r') raw.pop_back();
    const std::string t = trim(raw);
    if (t.empty() || t[0] == '#') continue;
    std::vector<std::string> f = split_commas(raw);
    for (auto& x : f) x = trim(x);
    if (!have_header) {
      have_header = true;
      header = f;
      int pos[7] = {-1, -1, -1, -1, -1, -1, -1};
      for (std::size_t c = 0; c < f.size(); ++c) {
        int id = -1;
        for (int r = 0; r < 6; ++r)
          if (f[c] == kRequired[r]) id = r;
        if (f[c] == "seed") id = 6;
        if (id < 0)
          throw fail(line_no, static_cast<int>(c) + 1,
                     "unknown column '" + f[c] +
                         "' (expected x0,y0,psi0_deg,u0,current_speed,current_dir_deg and optionally seed)");
        if (pos[id] >= 0) throw fail(line_no, static_cast<int>(c) + 1, "duplicate column '" + f[c] + "'");
        pos[id] = static_cast<int>(c);
        field_of.push_back(id);
      }
      for (int r = 0; r < 6; ++r)
        if (pos[r] < 0)
          throw fail(line_no, static_cast<int>(f.size()) + 1, std::string("missing column '") + kRequired[r] + "'");
      continue;
    }
    if (f.size() != header.size()) {
      const int col = static_cast<int>(std::min(f.size(), header.size())) + 1;
      throw fail(line_no, col,
                 "expected " + std::to_string(header.size()) + " fields, got " + std::to_string(f.size()));
    }
    Scenario s;
    s.line = line_no;
    s.group = suite.name;
    s.start = static_cast<int>(suite.episodes.size()) + 1;
    double v[6] = {0, 0, 0, 0, 0, 0};
    for (std::size_t c = 0; c < f.size(); ++c) {
      const int id = field_of[c];
      const int col = static_cast<int>(c) + 1;
      const std::string& cell = f[c];
      const std::string where = "column '" + header[c] + "': ";
      if (cell.empty()) throw fail(line_no, col, where + "empty value");
      if (id == 6) {
        std::size_t used = 0;
        unsigned long long sv = 0;
        bool ok = cell[0] != '-' && cell[0] != '+';
        try {
          sv = std::stoull(cell, &used, 10);
        } catch (...) {
          ok = false;
        }
        if (!ok || used != cell.size()) throw fail(line_no, col, where + "'" + cell + "' is not a non-negative integer");
        s.seed = static_cast<std::uint64_t>(sv);
        continue;
      }
      std::size_t used = 0;
      double d = 0;
      bool ok = true;
      try {
        d = std::stod(cell, &used);
      } catch (...) {
        ok = false;
      }
      if (!ok || used != cell.size()) throw fail(line_no, col, where + "'" + cell + "' is not a number");
      if (!std::isfinite(d)) throw fail(line_no, col, where + "'" + cell + "' is not finite");
      if (id == 4 && d < 0) throw fail(line_no, col, where + "current speed must be >= 0");
      v[id] = d;
    }
    s.init = EpisodeInit{v[0], v[1], rad(v[2]), v[3], v[4], rad(v[5])};
    suite.episodes.push_back(s);
  }
  if (!have_header) throw fail(std::max(line_no, 1), 1, "no header line (expected x0,y0,psi0_deg,u0,current_speed,current_dir_deg)");
  if (suite.episodes.empty()) throw fail(line_no + 1, 1, "no episodes after the header");
  return suite;
}

Suite load_scenarios_csv(const std::string& path) {
  std::ifstream f(path, std::ios::binary);
  if (!f) throw EvalError(path + ": cannot open scenario file");
  std::ostringstream ss;
  ss << f.rdbuf();
  return parse_scenarios_csv(ss.str(), path);
}

}  // namespace otter::eval
