#include "lock/controller.hpp"

#include <algorithm>
#include <cmath>
#include <complex>
#include <iterator>
#include <limits>
#include <numbers>
#include <stdexcept>

#include "lock/planner.hpp"

namespace gl::lock {
namespace {

ServoPlant servo_plant(const ControllerOptions& o) {
  ServoPlant p;
  p.sample_rate_hz = o.sample_rate_hz;
  p.pdh_gain_V_per_m = o.pdh_gain_V_per_m;
  p.actuator_gain_m_s2_per_V = o.actuator_gain_m_s2_per_V;
  p.latency_samples = o.output_latency_samples;
  p.cavity_pole_hz = o.cavity_pole_hz;
  p.actuator_pole_hz = o.actuator_pole_hz;
  return p;
}

}  // namespace

PassageDetectorOptions detector_options(const ControllerOptions& o) {
  PassageDetectorOptions d;
  d.threshold_V = o.passage_threshold * o.trans_max_V;
  d.exit_V = o.passage_exit * o.trans_max_V;
  d.slope_span = o.slope_span_samples;
  d.peak_window = static_cast<int>(std::lround(o.peak_window_s * o.sample_rate_hz));
  d.holdoff = static_cast<int>(std::lround(o.crossing_holdoff_s * o.sample_rate_hz));
  d.pdh_sign = o.pdh_gain_V_per_m >= 0.0 ? 1 : -1;
  d.sample_rate_hz = o.sample_rate_hz;
  return d;
}

ConfigErrors validate_all(const ControllerOptions& options, const ServoOptions& servo) {
  ConfigErrors all;
  for (auto& e : validate(options)) all.push_back({"lock." + e.key, e.message});
  for (auto& e : validate(servo)) all.push_back({"servo." + e.key, e.message});
  if (servo.output_limit_V > options.output_limit_V) {
    all.push_back({"servo.output_limit_V",
                   fmt::format("{:g} V exceeds the DAC range lock.dac_limit_V = {:g} V",
                               servo.output_limit_V, options.output_limit_V)});
  }
  return all;
}

ControllerConfig prepare(const ControllerOptions& options, const ServoOptions& servo,
                         std::uint32_t revision) {
  ConfigErrors errors = validate_all(options, servo);
  if (!errors.empty()) throw ConfigException(std::move(errors));
  return design(options, servo, revision);
}

ControllerConfig design(const ControllerOptions& options, const ServoOptions& servo,
                        std::uint32_t revision) {
  ControllerConfig c;
  c.options = options;
  c.servo = design_servo(servo, servo_plant(options));
  c.revision = revision;
  c.line_hz = options.line_hz > 0.0 ? options.line_hz : c.servo.ugf_hz;
  const std::complex<double> line = plant_response(servo_plant(options), c.line_hz);
  c.line_plant_re = line.real();
  c.line_plant_im = line.imag();
  return c;
}

namespace {
ActuatedModel actuated_model(const ControllerOptions& o) {
  return ActuatedModel(o.pendulum_hz, o.pendulum_q, o.actuator_pole_hz, o.sample_rate_hz);
}
// How long after a command it has stopped acting: the output latency and five time constants
// of the coil driver (its current is then within 1 % of zero) [samples].
double settle_samples(const ControllerOptions& o) {
  const double coil = o.actuator_pole_hz > 0.0
                          ? 5.0 * o.sample_rate_hz / (2.0 * std::numbers::pi * o.actuator_pole_hz)
                          : 0.0;
  return static_cast<double>(o.output_latency_samples) + coil;
}
}  // namespace

Controller::Controller(const ControllerConfig& config)
    : config_(config), dt_(1.0 / config.options.sample_rate_hz) {
  for (std::size_t i = 0; i < kStateCount; ++i) {
    if (kTable[i].state != static_cast<State>(i))
      throw std::logic_error("lock::Controller: the transition table's rows are out of order");
  }
  ConfigErrors errors = validate(config.options);
  if (!errors.empty()) throw ConfigException(prefixed(std::move(errors), "lock."));
  model_ = actuated_model(config_.options);
  detector_.configure(detector_options(config_.options));
  scale_.configure(config_.options, config_.line_hz, config_.line_plant_re, config_.line_plant_im,
                   false);
  settle_samples_ = settle_samples(config_.options);
  refresh_levels();
  servo_.load(config_.servo);
  ratio_ = config_.options.ratio;
}

// --- the state machine --------------------------------------------------------------------
//
// Every transition but the commands' starts in one of these cells. The states an event leads
// to from each (docs/method.md, Sections 4-12):
//   armed          crossing: first_passage (not for strategy none)
//                  sample:   catching (strategy none, the transmission through its threshold)
//   first_passage  measured: returning, or declined -> armed/idle
//                  sample:   past the measurement's deadline: declined
//   returning      crossing: pulse1, or aborted (the same direction: not the way back)
//                  sample:   past the return timeout: aborted (no_return)
//   pulse1         crossing: aborted (unexpected); measured: planned, or aborted
//                  sample:   pulse2 when the plan's tau2 ends; unmeasured by the deadline: aborted
//   pulse2         crossing: catching (lock), coasting (decel), or aborted (the wrong way)
//                  sample:   coasting when tau3 ends; catching at the gate (paper's methods)
//   coasting       crossing: as pulse2; measured (decel): the result, resting
//                  sample:   catching at the gate (lock), or aborted past the terminal timeout
//   catching       measured: vd recorded; sample: locked, or a failed catch
//   locked         measured: vd recorded; sample: a lock lost -> damping, lost or armed
//   damping        crossing, measured: a braking pulse, or armed; sample: armed past its timeout
//   lost, resting  sample: armed (or idle) once the hold is over
//   idle, fault    nothing but commands
// An aborted attempt that had started its sequence recovers (damping, lost or armed:
// recover_or_rearm); one that had not is declined (armed or idle).
using C = Controller;
using S = State;
// clang-format off
const Controller::Row Controller::kTable[] = {
    //                        crossing                 measured                sample
    {S::kIdle,         {nullptr,                 nullptr,                nullptr}},
    {S::kArmed,        {&C::start_on_crossing,   nullptr,                &C::armed_sample}},
    {S::kFirstPassage, {nullptr,                 &C::first_measured,     &C::measuring_sample}},
    {S::kReturning,    {&C::flip_on_crossing,    nullptr,                &C::returning_sample}},
    {S::kPulse1,       {&C::unexpected_crossing, &C::second_measured,    &C::pulse1_sample}},
    {S::kPulse2,       {&C::terminal_crossing,   nullptr,                &C::pulse2_sample}},
    {S::kCoasting,     {&C::terminal_crossing,   &C::terminal_measured,  &C::coasting_sample}},
    {S::kCatching,     {&C::catching_crossing,   &C::terminal_measured,  &C::catching_sample}},
    {S::kLocked,       {nullptr,                 &C::terminal_measured,  &C::locked_sample}},
    {S::kLost,         {nullptr,                 nullptr,                &C::holding_sample}},
    {S::kResting,      {nullptr,                 nullptr,                &C::holding_sample}},
    {S::kFault,        {nullptr,                 nullptr,                nullptr}},
    {S::kDamping,      {&C::damping_crossing,    &C::damping_measured,   &C::damping_sample}},
};
// clang-format on

bool Controller::handles(State state, Event event) noexcept {
  const auto s = static_cast<std::size_t>(state), e = static_cast<std::size_t>(event);
  return s < kStateCount && e < kEventCount && kTable[s].on[e] != nullptr;
}

void Controller::dispatch(Event e, const EventInput& in) noexcept {
  static_assert(std::size(kTable) == kStateCount, "one row of the table per state");
  const Handler h = kTable[static_cast<std::size_t>(state_)].on[static_cast<std::size_t>(e)];
  if (h != nullptr) (this->*h)(in);
}

// --- per sample ---------------------------------------------------------------------------

double Controller::update(double pdh_V, double trans_V) noexcept {
  marks_ = 0;
  if (!std::isfinite(pdh_V) || !std::isfinite(trans_V)) {
    if (state_ != State::kFault) fault(FaultCode::kInputNotFinite);
    track(0.0);
    ++n_;
    last_output_V_ = 0.0;
    return 0.0;
  }

  // The detectors' offsets come off first: every level below is one above the dark level.
  const double pdh_raw_V = pdh_V, trans_raw_V = trans_V;
  pdh_V -= scale_.pdh_offset_V();
  trans_V -= scale_.trans_offset_V();
  switch (detector_.update(n_, pdh_V, trans_V)) {
    case PassageDetector::Event::kCrossing:
      marks_ |= mark::kCrossing;
      drive_before_cross_ = last_drive_;  // what acted on the passage's rise
      crossing(detector_.passage());
      break;
    case PassageDetector::Event::kMeasured:
      marks_ |= mark::kMeasured;
      measured(detector_.passage());
      break;
    case PassageDetector::Event::kNone:
      break;
  }
  scale_.dark_sample(n_, pdh_raw_V, trans_raw_V,
                     !detector_.in_window() && trans_V < detector_.options().exit_V);
  sample(pdh_V, trans_V);

  double out = 0.0;
  if (servo_.engaged()) {
    // The servo was designed for the configured loop gain; the tracked one scales its input.
    out = servo_.update(pdh_V * scale_.servo_gain());
    if (state_ == State::kLocked) {
      const double servo_V = out;
      const double limit = config_.options.output_limit_V;
      // Clamped so that a NaN stays a NaN (and faults below), which fmin/fmax would hide.
      out += scale_.line_command(n_);
      if (out > limit) out = limit;
      if (out < -limit) out = -limit;
      scale_.locked_sample(n_, pdh_V, trans_V, clip_raw_V_ > 0.0 && trans_raw_V >= clip_raw_V_,
                           servo_V, out);
    }
  } else if (!force_.empty()) {
    const double limit = config_.options.output_limit_V;
    // act_ is the modelled state at now_act(), where this command starts to act.
    const double t0 = now_act();
    if (force_.edge_in(t0)) marks_ |= mark::kForceEdge;
    const double a = force_.accel(t0, model_.suspension_acceleration(act_));
    out = std::fmax(-limit, std::fmin(limit, a / config_.options.actuator_gain_m_s2_per_V));
  }
  // A command that is not a number must not reach the DAC (it would convert to a full-scale
  // code): the safe state, with the output at zero from this sample on.
  if (!std::isfinite(out)) [[unlikely]] {
    track(0.0);
    ++n_;
    fault(FaultCode::kOutputNotFinite);
    return 0.0;
  }
  last_output_V_ = out;
  if (out != 0.0) last_drive_ = n_;
  track(out);
  ++n_;
  return out;
}

void Controller::crossing(const Passage& p) noexcept {
  if (state_ == State::kArmed || state_ == State::kDamping || in_attempt(state_))
    ++counters_.passages;
  // The modelled actuated state (at actuator time n_ + L) and the command it was reached under.
  act_cross_ = act_;
  t_cross_state_ = now_act();
  u_cross_ = last_u_;
  EventInput in;
  in.passage = &p;
  dispatch(Event::kCrossing, in);
}

void Controller::measured(const Passage& p) noexcept {
  // Every passage whose rise no force disturbed measures the detectors' scale, this one's own
  // estimate included (docs/method.md, Section 13).
  const PassageCheck check = scale_.passage(n_, p, quiet_since(p.t_cross - p.rise_samples));
  if (check == PassageCheck::kMeasured) refresh_levels();
  if (!passage_pending_) return;
  passage_pending_ = false;
  EventInput in;
  in.passage = &p;
  in.check = check;
  in.v_m_s =
      measured_velocity(estimate_velocity(config_.options, strategy_, state_ == State::kPulse1, p,
                                          scale_.pdh_gain_V_per_m(), scale_.trans_span_V()),
                        p);
  dispatch(Event::kMeasured, in);
}

void Controller::sample(double pdh_V, double trans_V) noexcept {
  EventInput in;
  in.pdh_V = pdh_V;
  in.trans_V = trans_V;
  dispatch(Event::kSample, in);
}

bool Controller::quiet_since(double t) const noexcept {
  return static_cast<double>(drive_before_cross_) + settle_samples_ < t;
}

void Controller::refresh_levels() noexcept {
  const ControllerOptions& o = config_.options;
  const double span = scale_.trans_span_V();
  detector_.set_levels(o.passage_threshold * span, o.passage_exit * span, scale_.clip_V());
}

// The command of sample n acts over [n + L, n + L + 1): after it the model is at n + L + 1.
void Controller::track(double out_V) noexcept {
  last_u_ = out_V * config_.options.actuator_gain_m_s2_per_V;
  act_ = model_.step(act_, last_u_);
}

ActuatedState Controller::actuated_at(double t) const noexcept {
  return model_.propagate(act_cross_, u_cross_, (t - t_cross_state_) * dt_);
}

// --- crossings ----------------------------------------------------------------------------

void Controller::start_on_crossing(const EventInput& in) noexcept {
  if (strategy_ == Strategy::kNone) return;  // engages on the threshold instead
  const Passage& p = *in.passage;
  start_attempt();
  kin_.t1 = p.t_cross;  // moved back by the crossing lag once the speed is known
  sign1_ = p.direction;
  record_.t_start_s = kin_.t1 * dt_;
  // tau1: constant force back towards the resonance, from the next actuator sample.
  kin_.force_start1 = now_act();
  force_.clear();
  force_.set(ForceSlot::kReturn,
             {kin_.force_start1, kForever, -sign1_ * config_.options.a_act_m_s2});
  passage_pending_ = true;
  enter(State::kFirstPassage);
  wait(measurement_samples(config_.options));
}

void Controller::flip_on_crossing(const EventInput& in) noexcept {
  const Passage& p = *in.passage;
  if (p.direction == static_cast<int>(sign1_)) {
    return abort_attempt(AbortReason::kUnexpectedPassage);  // not the way back
  }
  kin_.t2 = p.t_cross;  // moved back by the crossing lag once the speed is known
  // Pulse 1: force towards the resonance just left (opposite to the tau1 force). Its end is set
  // when the velocity measurement completes. The return's boost ended at the turning point.
  kin_.flip = now_act();
  force_.end_at(ForceSlot::kReturn, kin_.flip);
  force_.drop(ForceSlot::kReturnBoost);
  force_.set(ForceSlot::kPulse1, {kin_.flip, kForever, -p.direction * config_.options.a_act_m_s2});
  passage_pending_ = true;
  enter(State::kPulse1);
  wait(measurement_samples(config_.options));
}

void Controller::unexpected_crossing(const EventInput&) noexcept {
  abort_attempt(AbortReason::kUnexpectedPassage);
}

void Controller::terminal_crossing(const EventInput& in) noexcept {
  // The final passage comes back against the departure from the second one; a crossing the
  // other way is a neighbouring resonance (the cavity was pushed a whole FSR away).
  if (in.passage->direction == kin_.dir2) return abort_attempt(AbortReason::kUnexpectedPassage);
  // In the deceleration test the force stops here and the velocity of this passage is the
  // result; in lock mode the servo takes over (if not already on).
  passage_pending_ = true;
  if (mode_ == Mode::kDecel) {
    force_.clear();
    enter(State::kCoasting);
    wait(measurement_samples(config_.options));
  } else {
    engage_servo();
  }
}

void Controller::catching_crossing(const EventInput&) noexcept {
  passage_pending_ = true;  // its velocity is recorded as the terminal velocity
}

void Controller::damping_crossing(const EventInput& in) noexcept {
  passage_pending_ = true;
  damp_cross_ = in.passage->t_cross + static_cast<double>(config_.options.output_latency_samples);
}

// --- measurements -------------------------------------------------------------------------

void Controller::first_measured(const EventInput& in) noexcept {
  const ControllerOptions& o = config_.options;
  const Passage& p = *in.passage;
  const double v = in.v_m_s;
  record_.v1_m_s = v;
  record_.t_peak_ratio1 = p.t_peak_V / scale_.trans_span_V();
  const AbortReason verdict = judge_first_passage(o, strategy_, ratio_, v, in.check);
  if (verdict != AbortReason::kNone) return abort_attempt(verdict);
  commit_attempt();
  kin_.v1_m_s = v;
  kin_.t1 -= crossing_lag_samples(o, v);
  kin_.act1 = actuated_at(kin_.t1);
  record_.t_start_s = kin_.t1 * dt_;
  enter(State::kReturning);
  if (strategy_ == Strategy::kModel) {
    if (const auto boost = return_boost(o, kin_.v1_m_s, sign1_, kin_.force_start1, now_act()))
      force_.set(ForceSlot::kReturnBoost, *boost);
  }
  const double expected_s = 2.0 * std::fabs(v) / o.a_act_m_s2;
  deadline_ = static_cast<std::int64_t>(kin_.t1) +
              samples_in(o.return_timeout_factor * expected_s, o.sample_rate_hz);
}

void Controller::second_measured(const EventInput& in) noexcept {
  const ControllerOptions& o = config_.options;
  const Passage& p = *in.passage;
  const double v = in.v_m_s;
  record_.v2_m_s = v;
  record_.t_peak_ratio2 = p.t_peak_V / scale_.trans_span_V();
  const AbortReason verdict = judge_second_passage(o, v);
  if (verdict != AbortReason::kNone) return abort_attempt(verdict);
  kin_.v2_m_s = v;
  kin_.t2 -= crossing_lag_samples(o, v);
  record_.t_second_s = kin_.t2 * dt_;
  record_.tau1_s = (kin_.t2 - kin_.t1) * dt_;

  kin_.now = now_act();
  kin_.dir2 = p.direction;  // departure direction after the second passage
  kin_.u_return_m_s2 = force_[ForceSlot::kReturn].accel_m_s2;
  kin_.u_pulse1_m_s2 = force_[ForceSlot::kPulse1].accel_m_s2;
  kin_.act2 = strategy_ == Strategy::kModel ? actuated_at(kin_.t2) : ActuatedState{};
  const SequencePlan plan = plan_sequence(o, model_, strategy_, ratio_, kin_);
  if (strategy_ == Strategy::kModel) record_.gain_ratio = plan.gain_ratio;
  record_.a0_m_s2 = plan.a0_m_s2;
  record_.tau2_s = plan.tau2_s;
  record_.tau3_s = plan.tau3_s;
  if (!plan.ok()) return abort_attempt(plan.abort);
  force_.end_at(ForceSlot::kPulse1, plan.end1);
  force_.set(ForceSlot::kPulse2, plan.pulse2);
  if (plan.glide) force_.set(ForceSlot::kGlide, *plan.glide);
  if (plan.pulse1_boost) force_.set(ForceSlot::kPulse1Boost, *plan.pulse1_boost);
  deadline_ = 0;  // pulse ends are driven by the plan
}

void Controller::terminal_measured(const EventInput& in) noexcept {
  const double v = in.v_m_s;
  const bool valid = !std::isnan(v);
  if (std::isnan(record_.vd_m_s) && valid) record_.vd_m_s = v;
  if (state_ == State::kCoasting && mode_ == Mode::kDecel) {
    if (!valid) return abort_attempt(AbortReason::kMeasurementInvalid);
    ++counters_.decel_trials;
    finish(Outcome::kDecelMeasured, AbortReason::kNone);
    rearm_after(State::kResting, config_.options.rest_s);
  }
}

void Controller::damping_measured(const EventInput& in) noexcept {
  const double v = in.v_m_s;
  if (std::isnan(v)) return;
  if (std::fabs(v) <= config_.options.recover_speed_m_s) return end_recovery();
  if (const auto pulse = brake(config_.options, v, damp_cross_, now_act())) {
    force_.clear();
    force_.set(ForceSlot::kBrake, *pulse);
  }
}

// --- samples ------------------------------------------------------------------------------

void Controller::armed_sample(const EventInput& in) noexcept {
  const ControllerOptions& o = config_.options;
  const double t_max = scale_.trans_span_V();  // above the dark level, as trans_V is
  // Plain acquisition engages as the transmission rises through the threshold; re-armed by a
  // recovery at a passage's measurement, it waits for the transmission to fall first, or it
  // would engage on the tail of that passage.
  if (in.trans_V <= o.engage_threshold * t_max) dark_since_armed_ = true;
  if (strategy_ == Strategy::kNone && dark_since_armed_ &&
      in.trans_V > o.engage_threshold * t_max) {
    start_attempt();
    commit_attempt();
    record_.t_start_s = static_cast<double>(n_) * dt_;
    engage_servo();
  }
}

void Controller::measuring_sample(const EventInput&) noexcept {
  if (overdue()) abort_attempt(AbortReason::kMeasurementInvalid);
}

void Controller::returning_sample(const EventInput&) noexcept {
  if (overdue()) abort_attempt(AbortReason::kNoReturn);
}

void Controller::pulse1_sample(const EventInput&) noexcept {
  if (force_.used(ForceSlot::kPulse2)) {
    if (static_cast<double>(n_) >= force_[ForceSlot::kPulse2].start) enter(State::kPulse2);
  } else if (overdue()) {
    abort_attempt(AbortReason::kMeasurementInvalid);
  }
}

void Controller::pulse2_sample(const EventInput& in) noexcept {
  const ControllerOptions& o = config_.options;
  if (static_cast<double>(n_) >= force_[ForceSlot::kPulse2].end) {
    enter(State::kCoasting);
    wait(samples_in(o.terminal_timeout_s, o.sample_rate_hz));
  }
  // The method's cavity arrives as tau3 ends: the servo takes over as the transmission rises.
  // The model strategy's stops short and glides in: the transmission rises already in the
  // line's wings (its gate can be a few line widths out), so the servo waits for the glide, or
  // for a crossing (terminal_crossing) if the cavity does pass during pulse 2.
  if (mode_ == Mode::kLock && strategy_ != Strategy::kModel &&
      in.trans_V > o.engage_threshold * scale_.trans_span_V() && on_return_side(in.pdh_V))
    engage_servo();
}

void Controller::coasting_sample(const EventInput& in) noexcept {
  const ControllerOptions& o = config_.options;
  if (mode_ == Mode::kLock && in.trans_V > o.engage_threshold * scale_.trans_span_V() &&
      on_return_side(in.pdh_V)) {
    engage_servo();
  } else if (overdue()) {
    abort_attempt(passage_pending_ ? AbortReason::kMeasurementInvalid
                                   : AbortReason::kNoTerminalPassage);
  }
}

void Controller::catching_sample(const EventInput& in) noexcept {
  const ControllerOptions& o = config_.options;
  const double fs = o.sample_rate_hz;
  const double t_max = scale_.trans_span_V();
  if (good_.hold(in.trans_V >= o.success_threshold * t_max, n_, o.success_time_s * fs)) {
    finish(Outcome::kLocked, AbortReason::kNone);
    ++counters_.locks;
    enter(State::kLocked);
    low_.reset();
    return;
  }
  const bool low =
      low_.hold(in.trans_V < o.lock_loss_threshold * t_max, n_, o.lock_loss_time_s * fs);
  if (overdue() || low) abort_attempt(AbortReason::kCatchFailed);
}

void Controller::locked_sample(const EventInput& in) noexcept {
  const ControllerOptions& o = config_.options;
  if (low_.hold(in.trans_V < o.lock_loss_threshold * scale_.trans_span_V(), n_,
                o.lock_loss_time_s * o.sample_rate_hz)) {
    ++counters_.lock_losses;
    servo_.disengage();
    force_.clear();
    recover_or_rearm();
  }
}

void Controller::damping_sample(const EventInput&) noexcept {
  if (overdue()) end_recovery();
}

void Controller::holding_sample(const EventInput&) noexcept {
  if (n_ >= deadline_) {
    detector_.reset();
    rearm();
  }
}

// --- transitions --------------------------------------------------------------------------

void Controller::enter(State s) noexcept {
  if (s == State::kArmed) dark_since_armed_ = true;
  if (state_ == State::kLocked && s != State::kLocked) scale_.not_locked();
  state_ = s;
}

void Controller::start_attempt() noexcept {
  record_ = AttemptRecord{};
  record_.attempt = 0;  // numbered when the sequence starts (commit_attempt)
  record_.strategy = strategy_;
  record_.mode = mode_;
  record_.ratio = ratio_;
  passage_pending_ = false;
}

void Controller::commit_attempt() noexcept {
  ++counters_.attempts;
  record_.attempt = static_cast<std::uint32_t>(counters_.attempts);
}

void Controller::finish(Outcome outcome, AbortReason reason) noexcept {
  record_.outcome = outcome;
  record_.reason = reason;
  record_.t_end_s = time_s();
  marks_ |= mark::kRecord;
  if (!records_.push(record_)) ++counters_.records_dropped;
}

void Controller::abort_attempt(AbortReason reason) noexcept {
  // Before its sequence started (attempt 0), the passage is declined, not an attempt aborted.
  if (record_.attempt == 0) {
    ++counters_.declined;
    finish(Outcome::kDeclined, reason);
  } else {
    ++counters_.aborts[static_cast<std::size_t>(reason)];
    finish(Outcome::kAborted, reason);
  }
  servo_.disengage();
  force_.clear();
  passage_pending_ = false;
  detector_.reset();
  if (reason == AbortReason::kCommand || reason == AbortReason::kFault) {
    // The caller decides the next state.
  } else if (record_.attempt != 0) {
    // A sequence was started: its force has moved the mirror (Section 12).
    recover_or_rearm();
  } else {
    rearm();
  }
}

// Recovery (docs/method.md, Section 12): after force was applied and the attempt failed, the
// mirror swings on its suspension faster than the free motion would move it, and every passage
// it makes is declined or fails. Each passage faster than recover_speed_m_s is braked (brake()
// in attempt_plan.hpp), which stops the length within v^2 / (2 a_act) of the resonance; the
// pendulum's stored energy is taken out passage by passage. The first passage no faster than
// recover_speed_m_s ends the recovery (armed again: the next passage starts an attempt), as does
// recover_timeout_s. With recover_timeout_s = 0 there is no recovery: re-armed after
// lost_hold_s (a failed catch or a lost lock) or at once.
void Controller::recover_or_rearm() noexcept {
  const ControllerOptions& o = config_.options;
  force_.clear();
  if (o.recover_timeout_s > 0.0) {
    enter(State::kDamping);
    wait(samples_in(o.recover_timeout_s, o.sample_rate_hz));
    passage_pending_ = false;
  } else if (record_.reason == AbortReason::kCatchFailed || state_ == State::kLocked) {
    rearm_after(State::kLost, o.lost_hold_s);
  } else {
    rearm();
  }
}

void Controller::end_recovery() noexcept {
  force_.clear();
  passage_pending_ = false;
  rearm();
  dark_since_armed_ = false;
}

double measured_velocity(double estimate, const Passage& p) noexcept {
  // A clipped peak gives no ratio to T_max; a flat PDH (a zero slope: the signal within one ADC
  // step through the "crossing", as under the servo) gives no speed, only an estimate of 0 that
  // would read as a measurement of exactly zero; a speed against the crossing's direction is
  // not this passage's.
  const bool valid = std::isfinite(estimate) && estimate != 0.0 && p.t_peak_V > 0.0 && !p.clipped &&
                     (estimate > 0.0 ? 1 : -1) == p.direction;
  return valid ? estimate : std::numeric_limits<double>::quiet_NaN();
}

bool Controller::holding_zero() const noexcept {
  const bool zero_state = state_ == State::kIdle || state_ == State::kArmed ||
                          state_ == State::kResting || state_ == State::kLost;
  return zero_state && force_.empty() && !servo_.engaged();
}

void Controller::samples_lost() noexcept {
  detector_.gap();
  passage_pending_ = false;
}

void Controller::rearm_after(State s, double hold_s) noexcept {
  enter(s);
  wait(samples_in(hold_s, config_.options.sample_rate_hz));
}

void Controller::engage_servo() noexcept {
  force_.clear();
  servo_.engage();
  marks_ |= mark::kServoOn;
  record_.t_engage_s = time_s();
  good_.reset();
  low_.reset();
  enter(State::kCatching);
  wait(samples_in(config_.options.catch_timeout_s, config_.options.sample_rate_hz));
}

// The servo's direction gate: the terminal passage comes back from the side the cavity left
// into at the second passage, where the PDH signal (H times the length from the resonance, near
// it) has the sign dir2 sign(H) (kin_.dir2). A transmission rising with the other sign is another
// passage: a resonance approached from the far side (the sequence went astray, or a neighbouring
// free spectral range); the servo is not switched on there, and the crossing, if it comes, ends the
// attempt as an unexpected passage (terminal_crossing).
bool Controller::on_return_side(double pdh_V) const noexcept {
  return pdh_V * config_.options.pdh_gain_V_per_m * static_cast<double>(kin_.dir2) > 0.0;
}

void Controller::forget_scale() noexcept {
  scale_.forget(n_);
  refresh_levels();
}

void Controller::restore_scale(const TrackedScale& s) noexcept {
  scale_.restore(s, n_);
  refresh_levels();
}

void Controller::set_adc_full_scale(double volts) noexcept {
  // Within two codes of a 16-bit converter's top: clipped.
  clip_raw_V_ = volts > 0.0 ? volts * (1.0 - 2.0 / 32768.0) : 0.0;
  scale_.set_clip_level(clip_raw_V_);
  refresh_levels();
}

// --- commands -----------------------------------------------------------------------------

CommandStatus Controller::arm(Strategy strategy, double ratio, Mode mode) noexcept {
  if (state_ == State::kFault) return CommandStatus::kRejectedInFault;
  if (arm_error(strategy, ratio, mode) != nullptr) return CommandStatus::kInvalidArgument;
  if (in_attempt(state_) || state_ == State::kLocked) return CommandStatus::kNotApplicable;
  strategy_ = strategy;
  ratio_ = ratio;
  mode_ = mode;
  armed_ = true;
  // A rest after a release, the hold after a lost lock and a recovery are kept: the swing they
  // let decay is what the next attempt would meet. Armed when they end (holding_sample,
  // end_recovery), with these arguments.
  if (state_ == State::kResting || state_ == State::kLost || state_ == State::kDamping)
    return CommandStatus::kOk;
  force_.clear();
  detector_.reset();
  enter(State::kArmed);
  return CommandStatus::kOk;
}

CommandStatus Controller::disarm() noexcept {
  if (state_ == State::kFault) return CommandStatus::kRejectedInFault;
  if (in_attempt(state_)) abort_attempt(AbortReason::kCommand);
  armed_ = false;
  servo_.disengage();
  force_.clear();
  enter(State::kIdle);
  return CommandStatus::kOk;
}

CommandStatus Controller::abort() noexcept {
  if (state_ == State::kFault) return CommandStatus::kRejectedInFault;
  if (state_ == State::kDamping) {
    end_recovery();
    return CommandStatus::kOk;
  }
  if (!in_attempt(state_)) return CommandStatus::kNotApplicable;
  abort_attempt(AbortReason::kCommand);
  rearm();
  return CommandStatus::kOk;
}

CommandStatus Controller::release() noexcept {
  if (state_ == State::kFault) return CommandStatus::kRejectedInFault;
  if (state_ != State::kLocked) return CommandStatus::kNotApplicable;
  servo_.disengage();
  force_.clear();
  rearm_after(State::kResting, config_.options.rest_s);
  return CommandStatus::kOk;
}

CommandStatus Controller::reset_fault() noexcept {
  if (state_ != State::kFault) return CommandStatus::kNotApplicable;
  fault_code_ = FaultCode::kNone;
  detector_.reset();
  enter(State::kIdle);
  return CommandStatus::kOk;
}

void Controller::fault(FaultCode code) noexcept {
  if (in_attempt(state_)) abort_attempt(AbortReason::kFault);
  servo_.disengage();
  force_.clear();
  armed_ = false;
  // A fault is counted when it latches; the loop's safe state reports every failed block
  // again (the first code stays the one reported).
  if (state_ == State::kFault) {
    last_output_V_ = 0.0;
    return;
  }
  fault_code_ = code;
  ++counters_.faults;
  last_output_V_ = 0.0;
  enter(State::kFault);
}

CommandStatus Controller::apply(const ControllerConfig& config) noexcept {
  const bool servo_unchanged = servo_.runs_as(config.servo);
  if (state_ == State::kLocked && !servo_unchanged) return CommandStatus::kNotApplicable;
  // A plan made with the old parameters is not continued with the new ones.
  if (in_attempt(state_)) {
    abort_attempt(AbortReason::kCommand);
    rearm();
  }
  config_ = config;
  dt_ = 1.0 / config_.options.sample_rate_hz;
  model_ = actuated_model(config_.options);
  detector_.configure(detector_options(config_.options));
  scale_.configure(config_.options, config_.line_hz, config_.line_plant_re, config_.line_plant_im,
                   true);
  settle_samples_ = settle_samples(config_.options);
  refresh_levels();
  if (servo_unchanged) {
    servo_.retune(config_.servo);
  } else {
    servo_.load(config_.servo);  // resets the servo: not locked here
  }
  return CommandStatus::kOk;
}

}  // namespace gl::lock
