// The guided-lock controller: per-sample update(pdh, trans) -> actuator command, driving the
// state machine of docs/method.md (passage detection, velocity estimate, tau1 return, the two
// pulses, hand-over to the servo, success and loss detection).
//
// Real-time contract: every member function except the constructor and prepare() is noexcept,
// allocates nothing and takes no locks; commands are plain calls made between samples by the
// thread that runs update(). Configuration is prepared (validated, servo designed) off the RT
// path and applied between samples with apply().
#pragma once

#include <cstdint>

#include "lock/actuated_model.hpp"
#include "lock/attempt_plan.hpp"
#include "lock/options.hpp"
#include "lock/passage_detector.hpp"
#include "lock/record_sink.hpp"
#include "lock/scale_tracker.hpp"
#include "lock/servo.hpp"
#include "lock/types.hpp"

namespace gl::lock {

// A validated, ready-to-apply parameter set: the controller options and the servo designed for
// them. Produced off the RT path; trivially copyable, so apply() is a copy.
struct ControllerConfig {
  ControllerOptions options;
  ServoDesign servo;
  std::uint32_t revision = 0;  // caller's parameter revision, reported back in status
  // The calibration line's frequency (options.line_hz, or the servo's unity gain frequency when
  // that is 0) [Hz], and the loop model's plant from servo output to PDH signal there (servo.hpp,
  // plant_response): what the line's response is measured against [V/V].
  double line_hz = 0.0;
  double line_plant_re = 0.0;
  double line_plant_im = 0.0;
};

// Validates both option sets and designs the servo for the controller's calibration and
// latency. Throws std::invalid_argument listing every error (key: message) when invalid.
ControllerConfig prepare(const ControllerOptions& options, const ServoOptions& servo,
                         std::uint32_t revision = 0);
// The same for option sets validate_all() has passed: the servo design only (which throws
// ConfigException when its margins cannot be met).
ControllerConfig design(const ControllerOptions& options, const ServoOptions& servo,
                        std::uint32_t revision = 0);

// The passage detector's settings that the controller derives from its options (shared with
// the offline velocity studies, so they measure passages exactly as the controller does).
PassageDetectorOptions detector_options(const ControllerOptions& o);

// Errors of both option sets without throwing (keys prefixed "lock." and "servo.").
ConfigErrors validate_all(const ControllerOptions& options, const ServoOptions& servo);

// A passage's velocity estimate as the controller takes it: the estimate, or NaN where the
// passage does not measure a speed (a clipped peak, a zero slope, a sign against the crossing's
// direction). NaN is what the attempt records then ('-' in the clients), never a number.
double measured_velocity(double estimate, const Passage& p) noexcept;

class Controller {
 public:
  explicit Controller(const ControllerConfig& config);

  // One sample: the ADC readings (volts) in, the actuator command (volts, applied
  // output_latency_samples later) out. Never throws; a non-finite input drives the fault state.
  double update(double pdh_V, double trans_V) noexcept;

  // --- commands (between samples) --------------------------------------------------------
  // Idle or armed: armed now. Resting, lost or damping: armed when the rest, the hold or the
  // recovery ends (it is kept). In an attempt or locked: kNotApplicable.
  CommandStatus arm(Strategy strategy, double ratio, Mode mode) noexcept;
  CommandStatus disarm() noexcept;       // any state but fault -> idle, output zero
  CommandStatus abort() noexcept;        // ends an attempt in progress and re-arms
  CommandStatus release() noexcept;      // locked -> resting (force released), re-armed after rest
  CommandStatus reset_fault() noexcept;  // fault -> idle
  // External fault: output zero, state fault. Counted once per latch: again while in fault it
  // changes nothing (counters().faults counts faults, not failed blocks).
  void fault(FaultCode code) noexcept;
  // New parameters, atomically. kNotApplicable (nothing applied) while locked if the servo
  // would change: it restarts from zero then, which would drop the lock. A set that leaves the
  // servo as it runs keeps it running, locked or not. A tracked value whose configured value
  // changed starts again from it; the others are kept.
  CommandStatus apply(const ControllerConfig& config) noexcept;
  // The tracked detector scale (scale_tracker.hpp): back to the configured values, or from
  // values an earlier run persisted (the caller widened their sigmas by their age).
  void forget_scale() noexcept;
  void restore_scale(const TrackedScale& s) noexcept;
  // The ADC's full scale [V] (the loop's converter): a transmission at it is clipped.
  void set_adc_full_scale(double volts) noexcept;
  // Samples were lost (the loop stalled), before the next update(): what the passage detector
  // saw before the gap is not joined to what comes after it. Forgets a passage being measured;
  // changes no state.
  void samples_lost() noexcept;

