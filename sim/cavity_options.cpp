// Parameter table and validation of CavityOptions.
#include "sim/cavity_options.hpp"

#include <algorithm>
#include <array>
#include <cmath>
#include <numbers>

#include <fmt/format.h>

#include "sim/airy.hpp"
#include "sim/optics_constants.hpp"

namespace gl::sim {

namespace {

using P = gl::Param<CavityOptions>;
using O = CavityOptions;
constexpr double kPi = std::numbers::pi;

constexpr std::array kParams{
    P{"sample_rate_hz", "Hz", "ADC and DAC sampling rate", &O::sample_rate_hz, 1e3, 1e6},
    P{"adc_range_V", "V", "ADC full scale (+-, 16 bits)", &O::adc_range_V, 0.1, 100},
    P{"dac_range_V", "V", "DAC full scale (+-, 16 bits)", &O::dac_range_V, 0.1, 100},
    P{"length_m", "m", "cavity length L", &O::length_m, 1, 1e5},
    P{"finesse", "1", "cavity finesse", &O::finesse, 2, 1e5},
    P{"wavelength_m", "m", "laser wavelength", &O::wavelength_m, 2e-7, 2e-5},
    P{"end_mirror_transmission", "1", "end mirror power transmission T2",
      &O::end_mirror_transmission, 1e-8, 0.5},
    P{"laser_power_W", "W", "laser power incident on the cavity", &O::laser_power_W, 1e-6, 1000},
    P{"modulation_frequency_hz", "Hz", "PDH phase-modulation frequency",
      &O::modulation_frequency_hz, 1e5, 1e10},
    P{"modulation_depth_rad", "rad", "PDH modulation index", &O::modulation_depth_rad, 0.01, 2.4},
    P{"demod_phase_rad", "rad", "PDH demodulation phase from the maximum-slope phase",
      &O::demod_phase_rad, -kPi, kPi},
    P{"trans_gain_V_per_W", "V/W", "transmission photodetector gain", &O::trans_gain_V_per_W, 0,
      1e9},
    P{"pdh_gain_V_per_W", "V/W", "PDH detector and mixer gain", &O::pdh_gain_V_per_W, 0, 1e9},
    P{"trans_offset_V", "V", "electronic dark offset of the transmission detector",
      &O::trans_offset_V, -5, 5},
    P{"pdh_offset_V", "V", "electronic offset of the PDH signal", &O::pdh_offset_V, -5, 5},
    P{"trans_bandwidth_hz", "Hz", "transmission detector bandwidth (one pole)",
      &O::trans_bandwidth_hz, 100, 1e8},
    P{"pdh_bandwidth_hz", "Hz", "PDH demodulator low-pass (one pole)", &O::pdh_bandwidth_hz, 100,
      1e8},
    P{"trans_noise_V_rtHz", "V/rtHz", "transmission detector electronic noise",
      &O::trans_noise_V_rtHz, 0, 1e-3},
    P{"pdh_noise_V_rtHz", "V/rtHz", "PDH detector electronic noise", &O::pdh_noise_V_rtHz, 0, 1e-3},
    P{"shot_noise", "", "add shot noise of the detected powers", &O::shot_noise, 0, 1},
    P{"mirror_mass_kg", "kg", "mass of the actuated mirror", &O::mirror_mass_kg, 1e-3, 1e3},
    P{"actuator_N_per_V", "N/V", "static coil-magnet force per DAC volt", &O::actuator_N_per_V, 0,
      1},
    P{"coil_driver_pole_hz", "Hz", "coil driver roll-off (one pole)", &O::coil_driver_pole_hz, 1,
      1e5},
    P{"pendulum_hz", "Hz", "suspension resonance", &O::pendulum_hz, 0.01, 100},
    P{"pendulum_q", "1", "suspension quality factor", &O::pendulum_q, 0.51, 1e7},
    P{"seismic_enabled", "", "seismic free motion on", &O::seismic_enabled, 0, 1},
    P{"seismic_velocity_rms_m_s", "m/s", "rms free length velocity of this cavity alone",
      &O::seismic_velocity_rms_m_s, 0, 1e-3},
    P{"seismic_microseism_hz", "Hz", "microseismic peak of the free motion",
      &O::seismic_microseism_hz, 0.01, 10},
    P{"seismic_microseism_q", "1", "quality factor of the microseismic peak",
      &O::seismic_microseism_q, 0.5, 1000},
    P{"seismic_microseism_pole_hz", "Hz", "extra pole of the microseismic component",
      &O::seismic_microseism_pole_hz, 0.01, 1000},
    P{"seismic_pendulum_weight", "1", "pendulum-mode amplitude relative to the microseism",
      &O::seismic_pendulum_weight, 0, 100},
    P{"seismic_pendulum_pole_hz", "Hz", "extra pole of the pendulum component",
      &O::seismic_pendulum_pole_hz, 0.01, 1000},
    P{"seismic_noise_rate_hz", "Hz", "rate of the held noise that drives the free motion",
      &O::seismic_noise_rate_hz, 100, 1e6},
    P{"length_offset_m", "m", "static length offset from a resonance", &O::length_offset_m, -1e-3,
      1e-3},
    P{"reference_cavity_level", "1",
      "free motion of the reference cavity the laser follows, relative to this cavity's (0: a "
      "stable laser)",
      &O::reference_cavity_level, 0, 10},
};

}  // namespace

std::span<const gl::Param<CavityOptions>> cavity_params() { return kParams; }

SeismicParams seismic_params(const CavityOptions& o) {
  SeismicParams p;
  p.velocity_rms_m_s = o.seismic_velocity_rms_m_s;
  p.microseism_hz = o.seismic_microseism_hz;
  p.microseism_q = o.seismic_microseism_q;
  p.microseism_pole_hz = o.seismic_microseism_pole_hz;
  p.pendulum_hz = o.pendulum_hz;
  p.pendulum_q = o.pendulum_q;
  p.pendulum_weight = o.seismic_pendulum_weight;
  p.pendulum_pole_hz = o.seismic_pendulum_pole_hz;
  p.noise_rate_hz = o.seismic_noise_rate_hz;
  p.reference_level = o.reference_cavity_level;
  return p;
}

gl::ConfigErrors validate(const CavityOptions& o) {
  gl::ConfigErrors errors;
  gl::check_ranges(o, cavity_params(), errors);
  if (!errors.empty()) return errors;  // cross-field checks need sane values

  const OpticsConstants c = optics_constants(o);
  if (!(c.mirrors.r1 < 1.0)) {
    errors.push_back({"end_mirror_transmission",
                      fmt::format("{:g} is too large for finesse {:g}: needs T2 < {:g}",
                                  o.end_mirror_transmission, o.finesse,
                                  1.0 - c.round_trip_gain * c.round_trip_gain)});
    return errors;
  }
  const double fsr = kSpeedOfLight / (2.0 * o.length_m);
  const double frac = std::fmod(o.modulation_frequency_hz / fsr, 1.0);
  const double detuning_linewidths = std::fmin(frac, 1.0 - frac) * o.finesse;
  if (detuning_linewidths < 3.0) {
    errors.push_back({"modulation_frequency_hz",
                      fmt::format("{:g} Hz puts the sidebands {:.2g} line widths from a carrier "
                                  "resonance (FSR {:.6g} Hz); need >= 3",
                                  o.modulation_frequency_hz, detuning_linewidths, fsr)});
  }
  const double rt_per_sample = o.sample_rate_hz > 0 ? (1.0 / o.sample_rate_hz) / c.round_trip_s : 0;
  if (rt_per_sample > 1000.0) {
    errors.push_back({"length_m", fmt::format("{:g} m gives {:.0f} round trips per sample; the "
                                              "time-domain optics allow at most 1000",
                                              o.length_m, rt_per_sample)});
  }
  // The noise is held over a whole number of samples: the rate must divide the sample rate
  // (a rounded hold would silently run at another rate than the one configured).
  const double hold = o.sample_rate_hz / o.seismic_noise_rate_hz;
  const double whole = std::round(hold);
  if (hold < 1.0 || std::fabs(hold - whole) > 1e-9 * hold) {
    const double near = o.sample_rate_hz / std::max(1.0, whole);
    errors.push_back(
        {"seismic_noise_rate_hz",
         fmt::format("{:g} Hz must divide sample_rate_hz {:g} into a whole number of samples "
                     "(at most one value per sample); the nearest valid rate is {:g} Hz",
                     o.seismic_noise_rate_hz, o.sample_rate_hz, near)});
  }
  if (std::fabs(std::cos(o.demod_phase_rad)) < 0.1) {
    errors.push_back({"demod_phase_rad", fmt::format("{:g} rad leaves |cos| < 0.1 of the PDH slope",
                                                     o.demod_phase_rad)});
  }
  if (c.trans_max_V + o.trans_offset_V > o.adc_range_V) {
    errors.push_back(
        {"trans_gain_V_per_W",
         fmt::format("on-resonance transmission {:.3g} V (offset included) exceeds the ADC range "
                     "+-{:g} V",
                     c.trans_max_V + o.trans_offset_V, o.adc_range_V)});
  }
  if (c.pdh_static_peak_V + std::fabs(o.pdh_offset_V) > o.adc_range_V) {
    errors.push_back({"pdh_gain_V_per_W",
                      fmt::format("static PDH peak {:.3g} V (offset included) exceeds the ADC "
                                  "range +-{:g} V",
                                  c.pdh_static_peak_V + std::fabs(o.pdh_offset_V), o.adc_range_V)});
  }
  if (std::fabs(o.trans_offset_V) >= o.adc_range_V) {
    errors.push_back({"trans_offset_V", fmt::format("{:g} V is outside the ADC range +-{:g} V",
                                                    o.trans_offset_V, o.adc_range_V)});
  }
  return errors;
}

}  // namespace gl::sim
