// The linear servo's per-sample loop: real-time code (noexcept, no allocation, preallocated
// state). The design it runs is made at setup time by design_servo() (servo_design.cpp).
#include "lock/servo.hpp"

#include <algorithm>
#include <cmath>

namespace gl::lock {

void Servo::load(const ServoDesign& d) noexcept {
  d_ = d;
  for (int i = 0; i < ServoDesign::kMaxSections; ++i) filters_[i].set_coeffs(d_.sections[i]);
  fault_ = false;
  disengage();
}

bool Servo::runs_as(const ServoDesign& d) const noexcept {
  if (d.n_sections != d_.n_sections || d.boost_section != d_.boost_section || d.gain != d_.gain ||
      d.options.output_limit_V != d_.options.output_limit_V ||
      d.options.anti_windup != d_.options.anti_windup ||
      d.engage_ramp_samples != d_.engage_ramp_samples ||
      d.boost_delay_samples != d_.boost_delay_samples) {
    return false;
  }
  for (int i = 0; i < d.n_sections; ++i) {
    const BiquadCoeffs& a = d.sections[i];
    const BiquadCoeffs& b = d_.sections[i];
    if (a.b0 != b.b0 || a.b1 != b.b1 || a.b2 != b.b2 || a.a1 != b.a1 || a.a2 != b.a2) return false;
  }
  return true;
}

void Servo::clear_state() noexcept {
  for (auto& f : filters_) f.reset();
  saturated_ = false;
  boost_on_ = false;
  ramp_ = 0.0;
  samples_engaged_ = 0;
}

void Servo::engage() noexcept {
  if (engaged_) return;
  clear_state();
  engaged_ = true;
}

void Servo::disengage() noexcept {
  engaged_ = false;
  clear_state();
}

double Servo::boost_integral() const noexcept {
  return d_.boost_section >= 0 ? filters_[d_.boost_section].s1() : 0.0;
}

double Servo::update(double pdh_V) noexcept {
  if (!engaged_) return 0.0;
  if (!std::isfinite(pdh_V)) {
    fault_ = true;
    disengage();
    return 0.0;
  }
  ++samples_engaged_;
  if (!boost_on_ && d_.boost_section >= 0 && samples_engaged_ > d_.boost_delay_samples) {
    boost_on_ = true;
  }
  ramp_ = d_.engage_ramp_samples > 0
              ? std::min(1.0, static_cast<double>(samples_engaged_) / d_.engage_ramp_samples)
              : 1.0;

  double y = d_.gain * pdh_V;
  double boost_in = 0.0;
  double boost_out = 0.0;
  for (int i = 0; i < d_.n_sections; ++i) {
    if (i == d_.boost_section) {
      if (!boost_on_) continue;
      boost_in = y;
      boost_out = filters_[i].peek(y);
      y = boost_out;
    } else {
      y = filters_[i].process(y);
    }
  }
  const double raw = ramp_ * y;
  const double limit = d_.options.output_limit_V;
  const double u = std::clamp(raw, -limit, limit);
  saturated_ = u != raw;
  if (boost_on_) {
    // Conditional integration: every section after the boost has positive gain at low
    // frequency, so an input of the output's sign drives the output further into the clamp.
    // Holding the integral then is what keeps it from winding up; integrating back out of the
    // clamp is always allowed.
    const bool hold = d_.options.anti_windup && saturated_ && boost_in * raw > 0.0;
    if (!hold) filters_[d_.boost_section].commit(boost_in, boost_out);
  }
  return u;
}

}  // namespace gl::lock
