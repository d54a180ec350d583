// The controller's state machine driven directly: made-up passages raised as events
// (Controller::crossing, measured) and flat samples through update() to let time pass, so that
// each transition of the table at the top of lock/controller.cpp is checked on its own, without
// a cavity or a waveform (lock_controller_test.cpp runs them closed-loop on the kinematic cavity).
#include <gtest/gtest.h>

#include <cmath>

#include "lock/controller.hpp"

namespace gl::lock {
namespace {

using Event = Controller::Event;

ControllerOptions options() {
  ControllerOptions o;
  o.rest_s = 0.01;
  return o;
}

struct Machine {
  explicit Machine(const ControllerOptions& opts = options())
      : o(opts), c(prepare(opts, ServoOptions{})) {}
  // A passage at velocity v as the gamma law reads it: a peak at T_max, slope v H.
  Passage passage(double v) const {
    Passage p;
    p.t_cross = static_cast<double>(c.sample_index());
    p.direction = v > 0 ? 1 : -1;
    p.slope_V_per_s = v * o.pdh_gain_V_per_m;
    p.t_peak_V = o.trans_max_V;
    p.n_measured = c.sample_index();
    return p;
  }
  void run(std::int64_t samples, double trans_V = 0.0, double pdh_V = 0.0) {
    for (std::int64_t i = 0; i < samples; ++i) c.update(pdh_V, trans_V);
  }
  // Time passes until the state changes (at most `limit` samples).
  bool run_until_not(State s, std::int64_t limit, double trans_V = 0.0, double pdh_V = 0.0) {
    for (std::int64_t i = 0; i < limit && c.state() == s; ++i) c.update(pdh_V, trans_V);
    return c.state() != s;
  }
  // A whole passage: its crossing, `gap` samples, its measurement.
  void pass(double v, std::int64_t gap = 5) {
    c.crossing(passage(v));
    run(gap);
    c.measured(passage(v));
  }
  // An attempt started (guided2 at 5 um/s) whose cavity never returns: aborted past the return
  // timeout, after the tau1 force moved the mirror. True when it ended in the recovery.
  bool fail_into_damping() {
    c.arm(Strategy::kGuided2, 0.1, Mode::kLock);
    c.crossing(passage(5e-6));
    c.measured(passage(5e-6));
    if (c.state() != State::kReturning) return false;
    return run_until_not(State::kReturning, 200000) && c.state() == State::kDamping;
  }
  ControllerOptions o;
  Controller c;
};

TEST(ControllerTransitions, TheTableHasACellForWhatEachStateDoes) {
  for (auto e : {Event::kCrossing, Event::kMeasured, Event::kSample}) {
    EXPECT_FALSE(Controller::handles(State::kIdle, e));
    EXPECT_FALSE(Controller::handles(State::kFault, e));
  }
  EXPECT_TRUE(Controller::handles(State::kArmed, Event::kCrossing));
  EXPECT_FALSE(Controller::handles(State::kArmed, Event::kMeasured));
  EXPECT_FALSE(Controller::handles(State::kFirstPassage, Event::kCrossing));  // in its holdoff
  EXPECT_TRUE(Controller::handles(State::kPulse1, Event::kMeasured));
  EXPECT_FALSE(Controller::handles(State::kLocked, Event::kCrossing));
  // Every state with a deadline or a level to watch has a sample handler.
  for (std::size_t s = 1; s < kStateCount; ++s) {
    const auto state = static_cast<State>(s);
    if (state == State::kFault) continue;
    EXPECT_TRUE(Controller::handles(state, Event::kSample)) << to_string(state);
  }
}

TEST(ControllerTransitions, IdleIgnoresPassages) {
  Machine m;
  m.c.crossing(m.passage(5e-6));
  m.c.measured(m.passage(5e-6));
  EXPECT_EQ(m.c.state(), State::kIdle);
  EXPECT_TRUE(m.c.force().empty());
}

TEST(ControllerTransitions, Guided1GoesFromTheFirstCrossingToALock) {
  Machine m;
  Controller& c = m.c;
  const double a = m.o.a_act_m_s2;
  ASSERT_EQ(c.arm(Strategy::kGuided1, 0.1, Mode::kLock), CommandStatus::kOk);
  m.run(10);
  c.crossing(m.passage(+5e-6));
  EXPECT_EQ(c.state(), State::kFirstPassage);
  ASSERT_TRUE(c.force().used(ForceSlot::kReturn));
  EXPECT_DOUBLE_EQ(c.force()[ForceSlot::kReturn].accel_m_s2, -a);
  m.run(5);
  c.measured(m.passage(+5e-6));
  EXPECT_EQ(c.state(), State::kReturning);
  EXPECT_EQ(c.counters().attempts, 1u);
  m.run(static_cast<std::int64_t>(2 * 5e-6 / a * m.o.sample_rate_hz) - 10);
  c.crossing(m.passage(-5e-6));
  EXPECT_EQ(c.state(), State::kPulse1);
  EXPECT_DOUBLE_EQ(c.force()[ForceSlot::kPulse1].accel_m_s2, a);
  EXPECT_LT(c.force()[ForceSlot::kReturn].end, 1e300);  // the tau1 force ends at the flip
  m.run(5);
  c.measured(m.passage(-5e-6));
  ASSERT_EQ(c.state(), State::kPulse1) << "aborted: " << to_string(c.current_record().reason);
  ASSERT_TRUE(c.force().used(ForceSlot::kPulse2));
  const auto& record = c.current_record();
  EXPECT_NEAR(record.tau2_s, 5e-6 / a * (std::sqrt(0.505) + 1.0), 0.05 * record.tau2_s);
  ASSERT_TRUE(m.run_until_not(State::kPulse1, 100000));
  EXPECT_EQ(c.state(), State::kPulse2);
  ASSERT_TRUE(m.run_until_not(State::kPulse2, 100000));
  EXPECT_EQ(c.state(), State::kCoasting);
  c.crossing(m.passage(+0.5e-6));  // back against the departure from the second passage
  EXPECT_EQ(c.state(), State::kCatching);
  EXPECT_TRUE(c.servo().engaged());
  m.run(5);
  c.measured(m.passage(+0.5e-6));
  ASSERT_TRUE(m.run_until_not(State::kCatching, 100000, m.o.trans_max_V));
  EXPECT_EQ(c.state(), State::kLocked);
  EXPECT_EQ(c.counters().locks, 1u);
  AttemptRecord r;
  ASSERT_TRUE(c.pop_record(r));
  EXPECT_EQ(r.outcome, Outcome::kLocked);
  EXPECT_NEAR(r.vd_m_s, 0.5e-6, 1e-12);  // the terminal passage's measurement, while catching
}

TEST(ControllerTransitions, APassageThatIsNotMeasuredInTimeIsDeclined) {
  Machine m;
  m.c.arm(Strategy::kGuided2, 0.1, Mode::kLock);
  m.c.crossing(m.passage(5e-6));
  ASSERT_TRUE(m.run_until_not(State::kFirstPassage, measurement_samples(m.o) + 2));
  EXPECT_EQ(m.c.state(), State::kArmed);
  EXPECT_EQ(m.c.counters().declined, 1u);
  EXPECT_EQ(m.c.counters().attempts, 0u);
  EXPECT_TRUE(m.c.force().empty());
}

TEST(ControllerTransitions, ATooFastPassageIsDeclinedAtItsMeasurement) {
  Machine m;
  m.c.arm(Strategy::kModel, 0.1, Mode::kLock);
  m.c.crossing(m.passage(20e-6));
  m.c.measured(m.passage(20e-6));
  EXPECT_EQ(m.c.state(), State::kArmed);
  AttemptRecord r;
  ASSERT_TRUE(m.c.pop_record(r));
  EXPECT_EQ(r.outcome, Outcome::kDeclined);
  EXPECT_EQ(r.reason, AbortReason::kSpeedTooHigh);
}

TEST(ControllerTransitions, NoReturnEndsTheAttemptAndStartsTheRecovery) {
  Machine m;
  ASSERT_TRUE(m.fail_into_damping()) << to_string(m.c.state());  // the tau1 force moved it
  EXPECT_EQ(m.c.counters().aborts[static_cast<std::size_t>(AbortReason::kNoReturn)], 1u);
  // A fast passage is braked; a slow one ends the recovery.
  m.pass(-12e-6);
  ASSERT_TRUE(m.c.force().used(ForceSlot::kBrake));
  EXPECT_DOUBLE_EQ(m.c.force()[ForceSlot::kBrake].accel_m_s2, m.o.a_act_m_s2);
  m.c.crossing(m.passage(3e-6));
  m.c.measured(m.passage(3e-6));
  EXPECT_EQ(m.c.state(), State::kArmed);
  EXPECT_TRUE(m.c.force().empty());
}

TEST(ControllerTransitions, ACrossingTheSameWayAsTheFirstIsNotTheReturn) {
  Machine m;
  m.c.arm(Strategy::kGuided1, 0.1, Mode::kLock);
  m.c.crossing(m.passage(5e-6));
  m.c.measured(m.passage(5e-6));
  m.run(1000);
  m.c.crossing(m.passage(5e-6));
  EXPECT_EQ(m.c.state(), State::kDamping);
  EXPECT_EQ(m.c.counters().aborts[static_cast<std::size_t>(AbortReason::kUnexpectedPassage)], 1u);
}

TEST(ControllerTransitions, ALockIsLostAfterTheLossTimeAndAReleaseRestsFirst) {
  ControllerOptions o = options();
  o.recover_timeout_s = 0.0;  // no recovery: lost, then re-armed
  o.lost_hold_s = 0.01;
  Machine m(o);
  m.c.arm(Strategy::kNone, 0.1, Mode::kLock);
  m.run(1, m.o.trans_max_V);  // plain acquisition engages on the threshold
  ASSERT_EQ(m.c.state(), State::kCatching);
  ASSERT_TRUE(m.run_until_not(State::kCatching, 100000, m.o.trans_max_V));
  ASSERT_EQ(m.c.state(), State::kLocked);
  const auto loss = static_cast<std::int64_t>(std::ceil(o.lock_loss_time_s * o.sample_rate_hz));
  m.run(loss - 1);
  EXPECT_EQ(m.c.state(), State::kLocked);  // not yet: one sample short of the loss time
  m.run(1);
  EXPECT_EQ(m.c.state(), State::kLost);
  EXPECT_EQ(m.c.counters().lock_losses, 1u);
  ASSERT_TRUE(m.run_until_not(State::kLost, 10000));
  EXPECT_EQ(m.c.state(), State::kArmed);
  m.run(1, m.o.trans_max_V);
  ASSERT_TRUE(m.run_until_not(State::kCatching, 100000, m.o.trans_max_V));
  ASSERT_EQ(m.c.release(), CommandStatus::kOk);
  EXPECT_EQ(m.c.state(), State::kResting);
  // An arm during the rest keeps it: armed with the new arguments when it ends.
  ASSERT_EQ(m.c.arm(Strategy::kGuided2, 0.2, Mode::kLock), CommandStatus::kOk);
  EXPECT_EQ(m.c.state(), State::kResting);
  const auto rest = static_cast<std::int64_t>(std::ceil(o.rest_s * o.sample_rate_hz));
  m.run(rest - 2);
  EXPECT_EQ(m.c.state(), State::kResting);
  ASSERT_TRUE(m.run_until_not(State::kResting, 10));
  EXPECT_EQ(m.c.state(), State::kArmed);
  EXPECT_EQ(m.c.strategy(), Strategy::kGuided2);
  EXPECT_EQ(m.c.ratio(), 0.2);
}

TEST(ControllerTransitions, AnArmDuringARecoveryKeepsItsBrake) {
  Machine m;
  ASSERT_TRUE(m.fail_into_damping()) << to_string(m.c.state());
  m.pass(-12e-6);
  ASSERT_TRUE(m.c.force().used(ForceSlot::kBrake));
  ASSERT_EQ(m.c.arm(Strategy::kModel, 0.1, Mode::kLock), CommandStatus::kOk);
  EXPECT_EQ(m.c.state(), State::kDamping);
  EXPECT_TRUE(m.c.force().used(ForceSlot::kBrake)) << "the braking pulse was dropped";
  m.c.crossing(m.passage(3e-6));
  m.c.measured(m.passage(3e-6));
  EXPECT_EQ(m.c.state(), State::kArmed);
  EXPECT_EQ(m.c.strategy(), Strategy::kModel);
}

TEST(ControllerTransitions, AFaultIsCountedWhenItLatches) {
  Machine m;
  m.c.fault(FaultCode::kBackend);
  m.c.fault(FaultCode::kOverrun);
  EXPECT_EQ(m.c.counters().faults, 1u);
  EXPECT_EQ(m.c.fault_code(), FaultCode::kBackend);
  ASSERT_EQ(m.c.reset_fault(), CommandStatus::kOk);
  m.c.fault(FaultCode::kOverrun);
  EXPECT_EQ(m.c.counters().faults, 2u);
}

}  // namespace
}  // namespace gl::lock
