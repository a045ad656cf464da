// Writing exported policies (otter_export; not needed on the boat): an owning PolicyData, its
// binary file (format version kFormatVersion, docs/export.md) and its C++ header of arrays.
// Standard library only, like otter_policy.h; uses std::vector and std::string.
#pragma once

#include <cstdint>
#include <string>
#include <vector>

#include "otter_policy.h"

namespace otter_policy {

// A whole policy, owning its arrays. weight[l] is input-major (width(l) x width(l + 1), see
// PolicyView), bias[l] has width(l + 1) entries; hidden.size() hidden layers.
struct PolicyData {
  std::uint32_t obs_dim = 0, act_dim = kActDim;
  std::vector<std::uint32_t> hidden;
  Activation activation = Activation::tanh;
  bool norm_obs = false;
  bool mirror = false;  // PolicyView::mirror
  double obs_clip = 0, norm_eps = 0;
  std::vector<double> norm_mean, norm_var;  // obs_dim each
  std::vector<std::vector<float>> weight, bias;  // hidden.size() + 1 layers
  ObsConstants obs;
  ActionMap action;
  std::int64_t global_step = 0;
  std::string config_name, source;

  // A view of these arrays (valid while this object lives and is not changed).
  PolicyView view() const;
};

// The binary file's bytes (little-endian, checksummed). The data are not checked here: load the
// result (Policy::load_bytes) to check them.
std::vector<unsigned char> encode_binary(const PolicyData& p);

// A C++17 header defining namespace `ns` (a C++ identifier) with the policy as `static const`
// arrays and `inline otter_policy::PolicyView view()`: include it in one translation unit and
// call Policy::load_view(ns::view(), &err). Numbers are printed so that they read back exactly
// (floats with 9 significant digits, doubles with 17). `header_name` goes into the comment.
std::string header_source(const PolicyData& p, const std::string& ns, const std::string& header_name);

// `s` made into a C++ identifier: letters, digits and '_' kept, anything else '_', a leading
// digit prefixed with '_' ("case3-dvl" -> "case3_dvl"; "" -> "policy").
std::string identifier(const std::string& s);

}  // namespace otter_policy
