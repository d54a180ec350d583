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

}  // namespace gl::lock
