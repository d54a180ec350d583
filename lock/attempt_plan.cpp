#include "lock/attempt_plan.hpp"

#include <algorithm>
#include <bit>
#include <cmath>

#include "lock/planner.hpp"

namespace gl::lock {

double ForceSchedule::accel(double t0, double suspension_m_s2) const noexcept {
  const double t1 = t0 + 1.0;
  double a = 0.0;
  // The slots in use, lowest first (the slot order).
  for (unsigned used = used_; used != 0; used &= used - 1) {
    const Segment& s = slots_[std::countr_zero(used)];
    const double overlap = std::fmin(t1, s.end) - std::fmax(t0, s.start);
    if (overlap <= 0.0) continue;
    a += overlap * (s.hold ? s.accel_m_s2 - suspension_m_s2 : s.accel_m_s2);
  }
  return a;
}

bool ForceSchedule::edge_in(double t0) const noexcept {
  const double t1 = t0 + 1.0;
  const auto inside = [&](double t) { return t >= t0 && t < t1; };
  for (unsigned used = used_; used != 0; used &= used - 1) {
    const Segment& s = slots_[std::countr_zero(used)];
    if (s.end <= s.start) continue;  // an empty segment has no edges
    if (inside(s.start) || (s.end < kForever && inside(s.end))) return true;
  }
  return false;
}

std::int64_t samples_in(double seconds, double rate_hz) noexcept {
  return static_cast<std::int64_t>(std::ceil(seconds * rate_hz));
}

std::int64_t measurement_samples(const ControllerOptions& o) noexcept {
  return o.slope_span_samples + samples_in(o.peak_window_s, o.sample_rate_hz) + 2;
}

double crossing_lag_samples(const ControllerOptions& o, double v_m_s) noexcept {
  const double decades = std::log10(std::fmax(std::fabs(v_m_s), 1e-9) / 1e-6);
  const double lag = std::clamp(o.crossing_lag_s + o.crossing_lag_slope_s * decades, 0.0, 5e-3);
  return lag * o.sample_rate_hz;
}

double model_pulse_accel(const ControllerOptions& o) noexcept {
  return o.pulse_accel_m_s2 > 0.0 ? o.pulse_accel_m_s2
                                  : o.output_limit_V * std::fabs(o.actuator_gain_m_s2_per_V);
}

double estimate_velocity(const ControllerOptions& o, Strategy strategy, bool second_passage,
                         const Passage& p, double pdh_gain_V_per_m, double trans_max_V) noexcept {
  if (strategy == Strategy::kModel) {
    const VelocityCurve curve = second_passage ? second_passage_curve(o) : first_passage_curve(o);
    if (curve.calibrated())
      return curve.estimate(p.slope_V_per_s, p.t_peak_V, pdh_gain_V_per_m, trans_max_V);
  }
  const VelocityCalibration cal{pdh_gain_V_per_m, trans_max_V, o.gamma, o.velocity_scale};
  return cal.estimate(p.slope_V_per_s, p.t_peak_V);
}

// About 4 speed / a_act. The model strategy's return is boosted to pulse_accel_m_s2 until the
// turning point (return_boost): tau1 is then speed / a_pulse + speed / sqrt(a_pulse a_act), and
// the cavity comes back at speed sqrt(a_act / a_pulse), which its stronger pulses stop in about
// 2.3 times that over a_pulse.
double predicted_sequence_s(const ControllerOptions& o, Strategy strategy, double ratio,
                            double speed_m_s) noexcept {
  const double a_act = o.a_act_m_s2;
  if (strategy == Strategy::kModel) {
    const double a_pulse = model_pulse_accel(o);
    if (a_pulse > a_act) {
      const double back = speed_m_s * std::sqrt(a_act / a_pulse);
      const PulsePlan plan = lock::plan_pulses(back, 0.0, a_pulse, ratio);
      return speed_m_s / a_pulse + back / a_act + plan.tau2_s + plan.tau3_s;
    }
  }
  const double a_pulse = strategy == Strategy::kModel ? model_pulse_accel(o) : a_act;
  const PulsePlan plan = lock::plan_pulses(speed_m_s, 0.0, a_pulse, ratio);
  return 2.0 * speed_m_s / a_act + plan.tau2_s + plan.tau3_s;
}

AbortReason judge_first_passage(const ControllerOptions& o, Strategy strategy, double ratio,
                                double v_m_s, PassageCheck check) noexcept {
  // A peak the tracked scale cannot explain (a sideband's resonance, two passages in one) is
  // not a passage to plan on.
  if (std::isnan(v_m_s) || check == PassageCheck::kInconsistent)
    return AbortReason::kMeasurementInvalid;
  if (std::fabs(v_m_s) > o.max_speed_m_s) return AbortReason::kSpeedTooHigh;
  // A sequence that cannot end within max_sequence_s is declined before the tau1 push is
  // continued: a push on a passage too fast to finish only pumps the swing.
  if (predicted_sequence_s(o, strategy, ratio, std::fabs(v_m_s)) > o.max_sequence_s)
    return AbortReason::kSequenceTooLong;
  return AbortReason::kNone;
}

AbortReason judge_second_passage(const ControllerOptions& o, double v_m_s) noexcept {
  if (std::isnan(v_m_s)) return AbortReason::kMeasurementInvalid;
  if (std::fabs(v_m_s) > o.max_speed_m_s) return AbortReason::kSpeedTooHigh;
  return AbortReason::kNone;
}

// A return under two force levels tells the actuator's gain apart from the free acceleration
// (actuator_gain_ratio), which a return under one constant force cannot.
std::optional<Segment> return_boost(const ControllerOptions& o, double v1_m_s, double sign1,
                                    double force_start, double now) noexcept {
  const double a_pulse = model_pulse_accel(o);
  if (!(a_pulse > o.a_act_m_s2)) return std::nullopt;
  const double dt = 1.0 / o.sample_rate_hz;
  const double v_left = std::fabs(v1_m_s) - o.a_act_m_s2 * (now - force_start) * dt;
  if (!(v_left > 0.0)) return std::nullopt;
  const double end = now + v_left / a_pulse * o.sample_rate_hz;
  return Segment{now, end, -sign1 * (a_pulse - o.a_act_m_s2)};
}

std::optional<Segment> brake(const ControllerOptions& o, double v_m_s, double cross,
                             double now) noexcept {
  const double end = cross + std::fabs(v_m_s) / o.a_act_m_s2 * o.sample_rate_hz;
  if (end <= now) return std::nullopt;
  return Segment{now, end, -std::copysign(o.a_act_m_s2, v_m_s)};
}

// The length is at the same resonance at both passages and the free motion has a constant
// acceleration over tau1, so its displacement is tau1 (V1 + V2) / 2 with V_i = v_i - g v_act(t_i),
// and it cancels g times the modelled actuated displacement:
//     g (dx_act - tau1 (v_act1 + v_act2) / 2) = -tau1 (v1 + v2) / 2.
// Under one constant force the bracket vanishes (the trapezoid is exact for constant
// acceleration); the boosted return makes it about 0.55 |v1| tau1 / 2. The measurement's
// variance (from velocity_error) and the prior's (actuator_gain_error around 1) are combined as
// two Gaussian estimates.
double actuator_gain_ratio(const ControllerOptions& o, const AttemptKinematics& k) noexcept {
  const double sp = o.actuator_gain_error;
  if (!(sp > 0.0)) return 1.0;
  const double dt = 1.0 / o.sample_rate_hz;
  const double tau1 = (k.t2 - k.t1) * dt;
  const double den = (k.act2.x_m - k.act1.x_m) - 0.5 * tau1 * (k.act1.v_m_s + k.act2.v_m_s);
  const double num = -0.5 * tau1 * (k.v1_m_s + k.v2_m_s);
  if (!(std::fabs(den) > 0.0) || !std::isfinite(num)) return 1.0;
  const double measured = num / den;
  const double sm = 0.5 * tau1 * o.velocity_error * std::hypot(k.v1_m_s, k.v2_m_s) / std::fabs(den);
  const double w = sp * sp / (sp * sp + sm * sm);
  const double g = 1.0 + w * (measured - 1.0);
  return std::clamp(g, 1.0 - 3.0 * sp, 1.0 + 3.0 * sp);
}

namespace {

ActuatedState scaled(const ActuatedState& s, double g) noexcept {
  return {g * s.f_m_s2, g * s.x_m, g * s.v_m_s};
}

// The paper's methods (Section 5): guided1 plans with a0 = 0, guided2 with the a0 its return
// time measured; both from the moment the flipped force reaches the mirror.
void plan_free_mass(const ControllerOptions& o, Strategy strategy, double ratio,
                    const AttemptKinematics& k, SequencePlan& plan) noexcept {
  const double dt = 1.0 / o.sample_rate_hz;
  const double tau1 = (k.t2 - k.t1) * dt;
  double a0 = 0.0;
  if (strategy == Strategy::kGuided2) {
    const double delay1 = (k.force_start1 - k.t1) * dt;
    a0 = own_acceleration_from_return(std::fabs(k.v1_m_s), tau1, o.a_act_m_s2, delay1);
  }
  plan.a0_m_s2 = a0;
  if (!std::isfinite(a0)) {
    plan.abort = AbortReason::kPlanNotFinite;
    return;
  }
  if (std::fabs(a0) >= o.a_act_m_s2) {
    plan.abort = AbortReason::kAccelOutOfRange;
    return;
  }
  // State at the moment the flipped force reaches the mirror, in the frame of the departure
  // from the second passage: until then the tau1 force (+a_act) and a0 both act along it.
  const double speed = std::fabs(k.v2_m_s);
  const double d2 = (k.flip - k.t2) * dt;
  const double a_before = o.a_act_m_s2 + a0;
  const double y_s = speed * d2 + 0.5 * a_before * d2 * d2;
  const double v_s = speed + a_before * d2;
  const PulsePlan p = plan_pulses_from(y_s, v_s, ratio * speed, a0, o.a_act_m_s2);
  plan.tau2_s = p.tau2_s;
  plan.tau3_s = p.tau3_s;
  if (!p.feasible) plan.abort = AbortReason::kPlanNotFinite;
}

// The model strategy's plan (actuated_model.hpp). The free motion is what remains of the length
// once the modelled actuated part is taken out: at the two passages its velocities are
// V_i = v_i - v_act(t_i), and between them it moved by -(x_act(t2) - x_act(t1)) (the length is
// at the same resonance at both). With constant acceleration over tau1, the least-squares fit of
// the two velocities under that exact displacement gives a_f = (V2 - V1) / tau1 and, at the
// second passage, v_f = -(x_act(t2) - x_act(t1)) / tau1 + (V2 - V1) / 2: the mean velocity the
// return time measures, plus half the change. The pulses are then solved for the suspended
// mirror driven through the coil driver, from the free-mass plan as the starting point.
// Returns the pulse magnitude, the glide and its command through `plan` and the out-parameters.
void plan_suspended(const ControllerOptions& o, const ActuatedModel& model, double ratio,
                    const AttemptKinematics& k, SequencePlan& plan, double& pulse_accel,
                    double& glide_s, double& glide_accel) noexcept {
  const double dt = 1.0 / o.sample_rate_hz;
  const double tau1 = (k.t2 - k.t1) * dt;
  const double g = actuator_gain_ratio(o, k);
  plan.gain_ratio = g;
  const ActuatedState act1 = scaled(k.act1, g);
  const ActuatedState act2 = scaled(k.act2, g);
  const double v_free1 = k.v1_m_s - act1.v_m_s;
  const double v_free2_measured = k.v2_m_s - act2.v_m_s;
  const double a_free = (v_free2_measured - v_free1) / tau1;
  const double v_free2 = -(act2.x_m - act1.x_m) / tau1 + 0.5 * (v_free2_measured - v_free1);
  const double dir = static_cast<double>(k.dir2);
  const double a0 = a_free * dir;  // along the departure from the second passage
  plan.a0_m_s2 = a0;
  if (!std::isfinite(a0) || !std::isfinite(v_free2)) {
    plan.abort = AbortReason::kPlanNotFinite;
    return;
  }
  if (std::fabs(a0) >= o.a_act_m_s2) {
    plan.abort = AbortReason::kAccelOutOfRange;
    return;
  }
  const double speed = std::fabs(v_free2 + act2.v_m_s);

  const double d2 = (k.flip - k.t2) * dt;
  const double a_before = g * o.a_act_m_s2 + a0;
  const double y_s = speed * d2 + 0.5 * a_before * d2 * d2;
  const double v_s = speed + a_before * d2;
  // The plan works in the accelerations the actuator really gives: every command times g.
  ModelPlanInput in;
  in.start = act2;
  in.v_free_m_s = v_free2;
  in.a_free_m_s2 = a_free;
  in.u_before_m_s2 = g * k.u_return_m_s2;
  in.flip_delay_s = d2;
  // The terminal margin (planner.hpp, terminal_margin): tau3 ends short of the resonance and
  // the cavity glides in, so that an overestimate of the speed up to the margin still arrives
  // below D; the sequence after this passage gets what max_sequence_s leaves after tau1.
  // The pulses after this passage have the model strategy's own magnitude (pulse_accel_m_s2, by
  // default the actuator's range): every error that grows with the length of the sequence (the
  // own acceleration's, the extrapolation's) shrinks with it, while the margin's window, relative
  // to the speed, does not depend on it.
  const double budget = o.max_sequence_s - tau1 - d2;
  const double a_pulse = model_pulse_accel(o);
  const TerminalMargin margin = terminal_margin(speed, ratio, g * a_pulse, budget);
  // Pulse 1 has acted at a_act since the flip; from this sample's command on it has a_pulse.
  in.u_pulse1_early_m_s2 = g * k.u_pulse1_m_s2;
  in.early_s = (k.now - k.flip) * dt;
  in.u_pulse1_m_s2 = g * k.u_pulse1_m_s2 * (a_pulse / o.a_act_m_s2);
  // The free-mass plan to that gate, as Newton's starting point.
  const PulsePlan guess =
      plan_pulses_from(y_s - margin.glide_m, v_s, margin.approach_m_s, a0, g * a_pulse);
  in.v_final_m_s = -dir * margin.aim * speed;
  in.glide_s = margin.glide_s;
  in.tau2_guess_s = guess.tau2_s;
  in.tau3_guess_s = guess.tau3_s;
  const ModelPlan p = plan_with_model(model, in);
  plan.tau2_s = p.tau2_s;
  plan.tau3_s = p.tau3_s;
  if (!guess.feasible || !p.feasible) {
    plan.abort = AbortReason::kPlanNotFinite;
    return;
  }
  glide_s = margin.glide_s;
  glide_accel = -a_free / g;  // a command: the actuator gives g times it
  pulse_accel = a_pulse;
}

}  // namespace

SequencePlan plan_sequence(const ControllerOptions& o, const ActuatedModel& model,
                           Strategy strategy, double ratio, const AttemptKinematics& k) noexcept {
  SequencePlan plan;
  double pulse_accel = o.a_act_m_s2, glide_s = 0.0, glide_accel = 0.0;
  if (strategy == Strategy::kModel) {
    plan_suspended(o, model, ratio, k, plan, pulse_accel, glide_s, glide_accel);
  } else {
    plan_free_mass(o, strategy, ratio, k, plan);
  }
  if (!plan.ok()) return plan;
  const double fs = o.sample_rate_hz;
  const double tau1 = (k.t2 - k.t1) * (1.0 / fs);
  if (tau1 + plan.tau2_s + plan.tau3_s > o.max_sequence_s) {
    plan.abort = AbortReason::kSequenceTooLong;
    return plan;
  }
  const double end1 = k.flip + plan.tau2_s * fs;
  const double end2 = end1 + plan.tau3_s * fs;
  if (end1 < k.now) {
    plan.abort = AbortReason::kPlanTooLate;
    return plan;
  }
  plan.end1 = end1;
  plan.pulse2 = {end1, end2, k.dir2 * pulse_accel};
  if (strategy == Strategy::kModel) {
    // The glide (terminal_margin), held for twice its planned length: a cavity that comes in
    // slower than planned is still held; after that the force is off.
    if (glide_s > 0.0) plan.glide = Segment{end2, end2 + 2.0 * glide_s * fs, glide_accel, true};
    // Stronger pulses: pulse 1 gains the difference from the plan's first command on.
    if (pulse_accel > o.a_act_m_s2) {
      plan.pulse1_boost =
          Segment{k.now, end1, k.u_pulse1_m_s2 * (pulse_accel / o.a_act_m_s2 - 1.0)};
    }
  }
  return plan;
}

const char* arm_error(Strategy strategy, double ratio, Mode mode) noexcept {
  if (!valid_ratio(ratio)) return "ratio is out of range; valid range [0, 1]";
  if (strategy == Strategy::kNone && mode == Mode::kDecel)
    return "mode decel needs a guided strategy (guided1, guided2 or model), not none";
  return nullptr;
}

}  // namespace gl::lock
