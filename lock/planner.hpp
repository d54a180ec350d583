// The kinematics of guided lock (guided-lock.md Sections 3-5), as pure functions.
//
// Frame: after a passage, the direction of departure is positive. A pulse is a constant net
// acceleration; "own" acceleration a0 > 0 points towards the resonance during the first pulse
// of the return (the tau1 phase), as in the method's notation.
#pragma once

#include <cmath>

namespace gl::lock {

// Section 3: v = (1/H) dS/dt (T_pk/T_max)^-gamma, times an overall calibration scale.
struct VelocityCalibration {
  double pdh_gain_V_per_m = 1e10;  // H [V/m], signed
  double trans_max_V = 8.0;        // T_max [V]
  double gamma = 1.4;              // [1]
  double scale = 1.0;              // [1]

  // Signed velocity [m/s] from the PDH slope [V/s] and the passage's peak power [V].
  double estimate(double slope_V_per_s, double t_peak_V) const noexcept {
    const double ratio = t_peak_V / trans_max_V;
    return scale * slope_V_per_s / pdh_gain_V_per_m * std::pow(ratio, -gamma);
  }
};

// The per-cavity velocity curve of the model strategy: the same measured quantities, with the
// correction a cubic in x = ln(T_pk / T_max) instead of one power law,
//   v = (1/H) dS/dt exp(c0 + c1 x + c2 x^2 + c3 x^3),
// fitted on simulated (or measured) constant-speed passages over 0.2-20 um/s, once for first
// passages (no force) and once for second passages (the tau1 force on). c = {ln scale, -gamma,
// 0, 0} is the method's law exactly.
struct VelocityCurve {
  double c[4] = {0.0, -1.4, 0.0, 0.0};

