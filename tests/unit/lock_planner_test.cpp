// The guided-lock kinematics (docs/method.md Sections 4, 5 and 7) against exact integration.
//
// Covers: the own acceleration from the return time tau1 (with and without a delayed force),
// the pulse planner M, tau2, tau3 and its general-start form, and the error-propagation
// formulas of Section 7. Every expectation is either a closed form of the method or the exact
// piecewise-constant-acceleration trajectory, integrated analytically here.
#include <gtest/gtest.h>

#include <cmath>
#include <optional>
#include <vector>

#include "lock/planner.hpp"

namespace gl::lock {
namespace {

constexpr double kAct = 360e-6;  // a_act [m/s^2]
constexpr double kMicro = 1e-6;

struct Piece {
  double duration_s;
  double accel_m_s2;
};

struct Kinematic {
  double x;
  double v;
};

// Exact state after the pieces, from (x, v).
Kinematic integrate(Kinematic s, const std::vector<Piece>& pieces) {
  for (const auto& p : pieces) {
    s.x += s.v * p.duration_s + 0.5 * p.accel_m_s2 * p.duration_s * p.duration_s;
    s.v += p.accel_m_s2 * p.duration_s;
  }
  return s;
}

// Velocity at the first return to x = 0 after t > t_min, integrating the pieces exactly and
// coasting with `coast_accel` after them; nullopt if there is none within `horizon_s`.
std::optional<double> velocity_at_next_zero(Kinematic s, const std::vector<Piece>& pieces,
                                            double coast_accel, double t_min,
                                            double horizon_s = 10.0) {
  std::vector<Piece> all = pieces;
  all.push_back({horizon_s, coast_accel});
  double t = 0.0;
  for (const auto& p : all) {
    // Roots of x + v tau + a tau^2 / 2 = 0 in (0, duration].
    const double a = 0.5 * p.accel_m_s2, b = s.v, c = s.x;
    std::vector<double> roots;
    if (std::fabs(a) < 1e-30) {
      if (b != 0.0) roots.push_back(-c / b);
    } else {
      const double disc = b * b - 4 * a * c;
      if (disc >= 0) {
        const double q = -0.5 * (b + std::copysign(std::sqrt(disc), b));
        roots.push_back(q / a);
        if (q != 0.0) roots.push_back(c / q);
      }
    }
    double best = INFINITY;
    for (double r : roots) {
      if (r > 0 && r <= p.duration_s && t + r > t_min && r < best) best = r;
    }
    if (std::isfinite(best)) return s.v + p.accel_m_s2 * best;
    s = integrate(s, {p});
    t += p.duration_s;
  }
  return std::nullopt;
}

// Time of return to x = 0 for a cavity leaving at speed v under net deceleration, with the
// actuator starting after `delay`.
double return_time(double v, double a0, double delay) {
  // During the delay only a0 acts; then a0 + a_act. Solve piecewise.
  const double x_d = v * delay - 0.5 * a0 * delay * delay;
  const double v_d = v - a0 * delay;
  const double a = a0 + kAct;
  // x_d + v_d t - a t^2 / 2 = 0, positive root.
  const double t = (v_d + std::sqrt(v_d * v_d + 2 * a * x_d)) / a;
  return delay + t;
}

TEST(OwnAcceleration, RoundTripsThroughTheReturnTime) {
  for (double v : {0.1e-6, 1e-6, 4.5e-6, 12e-6}) {
    for (double a0 : {-0.8 * kAct, -0.3 * kAct, 0.4 * kAct, 0.8 * kAct}) {
      const double tau1 = 2.0 * v / (kAct + a0);  // exact with the force from t = 0
      EXPECT_NEAR(own_acceleration_from_return(v, tau1, kAct), a0, 1e-12 * kAct)
          << "v=" << v << " a0=" << a0;
    }
  }
}

TEST(OwnAcceleration, AccountsForAForceThatStartsLate) {
  for (double delay : {5e-6, 110e-6, 1e-3}) {
    for (double a0 : {-0.5 * kAct, 0.6 * kAct}) {
      const double v = 3e-6;
      const double tau1 = return_time(v, a0, delay);
      EXPECT_NEAR(own_acceleration_from_return(v, tau1, kAct, delay), a0, 1e-9 * kAct)
          << "delay=" << delay << " a0=" << a0;
    }
  }
}

TEST(PulsePlan, MatchesTheMethodsClosedForm) {
  const double v0 = 10e-6, a0 = 36e-6, d = 0.1;
  const PulsePlan p = plan_pulses(v0, a0, kAct, d);
  const double m = std::sqrt((kAct + a0) / (2 * kAct) + (kAct - a0) / (2 * kAct) * d * d);
  ASSERT_TRUE(p.feasible);
  EXPECT_DOUBLE_EQ(p.tau2_s, v0 / (kAct - a0) * (m + 1));
  EXPECT_DOUBLE_EQ(p.tau3_s, v0 / (kAct + a0) * (m - d));
  EXPECT_DOUBLE_EQ(p.v_cross_m_s, m * v0);
  // The method's rule of thumb: the whole sequence takes about 4 |v0| / a_act.
  const double tau1 = 2 * v0 / (kAct + a0);
  EXPECT_NEAR(tau1 + p.tau2_s + p.tau3_s, 4 * v0 / kAct, 0.1 * 4 * v0 / kAct);
}

TEST(PulsePlan, ReturnsToResonanceWithRequestedRatioOverTheWholeGrid) {
  int checked = 0;
  for (double v0 = 0.1e-6; v0 <= 12.01e-6; v0 *= 1.6) {
    for (double f = -0.8; f <= 0.801; f += 0.2) {
      for (double d = 0.0; d <= 1.001; d += 0.1) {
        const double a0 = f * kAct;
        const PulsePlan p = plan_pulses(v0, a0, kAct, d);
        ASSERT_TRUE(p.feasible) << "v0=" << v0 << " a0=" << a0 << " D=" << d;
        // In the departure frame own acceleration a0 points back (+ after the second
        // passage); pulse 1 pulls back (-a_act), pulse 2 pushes (+a_act).
        const Kinematic end = integrate({0.0, v0}, {{p.tau2_s, -kAct + a0}, {p.tau3_s, kAct + a0}});
        EXPECT_NEAR(end.x, 0.0, 1e-12 * v0 * v0 / kAct) << "v0=" << v0 << " a0=" << a0;
        EXPECT_NEAR(end.v, -d * v0, 1e-12 * v0) << "v0=" << v0 << " a0=" << a0 << " D=" << d;
        ++checked;
      }
    }
  }
  EXPECT_GT(checked, 500);
}

TEST(PulsePlan, GeneralStartArrivesAtResonanceFromAnOffsetState) {
  for (double ys : {0.0, 0.2e-9, 1e-9}) {
    for (double a0 : {-0.5 * kAct, 0.5 * kAct}) {
      const double vs = 5.2e-6, vf = 0.4e-6;
      const PulsePlan p = plan_pulses_from(ys, vs, vf, a0, kAct);
      ASSERT_TRUE(p.feasible);
      const Kinematic end = integrate({ys, vs}, {{p.tau2_s, -kAct + a0}, {p.tau3_s, kAct + a0}});
      EXPECT_NEAR(end.x, 0.0, 1e-20);
      EXPECT_NEAR(end.v, -vf, 1e-15);
    }
  }
  // With no offset it is the method's plan.
  const PulsePlan a = plan_pulses(7e-6, 20e-6, kAct, 0.3);
  const PulsePlan b = plan_pulses_from(0.0, 7e-6, 0.3 * 7e-6, 20e-6, kAct);
  EXPECT_DOUBLE_EQ(a.tau2_s, b.tau2_s);
  EXPECT_DOUBLE_EQ(a.tau3_s, b.tau3_s);
}

TEST(PulsePlan, IsInfeasibleWhenOwnAccelerationReachesTheActuators) {
  EXPECT_FALSE(plan_pulses(5e-6, kAct, kAct, 0.1).feasible);
  EXPECT_FALSE(plan_pulses(5e-6, -kAct, kAct, 0.1).feasible);
  EXPECT_FALSE(plan_pulses(5e-6, NAN, kAct, 0.1).feasible);
  EXPECT_FALSE(plan_pulses(0.0, 0.0, kAct, 0.1).feasible);
}

// Terminal speed ratio |v_d / v0| when the pulses are planned with |v0|(1 + delta), a0 = 0.
double terminal_ratio_with_error(double d, double delta) {
  const double v0 = 5e-6;
  const PulsePlan p = plan_pulses(v0 * (1 + delta), 0.0, kAct, d);
  const auto vd =
      velocity_at_next_zero({0.0, v0}, {{p.tau2_s, -kAct}, {p.tau3_s, kAct}}, 0.0, 0.5 * p.tau2_s);
  return vd ? std::fabs(*vd) / v0 : NAN;
}

TEST(ErrorPropagation, UnderestimateCoastsBackSlowerToFirstOrder) {
  for (double d : {0.1, 0.3}) {
    for (double delta : {-1e-4, -1e-3, -0.01}) {
      EXPECT_NEAR(terminal_ratio_with_error(d, delta), d + delta * (1 + d), 1e-9)
          << "D=" << d << " delta=" << delta;
    }
    // The linear form holds exactly down to -D/(1+D), where the cavity stops short.
    const double delta = -0.9 * d / (1 + d);
    EXPECT_NEAR(terminal_ratio_with_error(d, delta), d + delta * (1 + d), 1e-9);
  }
}

TEST(ErrorPropagation, OverestimateArrivesTooFastAsTheExactFormSays) {
  for (double d : {0.1, 0.3}) {
    const double m = std::sqrt((1 + d * d) / 2);
    for (double delta : {0.001, 0.01, 0.05}) {
      const double exact =
          std::sqrt(d * d + 4 * m * (m + 1) * delta + 2 * (m + 1) * (m + 1) * delta * delta);
      EXPECT_NEAR(terminal_ratio_with_error(d, delta), exact, 1e-9 * exact)
          << "D=" << d << " delta=" << delta;
    }
  }
}

TEST(ErrorPropagation, OverestimateFollowsTheFirstOrderFormWhereItHolds) {
  for (double d : {0.1, 0.3}) {
    const double m = std::sqrt((1 + d * d) / 2);
    const double limit = d * d / (4 * m * (m + 1));  // first order needs delta << this
    const double delta = 0.02 * limit;
    const double first = d + delta * (1 / d + d + std::sqrt(2 + 2 / (d * d)));
    // Second-order remainder of a sqrt expansion: relative size ~ (delta / limit).
    EXPECT_NEAR(terminal_ratio_with_error(d, delta), first, 0.05 * (first - d))
        << "D=" << d << " delta=" << delta;
  }
  // Overestimates hurt more than underestimates of the same size at small D.
  EXPECT_GT(terminal_ratio_with_error(0.1, 1e-3) - 0.1,
            0.1 - terminal_ratio_with_error(0.1, -1e-3));
}

TEST(VelocityCalibration, AppliesTheTransmittedPowerCorrection) {
  const VelocityCalibration cal{2e10, 8.0, 1.4, 1.1};
  const double slope = 2e10 * 3e-6;  // V/s for 3 um/s
  EXPECT_DOUBLE_EQ(cal.estimate(slope, 8.0), 1.1 * 3e-6);
  EXPECT_NEAR(cal.estimate(slope, 2.0), 1.1 * 3e-6 * std::pow(0.25, -1.4), 1e-18);
  EXPECT_LT(cal.estimate(-slope, 8.0), 0.0);  // sign follows the slope
  (void)kMicro;
}

// The model strategy's curve: exp of a polynomial in t = ln(-ln(T_pk/T_max)), t clamped to the
// fitted range; an empty range is no curve.
TEST(VelocityCurve, IsThePolynomialInItsVariableClampedToItsRange) {
  VelocityCurve c;
  EXPECT_FALSE(c.calibrated());
  c.c[0] = 0.1;
  c.c[1] = -0.2;
  c.c[7] = 0.01;
  c.t_lo = -3.0;
  c.t_hi = 0.5;
  ASSERT_TRUE(c.calibrated());
  const double r = 0.6;
  const double t = std::log(-std::log(r));
  EXPECT_NEAR(c.correction(r), std::exp(0.1 - 0.2 * t + 0.01 * std::pow(t, 7)), 1e-14);
  const double slope = 2e10 * 3e-6;
  EXPECT_NEAR(c.estimate(slope, 8.0 * r, 2e10, 8.0), 3e-6 * c.correction(r), 1e-18);
  // Beyond the range: the value at its end. T_pk >= T_max is the slow end.
  const auto at = [&](double tt) { return std::exp(0.1 - 0.2 * tt + 0.01 * std::pow(tt, 7)); };
  EXPECT_NEAR(c.correction(std::exp(-std::exp(2.0))), at(0.5), 1e-14);
  EXPECT_NEAR(c.correction(0.999999), at(-3.0), 1e-14);
  EXPECT_NEAR(c.correction(1.2), at(-3.0), 1e-14);
}

}  // namespace
}  // namespace gl::lock

