// The physics of an attempt (lock/attempt_plan.hpp) against closed forms, without waveforms:
// the force schedule's arithmetic, the debounce, the verdicts on a passage, the return's boost,
// the recovery's brake, the gain ratio from the return, and the pulses of each strategy.
#include "lock/attempt_plan.hpp"

#include <gtest/gtest.h>

#include <cmath>

#include "lock/planner.hpp"

namespace gl::lock {
namespace {

constexpr double kFs = 200e3;

TEST(ForceSchedule, ACommandTakesTheFractionOfEachSegmentItsSampleOverlaps) {
  ForceSchedule f;
  EXPECT_TRUE(f.empty());
  f.set(ForceSlot::kPulse1, {10.25, 12.5, 2.0});
  f.set(ForceSlot::kPulse2, {12.5, 14.0, -3.0});
  EXPECT_FALSE(f.empty());
  EXPECT_DOUBLE_EQ(f.accel(10.0, 0.0), 0.75 * 2.0);
  EXPECT_DOUBLE_EQ(f.accel(11.0, 0.0), 2.0);
  EXPECT_DOUBLE_EQ(f.accel(12.0, 0.0), 0.5 * 2.0 + 0.5 * -3.0);
  EXPECT_DOUBLE_EQ(f.accel(14.0, 0.0), 0.0);
  EXPECT_TRUE(f.edge_in(10.0));
  EXPECT_FALSE(f.edge_in(11.0));
  EXPECT_TRUE(f.edge_in(12.0));
  EXPECT_TRUE(f.edge_in(13.5));  // pulse 2 ends at 14.0, inside [13.5, 14.5)
  f.drop(ForceSlot::kPulse1);
  EXPECT_FALSE(f.used(ForceSlot::kPulse1));
  EXPECT_DOUBLE_EQ(f.accel(11.0, 0.0), 0.0);
  f.clear();
  EXPECT_TRUE(f.empty());
}

TEST(ForceSchedule, AHoldSegmentCancelsTheSuspensionAndAnOpenEndIsNoEdge) {
  ForceSchedule f;
  f.set(ForceSlot::kGlide, {0.0, 100.0, 1.0, true});
  EXPECT_DOUBLE_EQ(f.accel(5.0, 0.25), 0.75);
  f.set(ForceSlot::kReturn, {3.5, kForever, -2.0});
  EXPECT_TRUE(f.edge_in(3.0));
  EXPECT_FALSE(f.edge_in(1e6));
  f.end_at(ForceSlot::kReturn, 8.0);
  EXPECT_DOUBLE_EQ(f[ForceSlot::kReturn].end, 8.0);
  f.end_at(ForceSlot::kReturn, 9.0);  // only ever shortened
  EXPECT_DOUBLE_EQ(f[ForceSlot::kReturn].end, 8.0);
}

TEST(Persistence, CountsConsecutiveSamplesAndStartsAgainOnAMiss) {
  Persistence p;
  EXPECT_FALSE(p.hold(true, 10, 3.0));
  EXPECT_FALSE(p.hold(true, 11, 3.0));
  EXPECT_TRUE(p.hold(true, 12, 3.0));
  EXPECT_FALSE(p.hold(false, 13, 3.0));
  EXPECT_EQ(p.since, -1);
  EXPECT_FALSE(p.hold(true, 14, 3.0));
  EXPECT_FALSE(p.hold(true, 15, 3.0));
  EXPECT_TRUE(p.hold(true, 16, 3.0));
}

TEST(AttemptPlan, TimingHelpersAreTheirClosedForms) {
  ControllerOptions o;
  EXPECT_EQ(samples_in(1e-3, kFs), 200);
  EXPECT_EQ(samples_in(1.000001e-3, kFs), 201);
  EXPECT_EQ(measurement_samples(o),
            o.slope_span_samples + static_cast<std::int64_t>(std::ceil(o.peak_window_s * kFs)) + 2);
  o.crossing_lag_s = 20e-6;
  o.crossing_lag_slope_s = -5e-6;
  EXPECT_NEAR(crossing_lag_samples(o, 1e-5), (20e-6 - 5e-6) * kFs, 1e-9);  // one decade up
  EXPECT_NEAR(crossing_lag_samples(o, -1e-6), 20e-6 * kFs, 1e-9);          // sign ignored
  o.crossing_lag_s = 1.0;
  EXPECT_NEAR(crossing_lag_samples(o, 1e-6), 5e-3 * kFs, 1e-9);  // clamped to 5 ms
}

TEST(AttemptPlan, TheSequenceLengthOfThePapersMethodIsFourSpeedsOverTheForce) {
  ControllerOptions o;
  const double v = 5e-6, a = o.a_act_m_s2, d = 0.1;
  // plan_pulses with a0 = 0: M = sqrt((1 + D^2) / 2), tau2 = v/a (M + 1), tau3 = v/a (M - D).
  const double m = std::sqrt((1.0 + d * d) / 2.0);
  const double expected = 2.0 * v / a + v / a * (m + 1.0) + v / a * (m - d);
  EXPECT_NEAR(predicted_sequence_s(o, Strategy::kGuided2, d, v), expected, 1e-12);
  // The model strategy's boosted return and stronger pulses.
  const double ap = model_pulse_accel(o);
  EXPECT_DOUBLE_EQ(ap, o.output_limit_V * o.actuator_gain_m_s2_per_V);
  const double back = v * std::sqrt(a / ap);
  const double expected_model = v / ap + back / a + back / ap * (m + 1.0) + back / ap * (m - d);
  EXPECT_NEAR(predicted_sequence_s(o, Strategy::kModel, d, v), expected_model, 1e-12);
}

TEST(AttemptPlan, APassageIsDeclinedForTheFirstReasonThatApplies) {
  ControllerOptions o;
  const auto nan = std::numeric_limits<double>::quiet_NaN();
  EXPECT_EQ(judge_first_passage(o, Strategy::kGuided2, 0.1, nan, PassageCheck::kNotMeasured),
            AbortReason::kMeasurementInvalid);
  EXPECT_EQ(judge_first_passage(o, Strategy::kGuided2, 0.1, 5e-6, PassageCheck::kInconsistent),
            AbortReason::kMeasurementInvalid);
  EXPECT_EQ(judge_first_passage(o, Strategy::kGuided2, 0.1, -20e-6, PassageCheck::kMeasured),
            AbortReason::kSpeedTooHigh);
  o.max_sequence_s = 0.9 * predicted_sequence_s(o, Strategy::kGuided2, 0.1, 5e-6);
  EXPECT_EQ(judge_first_passage(o, Strategy::kGuided2, 0.1, 5e-6, PassageCheck::kNotMeasured),
            AbortReason::kSequenceTooLong);
  o.max_sequence_s = 1.1 * predicted_sequence_s(o, Strategy::kGuided2, 0.1, 5e-6);
  EXPECT_EQ(judge_first_passage(o, Strategy::kGuided2, 0.1, 5e-6, PassageCheck::kNotMeasured),
            AbortReason::kNone);
  EXPECT_EQ(judge_second_passage(o, nan), AbortReason::kMeasurementInvalid);
  EXPECT_EQ(judge_second_passage(o, 16e-6), AbortReason::kSpeedTooHigh);
  EXPECT_EQ(judge_second_passage(o, -5e-6), AbortReason::kNone);
}

TEST(AttemptPlan, TheReturnBoostLastsUntilThePredictedTurningPoint) {
  ControllerOptions o;
  const double a = o.a_act_m_s2, ap = model_pulse_accel(o), v1 = 6e-6;
  const double start = 1000.0, now = 1100.0;  // the tau1 force has acted for 100 samples
  const auto boost = return_boost(o, v1, +1.0, start, now);
  ASSERT_TRUE(boost);
  const double v_left = v1 - a * 100.0 / kFs;
  EXPECT_DOUBLE_EQ(boost->start, now);
  EXPECT_NEAR(boost->end, now + v_left / ap * kFs, 1e-9);
  EXPECT_DOUBLE_EQ(boost->accel_m_s2, -(ap - a));
  // Past the turning point, or with pulses no stronger than a_act: none.
  EXPECT_FALSE(return_boost(o, v1, +1.0, start, start + v1 / a * kFs + 1.0));
  o.pulse_accel_m_s2 = a;
  EXPECT_FALSE(return_boost(o, v1, +1.0, start, now));
}

TEST(AttemptPlan, ABrakeStopsThePassageWithinItsOwnDuration) {
  ControllerOptions o;
  const double a = o.a_act_m_s2, v = -12e-6, cross = 5000.0;
  const auto b = brake(o, v, cross, cross + 30.0);
  ASSERT_TRUE(b);
  EXPECT_DOUBLE_EQ(b->accel_m_s2, a);  // against the velocity
  EXPECT_NEAR(b->end, cross + 12e-6 / a * kFs, 1e-9);
  EXPECT_FALSE(brake(o, v, cross, b->end));  // already over
}

TEST(AttemptPlan, TheGainRatioIsTheReturnsMeasurementWeightedAgainstThePrior) {
  ControllerOptions o;
  AttemptKinematics k;
  k.t1 = 0.0;
  k.t2 = kFs;                 // tau1 = 1 s
  k.act2 = {0.0, 2e-6, 0.0};  // dx_act = 2 um, no actuated velocity at either end
  const double g_true = 1.2;  // num / den = -tau1 (v1 + v2) / 2 / dx_act
  k.v1_m_s = 3e-6;
  k.v2_m_s = -4.0 * g_true * 1e-6 - 3e-6;
  o.actuator_gain_error = 0.1;
  o.velocity_error = 0.0;  // an exact measurement: weight 1
  EXPECT_NEAR(actuator_gain_ratio(o, k), g_true, 1e-12);
  o.velocity_error = 0.05;
  const double sm = 0.5 * 1.0 * 0.05 * std::hypot(k.v1_m_s, k.v2_m_s) / 2e-6;
  const double w = 0.01 / (0.01 + sm * sm);
  EXPECT_NEAR(actuator_gain_ratio(o, k), 1.0 + w * (g_true - 1.0), 1e-12);
  o.velocity_error = 0.0;
  o.actuator_gain_error = 0.05;  // clamped to 1 + 3 sigma
  EXPECT_NEAR(actuator_gain_ratio(o, k), 1.15, 1e-12);
  o.actuator_gain_error = 0.0;  // no prior spread: the configured gain
  EXPECT_EQ(actuator_gain_ratio(o, k), 1.0);
}

// A free-mass return: the cavity left at +v at the first crossing, the tau1 force -a_act acted
// from it, and it is back at -v after tau1 = 2 v / a_act; pulse 1 starts at the second crossing.
AttemptKinematics free_return(const ControllerOptions& o, double v) {
  const double a = o.a_act_m_s2, tau1 = 2.0 * v / a;
  AttemptKinematics k;
  k.v1_m_s = v;
  k.v2_m_s = -v;
  k.t1 = 1000.0;
  k.force_start1 = k.t1;
  k.t2 = k.t1 + tau1 * kFs;
  k.flip = k.t2;
  k.now = k.t2;
  k.dir2 = -1;
  k.u_return_m_s2 = -a;
  k.u_pulse1_m_s2 = a;
  k.act2 = {-a, -0.5 * a * tau1 * tau1, -a * tau1};
  return k;
}

TEST(AttemptPlan, Guided1PlansTheMethodsClosedFormWithNoOwnAcceleration) {
  ControllerOptions o;
  const double v = 5e-6, a = o.a_act_m_s2, d = 0.1;
  const AttemptKinematics k = free_return(o, v);
  const SequencePlan p = plan_sequence(o, ActuatedModel{}, Strategy::kGuided1, d, k);
  ASSERT_TRUE(p.ok()) << to_string(p.abort);
  const double m = std::sqrt((1.0 + d * d) / 2.0);
  EXPECT_EQ(p.a0_m_s2, 0.0);
  EXPECT_NEAR(p.tau2_s, v / a * (m + 1.0), 1e-12);
  EXPECT_NEAR(p.tau3_s, v / a * (m - d), 1e-12);
  EXPECT_NEAR(p.end1, k.flip + p.tau2_s * kFs, 1e-6);
  EXPECT_DOUBLE_EQ(p.pulse2.start, p.end1);
  EXPECT_NEAR(p.pulse2.end, p.end1 + p.tau3_s * kFs, 1e-6);
  EXPECT_DOUBLE_EQ(p.pulse2.accel_m_s2, -a);  // along the departure from the second passage
  EXPECT_FALSE(p.glide);
  EXPECT_FALSE(p.pulse1_boost);
  EXPECT_TRUE(std::isnan(p.gain_ratio));
}

TEST(AttemptPlan, Guided2TakesTheOwnAccelerationItsReturnTimeMeasured) {
  ControllerOptions o;
  const double v = 5e-6, a = o.a_act_m_s2, d = 0.1;
  AttemptKinematics k = free_return(o, v);
  k.t2 = k.t1 + 0.9 * (k.t2 - k.t1);  // back sooner: an own acceleration towards the resonance
  k.flip = k.now = k.t2;
  const double tau1 = (k.t2 - k.t1) / kFs;
  const double a0 = (2.0 * v * tau1 - a * tau1 * tau1) / (tau1 * tau1);  // Section 4, delay 0
  const SequencePlan p = plan_sequence(o, ActuatedModel{}, Strategy::kGuided2, d, k);
  ASSERT_TRUE(p.ok()) << to_string(p.abort);
  EXPECT_NEAR(p.a0_m_s2, a0, 1e-15);
  const PulsePlan closed = plan_pulses(v, a0, a, d);  // Section 5's M formula
  EXPECT_NEAR(p.tau2_s, closed.tau2_s, 1e-12);
  EXPECT_NEAR(p.tau3_s, closed.tau3_s, 1e-12);
  // An own acceleration beyond a_act cannot be planned against.
  k.t2 = k.t1 + 0.3 * (k.t2 - k.t1);
  EXPECT_EQ(plan_sequence(o, ActuatedModel{}, Strategy::kGuided2, d, k).abort,
            AbortReason::kAccelOutOfRange);
}

TEST(AttemptPlan, APlanTooLongOrTooLateIsRefusedWithItsDurationsRecorded) {
  ControllerOptions o;
  AttemptKinematics k = free_return(o, 5e-6);
  o.max_sequence_s = (k.t2 - k.t1) / kFs + 1e-3;
  SequencePlan p = plan_sequence(o, ActuatedModel{}, Strategy::kGuided1, 0.1, k);
  EXPECT_EQ(p.abort, AbortReason::kSequenceTooLong);
  EXPECT_FALSE(std::isnan(p.tau2_s));
  o = ControllerOptions{};
  k.now = k.flip + 1.5 * p.tau2_s * kFs;  // pulse 1 would already have ended
  p = plan_sequence(o, ActuatedModel{}, Strategy::kGuided1, 0.1, k);
  EXPECT_EQ(p.abort, AbortReason::kPlanTooLate);
}

// On a nearly free mass (a pendulum at 1 mHz, a flat coil driver) and with the actuator's gain
// as configured, the model strategy's plan is the free-mass closed form to its terminal margin
// (planner.hpp, terminal_margin), with its stronger pulses and its glide.
TEST(AttemptPlan, TheModelPlanOnAFreeMassIsTheClosedFormToItsMargin) {
  ControllerOptions o;
  o.actuator_gain_error = 0.0;  // g = 1
  const double v = 5e-6, d = 0.1, ap = model_pulse_accel(o), a = o.a_act_m_s2;
  const AttemptKinematics k = free_return(o, v);
  const ActuatedModel free_mass(1e-3, 10.0, 0.0, kFs);
  const SequencePlan p = plan_sequence(o, free_mass, Strategy::kModel, d, k);
  ASSERT_TRUE(p.ok()) << to_string(p.abort);
  EXPECT_EQ(p.gain_ratio, 1.0);
  EXPECT_NEAR(p.a0_m_s2, 0.0, 1e-12);
  const double tau1 = (k.t2 - k.t1) / kFs;
  const TerminalMargin margin = terminal_margin(v, d, ap, o.max_sequence_s - tau1);
  const PulsePlan closed = plan_pulses_from(-margin.glide_m, v, margin.approach_m_s, 0.0, ap);
  // To Newton's tolerances (a few 1e-14 m of the terminal position here).
  EXPECT_NEAR(p.tau2_s, closed.tau2_s, 1e-5 * closed.tau2_s);
  EXPECT_NEAR(p.tau3_s, closed.tau3_s, 1e-5 * closed.tau3_s);
  EXPECT_DOUBLE_EQ(p.pulse2.accel_m_s2, -ap);
  ASSERT_TRUE(p.glide);
  EXPECT_TRUE(p.glide->hold);
  EXPECT_NEAR(p.glide->end - p.glide->start, 2.0 * margin.glide_s * kFs, 1e-6);
  ASSERT_TRUE(p.pulse1_boost);
  EXPECT_DOUBLE_EQ(p.pulse1_boost->accel_m_s2, a * (ap / a - 1.0));
  EXPECT_DOUBLE_EQ(p.pulse1_boost->end, p.end1);
}

TEST(AttemptPlan, ArmArgumentsAreCheckedInOnePlace) {
  EXPECT_EQ(arm_error(Strategy::kModel, 0.1, Mode::kLock), nullptr);
  EXPECT_NE(arm_error(Strategy::kModel, 1.5, Mode::kLock), nullptr);
  EXPECT_NE(arm_error(Strategy::kModel, std::nan(""), Mode::kLock), nullptr);
  EXPECT_NE(arm_error(Strategy::kNone, 0.1, Mode::kDecel), nullptr);
  EXPECT_EQ(arm_error(Strategy::kNone, 0.1, Mode::kLock), nullptr);
}

}  // namespace
}  // namespace gl::lock
