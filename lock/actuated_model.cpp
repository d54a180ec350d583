// See actuated_model.hpp for the model and the plan.
#include "lock/actuated_model.hpp"

#include <cmath>
#include <numbers>

namespace gl::lock {

ActuatedModel::ActuatedModel(double pendulum_hz, double pendulum_q, double actuator_pole_hz,
                             double sample_rate_hz) noexcept {
  const double w0 = 2.0 * std::numbers::pi * pendulum_hz;
  w0sq_ = w0 * w0;
  sigma_ = w0 / (2.0 * pendulum_q);
  wd_ = w0 * std::sqrt(1.0 - 1.0 / (4.0 * pendulum_q * pendulum_q));
  wc_ = 2.0 * std::numbers::pi * actuator_pole_hz;
  // The one-sample map, column by column: the response to each unit state and to a unit input.
  const double dt = 1.0 / sample_rate_hz;
  const ActuatedState unit[3] = {{1.0, 0.0, 0.0}, {0.0, 1.0, 0.0}, {0.0, 0.0, 1.0}};
  for (int j = 0; j < 3; ++j) {
    const ActuatedState c = propagate(unit[j], 0.0, dt);
    phi_[0 + j] = c.f_m_s2;
    phi_[3 + j] = c.x_m;
    phi_[6 + j] = c.v_m_s;
  }
  const ActuatedState g = propagate({}, 1.0, dt);
  gamma_[0] = g.f_m_s2;
  gamma_[1] = g.x_m;
  gamma_[2] = g.v_m_s;
  // A flat actuator applies the command at once: f is the input, not a state.
  if (flat_actuator()) {
    phi_[0] = phi_[3] = phi_[6] = 0.0;
  }
}

ActuatedState ActuatedModel::propagate(const ActuatedState& s, double u, double t) const noexcept {
  // With a flat actuator f jumps to u (the coil term vanishes).
  const double df = flat_actuator() ? 0.0 : s.f_m_s2 - u;
  const double e = flat_actuator() ? 0.0 : std::exp(-wc_ * t);
  const double ds = wc_ - sigma_;
  const double b = df / (ds * ds + wd_ * wd_);
  const double x_ss = u / w0sq_;
  const double c = s.x_m - x_ss - b;
  const double sn = (s.v_m_s + wc_ * b + sigma_ * c) / wd_;
  const double decay = std::exp(-sigma_ * t);
  const double cw = std::cos(wd_ * t), sw = std::sin(wd_ * t);
  ActuatedState r;
  r.f_m_s2 = u + df * e;
  r.x_m = x_ss + b * e + decay * (c * cw + sn * sw);
  r.v_m_s = -wc_ * b * e + decay * ((-sigma_ * c + wd_ * sn) * cw + (-sigma_ * sn - wd_ * c) * sw);
  return r;
}

Terminal model_terminal(const ActuatedModel& m, const ModelPlanInput& in, double tau2_s,
                        double tau3_s) noexcept {
  const ActuatedState flip = m.propagate(in.start, in.u_before_m_s2, in.flip_delay_s);
  const double early = std::fmin(std::fmax(in.early_s, 0.0), tau2_s);
  const ActuatedState mid1 = early > 0.0 ? m.propagate(flip, in.u_pulse1_early_m_s2, early) : flip;
  const ActuatedState end1 = m.propagate(mid1, in.u_pulse1_m_s2, tau2_s - early);
  const ActuatedState end2 = m.propagate(end1, -in.u_pulse1_m_s2, tau3_s);
  const double t = in.flip_delay_s + tau2_s + tau3_s;
  Terminal r;
  r.y_m = in.v_free_m_s * t + 0.5 * in.a_free_m_s2 * t * t + (end2.x_m - in.start.x_m);
  r.v_m_s = in.v_free_m_s + in.a_free_m_s2 * t + end2.v_m_s;
  if (in.glide_s > 0.0) {
    // The glide: the hold command cancels the free and the pendulum's accelerations, so the
    // length moves at constant velocity, apart from the coil's tail: its force decays from the
    // end of pulse 2 to the hold command with time constant T = 1/wc, adding
    // dv (1 - e^{-t/T}) to the velocity and dv (t - T (1 - e^{-t/T})) to the length after t,
    // dv = (f - u_hold) T (the pendulum's change over the glide is the hold's business).
    const double u_hold = -in.a_free_m_s2 - m.suspension_acceleration(end2);
    const double tc = m.coil_time_constant_s();
    const double dv = (end2.f_m_s2 - u_hold) * tc;
    const double settled = tc > 0.0 ? 1.0 - std::exp(-in.glide_s / tc) : 1.0;
    r.y_m += r.v_m_s * in.glide_s + dv * (in.glide_s - tc * settled);
    r.v_m_s += dv * settled;
  }
  return r;
}

ModelPlan plan_with_model(const ActuatedModel& m, const ModelPlanInput& in) noexcept {
  ModelPlan p;
  double t2 = in.tau2_guess_s, t3 = in.tau3_guess_s;
  if (!std::isfinite(t2) || !std::isfinite(t3) || !(t2 > 0.0) || !(t3 >= 0.0)) return p;
  // Tolerances: a thousandth of a nanometre, far inside the line width (1 nm), and 1e-11 m/s,
  // a ten-thousandth of the slowest terminal speed requested in practice (D = 0.1 at 1 um/s).
  constexpr double kTolY = 1e-12, kTolV = 1e-11;
  // Forward-difference step: the residuals change by v h ~ 1e-12 m, well above their rounding.
  constexpr double kH = 1e-7;
  // The size of a residual, each component in units of its tolerance (for the step control).
  const auto size = [&](const Terminal& t) {
    return std::hypot(t.y_m / kTolY, (t.v_m_s - in.v_final_m_s) / kTolV);
  };
  Terminal r = model_terminal(m, in, t2, t3);
  for (int it = 1; it <= kMaxModelPlanIterations; ++it) {
    const double ry = r.y_m, rv = r.v_m_s - in.v_final_m_s;
    if (!std::isfinite(ry) || !std::isfinite(rv)) return p;
    if (std::fabs(ry) < kTolY && std::fabs(rv) < kTolV) {
      p.tau2_s = t2;
      p.tau3_s = t3;
      p.iterations = it - 1;
      p.feasible = t2 > 0.0 && t3 >= 0.0;
      return p;
    }
    const Terminal a = model_terminal(m, in, t2 + kH, t3);
    const Terminal b = model_terminal(m, in, t2, t3 + kH);
    const double j11 = (a.y_m - r.y_m) / kH, j21 = (a.v_m_s - r.v_m_s) / kH;
    const double j12 = (b.y_m - r.y_m) / kH, j22 = (b.v_m_s - r.v_m_s) / kH;
    const double det = j11 * j22 - j12 * j21;
    if (!(std::fabs(det) > 0.0) || !std::isfinite(det)) return p;
    const double d2 = (j22 * ry - j12 * rv) / det;
    const double d3 = (-j21 * ry + j11 * rv) / det;
    // Damped Newton: halve the step until the residual shrinks (the pendulum makes the terminal
    // state strongly nonlinear in the durations for slow terminal speeds on stiff suspensions).
    // A pulse cannot have negative length: the trial point is clamped to it.
    const double before = size(r);
    double step = 1.0;
    for (int halvings = 0; halvings <= kMaxStepHalvings; ++halvings, step *= 0.5) {
      const double n2 = std::fmax(t2 - step * d2, 1e-6);
      const double n3 = std::fmax(t3 - step * d3, 0.0);
      const Terminal trial = model_terminal(m, in, n2, n3);
      if (size(trial) < before || halvings == kMaxStepHalvings) {
        t2 = n2;
        t3 = n3;
        r = trial;
        break;
      }
    }
  }
  return p;
}

}  // namespace gl::lock
