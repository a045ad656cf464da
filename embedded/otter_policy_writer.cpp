// Writing exported policies: see otter_policy_writer.h; the format is in docs/export.md.
#include "otter_policy_writer.h"

#include <cstdio>
#include <cstring>
#include <utility>

namespace otter_policy {
namespace {

struct Writer {
  std::vector<unsigned char> b;
  void le(std::uint64_t v, int bytes) {
    for (int i = 0; i < bytes; ++i) b.push_back(static_cast<unsigned char>(v >> (8 * i)));
  }
  void u32(std::uint32_t v) { le(v, 4); }
  void i64(std::int64_t v) { le(static_cast<std::uint64_t>(v), 8); }
  void f64(double d) {
    std::uint64_t u;
    std::memcpy(&u, &d, sizeof u);
    le(u, 8);
  }
  void f32(float f) {
    std::uint32_t u;
    std::memcpy(&u, &f, sizeof u);
    le(u, 4);
  }
  void str(const std::string& s) {
    u32(static_cast<std::uint32_t>(s.size()));
    b.insert(b.end(), s.begin(), s.end());
  }
};

// A literal that reads back as exactly `v`: %.9g for float, %.17g for double, with a '.0' where
// the digits alone would be an integer literal.
std::string literal(double v, bool is_float) {
  char buf[64];
  std::snprintf(buf, sizeof buf, is_float ? "%.9g" : "%.17g", v);
  std::string s = buf;
  if (s.find_first_of(".eEn") == std::string::npos) s += ".0";  // n: nan/inf never get here
  return is_float ? s + "f" : s;
}

std::string short_number(double v) {
  char buf[32];
  std::snprintf(buf, sizeof buf, "%g", v);
  return buf;
}

template <class T>
void array(std::string& out, const char* type, const std::string& name, const std::vector<T>& v,
           const std::string& comment) {
  out += "// " + comment + "\n";
  out += "static const " + std::string(type) + " " + name + "[" + std::to_string(v.size()) + "] = {";
  for (std::size_t i = 0; i < v.size(); ++i) {
    out += (i % (sizeof(T) == sizeof(float) ? 8 : 4) == 0) ? "\n    " : " ";
    out += literal(static_cast<double>(v[i]), sizeof(T) == sizeof(float));
    out += ",";
  }
  out += "\n};\n";
}

std::string quoted(const std::string& s) {
  std::string q = "\"";
  for (unsigned char c : s) {
    if (c == '"' || c == '\\') {
      q += '\\';
      q += static_cast<char>(c);
    } else if (c < 0x20 || c >= 0x7f) {
      char buf[8];
      std::snprintf(buf, sizeof buf, "\\%03o", c);
      q += buf;
    } else {
      q += static_cast<char>(c);
    }
  }
  return q + "\"";
}

}  // namespace

PolicyView PolicyData::view() const {
  PolicyView v;
  v.obs_dim = obs_dim;
  v.act_dim = act_dim;
  v.num_hidden = static_cast<std::uint32_t>(hidden.size());
  for (std::size_t l = 0; l < hidden.size() && l < static_cast<std::size_t>(kMaxHiddenLayers); ++l)
    v.hidden[l] = hidden[l];
  v.activation = activation;
  v.norm_obs = norm_obs;
  v.mirror = mirror;
  v.obs_clip = obs_clip;
  v.norm_eps = norm_eps;
  v.norm_mean = norm_mean.empty() ? nullptr : norm_mean.data();
  v.norm_var = norm_var.empty() ? nullptr : norm_var.data();
  for (std::size_t l = 0; l < weight.size() && l <= static_cast<std::size_t>(kMaxHiddenLayers); ++l) {
    v.weight[l] = weight[l].data();
    v.bias[l] = l < bias.size() ? bias[l].data() : nullptr;
  }
  v.obs = obs;
  v.action = action;
  v.global_step = global_step;
  v.config_name = config_name.c_str();
  v.source = source.c_str();
  return v;
}

std::vector<unsigned char> encode_binary(const PolicyData& p) {
  Writer w;
  w.b.insert(w.b.end(), kMagic, kMagic + 8);
  w.u32(kFormatVersion);
  w.u32(0);  // file size, patched below
  w.u32(p.obs_dim);
  w.u32(p.act_dim);
  w.u32(static_cast<std::uint32_t>(p.hidden.size()));
  w.u32(static_cast<std::uint32_t>(p.activation));
  w.u32((p.norm_obs ? 1u : 0u) | (p.obs.measured_current ? 2u : 0u) | (p.mirror ? 4u : 0u));
  for (std::uint32_t h : p.hidden) w.u32(h);
  w.f64(p.obs_clip);
  w.f64(p.norm_eps);
  for (std::uint32_t i = 0; i < p.obs_dim; ++i) w.f64(i < p.norm_mean.size() ? p.norm_mean[i] : 0.0);
  for (std::uint32_t i = 0; i < p.obs_dim; ++i) w.f64(i < p.norm_var.size() ? p.norm_var[i] : 1.0);
  for (std::size_t l = 0; l < p.weight.size(); ++l) {
    for (float x : p.weight[l]) w.f32(x);
    for (float x : p.bias[l]) w.f32(x);
  }
  const ObsConstants& c = p.obs;
  w.f64(c.control_period_s);
  w.u32(c.max_steps);
  for (double k : {c.x_d, c.y_d, c.psi_d, c.inv_pos, c.inv_u, c.inv_v, c.inv_r, c.inv_e_d, c.inv_current_speed,
                   c.current_dir_center, c.inv_current_dir})
    w.f64(k);
  w.f64(p.action.n_max);
  w.f64(p.action.n_min);
  w.i64(p.global_step);
  w.str(p.config_name);
  w.str(p.source);
  const std::uint32_t size = static_cast<std::uint32_t>(w.b.size() + 8);
  for (int i = 0; i < 4; ++i) w.b[12 + i] = static_cast<unsigned char>(size >> (8 * i));
  const std::uint64_t sum = fnv1a64(w.b.data(), w.b.size());
  w.le(sum, 8);
  return w.b;
}

std::string header_source(const PolicyData& p, const std::string& ns, const std::string& header_name) {
  const ObsConstants& c = p.obs;
  std::string hidden;
  for (std::size_t l = 0; l < p.hidden.size(); ++l) hidden += (l ? "x" : "") + std::to_string(p.hidden[l]);
  std::string o;
  o += "// " + header_name + ": the otter-dock docking policy '" + p.config_name + "' as C++ arrays, written by\n";
  o += "// otter_export (format version " + std::to_string(kFormatVersion) + ") from " + p.source + ", trained for " +
       std::to_string(p.global_step) + " env steps.\n";
  o += "// Actor " + std::to_string(p.obs_dim) + " -> " + hidden + " (" +
       (p.activation == Activation::tanh ? "tanh" : "relu") + ") -> " + std::to_string(p.act_dim) +
       ", observation " + (c.measured_current ? "x2" : "x1") + ", one tick per " + short_number(c.control_period_s) +
       " s.\n";
  o += "// Include it in one translation unit and run it with otter_policy.h (docs/export.md):\n";
  o += "//   otter_policy::Policy policy;\n";
  o += "//   otter_policy::Error err;\n";
  o += "//   if (policy.load_view(" + ns + "::view(), &err) != otter_policy::Status::ok) { /* err.message */ }\n";
  o += "#pragma once\n\n#include \"otter_policy.h\"\n\nnamespace " + ns + " {\n\n";
  array(o, "double", "kNormMean", p.norm_mean, "observation normaliser: running mean (obs_dim)");
  array(o, "double", "kNormVar", p.norm_var, "observation normaliser: running population variance (obs_dim)");
  for (std::size_t l = 0; l < p.weight.size(); ++l) {
    const std::size_t out = p.bias[l].size(), in = out ? p.weight[l].size() / out : 0;
    const std::string L = std::to_string(l);
    array(o, "float", "kWeight" + L, p.weight[l],
          "layer " + L + ": " + std::to_string(in) + " inputs x " + std::to_string(out) +
              " outputs, input-major (weight[i * " + std::to_string(out) + " + o])");
    array(o, "float", "kBias" + L, p.bias[l], "layer " + L + ": bias (" + std::to_string(out) + ")");
  }
  o += "\ninline otter_policy::PolicyView view() {\n  otter_policy::PolicyView v;\n";
  o += "  v.obs_dim = " + std::to_string(p.obs_dim) + ";\n";
  o += "  v.act_dim = " + std::to_string(p.act_dim) + ";\n";
  o += "  v.num_hidden = " + std::to_string(p.hidden.size()) + ";\n";
  for (std::size_t l = 0; l < p.hidden.size(); ++l)
    o += "  v.hidden[" + std::to_string(l) + "] = " + std::to_string(p.hidden[l]) + ";\n";
  o += std::string("  v.activation = otter_policy::Activation::") +
       (p.activation == Activation::tanh ? "tanh" : "relu") + ";\n";
  o += std::string("  v.norm_obs = ") + (p.norm_obs ? "true" : "false") + ";\n";
  if (p.mirror) o += "  v.mirror = true;\n";
  o += "  v.obs_clip = " + literal(p.obs_clip, false) + ";\n";
  o += "  v.norm_eps = " + literal(p.norm_eps, false) + ";\n";
  o += "  v.norm_mean = kNormMean;\n  v.norm_var = kNormVar;\n";
  for (std::size_t l = 0; l < p.weight.size(); ++l) {
    const std::string L = std::to_string(l);
    o += "  v.weight[" + L + "] = kWeight" + L + ";\n  v.bias[" + L + "] = kBias" + L + ";\n";
  }
  o += "  v.obs.control_period_s = " + literal(c.control_period_s, false) + ";  // [s]\n";
  o += "  v.obs.max_steps = " + std::to_string(c.max_steps) + ";\n";
  o += std::string("  v.obs.measured_current = ") + (c.measured_current ? "true" : "false") + ";\n";
  const std::pair<const char*, double> consts[] = {
      {"x_d", c.x_d}, {"y_d", c.y_d}, {"psi_d", c.psi_d}, {"inv_pos", c.inv_pos}, {"inv_u", c.inv_u},
      {"inv_v", c.inv_v}, {"inv_r", c.inv_r}, {"inv_e_d", c.inv_e_d}, {"inv_current_speed", c.inv_current_speed},
      {"current_dir_center", c.current_dir_center}, {"inv_current_dir", c.inv_current_dir}};
  for (const auto& [name, value] : consts) o += std::string("  v.obs.") + name + " = " + literal(value, false) + ";\n";
  o += "  v.action.n_max = " + literal(p.action.n_max, false) + ";  // [rad/s]\n";
  o += "  v.action.n_min = " + literal(p.action.n_min, false) + ";  // [rad/s]\n";
  o += "  v.global_step = " + std::to_string(p.global_step) + ";\n";
  o += "  v.config_name = " + quoted(p.config_name) + ";\n";
  o += "  v.source = " + quoted(p.source) + ";\n";
  o += "  return v;\n}\n\n}  // namespace " + ns + "\n";
  return o;
}

std::string identifier(const std::string& s) {
  std::string id;
  for (char ch : s) {
    const bool ok = (ch >= 'a' && ch <= 'z') || (ch >= 'A' && ch <= 'Z') || (ch >= '0' && ch <= '9') || ch == '_';
    id += ok ? ch : '_';
  }
  if (id.empty()) return "policy";
  if (id[0] >= '0' && id[0] <= '9') id = "_" + id;
  return id;
}

}  // namespace otter_policy
