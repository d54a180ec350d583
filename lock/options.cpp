#include "lock/options.hpp"

#include <array>
#include <cmath>

#include <fmt/format.h>

namespace gl::lock {
namespace {

using P = Param<ControllerOptions>;
using O = ControllerOptions;

const std::array kParams = {
    P{"sample_rate_hz", "Hz", "ADC/DAC sample rate", &O::sample_rate_hz, 1e3, 1e7},
    P{"output_latency_samples", "samples", "command-to-actuator delay (block + converter)",
      &O::output_latency_samples, 0, 4096},
    P{"pdh_gain_V_per_m", "V/m", "PDH optical gain H on resonance (signed)", &O::pdh_gain_V_per_m,
      -1e15, 1e15, "pdh_gain"},
    P{"trans_max_V", "V", "transmitted power with the cavity held on resonance", &O::trans_max_V,
      1e-3, 20.0, "trans_max"},
    P{"gamma", "1", "exponent of the (T_pk/T_max)^-gamma velocity correction", &O::gamma, 0.0, 5.0},
    P{"velocity_scale", "1", "overall scale of the velocity estimate", &O::velocity_scale, 0.1,
      10.0},
    P{"cavity_pole_hz", "Hz", "cavity pole of the PDH response to length, 0 = none (servo model)",
      &O::cavity_pole_hz, 0.0, 1e5, "cavity_pole"},
    P{"actuator_pole_hz", "Hz", "coil-driver corner of the actuator, 0 = flat (servo model)",
      &O::actuator_pole_hz, 0.0, 1e5, "actuator_pole"},
    P{"pendulum_hz", "Hz", "suspension resonance of the actuated mirror (model strategy)",
      &O::pendulum_hz, 0.01, 100.0, "pendulum"},
    P{"pendulum_q", "1", "suspension quality factor (model strategy); above 0.5", &O::pendulum_q,
      0.51, 1e7},
    P{"curve1_c0", "1", "first-passage velocity curve: constant term (model strategy)",
      &O::curve1_c0, -1000.0, 1000.0},
    P{"curve1_c1", "1", "first-passage velocity curve: coefficient of t = ln(-ln(T_pk/T_max))",
      &O::curve1_c1, -1000.0, 1000.0},
    P{"curve1_c2", "1", "first-passage velocity curve: coefficient of t^2", &O::curve1_c2, -1000.0,
      1000.0},
    P{"curve1_c3", "1", "first-passage velocity curve: coefficient of t^3", &O::curve1_c3, -1000.0,
      1000.0},
    P{"curve1_c4", "1", "first-passage velocity curve: coefficient of t^4", &O::curve1_c4, -1000.0,
      1000.0},
    P{"curve1_c5", "1", "first-passage velocity curve: coefficient of t^5", &O::curve1_c5, -1000.0,
      1000.0},
    P{"curve1_c6", "1", "first-passage velocity curve: coefficient of t^6", &O::curve1_c6, -1000.0,
      1000.0},
    P{"curve1_c7", "1", "first-passage velocity curve: coefficient of t^7", &O::curve1_c7, -1000.0,
      1000.0},
    P{"curve1_t_lo", "1",
      "first-passage velocity curve: lower end of its range of t; t_hi <= t_lo: no curve",
      &O::curve1_t_lo, -30.0, 5.0},
    P{"curve1_t_hi", "1", "first-passage velocity curve: upper end of its range of t",
      &O::curve1_t_hi, -30.0, 5.0},
    P{"curve2_c0", "1", "second-passage velocity curve: constant term (model strategy)",
      &O::curve2_c0, -1000.0, 1000.0},
    P{"curve2_c1", "1", "second-passage velocity curve: coefficient of t = ln(-ln(T_pk/T_max))",
      &O::curve2_c1, -1000.0, 1000.0},
    P{"curve2_c2", "1", "second-passage velocity curve: coefficient of t^2", &O::curve2_c2, -1000.0,
      1000.0},
    P{"curve2_c3", "1", "second-passage velocity curve: coefficient of t^3", &O::curve2_c3, -1000.0,
      1000.0},
    P{"curve2_c4", "1", "second-passage velocity curve: coefficient of t^4", &O::curve2_c4, -1000.0,
      1000.0},
    P{"curve2_c5", "1", "second-passage velocity curve: coefficient of t^5", &O::curve2_c5, -1000.0,
      1000.0},
    P{"curve2_c6", "1", "second-passage velocity curve: coefficient of t^6", &O::curve2_c6, -1000.0,
      1000.0},
    P{"curve2_c7", "1", "second-passage velocity curve: coefficient of t^7", &O::curve2_c7, -1000.0,
      1000.0},
    P{"curve2_t_lo", "1",
      "second-passage velocity curve: lower end of its range of t; t_hi <= t_lo: no curve",
      &O::curve2_t_lo, -30.0, 5.0},
    P{"curve2_t_hi", "1", "second-passage velocity curve: upper end of its range of t",
      &O::curve2_t_hi, -30.0, 5.0},
    P{"crossing_lag_s", "s", "lag of the seen PDH zero crossing behind the resonance at 1 um/s",
      &O::crossing_lag_s, 0.0, 5e-3, "crossing_lag"},
    P{"crossing_lag_slope_s", "s", "change of crossing_lag_s per decade of passage speed",
      &O::crossing_lag_slope_s, -5e-3, 5e-3, "crossing_lag_slope"},
    P{"actuator_gain_m_s2_per_V", "m/s^2/V", "length acceleration per DAC volt (signed)",
      &O::actuator_gain_m_s2_per_V, -1.0, 1.0, "actuator_gain"},
    P{"dac_limit_V", "V", "DAC full range the controller commands (servo.output_limit_V at most)",
      &O::output_limit_V, 0.1, 10.0, "output_limit"},
    P{"a_act_m_s2", "m/s^2", "guided-lock pulse acceleration magnitude", &O::a_act_m_s2, 1e-6, 1e-2,
      "a_act"},
    P{"pulse_accel_m_s2", "m/s^2",
      "model strategy: tau2 and tau3 pulse magnitude, from a_act_m_s2 to the actuator's range; 0 = "
      "the range",
      &O::pulse_accel_m_s2, 0.0, 1.0, "pulse_accel"},
    P{"actuator_gain_error", "1",
      "model strategy: relative rms error of the configured actuator gain, which every return "
      "measures against it; 0 = trust it",
      &O::actuator_gain_error, 0.0, 0.3},
    P{"velocity_error", "1",
      "model strategy: relative rms error of one velocity estimate of the curves "
      "(calibrate-velocity)",
      &O::velocity_error, 1e-4, 0.2},
    P{"ratio", "1", "default requested terminal speed ratio D", &O::ratio, 0.0, 1.0},
    P{"max_speed_m_s", "m/s", "passages faster than this abort the attempt", &O::max_speed_m_s,
      1e-8, 1e-3, "max_speed"},
    P{"max_sequence_s", "s", "limit on tau1 + tau2 + tau3", &O::max_sequence_s, 1e-3, 10.0,
      "max_sequence"},
    P{"passage_threshold", "1", "passage window opens at T above this fraction of T_max",
      &O::passage_threshold, 1e-4, 0.9},
    P{"passage_exit", "1", "passage window closes at T below this fraction of T_max",
      &O::passage_exit, 1e-4, 0.9},
    P{"slope_span_samples", "samples", "distance of the two PDH slope samples (even)",
      &O::slope_span_samples, 2, 200},
    P{"peak_window_s", "s", "T_pk is searched until this long after the crossing",
      &O::peak_window_s, 0.0, 5e-3, "peak_window"},
    P{"crossing_holdoff_s", "s", "minimum time between two accepted crossings",
      &O::crossing_holdoff_s, 0.0, 0.1, "crossing_holdoff"},
    P{"return_timeout_factor", "1", "return timeout as a multiple of 2|v0|/a_act",
      &O::return_timeout_factor, 1.1, 100.0},
    P{"terminal_timeout_s", "s", "wait for the final passage after tau3", &O::terminal_timeout_s,
      1e-3, 10.0, "terminal_timeout"},
    P{"engage_threshold", "1", "servo switched on at T above this fraction of T_max",
      &O::engage_threshold, 1e-3, 1.0},
    P{"success_threshold", "1", "success: T above this fraction of T_max", &O::success_threshold,
      1e-3, 1.0},
    P{"success_time_s", "s", "success: T above success_threshold for this long", &O::success_time_s,
      1e-4, 10.0, "success_time"},
    P{"catch_timeout_s", "s", "no success this long after engaging: attempt failed",
      &O::catch_timeout_s, 1e-3, 60.0, "catch_timeout"},
    P{"lock_loss_threshold", "1", "lock lost when T stays below this fraction of T_max",
      &O::lock_loss_threshold, 1e-3, 1.0},
    P{"lock_loss_time_s", "s", "lock lost when T stays low this long", &O::lock_loss_time_s, 1e-5,
      1.0, "lock_loss_time"},
    P{"lost_hold_s", "s", "output zero after a loss before re-arming", &O::lost_hold_s, 0.0, 10.0,
      "lost_hold"},
    P{"recover_speed_m_s", "m/s",
      "recovery: re-armed at the first passage no faster than this (braked if faster)",
      &O::recover_speed_m_s, 1e-8, 1e-3, "recover_speed"},
    P{"recover_timeout_s", "s", "recovery: longest damping before re-arming; 0 = no recovery",
      &O::recover_timeout_s, 0.0, 600.0, "recover_timeout"},
    P{"rest_s", "s", "rest after release or a deceleration trial before re-arming", &O::rest_s, 0.0,
      3600.0, "rest"},
    P{"trans_offset_V", "V", "transmission's dark level as the ADC reads it (tracked)",
      &O::trans_offset_V, -5.0, 5.0},
    P{"pdh_offset_V", "V", "PDH signal far from any resonance as the ADC reads it (tracked)",
      &O::pdh_offset_V, -5.0, 5.0},
    P{"track_scale", "", "track T_max, H, the offsets and the loop gain as the cavity runs",
      &O::track_scale, 0.0, 1.0},
    P{"trans_max_error", "1", "relative rms error of the configured T_max (tracking's prior)",
      &O::trans_max_error, 1e-4, 1.0},
    P{"pdh_gain_error", "1", "relative rms error of the configured H (tracking's prior)",
      &O::pdh_gain_error, 1e-4, 1.0},
    P{"offset_error_V", "V", "rms error of the configured offsets (tracking's prior)",
      &O::offset_error_V, 1e-5, 1.0},
    P{"scale_walk", "1",
      "light level's random walk the tracking follows, per square root of a second", &O::scale_walk,
      1e-6, 0.1},
    P{"rise_ratio_c0", "1", "rise curve of ln(T_pk/T_max): constant term", &O::rise_ratio_c0,
      -1000.0, 1000.0},
    P{"rise_ratio_c1", "1", "rise curve of ln(T_pk/T_max): coefficient of u = ln(rise / 1 ms)",
      &O::rise_ratio_c1, -1000.0, 1000.0},
    P{"rise_ratio_c2", "1", "rise curve of ln(T_pk/T_max): coefficient of u^2", &O::rise_ratio_c2,
      -1000.0, 1000.0},
    P{"rise_ratio_c3", "1", "rise curve of ln(T_pk/T_max): coefficient of u^3", &O::rise_ratio_c3,
      -1000.0, 1000.0},
    P{"rise_ratio_c4", "1", "rise curve of ln(T_pk/T_max): coefficient of u^4", &O::rise_ratio_c4,
      -1000.0, 1000.0},
    P{"rise_ratio_c5", "1", "rise curve of ln(T_pk/T_max): coefficient of u^5", &O::rise_ratio_c5,
      -1000.0, 1000.0},
    P{"rise_speed_c0", "1", "rise curve of ln(v / 1 m/s): constant term", &O::rise_speed_c0,
      -1000.0, 1000.0},
    P{"rise_speed_c1", "1", "rise curve of ln(v / 1 m/s): coefficient of u = ln(rise / 1 ms)",
      &O::rise_speed_c1, -1000.0, 1000.0},
    P{"rise_speed_c2", "1", "rise curve of ln(v / 1 m/s): coefficient of u^2", &O::rise_speed_c2,
      -1000.0, 1000.0},
    P{"rise_speed_c3", "1", "rise curve of ln(v / 1 m/s): coefficient of u^3", &O::rise_speed_c3,
      -1000.0, 1000.0},
    P{"rise_speed_c4", "1", "rise curve of ln(v / 1 m/s): coefficient of u^4", &O::rise_speed_c4,
      -1000.0, 1000.0},
    P{"rise_speed_c5", "1", "rise curve of ln(v / 1 m/s): coefficient of u^5", &O::rise_speed_c5,
      -1000.0, 1000.0},
    P{"rise_u_lo", "1", "rise curves: lower end of their range of u; u_hi <= u_lo: no curves",
      &O::rise_u_lo, -20.0, 10.0},
    P{"rise_u_hi", "1", "rise curves: upper end of their range of u", &O::rise_u_hi, -20.0, 10.0},
    P{"rise_error", "1", "relative rms error of one passage's T_max and speed from its rise",
      &O::rise_error, 1e-5, 0.2},
    P{"free_accel_m_s2", "m/s^2",
      "free motion's rms acceleration: a passage's speed changes by it times its rise",
      &O::free_accel_m_s2, 0.0, 1e-2},
    P{"line_hz", "Hz",
      "calibration line's frequency while locked (0: the servo's unity gain frequency)",
      &O::line_hz, 0.0, 1e6},
    P{"line_amplitude_V", "V", "calibration line's amplitude at the servo output (0: no line)",
      &O::line_amplitude_V, 0.0, 1.0},
    P{"line_average_s", "s", "calibration line: time each measurement averages", &O::line_average_s,
      0.01, 100.0},
    P{"scale_warn", "1", "warning when a tracked value is this far from its configured one",
      &O::scale_warn, 0.01, 10.0},
};

}  // namespace

std::span<const Param<ControllerOptions>> controller_params() { return kParams; }

ConfigErrors validate(const ControllerOptions& o) {
  ConfigErrors errors;
  check_ranges(o, controller_params(), errors);
  if (!errors.empty()) return errors;  // relations are meaningless on out-of-range values

  // Coefficients without a range would be ignored (no curve): a configuration written for
  // another curve format, or half a calibrate-velocity snippet.
  for (const auto& [name, curve] : {std::pair{"curve1", first_passage_curve(o)},
                                    std::pair{"curve2", second_passage_curve(o)}}) {
    bool any = false;
    for (const double c : curve.c) any = any || c != 0.0;
    if (any && !curve.calibrated()) {
      errors.push_back(
          {fmt::format("{}_t_hi", name),
           fmt::format("{:g} is not above {}_t_lo = {:g}, but {}_c* are set: a curve needs the "
                       "range of t = ln(-ln(T_pk/T_max)) it was fitted over (calibrate-velocity "
                       "writes both)",
                       curve.t_hi, name, curve.t_lo, name)});
    }
  }
  {
    const RiseCurve rise = rise_curve(o);
    bool any = false;
    for (int k = 0; k < RiseCurve::kTerms; ++k)
      any = any || rise.ratio[k] != 0.0 || rise.speed[k] != 0.0;
    if (any && !rise.calibrated()) {
      errors.push_back(
          {"rise_u_hi", fmt::format("{:g} is not above rise_u_lo = {:g}, but rise_ratio_c* or "
                                    "rise_speed_c* are set: the curves need the range of u = "
                                    "ln(rise / 1 ms) they were fitted over (calibrate-velocity "
                                    "writes both)",
                                    rise.u_hi, rise.u_lo)});
    }
  }
  if (o.line_hz > 0.2 * o.sample_rate_hz) {
    errors.push_back({"line_hz", fmt::format("{:g} Hz is above a fifth of sample_rate_hz ({:g} "
                                             "Hz); the line must lie well inside the band",
                                             o.line_hz, 0.2 * o.sample_rate_hz)});
  }
  if (o.line_amplitude_V > 0.5 * o.output_limit_V) {
    errors.push_back(
        {"line_amplitude_V", fmt::format("{:g} V is above half of dac_limit_V ({:g} V); the line "
                                         "must leave the servo its range",
                                         o.line_amplitude_V, 0.5 * o.output_limit_V)});
  }
  if (o.trans_max_V - o.trans_offset_V < 1e-3) {
    errors.push_back(
        {"trans_offset_V", fmt::format("{:g} V leaves trans_max_V = {:g} V no signal above it; the "
                                       "dark level must lie below the transmission on resonance",
                                       o.trans_offset_V, o.trans_max_V)});
  }
  if (std::fabs(o.pdh_gain_V_per_m) < 1e3) {
    errors.push_back(
        {"pdh_gain_V_per_m", fmt::format("{:g} V/m is too small; |pdh_gain_V_per_m| must be at "
                                         "least 1e3 V/m (its sign is the PDH sign)",
                                         o.pdh_gain_V_per_m)});
  }
  if (std::fabs(o.actuator_gain_m_s2_per_V) < 1e-9) {
    errors.push_back({"actuator_gain_m_s2_per_V",
                      fmt::format("{:g} m/s^2/V is too small; |actuator_gain_m_s2_per_V| "
                                  "must be at least 1e-9 m/s^2/V",
                                  o.actuator_gain_m_s2_per_V)});
  }
  const double full_range = std::fabs(o.actuator_gain_m_s2_per_V) * o.output_limit_V;
  if (o.a_act_m_s2 > full_range) {
    errors.push_back({"a_act_m_s2", fmt::format("{:g} m/s^2 exceeds the actuator's full range {:g} "
                                                "m/s^2 (actuator_gain_m_s2_per_V x dac_limit_V)",
                                                o.a_act_m_s2, full_range)});
  }
  if (o.pulse_accel_m_s2 != 0.0 &&
      (o.pulse_accel_m_s2 < o.a_act_m_s2 || o.pulse_accel_m_s2 > full_range)) {
    errors.push_back({"pulse_accel_m_s2",
                      fmt::format("{:g} m/s^2 is outside [a_act_m_s2, full range] = [{:g}, {:g}] "
                                  "m/s^2; 0 uses the full range",
                                  o.pulse_accel_m_s2, o.a_act_m_s2, full_range)});
  }
  if (o.slope_span_samples % 2 != 0) {
    errors.push_back({"slope_span_samples",
                      fmt::format("{} is odd; it must be even so the two samples are centred "
                                  "on the crossing",
                                  o.slope_span_samples)});
  }
  if (o.passage_exit > o.passage_threshold) {
    errors.push_back({"passage_exit", fmt::format("{:g} is above passage_threshold {:g}; the "
                                                  "window must close below where it opens",
                                                  o.passage_exit, o.passage_threshold)});
  }
  const double dt = 1.0 / o.sample_rate_hz;
  if (o.peak_window_s < o.slope_span_samples / 2 * dt) {
    errors.push_back(
        {"peak_window_s", fmt::format("{:g} s is shorter than half the slope span "
                                      "({:g} s); the peak must be searched at least "
                                      "as long as the slope is measured",
                                      o.peak_window_s, o.slope_span_samples / 2 * dt)});
  }
  if (o.lock_loss_threshold > o.success_threshold) {
    errors.push_back({"lock_loss_threshold",
                      fmt::format("{:g} is above success_threshold {:g}; a lock could be lost "
                                  "while meeting the success criterion",
                                  o.lock_loss_threshold, o.success_threshold)});
  }
  if (o.success_time_s >= o.catch_timeout_s) {
    errors.push_back(
        {"catch_timeout_s", fmt::format("{:g} s is not longer than success_time_s {:g} "
                                        "s; success could never be reached",
                                        o.catch_timeout_s, o.success_time_s)});
  }
  return errors;
}

namespace {

// The members of each curve's coefficients, c0 to c7.
constexpr std::array<double ControllerOptions::*, VelocityCurve::kTerms> kCurve1 = {
    &ControllerOptions::curve1_c0, &ControllerOptions::curve1_c1, &ControllerOptions::curve1_c2,
    &ControllerOptions::curve1_c3, &ControllerOptions::curve1_c4, &ControllerOptions::curve1_c5,
    &ControllerOptions::curve1_c6, &ControllerOptions::curve1_c7};
constexpr std::array<double ControllerOptions::*, VelocityCurve::kTerms> kCurve2 = {
    &ControllerOptions::curve2_c0, &ControllerOptions::curve2_c1, &ControllerOptions::curve2_c2,
    &ControllerOptions::curve2_c3, &ControllerOptions::curve2_c4, &ControllerOptions::curve2_c5,
    &ControllerOptions::curve2_c6, &ControllerOptions::curve2_c7};

VelocityCurve curve_of(const ControllerOptions& o, const auto& members,
                       double ControllerOptions::*lo, double ControllerOptions::*hi) noexcept {
  VelocityCurve c;
  for (int k = 0; k < VelocityCurve::kTerms; ++k) c.c[k] = o.*members[static_cast<std::size_t>(k)];
  c.t_lo = o.*lo;
  c.t_hi = o.*hi;
  return c;
}

void set_curve(ControllerOptions& o, const auto& members, double ControllerOptions::*lo,
               double ControllerOptions::*hi, const VelocityCurve& c) noexcept {
  for (int k = 0; k < VelocityCurve::kTerms; ++k) o.*members[static_cast<std::size_t>(k)] = c.c[k];
  o.*lo = c.t_lo;
  o.*hi = c.t_hi;
}

}  // namespace

constexpr std::array<double ControllerOptions::*, RiseCurve::kTerms> kRiseRatio = {
    &ControllerOptions::rise_ratio_c0, &ControllerOptions::rise_ratio_c1,
    &ControllerOptions::rise_ratio_c2, &ControllerOptions::rise_ratio_c3,
    &ControllerOptions::rise_ratio_c4, &ControllerOptions::rise_ratio_c5};
constexpr std::array<double ControllerOptions::*, RiseCurve::kTerms> kRiseSpeed = {
    &ControllerOptions::rise_speed_c0, &ControllerOptions::rise_speed_c1,
    &ControllerOptions::rise_speed_c2, &ControllerOptions::rise_speed_c3,
    &ControllerOptions::rise_speed_c4, &ControllerOptions::rise_speed_c5};

RiseCurve rise_curve(const ControllerOptions& o) noexcept {
  RiseCurve c;
  for (int k = 0; k < RiseCurve::kTerms; ++k) {
    c.ratio[k] = o.*kRiseRatio[static_cast<std::size_t>(k)];
    c.speed[k] = o.*kRiseSpeed[static_cast<std::size_t>(k)];
  }
  c.u_lo = o.rise_u_lo;
  c.u_hi = o.rise_u_hi;
  return c;
}

void set_rise_curve(ControllerOptions& o, const RiseCurve& c) noexcept {
  for (int k = 0; k < RiseCurve::kTerms; ++k) {
    o.*kRiseRatio[static_cast<std::size_t>(k)] = c.ratio[k];
    o.*kRiseSpeed[static_cast<std::size_t>(k)] = c.speed[k];
  }
  o.rise_u_lo = c.u_lo;
  o.rise_u_hi = c.u_hi;
}

VelocityCurve first_passage_curve(const ControllerOptions& o) noexcept {
  return curve_of(o, kCurve1, &ControllerOptions::curve1_t_lo, &ControllerOptions::curve1_t_hi);
}
VelocityCurve second_passage_curve(const ControllerOptions& o) noexcept {
  return curve_of(o, kCurve2, &ControllerOptions::curve2_t_lo, &ControllerOptions::curve2_t_hi);
}
void set_first_passage_curve(ControllerOptions& o, const VelocityCurve& c) noexcept {
  set_curve(o, kCurve1, &ControllerOptions::curve1_t_lo, &ControllerOptions::curve1_t_hi, c);
}
void set_second_passage_curve(ControllerOptions& o, const VelocityCurve& c) noexcept {
  set_curve(o, kCurve2, &ControllerOptions::curve2_t_lo, &ControllerOptions::curve2_t_hi, c);
}

}  // namespace gl::lock