  double correction(double t_peak_ratio) const noexcept {
    const double x = std::log(t_peak_ratio);
    return std::exp(c[0] + x * (c[1] + x * (c[2] + x * c[3])));
  }
  // Signed velocity [m/s] from the PDH slope [V/s], the peak power [V], H and T_max.
  double estimate(double slope_V_per_s, double t_peak_V, double pdh_gain_V_per_m,
                  double trans_max_V) const noexcept {
    return slope_V_per_s / pdh_gain_V_per_m * correction(t_peak_V / trans_max_V);
  }
};

// Section 4, generalised to a force that starts `delay_s` after the first crossing (the time
// the controller needs to see the crossing plus the output latency). The cavity leaves at
// speed v (> 0), is pulled back by a_act from t = delay, and returns after tau1:
//   0 = v tau1 - a0 tau1^2 / 2 - a_act (tau1 - delay)^2 / 2
// With delay = 0 this is the method's a0 = 2|v0|/tau1 - a_act.
inline double own_acceleration_from_return(double speed_m_s, double tau1_s, double a_act_m_s2,
                                           double delay_s = 0.0) noexcept {
  const double late = tau1_s - delay_s;
  return (2.0 * speed_m_s * tau1_s - a_act_m_s2 * late * late) / (tau1_s * tau1_s);
}

// The two deceleration pulses (Section 5).
struct PulsePlan {
  double tau2_s = 0.0;       // first pulse, net acceleration -(a_act - a0)
  double tau3_s = 0.0;       // second pulse, net acceleration +(a_act + a0)
  double v_cross_m_s = 0.0;  // speed at the switch between the pulses, |v_x| = M |v0|
  bool feasible = false;     // false when |a0| >= a_act or anything is not finite
};

// The method's closed form: the cavity leaves the resonance at speed v0 > 0 (x = 0 at t = 0),
// pulse 1 starts at once, and it is back at x = 0 at the end of tau3 with velocity -D v0.
//   M  = sqrt((a_act + a0)/(2 a_act) + (a_act - a0)/(2 a_act) D^2)
//   tau2 = v0 / (a_act - a0) (M + 1),  tau3 = v0 / (a_act + a0) (M - D)
inline PulsePlan plan_pulses(double v0_m_s, double a0_m_s2, double a_act_m_s2,
                             double ratio) noexcept {
  PulsePlan p;
  const double a1 = a_act_m_s2 - a0_m_s2;
  const double a2 = a_act_m_s2 + a0_m_s2;
  if (!(a1 > 0.0) || !(a2 > 0.0) || !(v0_m_s > 0.0)) return p;
  const double m = std::sqrt(a2 / (2.0 * a_act_m_s2) + a1 / (2.0 * a_act_m_s2) * ratio * ratio);
  p.tau2_s = v0_m_s / a1 * (m + 1.0);
  p.tau3_s = v0_m_s / a2 * (m - ratio);
  p.v_cross_m_s = m * v0_m_s;
  p.feasible = std::isfinite(p.tau2_s) && std::isfinite(p.tau3_s) && p.tau3_s >= 0.0;
  return p;
}

// The aim of the model strategy: the terminal ratio a (<= D) to plan for, so that the ratio the
// cavity really arrives with lands in (0, D] as often as possible when the speed the plan rests
// on has a fractional error delta ~ N(0, sigma^2) (the estimator's error model: sigma is its rms
// error over the calibration). By Section 7 (free mass, a0 = 0) the arrival ratio is
// a + delta (1 + a) for delta < 0 (it must stay > 0: the cavity returns) and
// sqrt(a^2 + 4M(M+1) delta + 2(M+1)^2 delta^2) for delta > 0 (it must stay <= D), so the accepted
// errors are the window (-a / (1 + a), delta_+(a)] and the probability is
//   P(a) = Phi(delta_+(a) / sigma) - Phi(-a / ((1 + a) sigma)).
// Overshoots hurt far more than undershoots, so the best aim lies below D; it is found by a
// golden-section search over [0, D] (P is unimodal there). sigma = 0 aims at D. Real-time safe
// (bounded: kAimIterations evaluations of two erfc).
inline constexpr int kAimIterations = 48;
inline double aim_ratio(double ratio, double sigma) noexcept {
  if (!(sigma > 0.0) || !(ratio > 0.0)) return ratio;
  const auto p = [ratio, sigma](double a) {
    const double m = std::sqrt(0.5 + 0.5 * a * a);
    const double b = 4.0 * m * (m + 1.0), c2 = 2.0 * (m + 1.0) * (m + 1.0);
    // delta_+: the root of c2 d^2 + b d + (a^2 - D^2) = 0 (>= 0 for a <= D).
    const double up = (-b + std::sqrt(b * b - 4.0 * c2 * (a * a - ratio * ratio))) / (2.0 * c2);
    const double lo = -a / (1.0 + a);
    const double k = 1.0 / (sigma * std::sqrt(2.0));
    return 0.5 * (std::erfc(-up * k) - std::erfc(-lo * k));
  };
  constexpr double kInvPhi = 0.6180339887498949;
  double lo = 0.0, hi = ratio;
  double x1 = hi - kInvPhi * (hi - lo), x2 = lo + kInvPhi * (hi - lo);
  double p1 = p(x1), p2 = p(x2);
  for (int i = 0; i < kAimIterations; ++i) {
    if (p1 < p2) {
      lo = x1;
      x1 = x2;
      p1 = p2;
      x2 = lo + kInvPhi * (hi - lo);
      p2 = p(x2);
    } else {
      hi = x2;
      x2 = x1;
      p2 = p1;
      x1 = hi - kInvPhi * (hi - lo);
      p1 = p(x1);
    }
  }
  return 0.5 * (lo + hi);
}

// The same pulses from a general start: when pulse 1 begins the cavity is at y_s (>= 0 in the
// departure frame) moving at v_s (> 0), and it must arrive at y = 0 with velocity -v_final.
// Equating the position of the switch seen from both pulses gives
//   u^2 = (2 a1 a2 y_s + a2 v_s^2 + a1 v_final^2) / (a1 + a2),
//   tau2 = (v_s + u) / a1,  tau3 = (u - v_final) / a2,
// with a1 = a_act - a0 and a2 = a_act + a0. With y_s = 0, v_s = v0, v_final = D v0 it is
// plan_pulses(). The controller uses it to absorb the time between the crossing and the
// moment the flipped force reaches the mirror.
inline PulsePlan plan_pulses_from(double y_s_m, double v_s_m_s, double v_final_m_s, double a0_m_s2,
                                  double a_act_m_s2) noexcept {
  PulsePlan p;
  const double a1 = a_act_m_s2 - a0_m_s2;
  const double a2 = a_act_m_s2 + a0_m_s2;
  if (!(a1 > 0.0) || !(a2 > 0.0) || !(v_s_m_s > 0.0) || !(v_final_m_s >= 0.0)) return p;
  const double u2 =
      (2.0 * a1 * a2 * y_s_m + a2 * v_s_m_s * v_s_m_s + a1 * v_final_m_s * v_final_m_s) / (a1 + a2);
  if (!(u2 >= 0.0)) return p;
  const double u = std::sqrt(u2);
  p.tau2_s = (v_s_m_s + u) / a1;
  p.tau3_s = (u - v_final_m_s) / a2;
  p.v_cross_m_s = u;
  p.feasible = std::isfinite(p.tau2_s) && std::isfinite(p.tau3_s) && p.tau3_s >= 0.0;
  return p;
}

}  // namespace gl::lock
