// The linear servo: the digital PDH loop that holds the cavity on resonance once the guided lock
// (or a lucky passage) has brought it there.
//
// Loop model (what design_servo() designs for and states its margins on):
//   PDH error e = H x [V], H the PDH slope (signed calibration constant);
//   servo output u [V] = C(z) e, C = gain * boost * lead(s) * roll-off (biquad cascade);
//   the output reaches the actuator latency_samples later, through the DAC's zero-order hold;
//   free-mass mirror above the 1 Hz pendulum: x'' = K_act u [m/s^2] (signed).
// Discretised exactly (ZOH), the plant from u to x is
//   P(z) = z^-L K_act T^2 / 2 (z + 1) / (z - 1)^2,
// and the open-loop gain G = -C P (negative feedback: the sign of `gain` is -sign(H K_act)).
// The pendulum (1 Hz) sits far below any useful unity gain frequency, so the free mass is the
// right model there; below 1 Hz the real plant has less phase lag, not more.
//
// Shape of C: an integrator boost (s + wb)/s below boost_corner_hz, so a constant own
// acceleration leaves no offset; one or two phase-lead stages centred on the unity gain
// frequency that supply exactly the phase the target margin needs once the delay, the ZOH, the
// boost and the roll-off have taken theirs; an optional second-order roll-off that keeps sensing
// noise at high frequency off the DAC. With the default 21-sample latency (105 us + half a
// sample of ZOH) the delay alone costs 19 deg at 500 Hz and 39 deg at 1 kHz; the cavity pole
// (500 Hz, compensated up to cavity_pole_zero_hz) and the coil driver (2 kHz in the simulated
// cavity) take more, and with 40 deg of phase margin the upper gain margin falls below 6 dB
// above about 300 Hz. Hence the default unity gain frequency of 300 Hz rather than the 1 kHz of
// the DSP design: our loop's latency, not the DSP's, decides.
//
// design_servo() runs at setup and may throw (servo_design.cpp); Servo is the real-time
// per-sample code: noexcept, no allocation, preallocated state (servo.cpp).
#pragma once

#include <array>
#include <complex>
#include <span>

#include "lock/biquad.hpp"
#include "params/param_table.hpp"

