#include "otter/vec_env.hpp"

namespace otter {
namespace {

std::string map_problem(const std::vector<int>& index, const std::vector<float>& sign, int dim, const char* what) {
  const std::string w(what);
  if (static_cast<int>(index.size()) != dim || static_cast<int>(sign.size()) != dim)
    return w + "_index and " + w + "_sign need " + std::to_string(dim) + " entries, got " +
           std::to_string(index.size()) + " and " + std::to_string(sign.size());
  for (int i = 0; i < dim; ++i) {
    const int j = index[i];
    if (j < 0 || j >= dim) return w + "_index[" + std::to_string(i) + "] = " + std::to_string(j) + " is out of range";
    if (index[j] != i) return w + "_index is not an involution at " + std::to_string(i);
    if (!(sign[i] == 1.0f || sign[i] == -1.0f)) return w + "_sign[" + std::to_string(i) + "] is not +1 or -1";
    if (sign[i] != sign[j]) return w + "_sign differs between the swapped entries " + std::to_string(i) + " and " + std::to_string(j);
  }
  return "";
}

}  // namespace

std::string mirror_problem(const Mirror& m, int obs_dim, int act_dim) {
  std::string p = map_problem(m.obs_index, m.obs_sign, obs_dim, "obs");
  if (p.empty()) p = map_problem(m.act_index, m.act_sign, act_dim, "act");
  return p;
}

}  // namespace otter