namespace gl::lock {
namespace {

// The terminal margin of the model strategy (terminal_margin), checked on the exact free-mass
// kinematics: the cavity leaves the resonance at its true speed V (a0 = 0), the pulses are
// planned from a measured speed V (1 + delta) and applied to the true motion, and the ratio it
// comes back through the resonance with is computed piece by piece (constant acceleration within
// each pulse, constant velocity in the coast).
double arrival_ratio_with_margin(double d, double delta, double budget_s) {
  constexpr double v_true = 5e-6;
  const double v_hat = v_true * (1.0 + delta);
  const TerminalMargin t = terminal_margin(v_hat, d, kAct, budget_s);
  const PulsePlan p = plan_pulses_from(-t.glide_m, v_hat, t.approach_m_s, 0.0, kAct);
  EXPECT_TRUE(p.feasible);
  // Departure frame: x > 0 on the side the cavity left to, the resonance at x = 0.
  double x = 0.0, v = v_true;
  const auto piece = [&](double a, double t_s) {
    // x(t) = x + v t - a t^2 / 2 comes back to 0 (moving towards it) at t = (v + sqrt(v^2 + 2 a x))
    // / a with speed sqrt(v^2 + 2 a x), for either sign of a; that crossing ends the motion.
    const double disc = v * v + 2.0 * a * x;
    if (disc >= 0.0) {
      const double tc = (v + std::sqrt(disc)) / a;
      if (tc >= 0.0 && tc <= t_s) return std::sqrt(disc);
    }
    x += v * t_s - 0.5 * a * t_s * t_s;
    v -= a * t_s;
    return -1.0;
  };
  // Pulse 1 decelerates the departure (a > 0 in this frame's braking sign), pulse 2 brakes the
  // approach.
  double r = piece(kAct, p.tau2_s);
  if (r < 0.0) r = piece(-kAct, p.tau3_s);
  if (r < 0.0 && v < 0.0 && x > 0.0) r = -v;  // the coast at constant velocity
  return r < 0.0 ? 0.0 : r / v_true;          // 0: it does not come back
}

TEST(TerminalMargin, ArrivesAtHalfDWithAnExactSpeedAndWithinDForErrorsUpToHalfD) {
  for (const double d : {0.1, 0.3}) {
    EXPECT_NEAR(arrival_ratio_with_margin(d, 0.0, 1.0), 0.5 * d, 1e-9) << "D " << d;
    // To first order the arrival ratio is D/2 + delta across the whole window.
    for (const double delta : {-0.4, -0.2, 0.2, 0.4}) {
      const double r = arrival_ratio_with_margin(d, delta * d, 1.0);
      EXPECT_GT(r, 0.0) << "D " << d << " delta " << delta * d;
      EXPECT_LE(r, d) << "D " << d << " delta " << delta * d;
      EXPECT_NEAR(r, 0.5 * d + delta * d, 0.1 * d) << "D " << d << " delta " << delta * d;
    }
  }
}

TEST(TerminalMargin, AbsorbsAnOverestimateThatTheMethodsPlanAmplifies) {
  // One per cent too fast: the method's plan (no margin: a budget too small for a coast) comes
  // back at ~0.26 (Section 7), the margin's at ~0.06.
  EXPECT_GT(arrival_ratio_with_margin(0.1, 0.01, 0.0), 0.2);
  EXPECT_LT(arrival_ratio_with_margin(0.1, 0.01, 1.0), 0.1);
}

TEST(TerminalMargin, FitsItsCoastIntoTheBudgetOrFallsBackToTheMethodsPlan) {
  constexpr double v = 8e-6;
  const TerminalMargin full = terminal_margin(v, 0.1, kAct, 1.0);
  EXPECT_DOUBLE_EQ(full.margin, 0.05);
  EXPECT_DOUBLE_EQ(full.aim, 0.05);
  const PulsePlan pf = plan_pulses(v, 0.0, kAct, full.aim);
  EXPECT_NEAR(full.glide_s, pf.tau2_s + pf.tau3_s, 1e-12);  // K |v0| / a_act
  for (const double budget : {0.09, 0.07, 0.055}) {
    const TerminalMargin t = terminal_margin(v, 0.1, kAct, budget);
    EXPECT_LT(t.margin, 0.05) << budget;
    EXPECT_NEAR(t.aim + t.margin, 0.1, 1e-12) << budget;
    const PulsePlan p = plan_pulses_from(-t.glide_m, v, t.approach_m_s, 0.0, kAct);
    EXPECT_NEAR(p.tau2_s + p.tau3_s + t.glide_s, budget, 1e-9) << budget;
  }
  const TerminalMargin none = terminal_margin(v, 0.1, kAct, 0.01);
  EXPECT_EQ(none.margin, 0.0);
  EXPECT_EQ(none.aim, 0.1);
  EXPECT_EQ(none.glide_s, 0.0);
}

}  // namespace
}  // namespace gl::lock
