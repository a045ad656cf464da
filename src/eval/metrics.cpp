// Per-episode metrics, the Wilson interval and the suite summary.
#include "otter/eval/metrics.hpp"

#include <algorithm>
#include <cmath>
#include <map>
#include <stdexcept>
#include <string>
#include <vector>

#include "util.hpp"

namespace otter::eval {

using namespace detail;

EpisodeMetrics compute_metrics(const Trajectory& traj, Outcome outcome, double h, double n_max, double n_min) {
  if (traj.empty()) throw std::invalid_argument("compute_metrics: empty trajectory");
  EpisodeMetrics m;
  m.outcome = outcome;
  m.steps = static_cast<int>(traj.size()) - 1;
  m.seconds = m.steps * h;
  const TrajRow& f = traj.back();
  m.final_e_d = f.e_d;
  m.final_x = f.x;
  m.final_y = f.y;
  m.final_u = f.u;
  m.final_abs_e_psi_deg = std::abs(deg(f.e_psi));
  m.time_to_dock = outcome == Outcome::docked ? m.seconds : kNaN;
  constexpr double kSatTol = 1e-3;  // rad/s
  int sat = 0;
  double sum = 0;
  for (int k = 1; k <= m.steps; ++k) {
    const TrajRow& r = traj[k];
    if (r.n_left >= n_max - kSatTol || r.n_left <= n_min + kSatTol || r.n_right >= n_max - kSatTol ||
        r.n_right <= n_min + kSatTol)
      ++sat;
    if (k >= 2) sum += std::abs(r.n_left - traj[k - 1].n_left) + std::abs(r.n_right - traj[k - 1].n_right);
  }
  m.saturated_fraction = m.steps > 0 ? static_cast<double>(sat) / m.steps : 0.0;
  m.mean_abs_dn_dt = m.steps >= 2 ? sum / (2.0 * (m.steps - 1) * h) : kNaN;
  for (const TrajRow& r : traj) m.max_abs_u = std::max(m.max_abs_u, std::abs(r.u));
  return m;
}

Interval wilson_interval(int k, int n, double z) {
  if (n <= 0) return {0.0, 1.0};
  if (k < 0 || k > n) throw std::invalid_argument("wilson_interval: need 0 <= k <= n");
  const double p = static_cast<double>(k) / n, z2 = z * z;
  const double denom = 1.0 + z2 / n;
  const double centre = (p + z2 / (2.0 * n)) / denom;
  const double half = z / denom * std::sqrt(p * (1.0 - p) / n + z2 / (4.0 * n * n));
  // Exact ends at k = 0 and k = n (avoid -1e-17 from rounding).
  return {k == 0 ? 0.0 : std::max(0.0, centre - half), k == n ? 1.0 : std::min(1.0, centre + half)};
}

Stat stat_of(std::vector<double> v) {
  v.erase(std::remove_if(v.begin(), v.end(), [](double x) { return !std::isfinite(x); }), v.end());
  Stat s{kNaN, kNaN, static_cast<int>(v.size())};
  if (v.empty()) return s;
  double sum = 0;
  for (double x : v) sum += x;
  s.mean = sum / v.size();
  std::sort(v.begin(), v.end());
  const std::size_t n = v.size();
  s.median = n % 2 ? v[n / 2] : 0.5 * (v[n / 2 - 1] + v[n / 2]);
  return s;
}

Summary summarize(const Suite& suite, const std::vector<EpisodeMetrics>& m) {
  if (m.size() != suite.episodes.size()) throw std::invalid_argument("summarize: metrics and suite differ in size");
  Summary s;
  s.episodes = static_cast<int>(m.size());
  std::vector<double> ed, x, u, epsi, ttd, dn, sat, umax, steps, cspeed;
  for (const EpisodeMetrics& e : m) {
    switch (e.outcome) {
      case Outcome::docked: ++s.docked; break;
      case Outcome::out_of_bounds: ++s.out_of_bounds; break;
      case Outcome::step_limit: ++s.step_limit; break;
      case Outcome::diverged: ++s.diverged; break;
      case Outcome::collision: ++s.collision; break;
      default: break;
    }
    if (e.collisions > 0) {
      ++s.collided;
      s.collision_events += e.collisions;
      cspeed.push_back(e.collision_speed);
      s.max_collision_speed = std::max(s.max_collision_speed, e.collision_speed);
    }
    for (int k = 0; k < 4; ++k) {
      s.fault_events[k] += e.fault_events[k];
      s.fault_episodes[k] += e.fault_events[k] > 0 ? 1 : 0;
    }
    ed.push_back(e.final_e_d);
    x.push_back(e.final_x);
    u.push_back(e.final_u);
    epsi.push_back(e.final_abs_e_psi_deg);
    ttd.push_back(e.time_to_dock);
    dn.push_back(e.mean_abs_dn_dt);
    sat.push_back(e.saturated_fraction);
    umax.push_back(e.max_abs_u);
    steps.push_back(e.steps);
  }
  s.success_rate = s.episodes ? static_cast<double>(s.docked) / s.episodes : 0.0;
  s.wilson = wilson_interval(s.docked, s.episodes);
  s.final_e_d = stat_of(ed);
  s.final_x = stat_of(x);
  s.final_u = stat_of(u);
  s.final_abs_e_psi_deg = stat_of(epsi);
  s.time_to_dock = stat_of(ttd);
  s.mean_abs_dn_dt = stat_of(dn);
  s.saturated_fraction = stat_of(sat);
  s.max_abs_u = stat_of(umax);
  s.steps = stat_of(steps);
  s.collision_speed = stat_of(cspeed);
  if (s.collided == 0) s.max_collision_speed = kNaN;

  std::map<std::string, std::size_t> index;
  for (std::size_t i = 0; i < m.size(); ++i) {
    const Scenario& sc = suite.episodes[i];
    auto it = index.find(sc.group);
    if (it == index.end()) {
      it = index.emplace(sc.group, s.groups.size()).first;
      GroupSummary g;
      g.name = sc.group;
      g.V_c = sc.init.V_c;
      g.beta_c_deg = deg(sc.init.beta_c);
      s.groups.push_back(g);
    }
    GroupSummary& g = s.groups[it->second];
    if (g.V_c != sc.init.V_c) g.V_c = kNaN;
    if (std::isfinite(g.beta_c_deg) && std::abs(g.beta_c_deg - deg(sc.init.beta_c)) > 1e-9) g.beta_c_deg = kNaN;
    ++g.episodes;
    if (m[i].outcome == Outcome::docked) ++g.docked;
    if (m[i].collisions > 0) ++g.collided;
  }
  for (GroupSummary& g : s.groups) {
    g.success_rate = static_cast<double>(g.docked) / g.episodes;
    g.wilson = wilson_interval(g.docked, g.episodes);
  }
  return s;
}

}  // namespace otter::eval
