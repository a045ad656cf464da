#include "otter/batch_state.hpp"

#include <cmath>
#include <stdexcept>

namespace otter {

template <class T>
void BatchState<T>::resize(int n) {
  if (n < 0) throw std::invalid_argument("BatchState: negative size");
  n_ = n;
  cap_ = padded_size(n);
  for (auto* group : {eta, nu}) {
    for (int k = 0; k < 6; ++k) group[k].assign(cap_, T(0));
  }
  for (int k = 0; k < 2; ++k) {
    n_act[k].assign(cap_, T(0));
    n_cmd[k].assign(cap_, T(0));
  }
  cur_n.assign(cap_, T(0));
  cur_e.assign(cap_, T(0));
  nonfinite.assign(cap_, 0);
}

template <class T>
void BatchState<T>::set_current(int i, double V_c, double beta_c) {
  cur_n[i] = static_cast<T>(V_c * std::cos(beta_c));
  cur_e[i] = static_cast<T>(V_c * std::sin(beta_c));
}

template <class T>
void BatchState<T>::set_vessel(int i, const VesselState& s) {
  if (i < 0 || i >= n_) throw std::out_of_range("BatchState::set_vessel: index out of range");
  for (int k = 0; k < 6; ++k) {
    eta[k][i] = static_cast<T>(s.eta[k]);
    nu[k][i] = static_cast<T>(s.nu[k]);
  }
  n_act[0][i] = static_cast<T>(s.n_act[0]);
  n_act[1][i] = static_cast<T>(s.n_act[1]);
  nonfinite[i] = 0;
}

template <class T>
VesselState BatchState<T>::vessel(int i) const {
  if (i < 0 || i >= n_) throw std::out_of_range("BatchState::vessel: index out of range");
  VesselState s;
  for (int k = 0; k < 6; ++k) {
    s.eta[k] = eta[k][i];
    s.nu[k] = nu[k][i];
  }
  s.n_act[0] = n_act[0][i];
  s.n_act[1] = n_act[1][i];
  return s;
}

template struct BatchState<float>;
template struct BatchState<double>;

}  // namespace otter
