// Options of the guided-lock control core: calibration, actuator, passage detection, timing.
// Defaults are the TAMA300 values of the method (guided-lock.md) for the simulated default
// cavity (cavity-model.md). Every field is in controller_params() with unit and valid range.
#pragma once

#include <span>

#include "lock/param_table.hpp"
#include "lock/types.hpp"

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
  // c0 + c1 x + c2 x^2 + c3 x^3, x = ln(T_pk / T_max), for first passages (no force) and second
  // passages (the tau1 force on); fitted by calibrate-velocity, and at start-up on the sim
  // backend. Each in [-50, 50]; the defaults are the method's gamma = 1.4, scale 1.
  double curve1_c0 = 0.0, curve1_c1 = -1.4, curve1_c2 = 0.0, curve1_c3 = 0.0;
  double curve2_c0 = 0.0, curve2_c1 = -1.4, curve2_c2 = 0.0, curve2_c3 = 0.0;
  // How late the PDH zero crossing is seen after the true resonance (the field's build-up),
  // as a function of the passage speed: lag = crossing_lag + crossing_lag_slope log10(|v| /
  // 1 um/s), clamped to [0, 5 ms]; measured (calibrate-velocity) [s], [s per decade].
  double crossing_lag_s = 0.0;
  double crossing_lag_slope_s = 0.0;

  // --- actuator and the guided-lock sequence (Sections 4, 5) ----------------------------
  double actuator_gain_m_s2_per_V = 180e-6;  // length acceleration per DAC volt [m/s^2/V], signed
  double output_limit_V = 10.0;              // DAC full range [V]
  double a_act_m_s2 = 360e-6;                // pulse acceleration magnitude [m/s^2]
  // The model strategy's pulses after the second passage (tau2, tau3) [m/s^2], at least a_act
  // and at most the actuator's range; 0 (the default): the range, actuator_gain x output_limit.
  // tau1 keeps a_act: the second-passage velocity curve is fitted under it.
  double pulse_accel_m_s2 = 0.0;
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

}  // namespace gl::lock
