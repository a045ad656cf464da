// Derived constants of make_model() against the numbers printed in docs/otter-model.md §2–§3, M's
// structure, and the Hoerner table lookup.
#include <gtest/gtest.h>

#include <Eigen/Eigenvalues>
#include <cmath>
#include <cstdlib>
#include <limits>
#include <stdexcept>
#include <string>

#include "otter/model.hpp"

namespace {

const otter::OtterModel& model() {
  static const otter::OtterModel m = otter::make_model();
  return m;
}

// `actual` equals the spec's printed decimal `printed` to the digits printed: within half a unit
// of its last printed digit (plus a few ulps for the last bit of the computation). A number with
// fewer than 7 significant digits is taken as exact (to a few ulps).
::testing::AssertionResult matches_printed(const char* expr, const char* /*printed_expr*/, double actual,
                                           const char* printed) {
  const std::string s(printed);
  const std::size_t dot = s.find('.');
  const std::size_t e = s.find_first_of("eE");
  int decimals = 0;
  if (dot != std::string::npos) decimals = static_cast<int>((e == std::string::npos ? s.size() : e) - dot - 1);
  const int exp10 = e == std::string::npos ? 0 : std::atoi(s.c_str() + e + 1);
  const double value = std::strtod(printed, nullptr);
  int digits = 0;  // significant digits printed
  bool leading = true;
  for (std::size_t i = 0; i < (e == std::string::npos ? s.size() : e); ++i) {
    if (s[i] < '0' || s[i] > '9') continue;
    if (leading && s[i] == '0') continue;
    leading = false;
    ++digits;
  }
  // Short numbers (fewer than 7 significant digits: 85.5, -19.75, 0.153125, 0) are exact values.
  const double ulps = 8.0 * std::numeric_limits<double>::epsilon() * std::abs(value);
  const double tol = digits < 7 ? ulps : 0.5 * std::pow(10.0, exp10 - decimals) * (1.0 + 1e-9) + ulps;
  if (std::abs(actual - value) <= tol) return ::testing::AssertionSuccess();
  char buf[256];
  std::snprintf(buf, sizeof buf, "%s = %.17g, spec prints %s (|diff| %.3g > tol %.3g)", expr, actual, printed,
                std::abs(actual - value), tol);
  return ::testing::AssertionFailure() << buf;
}
#define EXPECT_PRINTED(actual, printed) EXPECT_PRED_FORMAT2(matches_printed, actual, printed)

TEST(Model, PrintedDigitsCheckIsTight) {
  EXPECT_TRUE(matches_printed("a", "p", 16.67891960944, "16.6789196094"));
  EXPECT_FALSE(matches_printed("a", "p", 16.67891960946, "16.6789196094"));
  EXPECT_FALSE(matches_printed("a", "p", 0.0243915, "0.02439147"));
  EXPECT_TRUE(matches_printed("a", "p", 0.024391474, "0.02439147"));
  EXPECT_FALSE(matches_printed("a", "p", 1.004184470989764, "1.004184470989761"));
  EXPECT_FALSE(matches_printed("a", "p", 55.01, "55"));
  EXPECT_FALSE(matches_printed("a", "p", 1e-12, "0"));
  EXPECT_TRUE(matches_printed("a", "p", 0.0, "0"));
  EXPECT_FALSE(matches_printed("a", "p", 7.4741226, "7.474122"));
  EXPECT_TRUE(matches_printed("a", "p", 7.4741224, "7.474122"));
}

TEST(Model, MassAndInertia) {
  const auto& m = model();
  EXPECT_EQ(m.m_tot, 80.0);
  EXPECT_PRINTED(m.rg(0), "0.153125");
  EXPECT_EQ(m.rg(1), 0.0);
  EXPECT_PRINTED(m.rg(2), "-0.246875");
  EXPECT_PRINTED(m.nabla, "0.0780487805");
  EXPECT_PRINTED(m.T, "0.1951219512");
  // Ig as coded (total-CG lever arm for the hull term, §3).
  EXPECT_PRINTED(m.Ig(0, 0), "16.6789196094");
  EXPECT_PRINTED(m.Ig(1, 1), "21.5166992187");
  EXPECT_PRINTED(m.Ig(2, 2), "15.1020996094");
  EXPECT_PRINTED(m.Ig(0, 2), "2.5166503906");
  EXPECT_PRINTED(m.Ig(2, 0), "2.5166503906");
  EXPECT_EQ(m.Ig(0, 1), 0.0);
  EXPECT_EQ(m.Ig(1, 0), 0.0);
  EXPECT_EQ(m.Ig(1, 2), 0.0);
  EXPECT_EQ(m.Ig(2, 1), 0.0);
  // Independent: Ig = m diag(R44^2, R55^2, R66^2) + m ((rg.rg) I - rg rg^T) + mp ((rp.rp) I - rp rp^T).
  const otter::Vec3 rg(0.153125, 0.0, -0.246875), rp(0.05, 0.0, -0.35);
  const otter::Mat3 Ig = 55.0 * otter::Vec3(0.432 * 0.432, 0.25, 0.25).asDiagonal().toDenseMatrix() +
                         55.0 * (rg.dot(rg) * otter::Mat3::Identity() - rg * rg.transpose()) +
                         25.0 * (rp.dot(rp) * otter::Mat3::Identity() - rp * rp.transpose());
  EXPECT_LE((m.Ig - Ig).cwiseAbs().maxCoeff(), 1e-13);
}

TEST(Model, AddedMassAndMassMatrix) {
  const auto& m = model();
  const char* MA[6] = {"5.5", "82.5", "55", "3.3357839219", "17.213359375", "25.6735693359"};
  for (int i = 0; i < 6; ++i) {
    EXPECT_PRINTED(m.M_A(i, i), MA[i]);
    EXPECT_EQ(m.added_mass(i), m.M_A(i, i));
    for (int j = 0; j < 6; ++j)
      if (i != j) {
        EXPECT_EQ(m.M_A(i, j), 0.0);
      }
  }
  // §3, row by row.
  const char* M[6][6] = {{"85.5", "0", "0", "0", "-19.75", "0"},
                         {"0", "162.5", "0", "19.75", "0", "12.25"},
                         {"0", "0", "135", "0", "-12.25", "0"},
                         {"0", "19.75", "0", "24.8904847813", "0", "5.5408691406"},
                         {"-19.75", "0", "-12.25", "0", "45.4816210937", "0"},
                         {"0", "12.25", "0", "5.5408691406", "0", "42.6514501953"}};
  const char* Minv[6][6] = {
      {"0.0130363007", "0", "0.0005265431", "0", "0.0058027195", "0"},
      {"0", "0.0068804315", "0", "-0.0051690331", "0", "-0.0013046297"},
      {"0.0005265431", "0", "0.0076142477", "0", "0.0022794649", "0"},
      {"0", "-0.0051690331", "0", "0.0452557782", "0", "-0.0043945912"},
      {"0.0058027195", "0", "0.0022794649", "0", "0.025120634", "0"},
      {"0", "-0.0013046297", "0", "-0.0043945912", "0", "0.02439147"}};
  for (int i = 0; i < 6; ++i)
    for (int j = 0; j < 6; ++j) {
      EXPECT_PRINTED(m.M(i, j), M[i][j]) << "M(" << i << "," << j << ")";
      if (std::string(Minv[i][j]) == "0") {
        EXPECT_LE(std::abs(m.Minv(i, j)), 1e-16) << "Minv(" << i << "," << j << ")";
      } else {
        EXPECT_PRINTED(m.Minv(i, j), Minv[i][j]) << "Minv(" << i << "," << j << ")";
      }
    }
  EXPECT_LE((m.M_RB + m.M_A - m.M).cwiseAbs().maxCoeff(), 0.0);
  EXPECT_LE((m.M * m.Minv - otter::Mat6::Identity()).cwiseAbs().maxCoeff(), 1e-14);
  // Independent M_RB = H(rg)^T blockdiag(m_tot I, Ig) H(rg), H(r) = [[I, S(r)^T], [0, I]].
  otter::Mat6 H = otter::Mat6::Identity();
  H.block<3, 3>(0, 3) << 0, m.rg(2), -m.rg(1), -m.rg(2), 0, m.rg(0), m.rg(1), -m.rg(0), 0;
  EXPECT_LE((otter::transform_H(m.rg) - H).cwiseAbs().maxCoeff(), 0.0);
  otter::Mat6 MRB_CG = otter::Mat6::Zero();
  MRB_CG.block<3, 3>(0, 0) = 80.0 * otter::Mat3::Identity();
  MRB_CG.block<3, 3>(3, 3) = m.Ig;
  EXPECT_LE((H.transpose() * MRB_CG * H - m.M_RB).cwiseAbs().maxCoeff(), 1e-13);
}

TEST(Model, MassMatrixIsSymmetricPositiveDefinite) {
  const auto& m = model();
  EXPECT_LE((m.M - m.M.transpose()).cwiseAbs().maxCoeff(), 1e-13);
  Eigen::LLT<otter::Mat6> llt(m.M);
  ASSERT_EQ(llt.info(), Eigen::Success);
  Eigen::SelfAdjointEigenSolver<otter::Mat6> es(m.M);
  ASSERT_EQ(es.info(), Eigen::Success);
  const double lo = es.eigenvalues().minCoeff(), hi = es.eigenvalues().maxCoeff();
  // §3 prints the eigenvalue range "between 21.4 and 166.6" and the condition number "7.8" rounded
  // to one decimal (they are 21.401 and 166.622, ratio 7.786).
  EXPECT_GT(lo, 0.0);
  EXPECT_NEAR(lo, 21.4, 0.05);
  EXPECT_NEAR(hi, 166.6, 0.05);
  EXPECT_NEAR(hi / lo, 7.8, 0.05);
  // Two decoupled blocks: (u, w, q) and (v, p, r).
  const int lon[3] = {0, 2, 4}, lat[3] = {1, 3, 5};
  for (int i : lon)
    for (int j : lat) {
      EXPECT_EQ(m.M(i, j), 0.0);
      EXPECT_EQ(m.M(j, i), 0.0);
    }
}

TEST(Model, Hydrostatics) {
  const auto& m = model();
  EXPECT_PRINTED(m.Aw, "0.375");
  EXPECT_PRINTED(m.I_T, "0.1200321429");
  EXPECT_PRINTED(m.I_L, "0.2666666667");
  EXPECT_PRINTED(m.KB, "0.1365853659");
  EXPECT_PRINTED(m.BM_T, "1.5379118304");
  EXPECT_PRINTED(m.BM_L, "3.4166666667");
  EXPECT_PRINTED(m.KG, "0.4419969512");
  EXPECT_PRINTED(m.GM_T, "1.2325002450");
  EXPECT_PRINTED(m.GM_L, "3.1112550813");
  EXPECT_PRINTED(m.G33, "7541.4375");
  EXPECT_PRINTED(m.G44, "967.2661922692");
  EXPECT_PRINTED(m.G55, "2441.712988");
  // G at the CO: exactly five non-zeros.
  EXPECT_PRINTED(m.G(2, 2), "7541.4375");
  EXPECT_PRINTED(m.G(2, 4), "1508.2875");
  EXPECT_PRINTED(m.G(4, 2), "1508.2875");
  EXPECT_PRINTED(m.G(3, 3), "967.2661922692");
  EXPECT_PRINTED(m.G(4, 4), "2743.3704878049");
  EXPECT_EQ(m.G(2, 4), m.G(4, 2));
  for (int i = 0; i < 6; ++i)
    for (int j = 0; j < 6; ++j) {
      const bool nz = (i == 2 && j == 2) || (i == 2 && j == 4) || (i == 4 && j == 2) || (i == 3 && j == 3) ||
                      (i == 4 && j == 4);
      if (!nz) {
        EXPECT_EQ(m.G(i, j), 0.0) << "G(" << i << "," << j << ")";
      }
    }
  EXPECT_PRINTED(m.w3, "7.474122");
  EXPECT_PRINTED(m.w4, "6.233850");
  EXPECT_PRINTED(m.w5, "7.327053");
  EXPECT_NEAR(m.w3, std::sqrt(m.G33 / m.M(2, 2)), 1e-14);
  EXPECT_NEAR(m.w4, std::sqrt(m.G44 / m.M(3, 3)), 1e-14);
  EXPECT_NEAR(m.w5, std::sqrt(m.G55 / m.M(4, 4)), 1e-14);
}

TEST(Model, Damping) {
  const auto& m = model();
  EXPECT_PRINTED(m.X_u, "-77.5544323484");
  EXPECT_PRINTED(m.Y_v, "-162.5");
  EXPECT_PRINTED(m.Z_w, "-605.4038837834");
  EXPECT_PRINTED(m.K_p, "-62.0654163774");
  EXPECT_PRINTED(m.M_q, "-266.5970021509");
  EXPECT_PRINTED(m.N_r, "-42.6514501953");
  const char* D[6] = {"77.5544323484", "162.5", "605.4038837834", "62.0654163774", "266.5970021509", "42.6514501953"};
  for (int i = 0; i < 6; ++i) EXPECT_PRINTED(m.D_diag(i), D[i]);
  EXPECT_EQ(m.D_diag(0), -m.X_u);
  EXPECT_EQ(m.D_diag(5), -m.N_r);
}

TEST(Model, PropellerLimitsAndCrossFlow) {
  const auto& m = model();
  // scenarios.json: n_max = 103.93086427398005, n_min = -101.73666550381692.
  EXPECT_NEAR(m.n_max, 103.93086427398005, 1e-12);
  EXPECT_NEAR(m.n_min, -101.73666550381692, 1e-12);
  EXPECT_PRINTED(m.n_max, "103.930864273980");
  EXPECT_PRINTED(m.n_min, "-101.736665503817");
  EXPECT_NEAR(m.p.k_pos * m.n_max * m.n_max, 119.682, 1e-9);
  EXPECT_NEAR(m.p.k_neg * m.n_min * m.n_min, 66.708, 1e-9);

  EXPECT_PRINTED(m.p.B_pont / (2.0 * m.T), "0.640625");
  EXPECT_PRINTED(m.Cd_2D, "1.004184470989761");
  EXPECT_PRINTED(m.cf_const, "10.0516416315658");
  ASSERT_EQ(m.cf_n, 21);
  // x_i built by repeated addition of dx = 0.1 from -1.0, as the reference does.
  double x = -1.0;
  for (int i = 0; i < 21; ++i) {
    EXPECT_EQ(m.cf_x[i], x) << i;
    x += 0.1;
  }
  EXPECT_NEAR(m.cf_x[20], 1.0, 1e-14);
}

TEST(Model, Hoerner) {
  const double T = model().T;
  EXPECT_EQ(otter::hoerner(0.25, T), model().Cd_2D);
  // Table ends: clamped. B / (2T) = q, with T = 1: B = 2q.
  EXPECT_EQ(otter::hoerner(2 * 0.0109, 1.0), 1.9661);
  EXPECT_EQ(otter::hoerner(2 * 0.001, 1.0), 1.9661);
  EXPECT_EQ(otter::hoerner(0.0, 1.0), 1.9661);
  EXPECT_EQ(otter::hoerner(2 * 4.0031, 1.0), 0.5593);
  EXPECT_EQ(otter::hoerner(2 * 10.0, 1.0), 0.5593);
  EXPECT_EQ(otter::hoerner(2 * 1e6, 1.0), 0.5593);
  // Nodes and linear interpolation in between.
  EXPECT_NEAR(otter::hoerner(2 * 0.8336, 1.0), 0.8796, 1e-15);
  EXPECT_NEAR(otter::hoerner(2 * 2.6000, 1.0), 0.5962, 1e-15);
  EXPECT_NEAR(otter::hoerner(2 * 0.0109 + 2 * (0.1766 - 0.0109) / 4, 1.0), 1.9661 + (1.9657 - 1.9661) / 4, 1e-14);
  EXPECT_NEAR(otter::hoerner(2 * (3.7379 + 4.0031) / 2, 1.0), (0.5599 + 0.5593) / 2, 1e-14);
  // The spec's value at B_pont / 2T = 0.640625: between 0.5585 and 0.6464.
  EXPECT_NEAR(otter::hoerner(2 * 0.640625, 1.0), 1.0836 + (0.640625 - 0.5585) * (0.9986 - 1.0836) / (0.6464 - 0.5585),
              1e-15);
  // Only the ratio matters.
  EXPECT_NEAR(otter::hoerner(0.5, 0.5), otter::hoerner(1.0, 1.0), 1e-15);
}

TEST(Model, RejectsMeaninglessParameters) {
  auto bad = [](auto&& edit) {
    otter::OtterParams p;
    edit(p);
    return p;
  };
  EXPECT_THROW(otter::make_model(bad([](otter::OtterParams& p) { p.m = 0; })), std::invalid_argument);
  EXPECT_THROW(otter::make_model(bad([](otter::OtterParams& p) { p.m = -55; })), std::invalid_argument);
  EXPECT_THROW(otter::make_model(bad([](otter::OtterParams& p) { p.L = 0; })), std::invalid_argument);
  EXPECT_THROW(otter::make_model(bad([](otter::OtterParams& p) { p.T_n = 0; })), std::invalid_argument);
  EXPECT_THROW(otter::make_model(bad([](otter::OtterParams& p) { p.T_yaw = -1; })), std::invalid_argument);
  EXPECT_THROW(otter::make_model(bad([](otter::OtterParams& p) { p.cf_strips = 65; })), std::invalid_argument);
  EXPECT_NO_THROW(otter::make_model());
}

}  // namespace
