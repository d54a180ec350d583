// See optics_constants.hpp.
#include "sim/optics_constants.hpp"

#include <cmath>
#include <numbers>

namespace gl::sim {

OpticsConstants optics_constants(const CavityOptions& o) {
  OpticsConstants c;
  const double r2 = std::sqrt(1.0 - o.end_mirror_transmission);
  c.mirrors = mirrors_for_finesse(o.finesse, r2);
  c.round_trip_gain = c.mirrors.r1 * c.mirrors.r2;
  c.t1 = c.mirrors.r1 < 1.0 ? std::sqrt(1.0 - c.mirrors.r1 * c.mirrors.r1) : 0.0;
  c.round_trip_s = 2.0 * o.length_m / kSpeedOfLight;
  const double turns = o.modulation_frequency_hz * c.round_trip_s;
  c.theta_mod_rad = 2.0 * std::numbers::pi * (turns - std::floor(turns));
  const double j0 = std::cyl_bessel_j(0.0, o.modulation_depth_rad);
  const double j1 = std::cyl_bessel_j(1.0, o.modulation_depth_rad);
  c.carrier_power_W = j0 * j0 * o.laser_power_W;
  c.sideband_power_W = j1 * j1 * o.laser_power_W;
  if (!(c.mirrors.r1 < 1.0)) return c;

  const double t2sq = o.end_mirror_transmission;
  const double sb_rel =
      airy_normalised(c.theta_mod_rad, c.mirrors) + airy_normalised(-c.theta_mod_rad, c.mirrors);
  c.trans_max_per_W_gain =
      transmission_on_resonance(c.mirrors, t2sq) * (j0 * j0 + j1 * j1 * sb_rel);
  c.trans_max_V = o.trans_gain_V_per_W * transmission_on_resonance(c.mirrors, t2sq) *
                  (c.carrier_power_W + c.sideband_power_W * sb_rel);
  const double beat = std::sqrt(c.carrier_power_W * c.sideband_power_W);
  const double beat_per_W = std::fabs(j0 * j1);
  // The slope is linear in e^{-i psi}: S(psi) = S(0) cos psi + S(pi/2) sin psi. The option is
  // relative to the phase of maximum slope, which differs from 0 by ~0.1 rad at the defaults
  // because the sidebands are not fully reflected.
  const double s_c = pdh_error_slope(c.theta_mod_rad, c.mirrors, 0.0);
  const double s_s = pdh_error_slope(c.theta_mod_rad, c.mirrors, 0.5 * std::numbers::pi);
  c.demod_phase_rad = std::atan2(s_s, s_c) + o.demod_phase_rad;
  const double slope = pdh_error_slope(c.theta_mod_rad, c.mirrors, c.demod_phase_rad);
  c.pdh_slope_V_per_rad = o.pdh_gain_V_per_W * beat * slope;
  c.pdh_slope_per_W_gain = beat_per_W * slope;
  // A grid of 20000 points per FSR resolves the line (half width 1 - r1 r2 ~ 6e-3 rad by
  // default) with > 20 points; the peak is then found to better than 1 %.
  constexpr int kGrid = 20000;
  double peak = 0.0;
  for (int i = 0; i <= kGrid; ++i) {
    const double phi = std::numbers::pi * (2.0 * i / kGrid - 1.0);
    peak = std::fmax(
        peak, std::fabs(pdh_error_normalised(phi, c.theta_mod_rad, c.mirrors, c.demod_phase_rad)));
  }
  c.pdh_static_peak_V = o.pdh_gain_V_per_W * beat * peak;
  c.pdh_peak_per_W_gain = beat_per_W * peak;
  return c;
}

}  // namespace gl::sim
