// Every physics number of the simulated cavity, with TAMA300-like defaults
// (docs/cavity-model.md). The [sim] section of the configuration file sets these by the keys of
// cavity_params(); validate() checks ranges and the cross-field conditions the model relies on.
//
// Setup-time code (validation allocates error strings).
#pragma once

#include <span>

#include "params/param_table.hpp"
#include "sim/seismic.hpp"

namespace gl::sim {

struct CavityOptions {
  // --- converters ---
  double sample_rate_hz = 200e3;  // ADC and DAC sampling rate [Hz], [1e3, 1e6]
  double adc_range_V = 10.0;      // ADC full scale, +-adc_range_V over 16 bits [V], [0.1, 100]
  double dac_range_V = 10.0;      // DAC full scale, +-dac_range_V over 16 bits [V], [0.1, 100]

  // --- optics ---
  double length_m = 300.0;                // cavity length L [m], [1, 1e5]
  double finesse = 500.0;                 // finesse F = pi sqrt(r1 r2) / (1 - r1 r2) [1], [2, 1e5]
  double wavelength_m = 1064e-9;          // laser wavelength [m], [2e-7, 2e-5]
  double end_mirror_transmission = 1e-4;  // end mirror power transmission T2 [1], [1e-8, 0.5]
  double laser_power_W = 10.0;            // power incident on the cavity [W], [1e-6, 1000]
  double modulation_frequency_hz = 15e6;  // PDH phase modulation [Hz], [1e5, 1e10]
  double modulation_depth_rad = 0.3;      // PDH modulation index beta [rad], [0.01, 2.4]
  double demod_phase_rad = 0.0;           // demodulation phase from the optimum [rad], [-pi, pi]

  // --- detection ---
  // Transmission photodetector gain [V/W], [0, 1e9]: 6.0 V on resonance, 60 % of the ADC range,
  // so that the light level can rise by 60 % before the locked transmission clips.
  double trans_gain_V_per_W = 20.0;
  double pdh_gain_V_per_W = 0.87;  // PDH detector + mixer gain on eps [V/W], [0, 1e9]
  // The detectors' electronic dark offsets, added to their outputs [V], [-5, 5].
  double trans_offset_V = 0.0;
  double pdh_offset_V = 0.0;
  double trans_bandwidth_hz = 50e3;  // transmission detector pole [Hz], [100, 1e8]
  double pdh_bandwidth_hz = 50e3;    // PDH demodulator low-pass pole [Hz], [100, 1e8]
  double trans_noise_V_rtHz = 5e-7;  // electronic noise, transmission [V/rtHz], [0, 1e-3]
  double pdh_noise_V_rtHz = 5e-7;    // electronic noise, PDH [V/rtHz], [0, 1e-3]
  bool shot_noise = true;            // add shot noise of the detected powers

  // --- actuator and suspension ---
  double mirror_mass_kg = 1.0;          // actuated mirror mass [kg], [1e-3, 1e3]
  double actuator_N_per_V = 1.8e-4;     // static coil-magnet force per DAC volt [N/V], [0, 1]
  double coil_driver_pole_hz = 2000.0;  // coil driver roll-off (one pole) [Hz], [1, 1e5]
  double pendulum_hz = 1.0;             // suspension resonance [Hz], [0.01, 100]
  double pendulum_q = 10.0;             // suspension quality factor [1], [0.51, 1e7]

  // --- free motion ---
  bool seismic_enabled = true;  // seismic free motion on
  // rms of the acquired cavity's own free length velocity [m/s], [0, 1e-3]; the readout sees
  // sqrt(1 + reference_cavity_level^2) times it (seismic.hpp, The reference cavity)
  double seismic_velocity_rms_m_s = 3.7e-6;
  double seismic_microseism_hz = 0.255;      // microseismic peak [Hz], [0.01, 10]
  double seismic_microseism_q = 10.0;        // its quality factor [1], [0.5, 1000]
  double seismic_microseism_pole_hz = 0.45;  // extra pole of that component [Hz], [0.01, 1000]
  double seismic_pendulum_weight = 1.25;     // pendulum-mode amplitude relative [1], [0, 100]
  double seismic_pendulum_pole_hz = 1.0;  // extra pole of the pendulum component [Hz], [0.01, 1000]
  double seismic_noise_rate_hz = 20e3;    // held driving noise [Hz], [100, 1e6], divides the rate
  double length_offset_m = 0.0;  // static length offset from a resonance [m], [-1e-3, 1e-3]
  // The laser follows a second, identical suspended cavity: the amplitude of that reference
  // cavity's free motion relative to this one's, an independent realisation of the same model
  // entering the optical phase with the opposite sign; 0 = a perfectly stable laser [1], [0, 10]
  double reference_cavity_level = 1.0;
};

// The Param table of CavityOptions (keys are the field names).
std::span<const gl::Param<CavityOptions>> cavity_params();

// Ranges of every field plus the cross-field checks: the end mirror must allow the finesse, the
// sidebands must stay >= 3 line widths from any carrier resonance, the round trip must be at
// least 1/1000 of a sample (cost), the seismic noise rate must divide the sample rate, the
// demodulation phase must leave a usable slope, and the resonant transmission and the static PDH
// peak must fit the ADC range.
gl::ConfigErrors validate(const CavityOptions& o);

// The seismic free-motion parameters of these options (the pendulum is shared with the
// actuator response).
SeismicParams seismic_params(const CavityOptions& o);

}  // namespace gl::sim
