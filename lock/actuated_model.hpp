// The controller's model of what its own force does to the cavity length, and the pulse plan of
// the model-based strategy (Strategy::kModel) built on it.
//
// ## The actuated chain
//
// The commanded acceleration u (what the DAC asks of the actuator, in m/s^2 of length) reaches
// the mirror through the coil driver, one real pole at wc = 2 pi actuator_pole_hz (0: flat, the
// force follows at once), and moves it on its suspension, a damped oscillator at w0 = 2 pi
// pendulum_hz with quality factor Q:
//     f' = wc (u - f),    x'' + 2 sigma x' + w0^2 x = f,    sigma = w0 / (2 Q)
// (f: the acceleration the coil applies; x: the actuated part of the length). The free-mass plan
// of the method (planner.hpp) is the limit w0 -> 0, wc -> infinity. What the free mass misses:
//   - the pendulum's pull-back w0^2 x on the displaced mirror (about 4 v0^2 / a_act by the end
//     of a sequence, 0.9 um at 9 um/s): like an overestimate of the speed by ~3 (w0 v0/a_act)^2,
//     which D = 0.1 amplifies about 24 times (Section 7);
//   - the coil's lag 1/wc (80 us at 2 kHz) on every force edge, which a slow passage feels.
//
// For constant u over t the solution is closed form (Q > 1/2, underdamped):
//     f(t) = u + (f0 - u) e^{-wc t}
//     x(t) = u / w0^2 + B e^{-wc t} + e^{-sigma t} (C cos wd t + S sin wd t)
//     B = (f0 - u) / ((wc - sigma)^2 + wd^2),  C = x0 - u / w0^2 - B,
//     S = (v0 + wc B + sigma C) / wd,          wd = w0 sqrt(1 - 1/(4 Q^2))
// exact for any t. Negative t gives the state shortly before a known one; the coil's mode grows
// as e^{wc |t|} backwards, so that is for sub-millisecond steps (a crossing's lag), not more.
//
// ## The model-based plan
//
// At the second passage the length relative to the laser is the free motion (constant
// acceleration over the sequence, as the method extrapolates it) plus the actuated part:
//     y(t) = v_f t + a_f t^2 / 2 + x(t) - x(0),    t from the second crossing,
// with the force: u_before until the flip reaches the mirror, u1 for tau2, -u1 for tau3, then 0.
// tau2 and tau3 are the roots of y(T) = 0, y'(T) = v_final at T = flip + tau2 + tau3 + coast
// (the glide of planner.hpp's terminal_margin: the controller's hold segment cancels the free
// acceleration and the pendulum's, so the length moves at constant velocity): two
// equations in two unknowns, solved by Newton's method from the free-mass closed form
// (plan_pulses_from), with a forward-difference Jacobian and the step halved until the residual
// shrinks (damped Newton). Each evaluation is three closed-form propagations (two exponentials,
// a sine and a cosine each); at most kMaxModelPlanIterations steps of at most
// 3 + kMaxStepHalvings evaluations, so the plan's cost is bounded (a few us; usually 3-5 steps).
// The plan is refused (feasible = false) when Newton does not converge to the tolerances or a
// duration comes out negative.
//
// Pure and real-time safe: no allocation, no exceptions after construction.
#pragma once

namespace gl::lock {

// The actuated part of the length and the coil's acceleration (lab frame, signed).
struct ActuatedState {
  double f_m_s2 = 0.0;  // acceleration the coil driver applies [m/s^2]
  double x_m = 0.0;     // actuated displacement [m]
  double v_m_s = 0.0;   // its velocity [m/s]
};

class ActuatedModel {
 public:
  ActuatedModel() = default;
  // pendulum_hz > 0, pendulum_q > 0.5, actuator_pole_hz >= 0 (0 = flat), sample_rate_hz > 0;
  // the caller validates (ControllerOptions).
  ActuatedModel(double pendulum_hz, double pendulum_q, double actuator_pole_hz,
                double sample_rate_hz) noexcept;

  // The state t seconds after s under a constant commanded acceleration u [m/s^2].
  ActuatedState propagate(const ActuatedState& s, double u, double t) const noexcept;

  // One sample of the same, as the affine map phi s + gamma u (per-sample tracking).
  ActuatedState step(const ActuatedState& s, double u) const noexcept {
    return {phi_[0] * s.f_m_s2 + phi_[1] * s.x_m + phi_[2] * s.v_m_s + gamma_[0] * u,
            phi_[3] * s.f_m_s2 + phi_[4] * s.x_m + phi_[5] * s.v_m_s + gamma_[1] * u,
            phi_[6] * s.f_m_s2 + phi_[7] * s.x_m + phi_[8] * s.v_m_s + gamma_[2] * u};
  }

  bool flat_actuator() const noexcept { return !(wc_ > 0.0); }
  double coil_time_constant_s() const noexcept { return flat_actuator() ? 0.0 : 1.0 / wc_; }

  // The suspension's acceleration of the actuated part in state s, coil force aside: what a
  // command must add to hold the actuated part on a free-mass trajectory (the glide).
  double suspension_acceleration(const ActuatedState& s) const noexcept {
    return -2.0 * sigma_ * s.v_m_s - w0sq_ * s.x_m;
  }

 private:
  double w0sq_ = 1.0, sigma_ = 0.0, wd_ = 1.0, wc_ = 0.0;
  double phi_[9]{1, 0, 0, 0, 1, 0, 0, 0, 1};  // row-major: (f, x, v) from (f, x, v)
  double gamma_[3]{};
};

struct ModelPlanInput {
  ActuatedState start;         // actuated state at the second crossing
  double v_free_m_s = 0.0;     // free-motion velocity there (lab frame)
  double a_free_m_s2 = 0.0;    // free-motion acceleration over the sequence (lab frame)
  double u_before_m_s2 = 0.0;  // commanded acceleration until the flip reaches the mirror
  double flip_delay_s = 0.0;   // from the crossing to the flip, actuator time
  double u_pulse1_m_s2 = 0.0;  // pulse 1 (tau2); pulse 2 (tau3) is its opposite
  // Pulse 1 begins with another magnitude for its first early_s (it starts at the crossing,
  // before the plan has chosen its magnitude).
  double early_s = 0.0;
  double u_pulse1_early_m_s2 = 0.0;
  double v_final_m_s = 0.0;   // requested velocity at the terminal crossing (lab frame)
  double glide_s = 0.0;       // glide from the end of tau3 to that crossing (constant velocity)
  double tau2_guess_s = 0.0;  // starting point (the free-mass plan)
  double tau3_guess_s = 0.0;
};

struct ModelPlan {
  double tau2_s = 0.0;
  double tau3_s = 0.0;
  int iterations = 0;
  bool feasible = false;
};

// Length and velocity of y (above) at the end of the glide after tau3 for the given durations.
struct Terminal {
  double y_m = 0.0;
  double v_m_s = 0.0;
};
Terminal model_terminal(const ActuatedModel& m, const ModelPlanInput& in, double tau2_s,
                        double tau3_s) noexcept;

inline constexpr int kMaxModelPlanIterations = 16;
inline constexpr int kMaxStepHalvings = 8;  // per iteration (damped Newton)
ModelPlan plan_with_model(const ActuatedModel& m, const ModelPlanInput& in) noexcept;

}  // namespace gl::lock
