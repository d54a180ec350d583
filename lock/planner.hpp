// The kinematics of guided lock (docs/method.md Sections 3-5), as pure functions.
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
  double trans_max_V = 6.0;        // T_max [V]
  double gamma = 1.4;              // [1]
  double scale = 1.0;              // [1]

  // Signed velocity [m/s] from the PDH slope [V/s] and the passage's peak power [V].
  double estimate(double slope_V_per_s, double t_peak_V) const noexcept {
    const double ratio = t_peak_V / trans_max_V;
    return scale * slope_V_per_s / pdh_gain_V_per_m * std::pow(ratio, -gamma);
  }
};

// The per-cavity velocity curve of the model strategy: the same measured quantities, with the
// correction a polynomial of degree 7 in t = ln(-ln(T_pk / T_max)) instead of one power law,
//   v = (1/H) dS/dt exp(c0 + c1 t + ... + c7 t^7),
// fitted on simulated (or measured) passages over 0.2-30 um/s, once for first passages and once
// for second ones, each under the force the controller applies there; t is clamped to the
// fitted range [t_lo, t_hi] (a polynomial is not continued beyond its data). The variable t
// stretches the slow end, where T_pk/T_max approaches 1 and the correction changes fastest: on
// the default cavity a cubic in ln(T_pk/T_max) left errors of up to 2.3 % at the speeds most
// passages have, degree 7 in it 0.4 % (and 1.7 % under the tau1 force), degree 7 in t 0.07 %
// and 0.16 % (docs/method.md, Section 11). An empty range (t_hi <= t_lo, the defaults) means
// no curve: the estimator then uses the method's gamma law.
struct VelocityCurve {
  static constexpr int kTerms = 8;  // a polynomial of degree 7
  double c[kTerms] = {};
  double t_lo = 0.0, t_hi = 0.0;

  bool calibrated() const noexcept { return t_hi > t_lo; }
  static double variable(double t_peak_ratio) noexcept {
    // T_pk/T_max >= 1 (the slowest passages, with noise) is the slow end of the range.
    const double r = std::fmin(t_peak_ratio, 1.0 - 1e-12);
    return std::log(-std::log(r));
  }
  double correction(double t_peak_ratio) const noexcept {
    const double t = std::fmin(std::fmax(variable(t_peak_ratio), t_lo), t_hi);
    double y = c[kTerms - 1];
    for (int k = kTerms - 2; k >= 0; --k) y = c[k] + t * y;  // Horner
    return std::exp(y);
  }
  // Signed velocity [m/s] from the PDH slope [V/s], the peak power [V], H and T_max.
  double estimate(double slope_V_per_s, double t_peak_V, double pdh_gain_V_per_m,
                  double trans_max_V) const noexcept {
    return slope_V_per_s / pdh_gain_V_per_m * correction(t_peak_V / trans_max_V);
  }
};

// The power-independent measures of a passage (docs/method.md, Section 13). Its `rise`, the time
// from the transmission's rise through half its own peak to the PDH zero crossing, is set by the
// cavity's line width and storage time and by the speed, not by the light level or a detector's
// gain; so it gives the passage's speed, and its peak's share of T_max, by two curves fitted on
// simulated (or measured) constant-speed passages:
//   ln(T_pk / T_max) = p0 + p1 u + ... + p5 u^5,   ln(v / 1 m/s) = q0 + q1 u + ... + q5 u^5,
//   u = ln(rise / 1 ms), clamped to the fitted range [u_lo, u_hi].
// A passage's T_pk over the first is then T_max, and its PDH slope over the second, by the
// velocity curve's correction, is H. The rise lies before the crossing, so the force the
// controller applies from the crossing on does not change it. An empty range (u_hi <= u_lo,
// the defaults) means no curves: nothing is measured from passages.
struct RiseCurve {
  static constexpr int kTerms = 6;  // polynomials of degree 5
  double ratio[kTerms] = {};
  double speed[kTerms] = {};
  double u_lo = 0.0, u_hi = 0.0;

