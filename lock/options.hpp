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
  double trans_max_V = 8.0;          // T_max: transmitted power held on resonance [V]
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
  double passage_threshold = 0.03;     // window opens at T > this x T_max [1]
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
};

std::span<const Param<ControllerOptions>> controller_params();

// Every error in `o`: ranges of each field and the relations between fields.
ConfigErrors validate(const ControllerOptions& o);

// The model strategy's two velocity curves as the estimator uses them, and back.
VelocityCurve first_passage_curve(const ControllerOptions& o) noexcept;
VelocityCurve second_passage_curve(const ControllerOptions& o) noexcept;
void set_first_passage_curve(ControllerOptions& o, const VelocityCurve& c) noexcept;
void set_second_passage_curve(ControllerOptions& o, const VelocityCurve& c) noexcept;

}  // namespace gl::lock
