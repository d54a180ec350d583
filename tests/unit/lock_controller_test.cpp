// The guided-lock state machine on the kinematic test cavity (constant own acceleration plus
// the actuator, steady-state Airy/PDH optics, the loop's 21-sample output latency).
//
// Covers the success path of every strategy and mode, each failure path (no return,
// infeasible plan, too fast, sequence too long, no terminal passage, catch failure, lock
// loss), the commands and the safe state. Quantitative expectations are the method's closed
// forms, which assume exact estimates: for those the cavity's finesse is lowered to 50 and the
// slope span to 2 samples, so that the steady-state PDH curvature biases the velocity by
// ~1e-5 (at finesse 500 it is ~0.3 % at 5 um/s, which Section 7 turns into percent-level ratio
// errors, and into no return at all when a large a0 pushes away during the final coast).
#include <gtest/gtest.h>

#include <cmath>
#include <limits>
#include <memory>
#include <utility>

#include "lock/planner.hpp"
#include "support/kinematic_loop.hpp"

namespace gl::lock {
namespace {

using gl::testing::KinematicLoop;
using gl::testing::options_for;
using gl::testing::passing_cavity;

constexpr double kAct = 360e-6;  // default a_act [m/s^2]

ControllerOptions exact_options(const sim::KinematicCavityOptions& c) {
  ControllerOptions o = options_for(c);
  o.slope_span_samples = 2;
  o.peak_window_s = 50e-6;
  o.rest_s = 0.05;
  return o;
}

// A passing cavity whose passages the estimator measures exactly (see the top of the file).
sim::KinematicCavityOptions exact_cavity(double v_m_s, double a0_m_s2) {
  auto c = passing_cavity(v_m_s, a0_m_s2);
  c.finesse = 50.0;
  return c;
}

// Runs one attempt in the given strategy and mode and returns its record.
AttemptRecord one_attempt(const sim::KinematicCavityOptions& c, const ControllerOptions& o,
                          Strategy s, Mode m, double ratio, KinematicLoop** keep = nullptr,
                          const ServoOptions& servo = {}) {
  static thread_local std::unique_ptr<KinematicLoop> loop;
  loop = std::make_unique<KinematicLoop>(c, o, servo);
  EXPECT_EQ(loop->controller.arm(s, ratio, m), CommandStatus::kOk);
  AttemptRecord r;
  EXPECT_TRUE(loop->next_record(r, 2.0)) << "no attempt record within 2 s";
  if (keep) *keep = loop.get();
  return r;
}

// What a passage does not measure is recorded as unknown (NaN, '-' in the clients), never as a
// number: a zero slope (a flat PDH under the servo) used to record a terminal velocity of
// exactly 0, printed "vd +0.000 um/s (|vd/v2| 0.000)".
TEST(Controller, APassageThatMeasuresNoSpeedGivesNaNNotANumber) {
  Passage p;
  p.direction = -1;
  p.t_peak_V = 5.0;
  EXPECT_TRUE(std::isnan(measured_velocity(0.0, p)));  // zero slope
  EXPECT_TRUE(std::isnan(measured_velocity(-0.0, p)));
  EXPECT_TRUE(std::isnan(measured_velocity(+2e-6, p)));  // against the crossing
  EXPECT_EQ(measured_velocity(-2e-6, p), -2e-6);
  p.clipped = true;
  EXPECT_TRUE(std::isnan(measured_velocity(-2e-6, p)));
  p.clipped = false;
  p.t_peak_V = 0.0;
  EXPECT_TRUE(std::isnan(measured_velocity(-2e-6, p)));
  EXPECT_TRUE(std::isnan(measured_velocity(std::numeric_limits<double>::infinity(), p)));
}

TEST(Controller, StartsIdleWithZeroOutput) {
  const auto c = passing_cavity(3e-6, 0.0);
  KinematicLoop loop(c, exact_options(c));
  EXPECT_EQ(loop.controller.state(), State::kIdle);
  loop.run_for(0.02);  // passes the resonance unarmed
  EXPECT_EQ(loop.controller.last_output_V(), 0.0);
  EXPECT_EQ(loop.controller.counters().attempts, 0u);
}

// The exact return of a cavity leaving at speed v with own acceleration a0 (method sign) when
// the actuator's -a_act starts `delay` after the crossing: returns (tau1, speed at return).
std::pair<double, double> exact_return(double v, double a0, double delay) {
  const double x_d = v * delay - 0.5 * a0 * delay * delay;
  const double v_d = v - a0 * delay;
  const double a = a0 + kAct;
  const double t = (v_d + std::sqrt(v_d * v_d + 2 * a * x_d)) / a;
  return {delay + t, a * t - v_d};
}

TEST(Controller, Guided2MeasuresOwnAccelerationFromTheReturnTime) {
  for (double v : {2e-6, 5e-6, -8e-6}) {
    for (double a_phys : {-60e-6, 0.0, 90e-6}) {
      const auto c = exact_cavity(v, a_phys);
      const AttemptRecord r =
          one_attempt(c, exact_options(c), Strategy::kGuided2, Mode::kDecel, 0.1);
      // Method convention: a0 > 0 points back towards the resonance after the first passage.
      const double a0_method = -std::copysign(1.0, v) * a_phys;
      EXPECT_NEAR(r.a0_m_s2, a0_method, 1e-3 * kAct) << "v=" << v << " a=" << a_phys;
      EXPECT_NEAR(r.v1_m_s, v, 1e-3 * std::fabs(v));
      // The force starts on the sample after the crossing plus the output latency.
      const double t_cross = r.t_start_s * 200e3;
      const double delay = (std::floor(t_cross) + 1 + c.latency_samples - t_cross) / 200e3;
      const auto [tau1, speed2] = exact_return(std::fabs(v), a0_method, delay);
      EXPECT_NEAR(r.tau1_s, tau1, 0.05 / 200e3) << "v=" << v << " a=" << a_phys;
      EXPECT_NEAR(r.v2_m_s, -std::copysign(speed2, v), 1e-3 * std::fabs(v));
    }
  }
}

TEST(Controller, Guided2DeceleratesToTheRequestedRatio) {
  for (double d : {0.1, 0.3}) {
    for (double a_phys : {-100e-6, 0.0, 100e-6}) {
      const auto c = exact_cavity(5e-6, a_phys);
      const AttemptRecord r = one_attempt(c, exact_options(c), Strategy::kGuided2, Mode::kDecel, d);
      ASSERT_EQ(r.outcome, Outcome::kDecelMeasured) << to_string(r.reason);
      EXPECT_NEAR(r.vd_m_s / r.v2_m_s, -d, 0.005) << "D=" << d << " a=" << a_phys;
    }
  }
}

// The model strategy on a plant its model describes: the kinematic cavity is a free mass with a
// flat actuator, which the model is at a 0.01 Hz, Q 1e6 suspension with no coil pole. With exact
// speeds it arrives where its plan says: at D/2, through the glide of its terminal margin.
ControllerOptions model_of_the_kinematic_plant(const sim::KinematicCavityOptions& c) {
  ControllerOptions o = exact_options(c);
  o.pendulum_hz = 0.01;
  o.pendulum_q = 1e6;
  o.actuator_pole_hz = 0.0;
  return o;
}

TEST(Controller, ModelStrategyDeceleratesToTheRequestedRatioOnThePlantItModels) {
  for (double d : {0.1, 0.3}) {
    for (double a_phys : {-100e-6, 0.0, 100e-6}) {
      const auto c = exact_cavity(5e-6, a_phys);
      const ControllerOptions o = model_of_the_kinematic_plant(c);
      const AttemptRecord r = one_attempt(c, o, Strategy::kModel, Mode::kDecel, d);
      ASSERT_EQ(r.outcome, Outcome::kDecelMeasured) << to_string(r.reason);
      EXPECT_EQ(r.strategy, Strategy::kModel);
      // Its plan glides in at D/2 (planner.hpp, terminal_margin): the sequence fits max_sequence_s.
      EXPECT_NEAR(r.vd_m_s / r.v2_m_s, -0.5 * d, 0.005) << "D=" << d << " a=" << a_phys;
      // The own acceleration from the two passages and the return time, in the frame of the
      // departure from the second passage.
      EXPECT_NEAR(r.a0_m_s2, std::copysign(1.0, r.v2_m_s) * a_phys, 1e-6) << "a=" << a_phys;
    }
  }
}

// The servo's timing gate: the model strategy's pulse 2 ends a few line widths out (the glide's
// gate), where the transmission already rises above engage_threshold for a fast passage; the
// servo waits for the glide (engaged during pulse 2 it fails the catch at 9 um/s).
TEST(Controller, ModelStrategyEngagesTheServoOnlyAfterItsLastPulse) {
  for (double v : {2e-6, 5e-6, 9e-6}) {
    const auto c = exact_cavity(v, 0.0);
    KinematicLoop* loop = nullptr;
    const AttemptRecord r =
        one_attempt(c, model_of_the_kinematic_plant(c), Strategy::kModel, Mode::kLock, 0.1, &loop);
    ASSERT_EQ(r.outcome, Outcome::kLocked) << to_string(r.reason) << " v=" << v;
    EXPECT_GE(r.t_engage_s, r.t_second_s + r.tau2_s + r.tau3_s) << "v=" << v;
  }
}

// A fast passage, whose full margin would not fit max_sequence_s at a_act: the stronger pulses
// after the second passage ([lock] pulse_accel_m_s2, by default the actuator's range) shorten
// tau2 and tau3, and it still arrives at D/2 within the limit.
TEST(Controller, ModelStrategyShortensTheSequenceOfAFastPassageWithStrongerPulses) {
  for (double a_phys : {-50e-6, 0.0, 50e-6}) {
    const auto c = exact_cavity(11e-6, a_phys);
    const ControllerOptions o = model_of_the_kinematic_plant(c);
    const AttemptRecord r = one_attempt(c, o, Strategy::kModel, Mode::kDecel, 0.1);
    ASSERT_EQ(r.outcome, Outcome::kDecelMeasured) << to_string(r.reason);
    const double speed = std::fabs(r.v2_m_s);
    // At a_act the pulses alone would take about K |v0| / a_act and the glide as long again.
    const PulsePlan slow = plan_pulses(speed, r.a0_m_s2, kAct, 0.05);
    EXPECT_LT(r.tau2_s + r.tau3_s, 0.9 * (slow.tau2_s + slow.tau3_s)) << "a=" << a_phys;
    EXPECT_LE(r.tau1_s + r.tau2_s + r.tau3_s, o.max_sequence_s);
    EXPECT_NEAR(r.vd_m_s / r.v2_m_s, -0.05, 0.005) << "a=" << a_phys;
  }
}

// The actuator's gain, measured on the return (docs/method.md, Section 11, item 6): the plant's
// actuator is g times what the controller is configured for. With exact speeds (velocity_error
// at its floor) the return under two force levels gives g, and the plan scaled by it arrives at
// D/2 as on the nominal plant, whatever the free acceleration.
TEST(Controller, ModelStrategyMeasuresTheActuatorsGainOnItsReturn) {
  for (double g : {0.95, 1.0, 1.05}) {
    for (double a_phys : {-50e-6, 0.0, 50e-6}) {
      const auto nominal = exact_cavity(5e-6, a_phys);
      ControllerOptions o = model_of_the_kinematic_plant(nominal);
      o.velocity_error = 1e-4;
      auto plant = nominal;
      plant.actuator_gain_m_s2_per_V *= g;
      const AttemptRecord r = one_attempt(plant, o, Strategy::kModel, Mode::kDecel, 0.1);
      ASSERT_EQ(r.outcome, Outcome::kDecelMeasured) << to_string(r.reason) << " g=" << g;
      EXPECT_NEAR(r.gain_ratio, g, 2e-3) << "g=" << g << " a=" << a_phys;
      EXPECT_NEAR(r.vd_m_s / r.v2_m_s, -0.05, 0.005) << "g=" << g << " a=" << a_phys;
      EXPECT_NEAR(r.a0_m_s2, std::copysign(1.0, r.v2_m_s) * a_phys, 2e-3 * kAct) << "g=" << g;
    }
  }
}

// Without the measurement (actuator_gain_error = 0: the configured gain is trusted) a plant 5 %
// stronger takes the gain error for a free acceleration and misses the aim by about eps
// (|v0| + v_d + a_act T) / |v0|; a measurement weighed down by a large velocity_error stays near
// the configuration.
TEST(Controller, ModelStrategyTrustsTheConfiguredGainWhenToldTo) {
  const auto nominal = exact_cavity(5e-6, 0.0);
  auto plant = nominal;
  plant.actuator_gain_m_s2_per_V *= 1.05;
  ControllerOptions o = model_of_the_kinematic_plant(nominal);
  o.actuator_gain_error = 0.0;
  const AttemptRecord trusted = one_attempt(plant, o, Strategy::kModel, Mode::kDecel, 0.1);
  EXPECT_EQ(trusted.gain_ratio, 1.0);
  if (trusted.outcome == Outcome::kDecelMeasured) {
    EXPECT_GT(std::fabs(trusted.vd_m_s / trusted.v2_m_s + 0.05), 0.02);
  } else {
    EXPECT_EQ(trusted.reason, AbortReason::kNoTerminalPassage);  // stopped short
  }
  o.actuator_gain_error = 0.1;
  o.velocity_error = 0.2;  // a measurement ~0.5 rms against a prior of 0.1
  const AttemptRecord weighed = one_attempt(plant, o, Strategy::kModel, Mode::kDecel, 0.1);
  EXPECT_GT(weighed.gain_ratio, 1.0);
  EXPECT_LT(weighed.gain_ratio, 1.005);
}

// Recovery (Section 12): plain acquisition at a 6 um/s passage fails its catch (the servo
// cannot stop it within the line), and the servo's kick leaves the length moving. The
// controller then brakes every passage faster than recover_speed_m_s (a pulse against the
// measured velocity, nothing else on the output) and re-arms at the first one no faster; with
// recover_timeout_s = 0 it re-arms after lost_hold_s as before.
// Plain acquisition armed on a cavity passing at 6 um/s, run until that catch has failed.
std::unique_ptr<KinematicLoop> after_a_failed_catch(double recover_speed, double recover_timeout) {
  const auto c = passing_cavity(6e-6, 0.0);
  ControllerOptions o = exact_options(c);
  o.recover_speed_m_s = recover_speed;
  o.recover_timeout_s = recover_timeout;
  auto loop = std::make_unique<KinematicLoop>(c, o);
  EXPECT_EQ(loop->controller.arm(Strategy::kNone, 0.1, Mode::kLock), CommandStatus::kOk);
  AttemptRecord r;
  EXPECT_TRUE(loop->next_record(r, 1.0));
  EXPECT_EQ(r.reason, AbortReason::kCatchFailed);
  return loop;
}

TEST(Controller, RecoversAfterAFailedCatchBeforeReArming) {
  // Every passage of this drifting cavity is faster than recover_speed.
  const auto owned = after_a_failed_catch(1e-6, 2.0);
  KinematicLoop& loop = *owned;
  const double gain = loop.cavity.options().actuator_gain_m_s2_per_V;
  EXPECT_EQ(loop.controller.state(), State::kDamping);
  // Until the next passage is measured the output is zero; then a braking pulse against its
  // velocity (the drift's sign) follows.
  double v_before = loop.cavity.v_m_s();
  bool braked = false, wrong_sign = false;
  loop.run_until(
      [&] {
        const double out = loop.controller.last_output_V();
        if (out != 0.0) {
          braked = true;
          if (out * v_before * gain > 0.0) wrong_sign = true;
        } else {
          v_before = loop.cavity.v_m_s();
        }
        return loop.controller.state() != State::kDamping;
      },
      1.0);
  EXPECT_TRUE(braked);
  EXPECT_FALSE(wrong_sign);
  EXPECT_EQ(loop.controller.state(), State::kDamping);  // braked to rest: no passage since
  EXPECT_LT(std::fabs(loop.cavity.v_m_s()), 0.1e-6);
  EXPECT_EQ(loop.controller.counters().attempts, 1u);  // braking is no attempt
  // The timeout ends the recovery: armed again, output zero.
  loop.run_for(1.5);
  EXPECT_EQ(loop.controller.state(), State::kArmed);
  EXPECT_EQ(loop.controller.last_output_V(), 0.0);
}

TEST(Controller, ReArmsAtTheFirstPassageNoFasterThanRecoverSpeed) {
  const auto owned = after_a_failed_catch(1e-3, 10.0);
  KinematicLoop& loop = *owned;
  ASSERT_EQ(loop.controller.state(), State::kDamping);
  const std::uint64_t passages = loop.controller.counters().passages;
  ASSERT_TRUE(loop.run_until([&] { return loop.controller.state() != State::kDamping; }, 2.0));
  EXPECT_EQ(loop.controller.state(), State::kArmed);
  EXPECT_EQ(loop.controller.counters().passages, passages + 1);  // re-armed at that passage
  EXPECT_EQ(loop.controller.last_output_V(), 0.0);
}

TEST(Controller, WithoutRecoveryReArmsAfterLostHold) {
  const auto owned = after_a_failed_catch(10e-6, 0.0);
  KinematicLoop& loop = *owned;
  EXPECT_EQ(loop.controller.state(), State::kLost);
  loop.run_for(ControllerOptions{}.lost_hold_s + 1e-3);
  EXPECT_EQ(loop.controller.state(), State::kArmed);
}

TEST(Controller, CompensatesTheOutputLatency) {
  for (int latency : {0, 21, 41}) {
    auto c = exact_cavity(6e-6, 50e-6);
    c.latency_samples = latency;
    ServoOptions servo;
    servo.ugf_hz = 250.0;  // the servo's margins need a lower bandwidth at 41 samples
    const AttemptRecord r =
        one_attempt(c, exact_options(c), Strategy::kGuided2, Mode::kDecel, 0.1, nullptr, servo);
    ASSERT_EQ(r.outcome, Outcome::kDecelMeasured) << "latency " << latency;
    EXPECT_NEAR(r.vd_m_s / r.v2_m_s, -0.1, 0.005) << "latency " << latency;
    if (latency == 0) {
      // Without latency the pulses start within a sample of the crossing: the method's own
      // tau2 and tau3, to the few microseconds that sample shifts them.
      const PulsePlan p = plan_pulses(std::fabs(r.v2_m_s), r.a0_m_s2, kAct, 0.1);
      EXPECT_NEAR(r.tau2_s, p.tau2_s, 15e-6);
      EXPECT_NEAR(r.tau3_s, p.tau3_s, 15e-6);
    }
  }
}

TEST(Controller, CompensatesTheCrossingLag) {
  // The signals arrive 40 samples (200 us) late, as the cavity's build-up delays the PDH zero.
  constexpr int kLag = 40;
  auto c = exact_cavity(5e-6, 0.0);
  c.sensing_delay_samples = kLag;
  ControllerOptions o = exact_options(c);
  // Uncompensated, the tau1 force seems to start 200 us later than it did, which biases a0 by
  // -2 a_act lag / tau1 (from own_acceleration_from_return's delay term).
  const AttemptRecord raw = one_attempt(c, o, Strategy::kGuided2, Mode::kDecel, 0.1);
  const double lag_s = kLag / 200e3;
  EXPECT_NEAR(raw.a0_m_s2, -2 * kAct * lag_s / raw.tau1_s, 0.1 * 2 * kAct * lag_s / raw.tau1_s);
  // Compensated, the crossing times move back by the lag: a0 and the ratio are right again.
  o.crossing_lag_s = lag_s;
  const AttemptRecord r = one_attempt(c, o, Strategy::kGuided2, Mode::kDecel, 0.1);
  ASSERT_EQ(r.outcome, Outcome::kDecelMeasured) << to_string(r.reason);
  EXPECT_NEAR(r.a0_m_s2, 0.0, 1e-3 * kAct);
  EXPECT_NEAR(r.vd_m_s / r.v2_m_s, -0.1, 0.005);
  // Its dependence on speed: lag(v) = crossing_lag_s + slope log10(v / 1 um/s).
  o.crossing_lag_s = lag_s - 1e-4 * std::log10(5.0);
  o.crossing_lag_slope_s = 1e-4;
  const AttemptRecord s2 = one_attempt(c, o, Strategy::kGuided2, Mode::kDecel, 0.1);
  EXPECT_NEAR(s2.a0_m_s2, 0.0, 0.01 * kAct);
}

TEST(Controller, Guided1MissesTheRatioWhenOwnAccelerationIsLarge) {
  const double a_phys = -0.3 * kAct;  // points back after a positive first passage
  const auto c = exact_cavity(5e-6, a_phys);
  const AttemptRecord g1 = one_attempt(c, exact_options(c), Strategy::kGuided1, Mode::kDecel, 0.1);
  const AttemptRecord g2 = one_attempt(c, exact_options(c), Strategy::kGuided2, Mode::kDecel, 0.1);
  EXPECT_EQ(g1.a0_m_s2, 0.0);
  ASSERT_EQ(g2.outcome, Outcome::kDecelMeasured);
  EXPECT_NEAR(g2.vd_m_s / g2.v2_m_s, -0.1, 0.01);
  // Planned with a0 = 0 while a0 = +0.3 a_act acts: pulse 1 is too short for the weaker net
  // deceleration, and the cavity arrives far from -D, or not at all.
  if (g1.outcome == Outcome::kDecelMeasured) {
    EXPECT_GT(std::fabs(g1.vd_m_s / g1.v2_m_s + 0.1), 0.1);
  } else {
    // It did not come back: a timeout, or it reached the neighbouring resonance instead.
    EXPECT_TRUE(g1.reason == AbortReason::kNoTerminalPassage ||
                g1.reason == AbortReason::kUnexpectedPassage)
        << to_string(g1.reason);
  }
}

TEST(Controller, Guided2LockModeHandsOverToTheServoAndLocks) {
  for (double a_phys : {-50e-6, 0.0, 50e-6}) {
    const auto c = passing_cavity(5e-6, a_phys);
    KinematicLoop* loop = nullptr;
    const AttemptRecord r =
        one_attempt(c, exact_options(c), Strategy::kGuided2, Mode::kLock, 0.1, &loop);
    ASSERT_EQ(r.outcome, Outcome::kLocked) << to_string(r.reason) << " a=" << a_phys;
    EXPECT_EQ(loop->controller.state(), State::kLocked);
    EXPECT_GT(r.t_engage_s, r.t_second_s);
    loop->run_for(0.5);
    EXPECT_EQ(loop->controller.state(), State::kLocked);
    EXPECT_LT(std::fabs(loop->cavity.x_m()), 0.1e-9) << "held within a tenth of a line width";
    EXPECT_EQ(loop->controller.counters().locks, 1u);
  }
}

TEST(Controller, NoneStrategyCatchesSlowPassagesOnly) {
  {
    const auto c = passing_cavity(0.3e-6, 0.0);
    const AttemptRecord r = one_attempt(c, exact_options(c), Strategy::kNone, Mode::kLock, 0.1);
    EXPECT_EQ(r.outcome, Outcome::kLocked) << to_string(r.reason);
  }
  {
    const auto c = passing_cavity(8e-6, 0.0);
    KinematicLoop* loop = nullptr;
    const AttemptRecord r =
        one_attempt(c, exact_options(c), Strategy::kNone, Mode::kLock, 0.1, &loop);
    EXPECT_EQ(r.outcome, Outcome::kAborted);
    EXPECT_EQ(r.reason, AbortReason::kCatchFailed);
    // The servo's force moved the mirror: recovery before re-arming (Section 12).
    EXPECT_EQ(loop->controller.state(), State::kDamping);
  }
}

TEST(Controller, AbortsWhenTheCavityDoesNotReturn) {
  // Own acceleration pushing away at 0.9 a_act: the return takes ten times the nominal time.
  const auto c = passing_cavity(2e-6, 0.9 * kAct);
  KinematicLoop* loop = nullptr;
  const AttemptRecord r =
      one_attempt(c, exact_options(c), Strategy::kGuided2, Mode::kLock, 0.1, &loop);
  EXPECT_EQ(r.reason, AbortReason::kNoReturn);
  EXPECT_NEAR(r.t_end_s - r.t_start_s, 4.0 * 2 * 2e-6 / kAct, 1e-3);
  EXPECT_EQ(loop->controller.state(), State::kDamping);  // the tau1 force was applied
  EXPECT_EQ(loop->controller.counters().aborts[static_cast<int>(AbortReason::kNoReturn)], 1u);
}

TEST(Controller, AbortsAnInfeasiblePlanWithoutDrivingTheActuator) {
  // Own acceleration towards the resonance beyond a_act: no pulse pair can stop it.
  const auto c = passing_cavity(4e-6, -1.3 * kAct);
  KinematicLoop* loop = nullptr;
  const AttemptRecord r =
      one_attempt(c, exact_options(c), Strategy::kGuided2, Mode::kLock, 0.1, &loop);
  EXPECT_EQ(r.reason, AbortReason::kAccelOutOfRange);
  EXPECT_GT(r.a0_m_s2, kAct);
  EXPECT_EQ(loop->controller.last_output_V(), 0.0);
  EXPECT_EQ(loop->controller.state(), State::kDamping);  // the tau1 force was applied
}

// A passage the controller starts no sequence for is declined: it is no attempt (the method
// counts guided-lock sequences started), and its record says why.
TEST(Controller, DeclinesPassagesFasterThanTheLimit) {
  const auto c = passing_cavity(20e-6, 0.0);
  KinematicLoop* loop = nullptr;
  const AttemptRecord r =
      one_attempt(c, exact_options(c), Strategy::kGuided2, Mode::kLock, 0.1, &loop);
  EXPECT_EQ(r.outcome, Outcome::kDeclined);
  EXPECT_EQ(r.reason, AbortReason::kSpeedTooHigh);
  EXPECT_EQ(r.attempt, 0u);
  EXPECT_EQ(loop->controller.counters().attempts, 0u);
  EXPECT_EQ(loop->controller.counters().declined, 1u);
  EXPECT_EQ(loop->controller.counters().passages, 1u);
  EXPECT_EQ(loop->controller.last_output_V(), 0.0);
  EXPECT_EQ(loop->controller.state(), State::kArmed);
}

// A passage whose sequence could not end within max_sequence_s is declined at the first
// passage, before the tau1 push goes on (a push that cannot finish only pumps the swing).
TEST(Controller, DeclinesAtTheFirstPassageASequenceLongerThanTheExtrapolationHolds) {
  const auto c = passing_cavity(5e-6, 0.0);
  ControllerOptions o = exact_options(c);
  o.max_sequence_s = 0.04;  // the sequence needs about 4 |v0| / a_act = 56 ms
  KinematicLoop* loop = nullptr;
  const AttemptRecord r = one_attempt(c, o, Strategy::kGuided2, Mode::kLock, 0.1, &loop);
  EXPECT_EQ(r.outcome, Outcome::kDeclined);
  EXPECT_EQ(r.reason, AbortReason::kSequenceTooLong);
  EXPECT_TRUE(std::isnan(r.tau1_s)) << "declined before the return";
  EXPECT_LT(r.t_end_s - r.t_start_s, 1e-3);
  EXPECT_EQ(loop->controller.counters().attempts, 0u);
  EXPECT_EQ(loop->controller.last_output_V(), 0.0);
  // With room for it, the same passage starts a sequence and is attempt 1.
  o.max_sequence_s = 0.1;
  const AttemptRecord ok = one_attempt(c, o, Strategy::kGuided2, Mode::kLock, 0.1);
  EXPECT_EQ(ok.attempt, 1u);
  EXPECT_EQ(ok.outcome, Outcome::kLocked) << to_string(ok.reason);
}

// A 50 % velocity underestimate with a0 = 0 assumed (guided1): pulse 1 ends before the cavity
// turns and pulse 2 pushes it further away (Section 7: the underestimate is beyond -D/(1+D)).
AttemptRecord stopped_short(double terminal_timeout_s, Mode mode = Mode::kDecel) {
  const auto c = exact_cavity(5e-6, 0.0);
  ControllerOptions o = exact_options(c);
  o.velocity_scale = 0.5;
  o.terminal_timeout_s = terminal_timeout_s;
  return one_attempt(c, o, Strategy::kGuided1, mode, 0.1);
}

TEST(Controller, TimesOutWhenTheCavityStopsShortOfTheResonance) {
  EXPECT_EQ(stopped_short(0.01).reason, AbortReason::kNoTerminalPassage);
}

TEST(Controller, DoesNotTakeTheNeighbouringResonanceForTheFinalPassage) {
  // Given time, the cavity pushed away reaches the next resonance, lambda/2 further on,
  // crossing it in the direction of its departure.
  EXPECT_EQ(stopped_short(1.0).reason, AbortReason::kUnexpectedPassage);
}

TEST(Controller, DoesNotEngageTheServoOnAResonanceApproachedFromTheFarSide) {
  // In lock mode the transmission rises at that neighbouring resonance with the PDH signal of
  // the far side: the direction gate keeps the servo off, and the crossing ends the attempt.
  const AttemptRecord r = stopped_short(1.0, Mode::kLock);
  EXPECT_EQ(r.reason, AbortReason::kUnexpectedPassage);
  EXPECT_TRUE(std::isnan(r.t_engage_s)) << "engaged at " << r.t_engage_s << " s";
}

TEST(Controller, FailsTheCatchWhenTheCavityArrivesTooFast) {
  const auto c = passing_cavity(10e-6, 0.0);
  const AttemptRecord r = one_attempt(c, exact_options(c), Strategy::kGuided2, Mode::kLock, 1.0);
  EXPECT_EQ(r.outcome, Outcome::kAborted);
  EXPECT_EQ(r.reason, AbortReason::kCatchFailed);
}

TEST(Controller, DetectsLockLossAndRecovers) {
  const auto c = passing_cavity(0.3e-6, 0.0);
  KinematicLoop* loop = nullptr;
  const AttemptRecord r =
      one_attempt(c, exact_options(c), Strategy::kNone, Mode::kLock, 0.1, &loop);
  ASSERT_EQ(r.outcome, Outcome::kLocked);
  loop->cavity.set_own_acceleration(3e-3);  // beyond the actuator's 1.8e-3 m/s^2
  ASSERT_TRUE(loop->run_until([&] { return loop->controller.state() == State::kDamping; }, 0.1));
  EXPECT_EQ(loop->controller.counters().lock_losses, 1u);
  EXPECT_EQ(loop->controller.last_output_V(), 0.0);
}

TEST(Controller, DetectsLockLossAndReArmsWithoutRecovery) {
  const auto c = passing_cavity(0.3e-6, 0.0);
  KinematicLoop* loop = nullptr;
  ControllerOptions o = exact_options(c);
  o.recover_timeout_s = 0.0;
  const AttemptRecord r = one_attempt(c, o, Strategy::kNone, Mode::kLock, 0.1, &loop);
  ASSERT_EQ(r.outcome, Outcome::kLocked);
  loop->cavity.set_own_acceleration(3e-3);  // beyond the actuator's 1.8e-3 m/s^2
  ASSERT_TRUE(loop->run_until([&] { return loop->controller.state() == State::kLost; }, 0.1));
  EXPECT_EQ(loop->controller.counters().lock_losses, 1u);
  EXPECT_EQ(loop->controller.last_output_V(), 0.0);
  loop->cavity.set_own_acceleration(0.0);
  loop->run_for(0.03);
  EXPECT_EQ(loop->controller.state(), State::kArmed);
}

TEST(Controller, ReleaseRestsThenReArms) {
  const auto c = passing_cavity(0.3e-6, 0.0);
  KinematicLoop* loop = nullptr;
  one_attempt(c, exact_options(c), Strategy::kNone, Mode::kLock, 0.1, &loop);
  ASSERT_EQ(loop->controller.state(), State::kLocked);
  EXPECT_EQ(loop->controller.release(), CommandStatus::kOk);
  EXPECT_EQ(loop->controller.state(), State::kResting);
  // No force at all for the whole rest, then the next attempt (the cavity still sits on the
  // resonance, so plain acquisition engages again at once).
  const bool forced =
      loop->run_until([&] { return loop->controller.last_output_V() != 0.0; }, 0.049);
  EXPECT_FALSE(forced);
  EXPECT_EQ(loop->controller.state(), State::kResting);
  EXPECT_EQ(loop->controller.release(), CommandStatus::kNotApplicable);
  loop->run_for(0.002);
  EXPECT_NE(loop->controller.state(), State::kResting);
  EXPECT_EQ(loop->controller.counters().attempts, 2u);
}

TEST(Controller, DisarmDuringAnAttemptRecordsItAndZeroesTheOutput) {
  const auto c = passing_cavity(5e-6, 0.0);
  KinematicLoop loop(c, exact_options(c));
  ASSERT_EQ(loop.controller.arm(Strategy::kGuided2, 0.1, Mode::kLock), CommandStatus::kOk);
  ASSERT_TRUE(loop.run_until([&] { return loop.controller.state() == State::kReturning; }, 0.1));
  EXPECT_NE(loop.controller.last_output_V(), 0.0);
  EXPECT_EQ(loop.controller.disarm(), CommandStatus::kOk);
  loop.step();
  EXPECT_EQ(loop.controller.last_output_V(), 0.0);
  EXPECT_EQ(loop.controller.state(), State::kIdle);
  AttemptRecord r;
  ASSERT_TRUE(loop.controller.pop_record(r));
  EXPECT_EQ(r.reason, AbortReason::kCommand);
}

TEST(Controller, FaultDrivesTheSafeStateUntilReset) {
  const auto c = passing_cavity(5e-6, 0.0);
  KinematicLoop loop(c, exact_options(c));
  loop.controller.arm(Strategy::kGuided2, 0.1, Mode::kLock);
  ASSERT_TRUE(loop.run_until([&] { return loop.controller.state() == State::kReturning; }, 0.1));
  loop.controller.fault(FaultCode::kBackend);
  loop.step();
  EXPECT_EQ(loop.controller.state(), State::kFault);
  EXPECT_EQ(loop.controller.last_output_V(), 0.0);
  EXPECT_EQ(loop.controller.arm(Strategy::kGuided2, 0.1, Mode::kLock),
            CommandStatus::kRejectedInFault);
  loop.run_for(0.1);
  EXPECT_EQ(loop.controller.last_output_V(), 0.0);
  EXPECT_EQ(loop.controller.reset_fault(), CommandStatus::kOk);
  EXPECT_EQ(loop.controller.state(), State::kIdle);
  AttemptRecord r;
  ASSERT_TRUE(loop.controller.pop_record(r));
  EXPECT_EQ(r.reason, AbortReason::kFault);
}

TEST(Controller, NonFiniteInputIsAFault) {
  const auto c = passing_cavity(5e-6, 0.0);
  KinematicLoop loop(c, exact_options(c));
  loop.controller.arm(Strategy::kGuided2, 0.1, Mode::kLock);
  EXPECT_EQ(loop.controller.update(NAN, 1.0), 0.0);
  EXPECT_EQ(loop.controller.state(), State::kFault);
  EXPECT_EQ(loop.controller.fault_code(), FaultCode::kInputNotFinite);
}

// A servo driven into overflow (inf - inf in its filters) computes NaN: the controller must
// fault and command zero rather than hand NaN to the DAC conversion.
TEST(Controller, NonFiniteOutputIsAFaultWithZeroOutput) {
  const auto c = passing_cavity(5e-6, 0.0);
  KinematicLoop* loop = nullptr;
  const AttemptRecord r =
      one_attempt(c, exact_options(c), Strategy::kGuided2, Mode::kLock, 0.1, &loop);
  ASSERT_EQ(r.outcome, Outcome::kLocked) << to_string(r.reason);
  Controller& ctl = loop->controller;
  const double t_max = exact_options(c).trans_max_V;
  bool faulted = false;
  for (int i = 0; i < 64 && !faulted; ++i) {
    const double out = ctl.update((i % 2 ? -1.0 : 1.0) * 1e308, t_max);
    EXPECT_TRUE(std::isfinite(out)) << "sample " << i;
    faulted = ctl.state() == State::kFault;
    if (faulted) {
      EXPECT_EQ(out, 0.0);
    }
  }
  ASSERT_TRUE(faulted) << "the servo never overflowed: the test needs a larger input";
  EXPECT_EQ(ctl.fault_code(), FaultCode::kOutputNotFinite);
  EXPECT_EQ(to_string(ctl.fault_code()), "output_not_finite");
  for (int i = 0; i < 10; ++i) EXPECT_EQ(ctl.update(0.0, t_max), 0.0);
}

TEST(Controller, RejectsInvalidArmArguments) {
  const auto c = passing_cavity(5e-6, 0.0);
  KinematicLoop loop(c, exact_options(c));
  EXPECT_EQ(loop.controller.arm(Strategy::kGuided2, 1.5, Mode::kLock),
            CommandStatus::kInvalidArgument);
  EXPECT_EQ(loop.controller.arm(Strategy::kGuided2, NAN, Mode::kLock),
            CommandStatus::kInvalidArgument);
  EXPECT_EQ(loop.controller.arm(Strategy::kNone, 0.1, Mode::kDecel),
            CommandStatus::kInvalidArgument);
  EXPECT_EQ(loop.controller.state(), State::kIdle);
}

TEST(Controller, NewParametersAbortAPlanMadeWithTheOldOnes) {
  const auto c = passing_cavity(5e-6, 0.0);
  const ControllerOptions o = exact_options(c);
  KinematicLoop loop(c, o);
  loop.controller.arm(Strategy::kGuided2, 0.1, Mode::kLock);
  ASSERT_TRUE(loop.run_until([&] { return loop.controller.state() == State::kReturning; }, 0.1));
  ControllerOptions changed = o;
  changed.a_act_m_s2 = 300e-6;
  loop.controller.apply(prepare(changed, ServoOptions{}, 7));
  EXPECT_EQ(loop.controller.state(), State::kArmed);
  EXPECT_EQ(loop.controller.config().revision, 7u);
  EXPECT_EQ(loop.controller.config().options.a_act_m_s2, 300e-6);
  loop.step();
  EXPECT_EQ(loop.controller.last_output_V(), 0.0);
}

// While locked, a set that leaves the servo as it runs keeps the lock (the servo is not
// restarted); one that would change the servo is refused with nothing applied.
TEST(Controller, ParametersChangedWhileLockedKeepTheServoOrAreRefused) {
  // A constant force on the mirror: the locked servo holds a steady output against it.
  const auto c = passing_cavity(5e-6, 50e-6);
  const ControllerOptions o = exact_options(c);
  KinematicLoop* loop = nullptr;
  const AttemptRecord r = one_attempt(c, o, Strategy::kGuided2, Mode::kLock, 0.1, &loop);
  ASSERT_EQ(r.outcome, Outcome::kLocked) << to_string(r.reason);
  loop->run_for(0.05);
  Controller& ctl = loop->controller;
  ASSERT_EQ(ctl.state(), State::kLocked);
  const std::uint32_t revision = ctl.config().revision;
  ControllerOptions other_ratio = o;
  other_ratio.ratio = 0.3;  // the servo does not use it
  const double holding_V = ctl.last_output_V();
  ASSERT_GT(std::fabs(holding_V), 1e-3);
  EXPECT_EQ(ctl.apply(prepare(other_ratio, ServoOptions{}, revision + 1)), CommandStatus::kOk);
  EXPECT_EQ(ctl.state(), State::kLocked);
  EXPECT_EQ(ctl.config().revision, revision + 1);
  loop->step();
  // A restarted servo would ramp up from zero over engage_ramp_s.
  EXPECT_NEAR(ctl.last_output_V(), holding_V, 0.1 * std::fabs(holding_V))
      << "the servo went on, not restarted from zero";
  ServoOptions slower;
  slower.ugf_hz = 150.0;
  slower.boost_corner_hz = 10.0;
  EXPECT_EQ(ctl.apply(prepare(other_ratio, slower, revision + 2)), CommandStatus::kNotApplicable);
  EXPECT_EQ(ctl.config().revision, revision + 1) << "nothing applied";
  EXPECT_EQ(ctl.config().servo.options.ugf_hz, ServoOptions{}.ugf_hz);
  loop->run_for(0.2);
  EXPECT_EQ(ctl.state(), State::kLocked);
  EXPECT_LT(std::fabs(loop->cavity.x_m()), 0.1e-9);
}

TEST(Controller, DecelModeRestsAndRunsTheNextTrial) {
  const auto c = passing_cavity(5e-6, 0.0);
  KinematicLoop* loop = nullptr;
  const AttemptRecord r =
      one_attempt(c, exact_options(c), Strategy::kGuided2, Mode::kDecel, 0.3, &loop);
  ASSERT_EQ(r.outcome, Outcome::kDecelMeasured);
  EXPECT_EQ(loop->controller.state(), State::kResting);
  EXPECT_EQ(loop->controller.counters().decel_trials, 1u);
  loop->run_for(0.06);
  EXPECT_EQ(loop->controller.state(), State::kArmed);
}

}  // namespace
}  // namespace gl::lock
