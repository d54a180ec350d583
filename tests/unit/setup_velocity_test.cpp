// The velocity-estimator studies on the simulated cavity (docs/method.md Section 3).
//
// Covers: the raw slope estimate is exact in the adiabatic limit (passages much slower than a
// line width per storage time); the dynamic response makes fast passages look slower, by more
// the faster they are, and lowers T_pk/T_max; the gamma/scale fit recovers known constants
// exactly from synthetic rows; calibration improves the linearity on the simulated cavity;
// the systematic-error interpolation.
#include <gtest/gtest.h>

#include <cmath>

#include "setup/velocity_calibration.hpp"
#include "sim/cavity.hpp"

namespace gl::setup {
namespace {

constexpr std::uint64_t kSeed = 7;

lock::ControllerOptions raw_estimator() {
  lock::ControllerOptions o;
  o.gamma = 0.0;
  o.velocity_scale = 1.0;
  return o;
}

TEST(VelocityStudy, RawSlopeIsExactInTheAdiabaticLimit) {
  // 0.02 um/s crosses the 1.06 nm line width in 50 ms, 160 storage times.
  const auto rows = velocity_sweep(sim::CavityOptions{}, raw_estimator(), {0.02e-6}, kSeed);
  ASSERT_EQ(rows.size(), 1u);
  EXPECT_NEAR(rows[0].v_slope_m_s, 0.02e-6, 0.02 * 0.02e-6) << "seed " << kSeed;
  EXPECT_NEAR(rows[0].t_peak_ratio, 1.0, 0.01);
}

TEST(VelocityStudy, FastPassagesLookSlowerAndDimmer) {
  const auto rows =
      velocity_sweep(sim::CavityOptions{}, raw_estimator(), {1e-6, 4e-6, 10e-6}, kSeed);
  for (std::size_t i = 1; i < rows.size(); ++i) {
    EXPECT_LT(rows[i].v_slope_m_s / rows[i].v_true_m_s,
              rows[i - 1].v_slope_m_s / rows[i - 1].v_true_m_s);
    EXPECT_LT(rows[i].t_peak_ratio, rows[i - 1].t_peak_ratio);
  }
  EXPECT_LT(rows.back().v_slope_m_s, 0.5 * rows.back().v_true_m_s);
}

TEST(VelocityStudy, FitRecoversKnownConstantsFromSyntheticRows) {
  const double gamma = 1.7, scale = 1.15;
  std::vector<VelocityRow> rows;
  for (double r : {0.95, 0.8, 0.6, 0.45}) {
    VelocityRow row;
    row.v_true_m_s = 3e-6;
    row.t_peak_ratio = r;
    row.v_slope_m_s = row.v_true_m_s / (scale * std::pow(r, -gamma));
    rows.push_back(row);
  }
  const auto [g, s] = fit_gamma_scale(rows);
  EXPECT_NEAR(g, gamma, 1e-12);
  EXPECT_NEAR(s, scale, 1e-12);
}

TEST(VelocityStudy, CalibrationImprovesLinearityOnTheSimulatedCavity) {
  const auto fit =
      calibrate_velocity(sim::CavityOptions{}, raw_estimator(), 0.5e-6, 10e-6, 8, kSeed);
  const auto raw =
      velocity_sweep(sim::CavityOptions{}, raw_estimator(), log_space(0.5e-6, 10e-6, 8), kSeed);
  double raw_max = 0.0;
  for (const auto& r : raw)
    raw_max = std::max(raw_max, std::fabs(r.v_slope_m_s / r.v_true_m_s - 1));
  EXPECT_GT(fit.gamma, 0.0);
  EXPECT_LT(fit.max_abs_error, 0.5 * raw_max) << "seed " << kSeed;
}

// The model strategy's curves, fitted on one sweep, measure passages of another (other speeds,
// other noise) under the same force within 0.2 % over 0.5-15 um/s (0.14 % at most on the default
// cavity, where a cubic in ln(T_pk/T_max) was off by up to 2.2 % for first passages and 2.6 %
// for second ones).
TEST(VelocityStudy, CurvesMeasureOtherPassagesWithinTwoTenthsOfAPercent) {
  const lock::ControllerOptions o = raw_estimator();
  for (const PassageForce force : {first_passage_force(o), second_passage_force(o)}) {
    const VelocityCurveFit fit = calibrate_velocity_curve(
        sim::CavityOptions{}, o, kCurveMin_m_s, kCurveMax_m_s, kCurveSpeeds, kSeed, force);
    EXPECT_EQ(fit.degree, 7);
    const auto rows = velocity_sweep(sim::CavityOptions{}, o, log_space(0.53e-6, 14.7e-6, 13),
                                     kSeed + 11, 1, true, force);
    for (const auto& r : rows) {
      const double v = r.v_slope_m_s * fit.curve.correction(r.t_peak_ratio);
      EXPECT_NEAR(v / r.v_true_m_s, 1.0, 2e-3)
          << r.v_true_m_s * 1e6 << " um/s, force after " << force.after_m_s2;
    }
  }
}

TEST(VelocityStudy, InterpolatesTheSystematicErrorInLogSpeed) {
  std::vector<VelocityRow> rows(2);
  rows[0] = {1e-6, 0, 1.1e-6, 1};                         // +10 %
  rows[1] = {4e-6, 0, 3.6e-6, 1};                         // -10 %
  EXPECT_NEAR(systematic_error(rows, 2e-6), 0.0, 1e-12);  // halfway in log speed
  EXPECT_NEAR(systematic_error(rows, 0.1e-6), 0.1, 1e-12);
  EXPECT_NEAR(systematic_error(rows, 40e-6), -0.1, 1e-12);
}

}  // namespace
}  // namespace gl::setup
