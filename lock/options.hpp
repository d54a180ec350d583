// Options of the guided-lock control core: calibration, actuator, passage detection, timing.
// Defaults are the TAMA300 values of the method (docs/method.md) for the simulated default
// cavity (docs/cavity-model.md). Every field is in controller_params() with unit and valid range.
#pragma once

#include <span>

#include "lock/planner.hpp"
#include "lock/types.hpp"
#include "params/param_table.hpp"

namespace gl::lock {

struct ControllerOptions {
  // --- the loop -------------------------------------------------------------------------
  double sample_rate_hz = 200e3;    // ADC/DAC sample rate [Hz]; range [1e3, 1e7]
  int output_latency_samples = 21;  // command-to-actuator delay [samples] (block 20 + DAC 1)

  // --- calibration, measured beforehand (Section 3) -------------------------------------
  double pdh_gain_V_per_m = 1.0e10;  // H: PDH slope on resonance [V/m], signed, |H| >= 1e3
  double trans_max_V = 6.0;          // T_max: transmitted power held on resonance [V]
  double gamma = 1.4;                // exponent of the (T_pk/T_max)^-gamma correction [1]
  double velocity_scale = 1.0;       // overall scale of the velocity estimate [1]
  double cavity_pole_hz = 500.0;     // PDH response to length falls off above c/(4 L F) [Hz]
  double actuator_pole_hz = 0.0;     // coil driver corner, 0 = flat (measured) [Hz]
  // The suspension of the actuated mirror, for the model strategy's plan (measured; derived from
  // [sim] on the sim backend): resonance [Hz], [0.01, 100], and quality factor [1], [0.51, 1e7].
  double pendulum_hz = 1.0;
  double pendulum_q = 10.0;
  // The model strategy's velocity curves (planner.hpp, VelocityCurve): ln(v / v_slope) =
  // c0 + c1 t + ... + c7 t^7, t = ln(-ln(T_pk / T_max)) clamped to [t_lo, t_hi], for first
  // passages and second passages (each under the force the controller applies there); fitted by
  // calibrate-velocity, and at start-up on the sim backend. Coefficients in [-1000, 1000], the
  // range in [-30, 5]; an empty range (the default) means no curve: the gamma law above.
  double curve1_c0 = 0.0, curve1_c1 = 0.0, curve1_c2 = 0.0, curve1_c3 = 0.0;
  double curve1_c4 = 0.0, curve1_c5 = 0.0, curve1_c6 = 0.0, curve1_c7 = 0.0;
  double curve1_t_lo = 0.0, curve1_t_hi = 0.0;
  double curve2_c0 = 0.0, curve2_c1 = 0.0, curve2_c2 = 0.0, curve2_c3 = 0.0;
  double curve2_c4 = 0.0, curve2_c5 = 0.0, curve2_c6 = 0.0, curve2_c7 = 0.0;
  double curve2_t_lo = 0.0, curve2_t_hi = 0.0;
  // How late the PDH zero crossing is seen after the true resonance (the field's build-up),
  // as a function of the passage speed: lag = crossing_lag_s + crossing_lag_slope_s log10(|v| /
  // 1 um/s), clamped to [0, 5 ms]; measured (calibrate-velocity) [s], [s per decade].
  double crossing_lag_s = 0.0;
  double crossing_lag_slope_s = 0.0;

  // --- actuator and the guided-lock sequence (Sections 4, 5) ----------------------------
  double actuator_gain_m_s2_per_V = 180e-6;  // length acceleration per DAC volt [m/s^2/V], signed
  double output_limit_V = 10.0;              // DAC full range [V]
  double a_act_m_s2 = 360e-6;                // pulse acceleration magnitude [m/s^2]
  // The model strategy's pulses after the second passage (tau2, tau3) [m/s^2], at least
  // a_act_m_s2 and at most the actuator's range; 0 (the default): the range,
  // actuator_gain_m_s2_per_V x output_limit_V.
  // tau1 returns under a_act: the second-passage velocity curve is fitted under it (from the
  // first passage's measurement to the predicted turning point it has pulse_accel_m_s2, so that the
  // return measures the actuator's gain).
  double pulse_accel_m_s2 = 0.0;
  // The model strategy measures the actuator's gain on every return (docs/method.md, Section
  // 11), weighing the measurement against the configured gain by their errors: the relative rms
  // error of the configured actuator gain [1], [0, 0.3], 0 = trust it, measure nothing; and the
  // relative rms error of one velocity estimate of the curves [1], [1e-4, 0.2] (calibrate-velocity
  // reports their largest residual, which the sim backend derives it as).
  double actuator_gain_error = 0.1;
  double velocity_error = 0.01;
  double ratio = 0.1;            // default D, terminal/initial speed ratio [1]
  double max_speed_m_s = 15e-6;  // faster passages abort the attempt [m/s]
  double max_sequence_s = 0.15;  // tau1 + tau2 + tau3 limit (extrapolation) [s]

  // --- passage detection (Section 3) ----------------------------------------------------
  // Window opens at T > this x T_max [1]: above a sideband's resonance (2.5 % of T_max on the
  // default cavity) for a T_max up to three times the tracked one (before the tracking has seen
  // a passage, the configured one), far below the slowest passage handled (35 % at 15 um/s).
  double passage_threshold = 0.08;
  double passage_exit = 0.02;          // window closes at T < this x T_max [1]
  int slope_span_samples = 20;         // samples between the two slope points (even) [samples]
  double peak_window_s = 0.3e-3;       // T_pk searched until this long after the crossing [s]
  double crossing_holdoff_s = 1.5e-3;  // no new crossing accepted within this time [s]