namespace gl::lock {

// The plant as the controller's calibration knows it. Not servo tunables: the same numbers feed
// the estimators and the pulse planner.
struct ServoPlant {
  double sample_rate_hz = 200e3;             // loop rate [Hz], > 0
  double pdh_gain_V_per_m = 1e10;            // H, PDH slope at resonance [V/m], signed, != 0
  double actuator_gain_m_s2_per_V = 180e-6;  // K_act, length acceleration per volt [m/s^2/V],
                                             // signed, != 0
  int latency_samples = 21;                  // output latency: one 20-sample block plus one
                                             // converter sample [samples], 0..kMaxLatencySamples
  // The plant's own low-passes, part of the loop model (0 = absent): the PDH response to length
  // falls off above the cavity pole c / (4 L F) (about 500 Hz for the TAMA300 arm), and the
  // coil driver's current above its corner. First-order each [Hz].
  double cavity_pole_hz = 0.0;
  double actuator_pole_hz = 0.0;
  static constexpr int kMaxLatencySamples = 256;
};

// The servo's tunables. Valid ranges are in servo_params(); validate() also checks the
// cross-field rules written next to the fields.
struct ServoOptions {
  double ugf_hz = 300.0;                // target unity gain frequency [Hz], 10..5000
  double phase_margin_deg = 40.0;       // target phase margin at ugf_hz [deg], 10..80
  double boost_corner_hz = 50.0;        // integrator boost corner [Hz], 0 (no boost)..2000,
                                        // at most ugf_hz / 4
  double rolloff_hz = 10e3;             // second-order roll-off corner [Hz], 0 (none)..90e3,
                                        // at least 4 ugf_hz and below 0.45 sample_rate_hz
  double rolloff_q = 0.7;               // roll-off quality factor [1], 0.3..2
  double min_gain_margin_db = 6.0;      // designs with less (upper) gain margin are rejected
                                        // [dB], 0..20
  double output_limit_V = 10.0;         // output clamp, symmetric [V], 0.01..10 (DAC full range)
  double engage_ramp_s = 1e-3;          // gain ramp from 0 to 1 after engage() [s], 0..1;
                                        // 0 engages at full gain
  double boost_delay_s = 10e-3;         // the boost integrates from this long after engage()
                                        // [s], 0..10
  bool anti_windup = true;              // hold the boost integrator while the output is clamped
                                        // and the error pushes further into the clamp
  double cavity_pole_zero_hz = 5000.0;  // the compensation (1 + s/w_cav) / (1 + s/w_this)
                                        // cancels the plant's cavity pole; its own pole sits
                                        // here [Hz], 0 = no compensation; > ugf_hz, <= 0.2 fs
};

// The table behind configuration files, `set KEY=VALUE` and validate().
std::span<const gl::Param<ServoOptions>> servo_params();

// Range and cross-field checks; one error per bad field, keyed by the field name ("ugf_hz").
gl::ConfigErrors validate(const ServoOptions& o);

// A designed servo: filter coefficients plus the margins the design reaches on the discrete loop
// model. Computed off the real-time path; trivially copyable, so Servo::load() is a plain copy.
struct ServoDesign {
  static constexpr int kMaxSections = 8;
  std::array<BiquadCoeffs, kMaxSections> sections{};  // applied in order after `gain`
  int n_sections = 0;
  int boost_section = -1;  // index of the integrator boost in `sections`, -1 without boost; it
                           // passes its input through until the boost is on
  int n_lead_sections = 0;
  double gain = 0.0;                // [V/V] signed, multiplies the PDH signal; sign -sign(H K_act)
  double lead_deg_per_stage = 0.0;  // phase each lead stage gives at ugf_hz [deg]
  // Stated from the discrete loop model (ZOH free mass, latency, every section, boost on):
  double ugf_hz = 0.0;                // highest frequency where |G| = 1 [Hz]
  double phase_margin_deg = 0.0;      // 180 deg + arg G there [deg]
  double gain_margin_db = 0.0;        // gain increase to instability (upper) [dB]
  double lower_gain_margin_db = 0.0;  // gain decrease to instability with the boost on [dB];
                                      // +inf without boost
  double closed_loop_radius = 0.0;    // largest |eigenvalue| of the closed loop, boost on [1]
  ServoOptions options{};
  ServoPlant plant{};
  int engage_ramp_samples = 0;  // engage_ramp_s in samples
  int boost_delay_samples = 0;  // boost_delay_s in samples
};

// Designs the servo for the plant. Throws std::invalid_argument whose message starts with the
// offending field's key: invalid options or plant, a phase margin that the lead stages cannot
// reach at ugf_hz with this latency, a gain margin below min_gain_margin_db, or an unstable
// closed loop. Not real-time safe (allocates).
ServoDesign design_servo(const ServoOptions& options, const ServoPlant& plant);

// The loop model's open-loop gain G(f) = -C P at f_hz (see the top of this file), with or without
// the boost. Not real-time code; for tools and plots.
std::complex<double> open_loop_gain(const ServoDesign& d, double f_hz, bool boost_on = true);

// The loop model's plant from servo output [V] to PDH signal [V] at f_hz: H K_act P0 and the
// plant's own low-passes (so that open_loop_gain = -gain * sections * plant_response). What the
// calibration line's measured response is compared with. Not real-time code.
std::complex<double> plant_response(const ServoPlant& p, double f_hz);

// Largest |eigenvalue| of the closed-loop state matrix of the loop model with the design's
// controller and `plant` (which may differ from the one designed for, to study robustness).
// < 1 means stable. Not real-time code.
double closed_loop_radius(const ServoDesign& d, const ServoPlant& plant, bool boost_on = true);

class Servo {
 public:
  Servo() = default;  // outputs 0 until a design is loaded
  explicit Servo(const ServoDesign& d) { load(d); }

  // Real-time safe copy of a design; disengages and clears all state.
  void load(const ServoDesign& d) noexcept;
  // True if `d` runs exactly as the loaded design (same sections, gain, clamp, anti-windup,
  // ramp and boost delay): it can replace it without touching the filter state.
  bool runs_as(const ServoDesign& d) const noexcept;
  // Takes `d`, which runs_as() the loaded design, keeping the state (engaged, ramp, filters).
  void retune(const ServoDesign& d) noexcept { d_ = d; }

  // Starts the gain ramp; the boost turns on boost_delay_s later. No effect while engaged.
  void engage() noexcept;
  // Output 0 from the next update(), all filter state cleared.
  void disengage() noexcept;

  // One sample: PDH error [V] -> actuator command [V], clamped to +-output_limit_V; 0 when
  // disengaged. A non-finite input disengages the servo and sets fault() (output 0, the safe
  // state) rather than poisoning the filter state.
  double update(double pdh_V) noexcept;

  bool engaged() const noexcept { return engaged_; }
  bool saturated() const noexcept { return saturated_; }  // the last output was clamped
  bool boost_on() const noexcept { return boost_on_; }
  bool fault() const noexcept { return fault_; }  // a non-finite input was seen; cleared by load()
  double ramp() const noexcept { return ramp_; }  // current engage gain factor [1], 0..1
  // The boost integrator's running integral [V, in units of the boost input]; 0 without boost.
  double boost_integral() const noexcept;
  const ServoDesign& design() const noexcept { return d_; }

 private:
  void clear_state() noexcept;

  ServoDesign d_{};
  std::array<Biquad, ServoDesign::kMaxSections> filters_{};
  bool engaged_ = false;
  bool saturated_ = false;
  bool boost_on_ = false;
  bool fault_ = false;
  double ramp_ = 0.0;
  long samples_engaged_ = 0;
};

}  // namespace gl::lock