  // --- observation -----------------------------------------------------------------------
  State state() const noexcept { return state_; }
  Strategy strategy() const noexcept { return strategy_; }
  Mode mode() const noexcept { return mode_; }
  double ratio() const noexcept { return ratio_; }
  bool armed() const noexcept { return armed_; }
  FaultCode fault_code() const noexcept { return fault_code_; }
  // The output is zero and stays so until a passage or a command: idle, armed (waiting), resting
  // or lost, with no force planned and the servo off. Samples lost in such a state cost no force
  // and no plan (samples_lost() forgets a half-seen passage); in any other they cost both.
  bool holding_zero() const noexcept;
  const Counters& counters() const noexcept { return counters_; }
  const ControllerConfig& config() const noexcept { return config_; }
  std::int64_t sample_index() const noexcept { return n_; }
  double time_s() const noexcept { return static_cast<double>(n_) * dt_; }
  double last_output_V() const noexcept { return last_output_V_; }
  // What the last update() did: mark:: bits (crossing, measurement, force edge, servo, record).
  std::uint8_t marks() const noexcept { return marks_; }
  const Servo& servo() const noexcept { return servo_; }
  // The record of the attempt in progress (valid while in_attempt(state())).
  const AttemptRecord& current_record() const noexcept { return record_; }
  // The detectors' scale as tracked so far (what every threshold and estimate uses).
  const TrackedScale& tracked() const noexcept { return scale_.state(); }

  // Finished attempt records, oldest first; false when none is waiting.
  bool pop_record(AttemptRecord& out) noexcept { return records_.pop(out); }

  // --- the state machine ------------------------------------------------------------------
  // What happens to the controller, besides commands: the passage detector saw a PDH zero
  // crossing (kCrossing), it finished measuring that passage (kMeasured), and every sample's
  // levels and timers (kSample). update() raises them in that order; tests raise them directly
  // with made-up passages, without waveforms (tests/unit/lock_controller_transitions_test.cpp).
  enum class Event : std::uint8_t { kCrossing, kMeasured, kSample, kCount };
  static constexpr std::size_t kEventCount = static_cast<std::size_t>(Event::kCount);
  void crossing(const Passage& p) noexcept;
  void measured(const Passage& p) noexcept;
  void sample(double pdh_V, double trans_V) noexcept;  // levels above the dark level
  // Whether `state` does anything on `event` (its cell in the table is not empty).
  static bool handles(State state, Event event) noexcept;
  // The force planned so far, by slot (attempt_plan.hpp).
  const ForceSchedule& force() const noexcept { return force_; }

 private:
  // What an event's handler is given: the passage (crossing, measured), its velocity as the
  // controller takes it (measured: NaN when it measures none) and what the tracker made of it;
  // the sample's levels (sample).
  struct EventInput {
    const Passage* passage = nullptr;
    double v_m_s = 0.0;
    PassageCheck check = PassageCheck::kNotMeasured;
    double pdh_V = 0.0;
    double trans_V = 0.0;
  };
  using Handler = void (Controller::*)(const EventInput&) noexcept;
  // The transitions: one row per state, in the states' order, each naming its state (checked
  // when a controller is made), with a handler per event, nullptr where the event changes
  // nothing.
  struct Row {
    State state;
    Handler on[kEventCount];
  };
  static const Row kTable[];
  void dispatch(Event e, const EventInput& in) noexcept;

  // Crossings.
  void start_on_crossing(const EventInput& in) noexcept;    // armed: tau1 force on
  void flip_on_crossing(const EventInput& in) noexcept;     // returning: pulse 1
  void unexpected_crossing(const EventInput& in) noexcept;  // pulse 1: aborted
  void terminal_crossing(const EventInput& in) noexcept;    // pulse 2, coasting: arrival
  void catching_crossing(const EventInput& in) noexcept;    // its speed is recorded
  void damping_crossing(const EventInput& in) noexcept;     // a passage to brake
  // Measurements.
  void first_measured(const EventInput& in) noexcept;     // first passage: start or decline
  void second_measured(const EventInput& in) noexcept;    // pulse 1: the plan
  void terminal_measured(const EventInput& in) noexcept;  // coasting, catching, locked: vd
  void damping_measured(const EventInput& in) noexcept;   // braked, or the recovery ends
  // Samples.
  void armed_sample(const EventInput& in) noexcept;      // plain acquisition's threshold
  void measuring_sample(const EventInput& in) noexcept;  // first passage: its deadline
  void returning_sample(const EventInput& in) noexcept;  // the return timeout
  void pulse1_sample(const EventInput& in) noexcept;     // to pulse 2 as planned
  void pulse2_sample(const EventInput& in) noexcept;     // to coasting; the servo's gate
  void coasting_sample(const EventInput& in) noexcept;   // the servo's gate, the timeout
  void catching_sample(const EventInput& in) noexcept;   // success or a failed catch
  void locked_sample(const EventInput& in) noexcept;     // lock loss
  void damping_sample(const EventInput& in) noexcept;    // the recovery's timeout
  void holding_sample(const EventInput& in) noexcept;    // lost, resting: re-armed after

