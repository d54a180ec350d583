// The kinematic Monte Carlo of estimation errors (docs/method.md Section 9).
//
// Purely kinematic: piecewise-constant accelerations, no third- or higher-order motion. For a
// true speed v0 at the second passage and a true own acceleration a0, the pulses are planned
// with lock::plan_pulses() (the method's closed form, the one the controller uses with zero
// delays) from the erroneous estimates v0 (1 + e_v + s(v0)) and a0 (1 + e_a), then applied to
// the true motion:
//   pulse 1 (tau2'): net acceleration -(a_act - a0), in the frame of the departure (+);
//   pulse 2 (tau3'): net +(a_act + a0);
//   after tau3': no force (deceleration-test mode), own acceleration a0 only;
// and the velocity at the first return through x = 0 is the terminal velocity v_d.
//
// Draws (Section 9): a0 ~ N(0, sigma_a0^2), e_v ~ N(0, sigma_v^2), e_a ~ N(0, sigma_a^2)
// independent; s(v0) is the estimator's systematic fractional velocity error at v0 (from the
// calibration sweep, setup::systematic_error()). e_a is read as a fractional error of the
// measured a0 itself. With these kinematics the ratio v_d / v0 depends on v0 only through s(v0):
// every time scales with v0 and a0 enters as a0 / a_act.
//
// The closed loop's error model (McErrors::kClosedLoop, docs/method.md Section 9): the errors
// guided2 really makes, on the free mass. The cavity leaves the first passage at v0 and returns
// under a_act at v0 again; its velocity is measured twice by the same estimator, at the first
// passage (no force: e_1 = e + s_1(v0)) and at the second (the tau1 force on: e_2 = e' + s_2(v0)),
// e, e' ~ N(0, sigma_v^2) independent. The own acceleration is what the return time gives with
// the first measurement, 2 v0 (1 + e_1) / tau1 - a_act with tau1 = 2 v0 / (a_act + a0) exact:
//     a0_est = a0 + e_1 (a_act + a0),      v0_est = v0 (1 + e_2),
// so an error of the velocity becomes an error of a0 a_act times larger, correlated with it;
// a0 ~ N(0, sigma_a0^2) with the simulator's own spread. sigma_a does not enter.
//
// Pure: no I/O, seeded (sim::Xoshiro256ss and its normal deviates), reproducible bit for bit.
#pragma once

#include <cstdint>
#include <vector>

namespace gl::studies {

enum class McErrors : std::uint8_t {
  kPaper,       // Section 9's independent draws of the velocity and acceleration errors
  kClosedLoop,  // the errors the closed loop makes (above)
};

struct Terminal {
  double ratio = 0.0;     // v_d / v0, signed in the departure frame: -D is the request [1]
  bool returned = false;  // false: the cavity never comes back (drifts away after tau3')
  bool feasible = true;   // false: the estimates give no plan (|a0 estimate| >= a_act)
};

// One deceleration: true (v0 > 0, a0), estimates (v0_est > 0, a0_est), actuator a_act, ratio D.
Terminal decelerate(double v0_m_s, double a0_m_s2, double v0_est_m_s, double a0_est_m_s2,
                    double a_act_m_s2, double ratio) noexcept;

// Section 7's closed forms, a0 = 0 and fractional velocity error delta: |v_d / v0|.
double section7_exact(double ratio, double delta) noexcept;        // both signs of delta
double section7_first_order(double ratio, double delta) noexcept;  // delta > 0, small

struct McOptions {
  double v0_m_s = 5e-6;  // true |v0| [m/s]
  double ratio = 0.1;    // D
  int samples = 100000;
  double a_act_m_s2 = 360e-6;    // [m/s^2]
  double a0_sigma_m_s2 = 36e-6;  // own acceleration spread [m/s^2]
  double v_error_sigma = 0.030;  // fractional velocity error [1]
  double a_error_sigma = 0.042;  // fractional acceleration error [1]
  double v_systematic = 0.0;     // systematic fractional velocity error at v0 [1]
  McErrors errors = McErrors::kPaper;
  double v_systematic2 = 0.0;  // closed loop: the same at the second passage (force on) [1]
  std::uint64_t seed = 1;
  double hist_max = 1.0;  // histogram of |v_d / v0| over [0, hist_max) ...
  int hist_bins = 100;    // ... in this many bins (beyond: the overflow counts)
};

struct McResult {
  McOptions options;
  // Of |v_d / v0| over the returned samples.
  double median = 0.0, p16 = 0.0, p84 = 0.0, p2_5 = 0.0, p97_5 = 0.0;
  double fraction_below_ratio = 0.0;  // |v_d/v0| <= D: no worse than requested
  int n_returned = 0;
  int n_no_return = 0;
  int n_infeasible = 0;
  // Histogram split by the sign of the total error of the plan's velocity (e_v + s; closed
  // loop: e_2).
  std::vector<double> bin_edges;  // hist_bins + 1
  std::vector<int> counts_under;  // velocity underestimated (error < 0)
  std::vector<int> counts_over;   // overestimated (error >= 0)
  int overflow_under = 0, overflow_over = 0;
  int n_under = 0, n_over = 0;
};

McResult monte_carlo(const McOptions& options);

}  // namespace gl::studies
