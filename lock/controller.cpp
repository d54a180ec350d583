#include "lock/controller.hpp"

#include <algorithm>
#include <cmath>
#include <complex>
#include <limits>
#include <numbers>
#include <stdexcept>

#include "lock/planner.hpp"

namespace gl::lock {
namespace {

constexpr double kForever = 1e300;  // end of an open-ended force segment [sample]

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

std::int64_t samples(double seconds, double rate_hz) {
  return static_cast<std::int64_t>(std::ceil(seconds * rate_hz));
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
      on_crossing(detector_.passage());
      break;
    case PassageDetector::Event::kMeasured:
      marks_ |= mark::kMeasured;
      on_measured(detector_.passage());
      break;
    case PassageDetector::Event::kNone:
      break;
  }
  scale_.dark_sample(n_, pdh_raw_V, trans_raw_V,
                     !detector_.in_window() && trans_V < detector_.options().exit_V);
  step_timers(pdh_V, trans_V);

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
  } else if (n_segments_ > 0) {
    const double limit = config_.options.output_limit_V;
    if (force_edge_in_command()) marks_ |= mark::kForceEdge;
    out = std::fmax(-limit,
                    std::fmin(limit, scheduled_accel() / config_.options.actuator_gain_m_s2_per_V));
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

// The command of sample n acts on the mirror over [n + L, n + L + 1); a segment boundary
// inside that interval contributes its fraction, so the impulse of every pulse is exact.
double Controller::scheduled_accel() const noexcept {
  const double t0 = static_cast<double>(n_ + config_.options.output_latency_samples);
  const double t1 = t0 + 1.0;
  double a = 0.0;
  for (int i = 0; i < n_segments_; ++i) {
    const Segment& s = segments_[i];
    const double overlap = std::fmin(t1, s.end) - std::fmax(t0, s.start);
    if (overlap <= 0.0) continue;
    // act_ is the modelled state at t0, where this command starts to act.
    a += overlap * (s.hold ? s.accel_m_s2 - model_.suspension_acceleration(act_) : s.accel_m_s2);
  }
  return a;
}

bool Controller::force_edge_in_command() const noexcept {
  const double t0 = static_cast<double>(n_ + config_.options.output_latency_samples);
  const double t1 = t0 + 1.0;
  const auto inside = [&](double t) { return t >= t0 && t < t1; };
  for (int i = 0; i < n_segments_; ++i) {
    const Segment& s = segments_[i];
    if (s.end <= s.start) continue;  // an unused slot
    if (inside(s.start) || (s.end < kForever && inside(s.end))) return true;
  }
  return false;
}

// The true crossing came earlier than the PDH zero shows it: the intracavity field lags the
// length (by the cavity's storage time for slow passages, less for fast ones).
double Controller::crossing_lag_samples(double v_m_s) const noexcept {
  const ControllerOptions& o = config_.options;
  const double decades = std::log10(std::fmax(std::fabs(v_m_s), 1e-9) / 1e-6);
  const double lag = std::clamp(o.crossing_lag_s + o.crossing_lag_slope_s * decades, 0.0, 5e-3);
  return lag * o.sample_rate_hz;
}

// The paper's methods use the gamma law; the model strategy its per-cavity curves, the second
// for the second passage, which happens with the tau1 force on (the gamma law where a curve is
// not calibrated).
double Controller::estimate_velocity(const Passage& p) const noexcept {
  const ControllerOptions& o = config_.options;
  if (strategy_ == Strategy::kModel) {
    const VelocityCurve curve =
        state_ == State::kPulse1 ? second_passage_curve(o) : first_passage_curve(o);
    if (curve.calibrated())
      return curve.estimate(p.slope_V_per_s, p.t_peak_V, scale_.pdh_gain_V_per_m(),
                            scale_.trans_span_V());
  }
  const VelocityCalibration cal{scale_.pdh_gain_V_per_m(), scale_.trans_span_V(), o.gamma,
                                o.velocity_scale};
  return cal.estimate(p.slope_V_per_s, p.t_peak_V);
}

void Controller::on_crossing(const Passage& p) noexcept {
  const ControllerOptions& o = config_.options;
  if (state_ == State::kArmed || state_ == State::kDamping || in_attempt(state_))
    ++counters_.passages;
  // The modelled actuated state (at actuator time n_ + L) and the command it was reached under.
  act_cross_ = act_;
  t_cross_state_ = static_cast<double>(n_ + o.output_latency_samples);
  u_cross_ = last_u_;
  const double now_act = static_cast<double>(n_ + o.output_latency_samples);
  switch (state_) {
    case State::kArmed:
      if (strategy_ == Strategy::kNone) return;  // engages on the threshold instead
      start_attempt();
      t1_ = p.t_cross;  // moved back by the crossing lag once the speed is known
      sign1_ = p.direction;
      record_.t_start_s = t1_ * dt_;
      // tau1: constant force back towards the resonance, from the next actuator sample.
      force_start1_ = now_act;
      segments_[0] = {now_act, kForever, -sign1_ * o.a_act_m_s2};
      n_segments_ = 1;
      passage_pending_ = true;
      enter(State::kFirstPassage);
      deadline_ = n_ + o.slope_span_samples + samples(o.peak_window_s, o.sample_rate_hz) + 2;
      break;
    case State::kReturning: {
      if (p.direction == static_cast<int>(sign1_)) {
        abort_attempt(AbortReason::kUnexpectedPassage);  // not the way back
        return;
      }
      t2_ = p.t_cross;  // moved back by the crossing lag once the speed is known
      // Pulse 1: force towards the resonance just left (opposite to the tau1 force). Its end
      // is set when the velocity measurement completes.
      flip_ = now_act;
      segments_[0].end = flip_;
      segments_[1] = {flip_, kForever, -p.direction * o.a_act_m_s2};
      n_segments_ = 2;
      passage_pending_ = true;
      enter(State::kPulse1);
      deadline_ = n_ + o.slope_span_samples + samples(o.peak_window_s, o.sample_rate_hz) + 2;
      break;
    }
    case State::kPulse1:
      abort_attempt(AbortReason::kUnexpectedPassage);
      break;
    case State::kPulse2:
    case State::kCoasting:
      // The final passage comes back against the departure from the second one; a crossing
      // the other way is a neighbouring resonance (the cavity was pushed a whole FSR away).
      if (p.direction == dir2_) {
        abort_attempt(AbortReason::kUnexpectedPassage);
        return;
      }
      // In the deceleration test the force stops here and the velocity of this passage is the
      // result; in lock mode the servo takes over (if not already on).
      passage_pending_ = true;
      if (mode_ == Mode::kDecel) {
        clear_force();
        enter(State::kCoasting);
        deadline_ = n_ + o.slope_span_samples + samples(o.peak_window_s, o.sample_rate_hz) + 2;
      } else {
        engage_servo();
      }
      break;
    case State::kCatching:
      passage_pending_ = true;  // its velocity is recorded as the terminal velocity
      break;
    case State::kDamping:
      passage_pending_ = true;
      damp_cross_ = p.t_cross + static_cast<double>(o.output_latency_samples);
      break;
    default:
      break;
  }
}

void Controller::on_measured(const Passage& p) noexcept {
  // Every passage whose rise no force disturbed measures the detectors' scale, this one's own
  // estimate included (docs/method.md, Section 13).
  const PassageCheck check = scale_.passage(n_, p, quiet_since(p.t_cross - p.rise_samples));
  if (check == PassageCheck::kMeasured) refresh_levels();
  if (!passage_pending_) return;
  passage_pending_ = false;
  const ControllerOptions& o = config_.options;
  const double v = measured_velocity(estimate_velocity(p), p);
  const bool valid = !std::isnan(v);
  switch (state_) {
    case State::kFirstPassage: {
      record_.v1_m_s = v;
      record_.t_peak_ratio1 = p.t_peak_V / scale_.trans_span_V();
      // A peak the tracked scale cannot explain (a sideband's resonance, two passages in one) is
      // not a passage to plan on.
      if (!valid || check == PassageCheck::kInconsistent)
        return abort_attempt(AbortReason::kMeasurementInvalid);
      if (std::fabs(v) > o.max_speed_m_s) return abort_attempt(AbortReason::kSpeedTooHigh);
      // A sequence that cannot end within max_sequence_s is declined here, before the tau1
      // push is continued: a push on a passage too fast to finish only pumps the swing.
      if (predicted_sequence_s(std::fabs(v)) > o.max_sequence_s)
        return abort_attempt(AbortReason::kSequenceTooLong);
      commit_attempt();
      v1_ = v;
      t1_ -= crossing_lag_samples(v);
      act1_ = actuated_at(t1_);
      record_.t_start_s = t1_ * dt_;
      enter(State::kReturning);
      if (strategy_ == Strategy::kModel) boost_return();
      const double expected_s = 2.0 * std::fabs(v) / o.a_act_m_s2;
      deadline_ = static_cast<std::int64_t>(t1_) +
                  samples(o.return_timeout_factor * expected_s, o.sample_rate_hz);
      break;
    }
    case State::kPulse1:
      record_.v2_m_s = v;
      record_.t_peak_ratio2 = p.t_peak_V / scale_.trans_span_V();
      if (!valid) return abort_attempt(AbortReason::kMeasurementInvalid);
      if (std::fabs(v) > o.max_speed_m_s) return abort_attempt(AbortReason::kSpeedTooHigh);
      v2_ = v;
      t2_ -= crossing_lag_samples(v);
      record_.t_second_s = t2_ * dt_;
      record_.tau1_s = (t2_ - t1_) * dt_;
      plan_pulses(p);
      break;
    case State::kDamping:
      if (valid) damp(v);
      break;
    case State::kCoasting:
    case State::kCatching:
    case State::kLocked:
      if (std::isnan(record_.vd_m_s) && valid) record_.vd_m_s = v;
      if (state_ == State::kCoasting && mode_ == Mode::kDecel) {
        if (!valid) return abort_attempt(AbortReason::kMeasurementInvalid);
        ++counters_.decel_trials;
        finish(Outcome::kDecelMeasured, AbortReason::kNone);
        rearm_after(State::kResting, o.rest_s);
      }
      break;
    default:
      break;
  }
}

void Controller::plan_pulses(const Passage& p) noexcept {
  const ControllerOptions& o = config_.options;
  glide_s_ = 0.0;
  pulse_accel_ = o.a_act_m_s2;
  const double fs = o.sample_rate_hz;
  const double tau1 = (t2_ - t1_) * dt_;
  double tau2 = 0.0, tau3 = 0.0;
  if (strategy_ == Strategy::kModel) {
    plan_with_suspension(p, tau2, tau3);
    if (!in_attempt(state_)) return;  // aborted there
  } else {
    double a0 = 0.0;
    if (strategy_ == Strategy::kGuided2) {
      const double delay1 = (force_start1_ - t1_) * dt_;
      a0 = own_acceleration_from_return(std::fabs(v1_), tau1, o.a_act_m_s2, delay1);
    }
    record_.a0_m_s2 = a0;
    if (!std::isfinite(a0)) return abort_attempt(AbortReason::kPlanNotFinite);
    if (std::fabs(a0) >= o.a_act_m_s2) return abort_attempt(AbortReason::kAccelOutOfRange);

    // State at the moment the flipped force reaches the mirror, in the frame of the departure
    // from the second passage: until then the tau1 force (+a_act) and a0 both act along it.
    const double speed = std::fabs(v2_);
    const double d2 = (flip_ - t2_) * dt_;
    const double a_before = o.a_act_m_s2 + a0;
    const double y_s = speed * d2 + 0.5 * a_before * d2 * d2;
    const double v_s = speed + a_before * d2;
    const PulsePlan plan = plan_pulses_from(y_s, v_s, ratio_ * speed, a0, o.a_act_m_s2);
    record_.tau2_s = plan.tau2_s;
    record_.tau3_s = plan.tau3_s;
    if (!plan.feasible) return abort_attempt(AbortReason::kPlanNotFinite);
    tau2 = plan.tau2_s;
    tau3 = plan.tau3_s;
  }
  if (tau1 + tau2 + tau3 > o.max_sequence_s) {
    return abort_attempt(AbortReason::kSequenceTooLong);
  }
  const double end1 = flip_ + tau2 * fs;
  const double end2 = end1 + tau3 * fs;
  if (end1 < static_cast<double>(n_ + o.output_latency_samples)) {
    return abort_attempt(AbortReason::kPlanTooLate);
  }
  dir2_ = p.direction;  // departure direction after the second passage
  segments_[1].end = end1;
  segments_[2] = {end1, end2, dir2_ * pulse_accel_};
  n_segments_ = 3;
  if (strategy_ == Strategy::kModel) {
    // The glide (terminal_margin), held for twice its planned length: a cavity that comes in
    // slower than planned is still held; after that the force is off.
    segments_[3] =
        glide_s_ > 0.0 ? Segment{end2, end2 + 2.0 * glide_s_ * fs, glide_accel_, true} : Segment{};
    // Stronger pulses: pulse 1 gains the difference from the plan's first command on.
    segments_[4] = pulse_accel_ > o.a_act_m_s2
                       ? Segment{boost_start_, end1,
                                 segments_[1].accel_m_s2 * (pulse_accel_ / o.a_act_m_s2 - 1.0)}
                       : Segment{};
    n_segments_ = 5;
  }
  deadline_ = 0;  // pulse ends are driven by the plan
}

// The model strategy's plan (actuated_model.hpp). The free motion is what remains of the length
// once the modelled actuated part is taken out: at the two passages its velocities are
// V_i = v_i - v_act(t_i), and between them it moved by -(x_act(t2) - x_act(t1)) (the length is
// at the same resonance at both). With constant acceleration over tau1, the least-squares fit of
// the two velocities under that exact displacement gives a_f = (V2 - V1) / tau1 and, at the
// second passage, v_f = -(x_act(t2) - x_act(t1)) / tau1 + (V2 - V1) / 2: the mean velocity the
// return time measures, plus half the change. The pulses are then solved for the suspended
// mirror driven through the coil driver, from the free-mass plan as the starting point.
void Controller::plan_with_suspension(const Passage& p, double& tau2_s, double& tau3_s) noexcept {
  const ControllerOptions& o = config_.options;
  const double tau1 = (t2_ - t1_) * dt_;
  const ActuatedState act2_nominal = actuated_at(t2_);
  const double g = actuator_gain_ratio(act2_nominal);
  record_.gain_ratio = g;
  const ActuatedState act1 = scaled(act1_, g);
  const ActuatedState act2 = scaled(act2_nominal, g);
  const double v_free1 = v1_ - act1.v_m_s;
  const double v_free2_measured = v2_ - act2.v_m_s;
  const double a_free = (v_free2_measured - v_free1) / tau1;
  const double v_free2 = -(act2.x_m - act1.x_m) / tau1 + 0.5 * (v_free2_measured - v_free1);
  const double dir = static_cast<double>(p.direction);
  const double a0 = a_free * dir;  // along the departure from the second passage
  record_.a0_m_s2 = a0;
  if (!std::isfinite(a0) || !std::isfinite(v_free2))
    return abort_attempt(AbortReason::kPlanNotFinite);
  if (std::fabs(a0) >= o.a_act_m_s2) return abort_attempt(AbortReason::kAccelOutOfRange);
  const double speed = std::fabs(v_free2 + act2.v_m_s);

  const double d2 = (flip_ - t2_) * dt_;
  const double a_before = g * o.a_act_m_s2 + a0;
  const double y_s = speed * d2 + 0.5 * a_before * d2 * d2;
  const double v_s = speed + a_before * d2;
  // The plan works in the accelerations the actuator really gives: every command times g.
  ModelPlanInput in;
  in.start = act2;
  in.v_free_m_s = v_free2;
  in.a_free_m_s2 = a_free;
  in.u_before_m_s2 = g * segments_[0].accel_m_s2;
  in.flip_delay_s = d2;
  // The terminal margin (planner.hpp, terminal_margin): tau3 ends short of the resonance and
  // the cavity glides in, so that an overestimate of the speed up to the margin still arrives
  // below D; the sequence after this passage gets what max_sequence_s leaves after tau1.
  // The pulses after this passage have the model strategy's own magnitude (pulse_accel_m_s2, by
  // default the actuator's range): every error that grows with the length of the sequence (the
  // own acceleration's, the extrapolation's) shrinks with it, while the margin's window, relative
  // to the speed, does not depend on it.
  const double budget = o.max_sequence_s - tau1 - d2;
  const double a_pulse = model_pulse_accel();
  const TerminalMargin margin = terminal_margin(speed, ratio_, g * a_pulse, budget);
  // Pulse 1 has acted at a_act since the flip; from this sample's command on it has a_pulse.
  const double now_act = static_cast<double>(n_ + o.output_latency_samples);
  in.u_pulse1_early_m_s2 = g * segments_[1].accel_m_s2;
  in.early_s = (now_act - flip_) * dt_;
  in.u_pulse1_m_s2 = g * segments_[1].accel_m_s2 * (a_pulse / o.a_act_m_s2);
  // The free-mass plan to that gate, as Newton's starting point.
  const PulsePlan guess =
      plan_pulses_from(y_s - margin.glide_m, v_s, margin.approach_m_s, a0, g * a_pulse);
  in.v_final_m_s = -dir * margin.aim * speed;
  in.glide_s = margin.glide_s;
  in.tau2_guess_s = guess.tau2_s;
  in.tau3_guess_s = guess.tau3_s;
  const ModelPlan plan = plan_with_model(model_, in);
  record_.tau2_s = plan.tau2_s;
  record_.tau3_s = plan.tau3_s;
  if (!guess.feasible || !plan.feasible) return abort_attempt(AbortReason::kPlanNotFinite);
  tau2_s = plan.tau2_s;
  tau3_s = plan.tau3_s;
  glide_s_ = margin.glide_s;
  glide_accel_ = -a_free / g;  // a command: the actuator gives g times it
  pulse_accel_ = a_pulse;
  boost_start_ = now_act;
}

// The servo's direction gate: the terminal passage comes back from the side the cavity left
// into at the second passage, where the PDH signal (H times the length from the resonance, near
// it) has the sign dir2_ sign(H). A transmission rising with the other sign is another passage:
// a resonance approached from the far side (the sequence went astray, or a neighbouring free
// spectral range); the servo is not switched on there, and the crossing, if it comes, ends the
// attempt as an unexpected passage (on_crossing).
bool Controller::on_return_side(double pdh_V) const noexcept {
  return pdh_V * config_.options.pdh_gain_V_per_m * static_cast<double>(dir2_) > 0.0;
}

void Controller::step_timers(double pdh_V, double trans_V) noexcept {
  const ControllerOptions& o = config_.options;
  const double fs = o.sample_rate_hz;
  const double t_max = scale_.trans_span_V();  // above the dark level, as trans_V is
  const double now = static_cast<double>(n_);
  switch (state_) {
    case State::kArmed:
      // Plain acquisition engages as the transmission rises through the threshold; re-armed by
      // a recovery at a passage's measurement, it waits for the transmission to fall first, or
      // it would engage on the tail of that passage.
      if (trans_V <= o.engage_threshold * t_max) dark_since_armed_ = true;
      if (strategy_ == Strategy::kNone && dark_since_armed_ &&
          trans_V > o.engage_threshold * t_max) {
        start_attempt();
        commit_attempt();
        record_.t_start_s = now * dt_;
        engage_servo();
      }
      break;
    case State::kFirstPassage:
    case State::kReturning:
      if (n_ > deadline_) {
        abort_attempt(state_ == State::kReturning ? AbortReason::kNoReturn
                                                  : AbortReason::kMeasurementInvalid);
      }
      break;
    case State::kPulse1:
      if (n_segments_ >= 3) {
        if (now >= segments_[2].start) enter(State::kPulse2);
      } else if (n_ > deadline_) {
        abort_attempt(AbortReason::kMeasurementInvalid);
      }
      break;
    case State::kPulse2:
      if (now >= segments_[2].end) {
        enter(State::kCoasting);
        deadline_ = n_ + samples(o.terminal_timeout_s, fs);
      }
      // The method's cavity arrives as tau3 ends: the servo takes over as the transmission
      // rises. The model strategy's stops short and glides in: the transmission rises already
      // in the line's wings (its gate can be a few line widths out), so the servo waits for the
      // glide, or for a crossing (on_crossing) if the cavity does pass during pulse 2.
      if (mode_ == Mode::kLock && strategy_ != Strategy::kModel &&
          trans_V > o.engage_threshold * t_max && on_return_side(pdh_V))
        engage_servo();
      break;
    case State::kCoasting:
      if (mode_ == Mode::kLock && trans_V > o.engage_threshold * t_max && on_return_side(pdh_V)) {
        engage_servo();
      } else if (n_ > deadline_) {
        abort_attempt(passage_pending_ ? AbortReason::kMeasurementInvalid
                                       : AbortReason::kNoTerminalPassage);
      }
      break;
    case State::kCatching:
      if (trans_V >= o.success_threshold * t_max) {
        if (good_since_ < 0) good_since_ = n_;
        if (static_cast<double>(n_ - good_since_ + 1) >= o.success_time_s * fs) {
          finish(Outcome::kLocked, AbortReason::kNone);
          ++counters_.locks;
          enter(State::kLocked);
          low_since_ = -1;
          break;
        }
      } else {
        good_since_ = -1;
      }
      if (trans_V < o.lock_loss_threshold * t_max) {
        if (low_since_ < 0) low_since_ = n_;
      } else {
        low_since_ = -1;
      }
      if (n_ > deadline_ || (low_since_ >= 0 &&
                             static_cast<double>(n_ - low_since_ + 1) >= o.lock_loss_time_s * fs)) {
        abort_attempt(AbortReason::kCatchFailed);
      }
      break;
    case State::kLocked:
      if (trans_V < o.lock_loss_threshold * t_max) {
        if (low_since_ < 0) low_since_ = n_;
        if (static_cast<double>(n_ - low_since_ + 1) >= o.lock_loss_time_s * fs) {
          ++counters_.lock_losses;
          servo_.disengage();
          clear_force();
          recover_or_rearm();
        }
      } else {
        low_since_ = -1;
      }
      break;
    case State::kDamping:
      if (n_ > deadline_) end_recovery();
      break;
    case State::kLost:
    case State::kResting:
      if (n_ >= deadline_) {
        detector_.reset();
        enter(armed_ ? State::kArmed : State::kIdle);
      }
      break;
    case State::kIdle:
    case State::kFault:
      break;
  }
}

// --- transitions --------------------------------------------------------------------------

void Controller::enter(State s) noexcept {
  if (s == State::kArmed) dark_since_armed_ = true;
  if (state_ == State::kLocked && s != State::kLocked) scale_.not_locked();
  state_ = s;
  state_since_ = n_;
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

// The model strategy's return (docs/method.md, Section 11): once the first passage is measured,
// the tau1 force is raised to pulse_accel_m_s2 until the predicted turning point; the cavity comes
// back under a_act. A return under two force levels tells the actuator's gain apart from the
// free acceleration (actuator_gain_ratio), which a return under one constant force cannot.
void Controller::boost_return() noexcept {
  const ControllerOptions& o = config_.options;
  const double a_pulse = model_pulse_accel();
  if (!(a_pulse > o.a_act_m_s2)) return;
  const double now_act = static_cast<double>(n_ + o.output_latency_samples);
  const double v_left = std::fabs(v1_) - o.a_act_m_s2 * (now_act - force_start1_) * dt_;
  if (!(v_left > 0.0)) return;
  const double end = now_act + v_left / a_pulse * o.sample_rate_hz;
  segments_[1] = {now_act, end, -sign1_ * (a_pulse - o.a_act_m_s2)};
  n_segments_ = 2;
}

// The actuator's gain relative to the configured one, from the return (docs/method.md, Section 11).
// The length is at the same resonance at both passages and the free motion has a constant
// acceleration over tau1, so its displacement is tau1 (V1 + V2) / 2 with V_i = v_i - g v_act(t_i),
// and it cancels g times the modelled actuated displacement:
//     g (dx_act - tau1 (v_act1 + v_act2) / 2) = -tau1 (v1 + v2) / 2.
// Under one constant force the bracket vanishes (the trapezoid is exact for constant
// acceleration); the boosted return makes it about 0.55 |v1| tau1 / 2. The measurement's
// variance (from velocity_error) and the prior's (actuator_gain_error around 1) are combined as
// two Gaussian estimates; the result is clamped to 1 +- 3 actuator_gain_error.
double Controller::actuator_gain_ratio(const ActuatedState& act2) const noexcept {
  const ControllerOptions& o = config_.options;
  const double sp = o.actuator_gain_error;
  if (!(sp > 0.0)) return 1.0;
  const double tau1 = (t2_ - t1_) * dt_;
  const double den = (act2.x_m - act1_.x_m) - 0.5 * tau1 * (act1_.v_m_s + act2.v_m_s);
  const double num = -0.5 * tau1 * (v1_ + v2_);
  if (!(std::fabs(den) > 0.0) || !std::isfinite(num)) return 1.0;
  const double measured = num / den;
  const double sm = 0.5 * tau1 * o.velocity_error * std::hypot(v1_, v2_) / std::fabs(den);
  const double w = sp * sp / (sp * sp + sm * sm);
  const double g = 1.0 + w * (measured - 1.0);
  return std::clamp(g, 1.0 - 3.0 * sp, 1.0 + 3.0 * sp);
}

double Controller::model_pulse_accel() const noexcept {
  const ControllerOptions& o = config_.options;
  return o.pulse_accel_m_s2 > 0.0 ? o.pulse_accel_m_s2
                                  : o.output_limit_V * std::fabs(o.actuator_gain_m_s2_per_V);
}

// tau1 + tau2 + tau3 of the free-mass plan with a0 = 0 for a passage at `speed`: about
// 4 speed / a_act, the length of the sequence the passage would start. The model strategy's
// return is boosted to pulse_accel_m_s2 until the turning point (boost_return): tau1 is then
// speed / a_pulse + speed / sqrt(a_pulse a_act), and the cavity comes back at speed
// sqrt(a_act / a_pulse), which its stronger pulses stop in about 2.3 times that over a_pulse.
double Controller::predicted_sequence_s(double speed_m_s) const noexcept {
  const ControllerOptions& o = config_.options;
  const double a_act = o.a_act_m_s2;
  if (strategy_ == Strategy::kModel) {
    const double a_pulse = model_pulse_accel();
    if (a_pulse > a_act) {
      const double back = speed_m_s * std::sqrt(a_act / a_pulse);
      const PulsePlan plan = lock::plan_pulses(back, 0.0, a_pulse, ratio_);
      return speed_m_s / a_pulse + back / a_act + plan.tau2_s + plan.tau3_s;
    }
  }
  const double a_pulse = strategy_ == Strategy::kModel ? model_pulse_accel() : a_act;
  const PulsePlan plan = lock::plan_pulses(speed_m_s, 0.0, a_pulse, ratio_);
  return 2.0 * speed_m_s / a_act + plan.tau2_s + plan.tau3_s;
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
  clear_force();
  passage_pending_ = false;
  detector_.reset();
  if (reason == AbortReason::kCommand || reason == AbortReason::kFault) {
    // The caller decides the next state.
  } else if (record_.attempt != 0) {
    // A sequence was started: its force has moved the mirror (Section 12).
    recover_or_rearm();
  } else {
    enter(armed_ ? State::kArmed : State::kIdle);
  }
}

// Recovery (docs/method.md, Section 12): after force was applied and the attempt failed, the
// mirror swings on its suspension faster than the free motion would move it, and every passage
// it makes is declined or fails. Each passage faster than recover_speed_m_s is braked: a pulse of
// a_act against the measured velocity, lasting |v| / a_act from the crossing (as far as the
// measurement's delay leaves), which stops the length within v^2 / (2 a_act) of the resonance;
// the pendulum's stored energy is taken out passage by passage. The first passage no faster
// than recover_speed_m_s ends the recovery (armed again: the next passage starts an attempt), as
// does recover_timeout_s. With recover_timeout_s = 0 there is no recovery: re-armed after
// lost_hold_s (a failed catch or a lost lock) or at once.
void Controller::recover_or_rearm() noexcept {
  const ControllerOptions& o = config_.options;
  clear_force();
  if (o.recover_timeout_s > 0.0) {
    enter(State::kDamping);
    deadline_ = n_ + samples(o.recover_timeout_s, o.sample_rate_hz);
    passage_pending_ = false;
  } else if (record_.reason == AbortReason::kCatchFailed || state_ == State::kLocked) {
    rearm_after(State::kLost, o.lost_hold_s);
  } else {
    enter(armed_ ? State::kArmed : State::kIdle);
  }
}

void Controller::damp(double v_m_s) noexcept {
  const ControllerOptions& o = config_.options;
  if (std::fabs(v_m_s) <= o.recover_speed_m_s) return end_recovery();
  const double now_act = static_cast<double>(n_ + o.output_latency_samples);
  const double end = damp_cross_ + std::fabs(v_m_s) / o.a_act_m_s2 * o.sample_rate_hz;
  if (end <= now_act) return;
  segments_[0] = {now_act, end, -std::copysign(o.a_act_m_s2, v_m_s)};
  n_segments_ = 1;
}

void Controller::end_recovery() noexcept {
  clear_force();
  passage_pending_ = false;
  enter(armed_ ? State::kArmed : State::kIdle);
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
  return zero_state && n_segments_ == 0 && !servo_.engaged();
}

void Controller::samples_lost() noexcept {
  detector_.gap();
  passage_pending_ = false;
}

void Controller::rearm_after(State s, double hold_s) noexcept {
  enter(s);
  deadline_ = n_ + samples(hold_s, config_.options.sample_rate_hz);
}

void Controller::clear_force() noexcept { n_segments_ = 0; }

void Controller::engage_servo() noexcept {
  clear_force();
  servo_.engage();
  marks_ |= mark::kServoOn;
  record_.t_engage_s = time_s();
  good_since_ = -1;
  low_since_ = -1;
  enter(State::kCatching);
  deadline_ = n_ + samples(config_.options.catch_timeout_s, config_.options.sample_rate_hz);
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
  if (!(ratio >= 0.0 && ratio <= 1.0)) return CommandStatus::kInvalidArgument;
  if (strategy == Strategy::kNone && mode == Mode::kDecel) return CommandStatus::kInvalidArgument;
  if (in_attempt(state_) || state_ == State::kLocked) return CommandStatus::kNotApplicable;
  strategy_ = strategy;
  ratio_ = ratio;
  mode_ = mode;
  armed_ = true;
  clear_force();  // a recovery's braking pulse
  detector_.reset();
  enter(State::kArmed);
  return CommandStatus::kOk;
}

CommandStatus Controller::disarm() noexcept {
  if (state_ == State::kFault) return CommandStatus::kRejectedInFault;
  if (in_attempt(state_)) abort_attempt(AbortReason::kCommand);
  armed_ = false;
  servo_.disengage();
  clear_force();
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
  enter(armed_ ? State::kArmed : State::kIdle);
  return CommandStatus::kOk;
}

CommandStatus Controller::release() noexcept {
  if (state_ == State::kFault) return CommandStatus::kRejectedInFault;
  if (state_ != State::kLocked) return CommandStatus::kNotApplicable;
  servo_.disengage();
  clear_force();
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
  clear_force();
  armed_ = false;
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
    enter(armed_ ? State::kArmed : State::kIdle);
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
