// Second-order IIR sections for the servo filters: coefficients, a transposed direct-form II
// section, its frequency response, and Tustin (bilinear) discretisation of analog first- and
// second-order sections with frequency prewarping.
//
// Conventions: H(z) = (b0 + b1 z^-1 + b2 z^-2) / (1 + a1 z^-1 + a2 z^-2), i.e. a0 = 1 and the
// denominator signs are those of the difference equation y = b.x - a.y. A first-order section
// has b2 = a2 = 0. Analog sections are given by their polynomial coefficients, highest power of
// s first. Frequencies are in Hz (cycles per second), NOT radians.
//
// Biquad::process() is real-time safe: noexcept, no allocation. The design helpers are too (pure
// arithmetic), but they belong off the real-time path.
#pragma once

#include <cmath>
#include <complex>
#include <numbers>

namespace gl::lock {

struct BiquadCoeffs {
  // The identity section by default, so an unused slot passes its input through.
  double b0 = 1.0;
  double b1 = 0.0;
  double b2 = 0.0;
  double a1 = 0.0;
  double a2 = 0.0;
};

// H(e^{j 2 pi f / fs}): the section's frequency response at f_hz.
inline std::complex<double> frequency_response(const BiquadCoeffs& c, double f_hz,
                                               double sample_rate_hz) {
  const std::complex<double> zi = std::polar(1.0, -2.0 * std::numbers::pi * f_hz / sample_rate_hz);
  return (c.b0 + zi * (c.b1 + zi * c.b2)) / (1.0 + zi * (c.a1 + zi * c.a2));
}

// Transposed direct form II: two state variables, the best-conditioned of the direct forms for
// floating point (no large internal signals for poles near z = 1, as the integrator boost has).
class Biquad {
 public:
  Biquad() = default;
  explicit Biquad(const BiquadCoeffs& c) : c_(c) {}

  void set_coeffs(const BiquadCoeffs& c) noexcept { c_ = c; }
  const BiquadCoeffs& coeffs() const noexcept { return c_; }
  void reset() noexcept { s1_ = s2_ = 0.0; }

  // One sample through the section.
  double process(double x) noexcept {
    const double y = peek(x);
    commit(x, y);
    return y;
  }

  // The output for input x without advancing the state. With commit() this lets a caller decide
  // after seeing the loop output whether the section integrates this sample (anti-windup by
  // conditional integration: skipping commit() holds the state).
  double peek(double x) const noexcept { return c_.b0 * x + s1_; }
  void commit(double x, double y) noexcept {
    s1_ = c_.b1 * x - c_.a1 * y + s2_;
    s2_ = c_.b2 * x - c_.a2 * y;
  }

  // For a first-order section with its pole at z = 1 (an integrator), s1 is the running
  // integral: (b0 + b1) times the sum of past inputs.
  double s1() const noexcept { return s1_; }
  double s2() const noexcept { return s2_; }

 private:
  BiquadCoeffs c_{};
  double s1_ = 0.0;
  double s2_ = 0.0;
};

// The bilinear substitution s = c (1 - z^-1) / (1 + z^-1) with c = w0 / tan(w0 T / 2): the
// discrete response at prewarp_hz equals the analog response there exactly (magnitude and
// phase), so a section's critical frequency keeps its place. prewarp_hz must be in
// (0, sample_rate_hz / 2).
inline double tustin_constant(double prewarp_hz, double sample_rate_hz) {
  const double w0 = 2.0 * std::numbers::pi * prewarp_hz;
  return w0 / std::tan(w0 / (2.0 * sample_rate_hz));
}

// (n1 s + n0) / (d1 s + d0) -> first-order section.
inline BiquadCoeffs tustin_first_order(double n1, double n0, double d1, double d0,
                                       double prewarp_hz, double sample_rate_hz) {
  const double c = tustin_constant(prewarp_hz, sample_rate_hz);
  const double a0 = d1 * c + d0;
  return BiquadCoeffs{(n1 * c + n0) / a0, (n0 - n1 * c) / a0, 0.0, (d0 - d1 * c) / a0, 0.0};
}

// (n2 s^2 + n1 s + n0) / (d2 s^2 + d1 s + d0) -> second-order section.
inline BiquadCoeffs tustin_second_order(double n2, double n1, double n0, double d2, double d1,
                                        double d0, double prewarp_hz, double sample_rate_hz) {
  const double c = tustin_constant(prewarp_hz, sample_rate_hz);
  const double c2 = c * c;
  const double a0 = d2 * c2 + d1 * c + d0;
  return BiquadCoeffs{(n2 * c2 + n1 * c + n0) / a0, 2.0 * (n0 - n2 * c2) / a0,
                      (n2 * c2 - n1 * c + n0) / a0, 2.0 * (d0 - d2 * c2) / a0,
                      (d2 * c2 - d1 * c + d0) / a0};
}

// The servo's building blocks. All have unit gain where the loop needs its gain defined
// (lead and low-pass at DC, boost at high frequency), so the overall loop gain is one number.

// Integrator boost (s + wb) / s: an integrator below corner_hz, unity above. Prewarped at the
// corner. Its pole sits exactly at z = 1.
inline BiquadCoeffs boost_section(double corner_hz, double sample_rate_hz) {
  const double wb = 2.0 * std::numbers::pi * corner_hz;
  return tustin_first_order(1.0, wb, 1.0, 0.0, corner_hz, sample_rate_hz);
}

// Phase lead (s / wz + 1) / (s / wp + 1) with its maximum phase lead_deg at center_hz
// (wz = wc / sqrt(alpha), wp = wc sqrt(alpha), alpha = (1 + sin phi) / (1 - sin phi)). Prewarped
// at center_hz, so the discrete section has exactly lead_deg of phase there. lead_deg in (0, 90).
inline BiquadCoeffs lead_section(double center_hz, double lead_deg, double sample_rate_hz) {
  const double s = std::sin(lead_deg * std::numbers::pi / 180.0);
  const double sqrt_alpha = std::sqrt((1.0 + s) / (1.0 - s));
  const double wc = 2.0 * std::numbers::pi * center_hz;
  const double wz = wc / sqrt_alpha;
  const double wp = wc * sqrt_alpha;
  return tustin_first_order(1.0 / wz, 1.0, 1.0 / wp, 1.0, center_hz, sample_rate_hz);
}

// Second-order low-pass w0^2 / (s^2 + (w0 / q) s + w0^2), unity at DC; prewarped at f0_hz.
inline BiquadCoeffs lowpass_section(double f0_hz, double q, double sample_rate_hz) {
  const double w0 = 2.0 * std::numbers::pi * f0_hz;
  return tustin_second_order(0.0, 0.0, w0 * w0, 1.0, w0 / q, w0 * w0, f0_hz, sample_rate_hz);
}

}  // namespace gl::lock
