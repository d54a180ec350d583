// The velocity estimator's calibration on the simulated cavity (docs/method.md Section 3):
// constant-speed passages measured by the control core's own passage detector and estimator,
// and the fit of the estimator's gamma and overall scale for best linearity over a speed range.
// It needs both the plant (sim/) and the control core (lock/), so it lives in setup/, above
// both.
//
// Pure (no threads, clocks or I/O) but not real-time code: it allocates. The per-sample parts
// are the real sim::Cavity and lock::PassageDetector, so the calibration measures exactly what the
// daemon would. derive_from_backend() uses calibrate_velocity() to calibrate the controller on
// the simulated backend when the configuration gives no gamma and velocity_scale;
// `guidelock-sim velocity-sweep` and `calibrate-velocity` show the same fit.
#pragma once

#include <cstdint>
#include <utility>
#include <vector>

#include "lock/options.hpp"
#include "lock/planner.hpp"
#include "sim/cavity_options.hpp"

namespace gl::setup {

struct VelocityRow {
  double v_true_m_s = 0.0;       // imposed constant speed [m/s]
  double v_slope_m_s = 0.0;      // raw PDH slope / H (gamma = 0, scale = 1) [m/s]
  double v_corrected_m_s = 0.0;  // the estimator with the given calibration [m/s]
  double t_peak_ratio = 0.0;     // T_pk / T_max of the passage [1]
  double lag_s = 0.0;            // detected minus true crossing time (field build-up) [s]
  double rise_s = 0.0;  // from the transmission's rise through T_pk / 2 to the crossing [s]
};

// The force a passage sees, along its motion: `before_m_s2` up to the crossing, and from the
// moment the controller's reaction to the detected crossing reaches the actuator (the detector's
// kCrossing sample plus output_latency_samples, as lock::Controller schedules it) `after_m_s2`,
// the step between the two going through the simulated coil driver and suspension. The guided
// lock's passages are not at constant speed: the tau1 force starts at the first crossing, and
// the second crossing flips it. On the default cavity the transmission's peak comes before
// that force reaches the mirror (the crossing is seen 70-240 us late, and the command needs
// output_latency_samples more), and the curves change by less than 0.01 %; a cavity with a
// longer storage time would feel it, so the calibration reproduces what the controller does.
struct PassageForce {
  double before_m_s2 = 0.0;
  double after_m_s2 = 0.0;
};
// What the controller applies at its first passage (no force, then the tau1 force a_act against
// the motion) and at its second (the tau1 force along the motion, flipped against it).
inline PassageForce first_passage_force(const lock::ControllerOptions& o) noexcept {
  return {0.0, -o.a_act_m_s2};
}
inline PassageForce second_passage_force(const lock::ControllerOptions& o) noexcept {
  return {o.a_act_m_s2, -o.a_act_m_s2};
}

// Passages through the simulated cavity at each speed (positive direction, starting 30 line
// widths away with the optics settled), each the mean of `repeats` passages with independent
// noise. `calibration` supplies H, T_max, gamma, scale, the detector settings and, for a force
// that changes at the crossing, the output latency and the actuator gain; H and T_max are taken
// from the cavity's analytic responses when `use_analytic`. The default force is none: passages
// at constant speed.
std::vector<VelocityRow> velocity_sweep(const sim::CavityOptions& cavity,
                                        const lock::ControllerOptions& calibration,
                                        const std::vector<double>& speeds_m_s, std::uint64_t seed,
                                        int repeats = 3, bool use_analytic = true,
                                        PassageForce force = {});

struct VelocityFit {
  double gamma = 0.0;
  double scale = 1.0;
  double rms_error = 0.0;      // rms of v_corrected / v_true - 1 over the fitted range [1]
  double max_abs_error = 0.0;  // largest |v_corrected / v_true - 1| there [1]
  // The detected crossing's lag behind the true one, fitted as
  // lag = crossing_lag_s + crossing_lag_slope_s log10(v / 1 um/s) [s], [s per decade].
  double crossing_lag_s = 0.0;
  double crossing_lag_slope_s = 0.0;
  std::vector<VelocityRow> rows;  // the sweep with the fitted constants
};

// The least-squares gamma and scale for rows measured with gamma = 0, scale = 1 (only
// v_true, v_slope and t_peak_ratio are used): returns {gamma, scale}.
std::pair<double, double> fit_gamma_scale(const std::vector<VelocityRow>& raw);

// Fits gamma and scale by linear least squares of log(v_true / v_slope) = log(scale) -
// gamma log(T_pk/T_max) over n_speeds log-spaced speeds in [v_min, v_max].
VelocityFit calibrate_velocity(const sim::CavityOptions& cavity,
                               const lock::ControllerOptions& base, double v_min_m_s,
                               double v_max_m_s, int n_speeds, std::uint64_t seed);

// The model strategy's velocity curve (lock::VelocityCurve): ln(v_true / v_slope) fitted as a
// polynomial of degree 7 in t = ln(-ln(T_pk / T_max)) over the sweep's range of t on passages at
// n_speeds log-spaced speeds in [v_min, v_max], under `force` (first_passage_force() for the first
// passages, second_passage_force() for the second). Falls back to a lower degree when the estimate
// is not monotone in the speed over the sweep (between its points too) or a coefficient leaves its
// range; throws when no degree is.
struct VelocityCurveFit {
  lock::VelocityCurve curve;
  int degree = 7;
  double rms_error = 0.0;      // rms of v_corrected / v_true - 1 over the sweep [1]
  double max_abs_error = 0.0;  // largest |v_corrected / v_true - 1| there [1]
  std::vector<VelocityRow> rows;
};
// The range the daemon (on the sim backend) and calibrate-velocity fit the curves over: from
// the slowest passage that matters to twice the default max_speed_m_s, at 32 speeds. On the default
// cavity the curves leave 0.07 % (first passages) and 0.16 % (second) at most, where a cubic in
// ln(T_pk/T_max) left 2.3 % at the speeds most passages have (docs/method.md, Section 11).
inline constexpr double kCurveMin_m_s = 0.2e-6;
inline constexpr double kCurveMax_m_s = 30e-6;
inline constexpr int kCurveSpeeds = 32;
inline constexpr int kCurveRepeats = 2;  // passages averaged per speed
// The valid range of each coefficient ([lock] curve*_c*).
inline constexpr double kCurveCoefficientLimit = 1000.0;
VelocityCurveFit calibrate_velocity_curve(const sim::CavityOptions& cavity,
                                          const lock::ControllerOptions& base, double v_min_m_s,
                                          double v_max_m_s, int n_speeds, std::uint64_t seed,
                                          PassageForce force);

// The rise curves (lock::RiseCurve): ln(T_pk / T_max) and ln(v / 1 m/s) fitted as polynomials of
// degree 5 in u = ln(rise / 1 ms) over the sweep's range of u, on constant-speed passages at
// n_speeds log-spaced speeds in [v_min, v_max] (the rise lies before the crossing: the force the
// controller applies from the crossing on does not reach it). Falls back to a lower degree
// when either curve is not monotone in the rise over the sweep (between its points too) or a
// coefficient leaves its range; throws when no degree is.
struct RiseCurveFit {
  lock::RiseCurve curve;
  int degree = 5;
  double ratio_max_abs_error = 0.0;  // largest |T_pk / T_max fitted / measured - 1| [1]
  double speed_max_abs_error = 0.0;  // largest |v fitted / v true - 1| [1]
  double max_abs_error() const noexcept {
    return ratio_max_abs_error > speed_max_abs_error ? ratio_max_abs_error : speed_max_abs_error;
  }
};
RiseCurveFit calibrate_rise_curve(const sim::CavityOptions& cavity,
                                  const lock::ControllerOptions& base, double v_min_m_s,
                                  double v_max_m_s, int n_speeds, std::uint64_t seed);

// Fractional systematic error v_corrected / v_true - 1 at `speed_m_s`, interpolated in log
// speed between the rows (clamped to the end rows).
double systematic_error(const std::vector<VelocityRow>& rows, double speed_m_s);

// n log-spaced values from a to b inclusive.
std::vector<double> log_space(double a, double b, int n);

}  // namespace gl::setup