  void enter(State s) noexcept;
  // The state waits at most `samples` from now (deadline_).
  void wait(std::int64_t samples) noexcept { deadline_ = n_ + samples; }
  bool overdue() const noexcept { return n_ > deadline_; }
  double now_act() const noexcept {
    return static_cast<double>(n_ + config_.options.output_latency_samples);
  }
  void start_attempt() noexcept;   // a passage is acted on: its record begins (attempt 0)
  void commit_attempt() noexcept;  // its sequence starts: counted and numbered
  void finish(Outcome outcome, AbortReason reason) noexcept;
  void abort_attempt(AbortReason reason) noexcept;
  void rearm() noexcept { enter(armed_ ? State::kArmed : State::kIdle); }
  void rearm_after(State s, double hold_s) noexcept;
  void recover_or_rearm() noexcept;  // after a failure that applied force (Section 12)
  void end_recovery() noexcept;
  void engage_servo() noexcept;
  void refresh_levels() noexcept;  // the detector's window after the tracked T_max moved

  // The model takes this sample's command: one sample on, in actuator time.
  void track(double out_V) noexcept;
  // The modelled actuated state at time t [sample, fractional] shortly before the last crossing.
  ActuatedState actuated_at(double t) const noexcept;
  // No force reached the mirror between `t` [sample] and the last crossing: the commands given
  // before that crossing was seen were zero from `t` back over the latency and the coil
  // driver's settling (the commands after it act after the crossing).
  bool quiet_since(double t) const noexcept;
  bool on_return_side(double pdh_V) const noexcept;  // the servo's direction gate

  ControllerConfig config_;
  double dt_;
  PassageDetector detector_;
  ScaleTracker scale_;
  Servo servo_;
  RecordSink records_;
  Counters counters_;
  AttemptRecord record_;

  State state_ = State::kIdle;
  Strategy strategy_ = Strategy::kModel;
  Mode mode_ = Mode::kLock;
  double ratio_ = 0.1;
  bool armed_ = false;
  FaultCode fault_code_ = FaultCode::kNone;

  std::int64_t n_ = 0;         // index of the sample being processed
  std::int64_t deadline_ = 0;  // timeout of the current waiting state [sample]
  Persistence good_;           // T above the success threshold (catching)
  Persistence low_;            // T below the lock-loss threshold (catching, locked)

  // The force plan, in actuator time (samples at which the force acts), by slot.
  ForceSchedule force_;

  // What the attempt has measured, filled in as it goes (attempt_plan.hpp): the crossings (moved
  // back by their lag once measured), the velocities, the force's start and flip, the departure
  // direction after the second passage and the modelled actuated state at the first.
  AttemptKinematics kin_;
  double sign1_ = 0.0;             // direction of the first departure (+1/-1)
  bool passage_pending_ = false;   // a crossing whose measurement is not complete yet
  double damp_cross_ = 0.0;        // recovery: the last crossing, in actuator time [sample]
  bool dark_since_armed_ = false;  // the transmission was below engage_threshold since armed

  // The actuated chain (model strategy): the model and its state in actuator time, after every
  // command given so far (at n_ + output_latency_samples before this sample's command), the
  // latest commanded acceleration, and the state at the last crossing and at the first passage
  // of the attempt. A crossing lies output_latency_samples (plus its optical lag) before the
  // state then: the model goes back over that stretch, under the command that was acting (the
  // commands of the last output_latency_samples samples, constant around every passage the
  // plan uses: zero while armed, the tau1 force while returning).
  ActuatedModel model_;
  ActuatedState act_{};
  double last_u_ = 0.0;         // the latest commanded acceleration [m/s^2]
  ActuatedState act_cross_{};   // act_ when the last crossing was seen ...
  double t_cross_state_ = 0.0;  // ... at this actuator time [sample]
  double u_cross_ = 0.0;        // ... under this commanded acceleration

  double last_output_V_ = 0.0;
  std::uint8_t marks_ = 0;
  std::int64_t last_drive_ = INT64_MIN / 2;          // last sample whose command was not zero
  std::int64_t drive_before_cross_ = INT64_MIN / 2;  // ... before the last crossing was seen
  double settle_samples_ = 0.0;  // latency + five coil-driver time constants [samples]
  double clip_raw_V_ = 0.0;      // the ADC's clip level of the raw transmission [V]
};

}  // namespace gl::lock