  // --- timeouts and success (Section 6) -------------------------------------------------
  double return_timeout_factor = 4.0;  // tau1 limit as a multiple of 2|v0|/a_act [1]
  double terminal_timeout_s = 0.3;     // wait for the final passage after tau3 [s]
  double engage_threshold = 0.1;       // servo switched on at T > this x T_max [1]
  double success_threshold = 0.2;      // success: T above this x T_max ... [1]
  double success_time_s = 0.1;         // ... continuously for this long [s]
  double catch_timeout_s = 0.5;        // no success within this after engaging: failed [s]
  double lock_loss_threshold = 0.1;    // lock lost: T below this x T_max ... [1]
  double lock_loss_time_s = 2e-3;      // ... for this long [s]
  double lost_hold_s = 20e-3;          // output zero after a loss before re-arming [s]
  double rest_s = 30.0;                // rest after release or a deceleration trial [s]
  // --- recovery (docs/method.md, Section 12) --------------------------------------------
  double recover_speed_m_s = 10e-6;  // re-armed at a passage no faster than this [m/s]
  double recover_timeout_s = 10.0;   // longest recovery [s]; 0: none (re-armed at once)

  // --- the detectors' scale, tracked as the cavity runs (docs/method.md, Section 13) -------
  // The detectors' offsets: the transmission's dark level and the PDH signal far from any
  // resonance, as the ADC reads them [V], [-5, 5]; the starting values of their tracking.
  double trans_offset_V = 0.0;
  double pdh_offset_V = 0.0;
  // Track T_max, H, the offsets and the loop's gain from what the detectors see (scale_tracker
  // .hpp); false: use the configured values as they are (the behaviour before tracking).
  bool track_scale = true;
  // Relative rms error of the configured T_max and H [1], [1e-4, 1], and rms error of the
  // configured offsets [V], [1e-5, 1]: the tracking's prior.
  double trans_max_error = 0.3;
  double pdh_gain_error = 0.3;
  double offset_error_V = 0.05;
  // The light level's random walk the tracking follows, per square root of a second [1],
  // [1e-6, 0.1]. At 0.01 the tracking follows a drift of a per cent a second (a lab's is a few
  // per cent an hour) while each estimate stays about as precise as one passage's (0.05 %).
  double scale_walk = 0.01;
  // The rise curves (planner.hpp, RiseCurve): ln(T_pk / T_max) and ln(v / 1 m/s) as
  // polynomials of degree 5 in u = ln(rise / 1 ms), clamped to [u_lo, u_hi]; fitted by
  // calibrate-velocity and at start-up on the sim backend. Coefficients in [-1000, 1000], the
  // range in [-20, 10]; an empty range (the default) means no curves: nothing is measured from
  // passages.
  double rise_ratio_c0 = 0.0, rise_ratio_c1 = 0.0, rise_ratio_c2 = 0.0;
  double rise_ratio_c3 = 0.0, rise_ratio_c4 = 0.0, rise_ratio_c5 = 0.0;
  double rise_speed_c0 = 0.0, rise_speed_c1 = 0.0, rise_speed_c2 = 0.0;
  double rise_speed_c3 = 0.0, rise_speed_c4 = 0.0, rise_speed_c5 = 0.0;
  double rise_u_lo = 0.0, rise_u_hi = 0.0;
  // Relative rms error of one passage's T_max and speed from its rise [1], [1e-5, 0.2]
  // (calibrate-velocity reports the curves' largest residual, which the sim backend derives).
  double rise_error = 5e-4;
  // The free motion's rms acceleration [m/s^2], [0, 1e-2]: a passage's speed changes by about it
  // times its rise, which weighs slow passages' H less (the default plant's is 1.1e-5).
  double free_accel_m_s2 = 1e-5;
  // The calibration line while locked: its frequency [Hz], [0, 0.2 sample_rate_hz] (0: the
  // servo's unity gain frequency, where the loop's gain is what the servo's margins depend on),
  // its amplitude at the servo's output [V], [0, 1] (0: no line; the loop's gain is then taken
  // from the passages' H alone), and the time each measurement averages [s], [0.01, 100].
  double line_hz = 0.0;
  double line_amplitude_V = 0.02;
  double line_average_s = 1.0;
  // A warning when a tracked value is this far from its configured one [1], [0.01, 10].
  double scale_warn = 0.25;
};

std::span<const Param<ControllerOptions>> controller_params();

// Every error in `o`: ranges of each field and the relations between fields.
ConfigErrors validate(const ControllerOptions& o);

// The model strategy's two velocity curves as the estimator uses them, and back.
VelocityCurve first_passage_curve(const ControllerOptions& o) noexcept;
VelocityCurve second_passage_curve(const ControllerOptions& o) noexcept;
void set_first_passage_curve(ControllerOptions& o, const VelocityCurve& c) noexcept;
void set_second_passage_curve(ControllerOptions& o, const VelocityCurve& c) noexcept;
RiseCurve rise_curve(const ControllerOptions& o) noexcept;
void set_rise_curve(ControllerOptions& o, const RiseCurve& c) noexcept;

}  // namespace gl::lock