  bool calibrated() const noexcept { return u_hi > u_lo; }
  static double variable(double rise_s) noexcept { return std::log(rise_s / 1e-3); }
  bool in_range(double rise_s) const noexcept {
    const double u = variable(rise_s);
    return u >= u_lo && u <= u_hi;
  }
  static double horner(const double* c, double u) noexcept {
    double y = c[kTerms - 1];
    for (int k = kTerms - 2; k >= 0; --k) y = c[k] + u * y;
    return y;
  }
  double clamped(double rise_s) const noexcept {
    return std::fmin(std::fmax(variable(rise_s), u_lo), u_hi);
  }
  double peak_ratio(double rise_s) const noexcept {
    return std::exp(horner(ratio, clamped(rise_s)));
  }
  double speed_m_s(double rise_s) const noexcept {
    return std::exp(horner(speed, clamped(rise_s)));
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

// The terminal margin of the model strategy (docs/method.md, Section 11). The method's plan
// reaches the resonance exactly when tau3 ends, so a speed overestimated by delta (measured =
// true (1 + delta)) passes it while still braking: the arrival ratio grows like
// sqrt(D^2 + 4M(M+1) delta) (Section 7), by about 24 delta at D = 0.1, while an underestimate
// only coasts in a little slower. The model plan therefore ends tau3 a distance c short of the
// resonance, approaching at w, and glides the rest of the way at constant velocity (the
// controller's hold command cancels the free acceleration it estimated and the pendulum's pull
// on the displaced mirror, which would otherwise accelerate the approach by tens of um/s^2).
// To first order in delta (free mass, a0 = 0): the end of tau3 moves by delta K v0^2 / a_act
// towards the resonance, K = 2M + 1 - w/|v0| with M = sqrt((1 + (w/|v0|)^2) / 2), and its
// approach speed by +delta |v0|; so the cavity arrives with the ratio w/|v0| + delta for every
// delta in [-w/|v0|, m], where m = c a_act / (K v0^2) is the overestimate that just reaches the
// resonance as tau3 ends.
//
// The window's top is put at D (w/|v0| + m = D), and its position where it catches most of the
// estimator's error distribution: for an unbiased error (the curves are fitted, so their error
// model has no known bias) and any symmetric unimodal distribution that is the centre,
// m = w/|v0| = D / 2, whatever the spread. The exact estimate then arrives at D / 2, after a glide
// of c / w = K |v0| / a_act. The sequence after the second passage (tau2 + tau3 + glide, about
// K D / (D - m) |v0| / a_act) must fit budget_s (what max_sequence_s leaves after tau1); when it
// does not, m is reduced until it does (bisection, bounded: kMarginIterations), down to m = 0:
// the method's plan, aimed at D. Real-time safe.
struct TerminalMargin {
  double aim = 0.0;           // w / |v0|: the arrival ratio planned for
  double glide_s = 0.0;       // the glide, from the end of tau3 to the terminal crossing
  double glide_m = 0.0;       // c: the distance from the resonance where tau3 ends
  double approach_m_s = 0.0;  // w: the approach speed of the glide
  double margin = 0.0;        // m: the overestimate of the speed still absorbed
};
inline constexpr int kMarginIterations = 40;
inline TerminalMargin terminal_margin(double speed_m_s, double ratio, double a_act_m_s2,
                                      double budget_s) noexcept {
  const auto design = [=](double m) {
    TerminalMargin t;
    t.aim = ratio - m;
    t.margin = m;
    const double k = 2.0 * std::sqrt(0.5 + 0.5 * t.aim * t.aim) + 1.0 - t.aim;
    t.glide_m = m * k * speed_m_s * speed_m_s / a_act_m_s2;
    t.approach_m_s = t.aim * speed_m_s;
    t.glide_s = m > 0.0 ? t.glide_m / t.approach_m_s : 0.0;
    return t;
  };
  // tau2 + tau3 + glide of the free-mass plan (a0 = 0) to that gate.
  const auto length = [=](const TerminalMargin& t) {
    const PulsePlan p = plan_pulses_from(-t.glide_m, speed_m_s, t.approach_m_s, 0.0, a_act_m_s2);
    return p.tau2_s + p.tau3_s + t.glide_s;
  };
  if (!(speed_m_s > 0.0) || !(ratio > 0.0) || !(a_act_m_s2 > 0.0)) return design(0.0);
  const TerminalMargin best = design(0.5 * ratio);
  if (!(length(best) > budget_s)) return best;
  if (length(design(0.0)) > budget_s) return design(0.0);  // the caller's max_sequence_s decides
  double lo = 0.0, hi = 0.5 * ratio;
  for (int i = 0; i < kMarginIterations; ++i) {
    const double mid = 0.5 * (lo + hi);
    (length(design(mid)) > budget_s ? hi : lo) = mid;
  }
  return design(lo);
}

}  // namespace gl::lock
