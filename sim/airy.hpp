// Steady-state (adiabatic) response of a two-mirror Fabry-Perot cavity: the closed forms that
// the time-domain optics must reproduce for slow motion, and the optical response of the
// kinematic test cavity. Pure functions, real-time safe.
//
// Conventions: x is the single-trip length deviation from a resonance [m]; the round-trip phase
// is phi = 4 pi x / lambda, so resonances repeat every lambda/2 in x. r1, r2 are the amplitude
// reflectivities of the input and end mirrors (lossless input coupler: t1^2 = 1 - r1^2).
#pragma once

#include <cmath>
#include <complex>
#include <numbers>

namespace gl::sim {

struct Mirrors {
  double r1;  // input mirror amplitude reflectivity, 0 < r1 < 1
  double r2;  // end mirror amplitude reflectivity, 0 < r2 <= 1
};

// Mirrors with the given finesse, the end mirror of reflectivity r2 (default a perfect end
// mirror). Finesse F = pi sqrt(r) / (1 - r) with r = r1 r2, solved for r.
inline Mirrors mirrors_for_finesse(double finesse, double r2 = 1.0) {
  const double k = std::numbers::pi / finesse;
  // sqrt(r) = s solves s^2 + k s - 1 = 0.
  const double s = (-k + std::sqrt(k * k + 4.0)) / 2.0;
  return Mirrors{s * s / r2, r2};
}

inline double finesse_of(const Mirrors& m) {
  const double r = m.r1 * m.r2;
  return std::numbers::pi * std::sqrt(r) / (1.0 - r);
}

inline double round_trip_phase(double x_m, double wavelength_m) {
  return 4.0 * std::numbers::pi * x_m / wavelength_m;
}

// Transmitted power normalised to its value on resonance: the Airy function.
inline double airy_normalised(double phi, const Mirrors& m) {
  const double r = m.r1 * m.r2;
  return (1.0 - r) * (1.0 - r) / (1.0 + r * r - 2.0 * r * std::cos(phi));
}

// Amplitude reflection coefficient of the cavity for the carrier at round-trip phase phi.
inline std::complex<double> reflection(double phi, const Mirrors& m) {
  const std::complex<double> e = std::polar(1.0, phi);
  const double t1sq = 1.0 - m.r1 * m.r1;
  return (-m.r1 + (m.r1 * m.r1 + t1sq) * m.r2 * e) / (1.0 - m.r1 * m.r2 * e);
}

// Imaginary part of the carrier reflection, which is the PDH error signal up to a constant
// factor when the sidebands are far from resonance (fully reflected, F = -1):
// eps = 4 sqrt(Pc Ps) Im F (Black, Am. J. Phys. 69, 79 (2001), eq. 4.4 in that limit).
inline double pdh_shape(double phi, const Mirrors& m) {
  const double r = m.r1 * m.r2;
  const double t1sq = 1.0 - m.r1 * m.r1;
  return m.r2 * t1sq * std::sin(phi) / (1.0 + r * r - 2.0 * r * std::cos(phi));
}

// d pdh_shape / d phi at phi = 0.
inline double pdh_shape_slope(const Mirrors& m) {
  const double r = m.r1 * m.r2;
  const double t1sq = 1.0 - m.r1 * m.r1;
  return m.r2 * t1sq / ((1.0 - r) * (1.0 - r));
}

// Demodulated PDH error signal with both sidebands treated exactly (static), normalised so that
// the signal is eps = sqrt(Pc Ps) * pdh_error_normalised(...) [W] for carrier power Pc and power
// Ps in each first-order sideband (Black, Am. J. Phys. 69, 79 (2001), eq. 4.3):
//   eps = 2 sqrt(Pc Ps) Im{ [F(phi) F*(phi + theta) - F*(phi) F(phi - theta)] e^{-i psi} },
// with theta = 2 pi f_mod 2L/c the sidebands' extra round-trip phase and psi the demodulation
// phase (psi = 0: the dispersive quadrature when the sidebands are fully reflected).
inline double pdh_error_normalised(double phi, double theta, const Mirrors& m,
                                   double demod_phase = 0.0) {
  const std::complex<double> f = reflection(phi, m);
  const std::complex<double> x =
      f * std::conj(reflection(phi + theta, m)) - std::conj(f) * reflection(phi - theta, m);
  return 2.0 * (x * std::polar(1.0, -demod_phase)).imag();
}

// d reflection / d phi, closed form: F = (-r1 + r2 u) / (1 - r u) with u = e^{i phi}, so
// dF/dphi = i u (r2 - r r1) / (1 - r u)^2 (lossless input coupler).
inline std::complex<double> reflection_slope(double phi, const Mirrors& m) {
  const std::complex<double> u = std::polar(1.0, phi);
  const double r = m.r1 * m.r2;
  const std::complex<double> d = 1.0 - r * u;
  return std::complex<double>(0.0, 1.0) * u * (m.r2 - r * m.r1) / (d * d);
}

// d pdh_error_normalised / d phi at phi = 0 (the optical gain per radian of round-trip phase).
inline double pdh_error_slope(double theta, const Mirrors& m, double demod_phase = 0.0) {
  const std::complex<double> f = reflection(0.0, m);
  const std::complex<double> df = reflection_slope(0.0, m);
  const std::complex<double> fp = reflection(theta, m);
  const std::complex<double> dfp = reflection_slope(theta, m);
  const std::complex<double> fm = reflection(-theta, m);
  const std::complex<double> dfm = reflection_slope(-theta, m);
  const std::complex<double> dx =
      df * std::conj(fp) + f * std::conj(dfp) - std::conj(df) * fm - std::conj(f) * dfm;
  return 2.0 * (dx * std::polar(1.0, -demod_phase)).imag();
}

// Transmitted power through an end mirror of power transmission t2sq, relative to the input
// power, on resonance: t1^2 t2^2 / (1 - r1 r2)^2; multiply by airy_normalised() off resonance.
inline double transmission_on_resonance(const Mirrors& m, double t2sq) {
  const double r = m.r1 * m.r2;
  return (1.0 - m.r1 * m.r1) * t2sq / ((1.0 - r) * (1.0 - r));
}

}  // namespace gl::sim
