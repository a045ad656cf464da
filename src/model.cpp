// Derived constants of the Otter model (docs/otter-model.md §3), computed from the parameters.
#include "otter/model.hpp"

#include <cmath>
#include <stdexcept>
#include <string>

namespace otter {

Mat3 skew(const Vec3& a) {
  Mat3 S;
  S << 0, -a(2), a(1), a(2), 0, -a(0), -a(1), a(0), 0;
  return S;
}

Mat6 transform_H(const Vec3& r) {
  Mat6 H = Mat6::Identity();
  H.block<3, 3>(0, 3) = skew(r).transpose();
  return H;
}

double hoerner(double B, double T) {
  // The reference's table (gnc.py, Hoerner): B/(2T) and the 2-D cross-flow coefficient C_D.
  static const double x[20] = {0.0109, 0.1766, 0.3530, 0.4519, 0.4728, 0.4929, 0.4933,
                               0.5585, 0.6464, 0.8336, 0.9880, 1.3081, 1.6392, 1.8600,
                               2.3129, 2.6000, 3.0088, 3.4508, 3.7379, 4.0031};
  static const double cd[20] = {1.9661, 1.9657, 1.8976, 1.7872, 1.5837, 1.2786, 1.2108,
                                1.0836, 0.9986, 0.8796, 0.8284, 0.7599, 0.6914, 0.6571,
                                0.6307, 0.5962, 0.5868, 0.5859, 0.5599, 0.5593};
  const double q = B / (2.0 * T);
  if (!(q > x[0])) return cd[0];  // numpy.interp clamps at both ends
  if (q >= x[19]) return cd[19];
  int i = 0;
  while (q > x[i + 1]) ++i;
  return cd[i] + (q - x[i]) * (cd[i + 1] - cd[i]) / (x[i + 1] - x[i]);
}

namespace {
void require(bool ok, const char* what) {
  if (!ok) throw std::invalid_argument(std::string("OtterParams: ") + what);
}
}  // namespace

OtterModel make_model(const OtterParams& p) {
  require(p.m > 0 && p.mp >= 0 && p.L > 0 && p.B > 0, "masses and dimensions must be positive");
  require(p.g > 0 && p.rho > 0 && p.rho_cf > 0, "g and densities must be positive");
  require(p.T_sway > 0 && p.T_yaw > 0 && p.T_n > 0 && p.Umax > 0, "time constants and Umax must be positive");
  require(p.k_pos > 0 && p.k_neg > 0, "thrust coefficients must be positive");
  require(p.cf_strips >= 2 && p.cf_strips <= 64, "cf_strips must be in [2, 64]");

  OtterModel md;
  md.p = p;
  const double g = p.g, rho = p.rho, L = p.L;

  // Mass and inertia (§3).
  md.m_tot = p.m + p.mp;
  md.rg = (p.m * p.rg_hull + p.mp * p.rp) / md.m_tot;
  md.nabla = md.m_tot / rho;
  md.T = md.nabla / (2.0 * p.Cb_pont * p.B_pont * L);
  const double R44 = p.R44_factor * p.B, R55 = p.R55_factor * L, R66 = p.R66_factor * L;
  const Mat3 Ig_CG = p.m * Vec3(R44 * R44, R55 * R55, R66 * R66).asDiagonal().toDenseMatrix();
  const Mat3 Srg = skew(md.rg), Srp = skew(p.rp);
  // As coded: total CG lever arm for the hull term, then treated as about the CG (§3, §11).
  md.Ig = Ig_CG - p.m * Srg * Srg - p.mp * Srp * Srp;

  Mat6 MRB_CG = Mat6::Zero();
  MRB_CG.block<3, 3>(0, 0) = md.m_tot * Mat3::Identity();
  MRB_CG.block<3, 3>(3, 3) = md.Ig;
  const Mat6 Hg = transform_H(md.rg);
  md.M_RB = Hg.transpose() * MRB_CG * Hg;

  // Added mass: hull mass m (not m_tot) for the first three, inertia-based for the rest.
  md.added_mass << 0.1 * p.m, 1.5 * p.m, 1.0 * p.m, 0.2 * md.Ig(0, 0), 0.8 * md.Ig(1, 1), 1.7 * md.Ig(2, 2);
  md.M_A = md.added_mass.asDiagonal();
  md.M = md.M_RB + md.M_A;
  md.Minv = md.M.inverse();

  // Hydrostatics of the two pontoons (§3).
  const double Cw = p.Cw_pont, Bp = p.B_pont;
  md.Aw = Cw * L * Bp;
  md.I_T = 2.0 * (1.0 / 12.0) * L * Bp * Bp * Bp * (6.0 * Cw * Cw * Cw / ((1.0 + Cw) * (1.0 + 2.0 * Cw))) +
           2.0 * md.Aw * p.y_pont * p.y_pont;
  md.I_L = 0.8 * 2.0 * (1.0 / 12.0) * Bp * L * L * L;
  md.KB = (1.0 / 3.0) * (5.0 * md.T / 2.0 - 0.5 * md.nabla / (L * Bp));
  md.BM_T = md.I_T / md.nabla;
  md.BM_L = md.I_L / md.nabla;
  md.KG = md.T - md.rg(2);
  md.GM_T = md.KB + md.BM_T - md.KG;
  md.GM_L = md.KB + md.BM_L - md.KG;
  md.G33 = rho * g * (2.0 * md.Aw);
  md.G44 = rho * g * md.nabla * md.GM_T;
  md.G55 = rho * g * md.nabla * md.GM_L;
  Mat6 G_CF = Mat6::Zero();
  G_CF(2, 2) = md.G33;
  G_CF(3, 3) = md.G44;
  G_CF(4, 4) = md.G55;
  const Mat6 Hf = transform_H(Vec3(p.LCF, 0.0, 0.0));
  md.G = Hf.transpose() * G_CF * Hf;

  // Natural frequencies and linear damping (§3).
  md.w3 = std::sqrt(md.G33 / md.M(2, 2));
  md.w4 = std::sqrt(md.G44 / md.M(3, 3));
  md.w5 = std::sqrt(md.G55 / md.M(4, 4));
  md.X_u = -p.bollard_pull_kgf * g / p.Umax;
  md.Y_v = -md.M(1, 1) / p.T_sway;
  md.Z_w = -2.0 * p.zeta3 * md.w3 * md.M(2, 2);
  md.K_p = -2.0 * p.zeta4 * md.w4 * md.M(3, 3);
  md.M_q = -2.0 * p.zeta5 * md.w5 * md.M(4, 4);
  md.N_r = -md.M(5, 5) / p.T_yaw;
  md.D_diag << -md.X_u, -md.Y_v, -md.Z_w, -md.K_p, -md.M_q, -md.N_r;

  // Propeller limits from the bollard pulls (§3).
  md.n_max = std::sqrt(0.5 * p.bollard_pull_kgf * g / p.k_pos);
  md.n_min = -std::sqrt(0.5 * p.reverse_pull_kgf * g / p.k_neg);

  // Cross-flow drag (§4.7): strips built by repeated addition, as the reference does.
  md.Cd_2D = hoerner(p.B_pont, md.T);
  md.cf_n = p.cf_strips;
  const double dx = L / (p.cf_strips - 1);
  md.cf_const = 0.5 * p.rho_cf * md.T * md.Cd_2D * dx;
  double xL = -L / 2.0;
  for (int i = 0; i < md.cf_n; ++i) {
    md.cf_x[i] = xL;
    xL += dx;
  }
  return md;
}

OtterModel perturbed_model(const OtterParams& p, const ModelFactors& f) {
  OtterParams q = p;
  q.mp = p.mp * f.payload_mass;
  q.rp(0) = p.rp(0) + f.payload_dx;
  q.rp(1) = p.rp(1) + f.payload_dy;
  OtterModel md = make_model(q);
  if (f.damping != 1.0) {
    md.X_u *= f.damping;
    md.Y_v *= f.damping;
    md.Z_w *= f.damping;
    md.K_p *= f.damping;
    md.M_q *= f.damping;
    md.N_r *= f.damping;
    md.D_diag *= f.damping;
  }
  return md;
}

}  // namespace otter
