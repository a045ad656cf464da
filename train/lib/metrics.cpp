// metrics.csv rows: see metrics.hpp.
#include "otter_rl/metrics.hpp"

#include <cmath>
#include <iomanip>
#include <sstream>

namespace otter::rl {
namespace {

std::string fmt(double v, int prec = 6) {
  if (std::isnan(v)) return "";
  std::ostringstream os;
  os << std::setprecision(prec) << v;
  return os.str();
}

}  // namespace

std::string metrics_csv_header() {
  return "iteration,global_step,wall_s,sps,rollout_s,env_s,update_s,episodes,mean_return,success_rate,"
         "mean_length,action_std,lr,approx_kl,clip_frac,pg_loss,v_loss,entropy,grad_norm,"
         "explained_variance,minibatches,early_stopped,iteration_s,inference_s,gae_s";
}

std::string metrics_csv_row(const IterationMetrics& m) {
  const auto& u = m.update;
  std::ostringstream os;
  os << m.iteration << ',' << m.global_step << ',' << fmt(m.wall_s) << ',' << fmt(m.sps) << ','
     << fmt(m.rollout_s) << ',' << fmt(m.env_s) << ',' << fmt(m.update_s) << ',' << m.episodes << ','
     << fmt(m.mean_return) << ',' << fmt(m.success_rate) << ',' << fmt(m.mean_length) << ','
     << fmt(m.action_std) << ',' << fmt(u.lr) << ',' << fmt(u.approx_kl) << ',' << fmt(u.clip_frac) << ','
     << fmt(u.pg_loss) << ',' << fmt(u.v_loss) << ',' << fmt(u.entropy) << ',' << fmt(u.grad_norm) << ','
     << fmt(u.explained_variance) << ',' << u.minibatches_done << ',' << (u.early_stopped ? 1 : 0) << ','
     << fmt(m.iteration_s) << ',' << fmt(m.inference_s) << ',' << fmt(m.gae_s);
  return os.str();
}

}  // namespace otter::rl
