// Derived optical constants of a CavityOptions: the mirrors, the round trip, the powers in the
// carrier and sidebands and the analytic detector outputs. Shared by validate() and Cavity so the
// two cannot disagree. Setup-time code.
#pragma once

#include "sim/airy.hpp"
#include "sim/cavity_options.hpp"

namespace gl::sim {

inline constexpr double kSpeedOfLight_m_s = 299792458.0;
inline constexpr double kSpeedOfLight = kSpeedOfLight_m_s;
inline constexpr double kPlanck_J_s = 6.62607015e-34;

struct OpticsConstants {
  Mirrors mirrors{};               // r1 from the finesse and r2 = sqrt(1 - T2)
  double round_trip_gain = 0;      // r1 r2
  double t1 = 0;                   // input mirror amplitude transmission
  double round_trip_s = 0;         // 2 L / c
  double theta_mod_rad = 0;        // sidebands' extra round-trip phase, 2 pi f_mod 2L/c mod 2 pi
  double demod_phase_rad = 0;      // absolute demodulation phase: optimum + demod_phase_rad option
  double carrier_power_W = 0;      // J0(beta)^2 P
  double sideband_power_W = 0;     // J1(beta)^2 P, each sideband
  double trans_max_V = 0;          // transmission signal on resonance, carrier + static sidebands
  double pdh_slope_V_per_rad = 0;  // signed static PDH slope at resonance, per radian of phase
  double pdh_static_peak_V = 0;    // largest |static PDH| over one free spectral range
  // The three above per watt of laser power and per unit of detector gain (V/W): each is linear
  // in both, so a light level that drifts while the cavity runs rescales them (Cavity::
  // set_light_level) without the scan of the PDH response.
  double trans_max_per_W_gain = 0;  // [V / (W V/W)]
  double pdh_slope_per_W_gain = 0;  // [V/rad / (W V/W)], signed
  double pdh_peak_per_W_gain = 0;   // [V / (W V/W)]
};

OpticsConstants optics_constants(const CavityOptions& o);

}  // namespace gl::sim
