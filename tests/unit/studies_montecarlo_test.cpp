// The kinematic Monte Carlo of docs/method.md Section 9 (studies/mc_study.hpp):
// the deceleration kinematics against Section 5's exact return and Section 7's error-propagation
// forms, and the Monte Carlo's narrow-error limit against those forms.
#include <gtest/gtest.h>

#include <cmath>

#include "lock/planner.hpp"
#include "studies/mc_study.hpp"

namespace gl::studies {
namespace {

constexpr double kAct = 360e-6;  // m/s^2
constexpr double kV0 = 5e-6;     // m/s

TEST(Decelerate, ReturnsWithRequestedRatioWhenEstimatesExact) {
  for (double d : {0.0, 0.1, 0.3, 1.0}) {
    for (double a0 : {-100e-6, -36e-6, 0.0, 36e-6, 100e-6}) {
      const Terminal t = decelerate(kV0, a0, kV0, a0, kAct, d);
      ASSERT_TRUE(t.feasible);
      if (d == 0.0) {
        // D = 0 arrives with zero speed exactly at tau3: the return is marginal, no assertion
        // beyond a tiny speed when it is found.
        if (t.returned) {
          EXPECT_LT(std::fabs(t.ratio), 1e-6);
        }
        continue;
      }
      ASSERT_TRUE(t.returned) << "D " << d << " a0 " << a0;
      EXPECT_NEAR(t.ratio, -d, 1e-9) << "D " << d << " a0 " << a0;
    }
  }
}

TEST(Decelerate, UnderestimateCoastsBackAtSection7Rate) {
  const double d = 0.1;
  for (double delta : {-0.08, -0.05, -0.02, -0.005}) {
    const Terminal t = decelerate(kV0, 0.0, kV0 * (1.0 + delta), 0.0, kAct, d);
    ASSERT_TRUE(t.returned);
    EXPECT_NEAR(std::fabs(t.ratio), section7_exact(d, delta), 1e-9) << "delta " << delta;
    EXPECT_NEAR(std::fabs(t.ratio), d + delta * (1.0 + d), 1e-9) << "delta " << delta;
  }
}

TEST(Decelerate, OverestimateMatchesSection7ExactForm) {
  for (double d : {0.1, 0.3}) {
    for (double delta : {0.001, 0.01, 0.03, 0.1}) {
      const Terminal t = decelerate(kV0, 0.0, kV0 * (1.0 + delta), 0.0, kAct, d);
      ASSERT_TRUE(t.returned);
      EXPECT_NEAR(std::fabs(t.ratio), section7_exact(d, delta), 1e-9)
          << "D " << d << " delta " << delta;
    }
  }
}

TEST(Decelerate, OverestimateMatchesFirstOrderFormWhereItHolds) {
  // Valid while delta << D^2 / (4 M (M + 1)), about 0.002 for D = 0.1.
  const double d = 0.1;
  const double m = std::sqrt(0.5 * (1.0 + d * d));
  const double limit = d * d / (4.0 * m * (m + 1.0));
  const double delta = 0.02 * limit;
  const Terminal t = decelerate(kV0, 0.0, kV0 * (1.0 + delta), 0.0, kAct, d);
  ASSERT_TRUE(t.returned);
  const double first = section7_first_order(d, delta);
  EXPECT_NEAR(std::fabs(t.ratio) - d, first - d, 0.05 * (first - d));
}

TEST(Decelerate, OverestimatesHurtMoreThanUnderestimatesAtSmallRatio) {
  const double d = 0.1, delta = 0.02;
  const double over = std::fabs(decelerate(kV0, 0.0, kV0 * (1 + delta), 0.0, kAct, d).ratio);
  const double under = std::fabs(decelerate(kV0, 0.0, kV0 * (1 - delta), 0.0, kAct, d).ratio);
  EXPECT_GT(over - d, 5.0 * (d - under));
}

TEST(MonteCarlo, NarrowErrorLimitIsSection7AtTheSystematicError) {
  // a0 = 0, a vanishing random error and a fixed systematic error delta: every sample is the
  // Section 7 deceleration with that delta, so the quantiles collapse onto the exact form.
  for (double delta : {-0.03, -0.01, 0.002, 0.01, 0.03}) {
    McOptions o;
    o.samples = 2000;
    o.a0_sigma_m_s2 = 0.0;
    o.v_error_sigma = 1e-7;
    o.a_error_sigma = 0.0;
    o.v_systematic = delta;
    o.seed = 7;
    const McResult r = monte_carlo(o);
    const double expect = section7_exact(o.ratio, delta);
    EXPECT_EQ(r.n_returned, o.samples) << "delta " << delta;
    EXPECT_NEAR(r.median, expect, 1e-4) << "delta " << delta << " seed " << o.seed;
    EXPECT_NEAR(r.p2_5, expect, 1e-4) << "delta " << delta;
    EXPECT_NEAR(r.p97_5, expect, 1e-4) << "delta " << delta;
  }
}

TEST(MonteCarlo, SmallGaussianErrorMapsQuantilesThroughSection7) {
  // a0 = 0 and a Gaussian velocity error delta ~ N(0, sigma^2): |v_d/v0| = f(delta) with f the
  // Section 7 form, increasing in delta on both sides of 0, so each quantile of |v_d/v0| is f at
  // the same quantile of delta (z = 0.9945 for 16/84 %, 1.95996 for 2.5/97.5 %).
  McOptions o;
  o.samples = 40000;
  o.a0_sigma_m_s2 = 0.0;
  o.a_error_sigma = 0.0;
  o.v_error_sigma = 0.01;
  o.seed = 11;
  const McResult r = monte_carlo(o);
  const double s = o.v_error_sigma, d = o.ratio;
  // Sampling error of a quantile: a few percent of the spread f(z s) - D at these counts.
  const auto tol = [&](double z) { return 0.03 * std::fabs(section7_exact(d, z * s) - d) + 1e-4; };
  EXPECT_NEAR(r.median, d, tol(0.03)) << "seed " << o.seed;
  for (double z : {-1.95996, -0.9945, 0.9945, 1.95996}) {
    const double q = z < -1.0 ? r.p2_5 : z < 0.0 ? r.p16 : z < 1.0 ? r.p84 : r.p97_5;
    EXPECT_NEAR(q, section7_exact(d, z * s), tol(z)) << "z " << z << " seed " << o.seed;
  }
}

TEST(MonteCarlo, DistributionIsAsymmetricWithTheOverestimatesInTheTail) {
  McOptions o;  // Section 9 defaults: v0 = 5 um/s, D = 0.1
  o.samples = 20000;
  o.seed = 3;
  const McResult r = monte_carlo(o);
  EXPECT_EQ(r.n_infeasible, 0);
  // Overestimates populate the far tail: the upper 95 % bound is from the overestimate side,
  // far above D, while underestimates stay between 0 and D.
  EXPECT_GT(r.p97_5, 3.0 * o.ratio) << "seed " << o.seed;
  // Every overestimate comes back (too fast); some underestimates never do (they stop short,
  // and a0 pointing away keeps them away): the returned samples are not split evenly.
  EXPECT_NEAR(static_cast<double>(r.n_over) / o.samples, 0.5, 0.02) << "seed " << o.seed;
  EXPECT_EQ(r.n_over + r.n_under + r.n_no_return, o.samples);
  int under_above_2d = 0, over_above_2d = 0;
  for (std::size_t i = 0; i < r.counts_under.size(); ++i) {
    if (r.bin_edges[i] >= 2.0 * o.ratio) {
      under_above_2d += r.counts_under[i];
      over_above_2d += r.counts_over[i];
    }
  }
  EXPECT_GT(over_above_2d, 10 * (under_above_2d + 1));
}

// The closed loop's error model (mc_study.hpp): with exact velocities the return time gives a0
// exactly, whatever its spread, so every sample ends at D; the paper's independent acceleration
// error spreads the same samples.
TEST(MonteCarlo, ClosedLoopWithExactVelocitiesMeasuresTheOwnAccelerationExactly) {
  McOptions o;
  o.samples = 5000;
  o.a0_sigma_m_s2 = 36e-6;
  o.v_error_sigma = 0.0;
  o.seed = 5;
  o.errors = McErrors::kClosedLoop;
  const McResult closed = monte_carlo(o);
  EXPECT_EQ(closed.n_returned, o.samples);
  EXPECT_NEAR(closed.p2_5, o.ratio, 1e-9);
  EXPECT_NEAR(closed.p97_5, o.ratio, 1e-9);
  o.errors = McErrors::kPaper;
  const McResult paper = monte_carlo(o);
  EXPECT_GT(paper.p97_5 - paper.p2_5, 0.01);
}

// A systematic error s1 of the first passage's velocity becomes the a0 error s1 (a_act + a0),
// and s2 that of the plan's velocity: with a0 = 0 and no scatter every sample is the one
// deceleration planned from v0 (1 + s2) and a0_est = s1 a_act.
TEST(MonteCarlo, ClosedLoopTurnsTheFirstVelocityErrorIntoAnAccelerationErrorTimesAAct) {
  McOptions o;
  o.samples = 200;
  o.a0_sigma_m_s2 = 0.0;
  o.v_error_sigma = 0.0;
  o.errors = McErrors::kClosedLoop;
  for (const auto& [s1, s2] :
       {std::pair{-0.02, 0.0}, std::pair{0.0, 0.01}, std::pair{0.01, 0.01}}) {
    o.v_systematic = s1;
    o.v_systematic2 = s2;
    const McResult r = monte_carlo(o);
    const Terminal t =
        decelerate(o.v0_m_s, 0.0, o.v0_m_s * (1.0 + s2), s1 * o.a_act_m_s2, o.a_act_m_s2, o.ratio);
    ASSERT_TRUE(t.returned) << s1 << " " << s2;
    EXPECT_NEAR(r.median, std::fabs(t.ratio), 1e-12) << s1 << " " << s2;
    EXPECT_EQ(r.n_returned, o.samples);
  }
  // The paper's draw with the same systematic error and no a0 has no acceleration error at all.
  o.errors = McErrors::kPaper;
  o.a_error_sigma = 0.042;
  o.v_systematic = 0.0;
  EXPECT_NEAR(monte_carlo(o).median, o.ratio, 1e-9);
}

TEST(MonteCarlo, SameSeedSameResult) {
  McOptions o;
  o.samples = 5000;
  const McResult a = monte_carlo(o), b = monte_carlo(o);
  EXPECT_EQ(a.median, b.median);
  EXPECT_EQ(a.counts_over, b.counts_over);
}

}  // namespace
}  // namespace gl::studies
