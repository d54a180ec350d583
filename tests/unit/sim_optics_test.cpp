// Time-domain optics of the simulated cavity (sim/cavity.hpp) against closed forms: the
// steady-state transmission over detuning follows the Airy function, the static PDH response and
// its optical gain H follow Black's formula with both sidebands, the ring-down decays with the
// storage time set by finesse and length, and after a constant-speed passage the transmitted
// power rings with an instantaneous frequency growing linearly in time at the Doppler rate
// c v / (L lambda). Noise is switched off so that the closed forms apply exactly.
#include <cmath>
#include <numbers>
#include <vector>

#include <gtest/gtest.h>

#include "sim/airy.hpp"
#include "sim/cavity.hpp"

namespace {

using gl::sim::Cavity;
using gl::sim::CavityOptions;
using gl::sim::ImposedMotion;

constexpr std::uint64_t kSeed = 12345;
constexpr double kPi = std::numbers::pi;
constexpr double kC = 299792458.0;

CavityOptions quiet_options() {
  CavityOptions o;
  o.seismic_enabled = false;
  o.shot_noise = false;
  o.trans_noise_V_rtHz = 0.0;
  o.pdh_noise_V_rtHz = 0.0;
  return o;
}

// Holds the length at x and runs `storage_times` storage times from the current field.
void hold_at(Cavity& cav, double x_m, double storage_times) {
  cav.set_imposed_motion(ImposedMotion{x_m, 0.0, 0.0});
  const int n =
      static_cast<int>(storage_times * cav.storage_time_s() * cav.options().sample_rate_hz);
  for (int i = 0; i < n; ++i) cav.step(0);
}

double line_width_m(const CavityOptions& o) { return o.wavelength_m / (2.0 * o.finesse); }

}  // namespace

TEST(SimOptics, SteadyStateTransmissionFollowsAiryOverDetuning) {
  const CavityOptions o = quiet_options();
  Cavity cav(o, kSeed);
  const auto& k = cav.optics();
  const double t_res = gl::sim::transmission_on_resonance(k.mirrors, o.end_mirror_transmission);
  for (double lw : {0.0, 0.05, -0.2, 0.5, -1.0, 2.0, 7.5, -60.0, 130.0}) {
    const double x = lw * line_width_m(o) + 3.0 * o.wavelength_m / 2.0;  // a few FSRs away
    hold_at(cav, x, 40.0);
    const double phi = gl::sim::round_trip_phase(x, o.wavelength_m);
    const double expected =
        t_res * (k.carrier_power_W * gl::sim::airy_normalised(phi, k.mirrors) +
                 k.sideband_power_W * (gl::sim::airy_normalised(phi + k.theta_mod_rad, k.mirrors) +
                                       gl::sim::airy_normalised(phi - k.theta_mod_rad, k.mirrors)));
    EXPECT_NEAR(cav.signals().trans_power_W / expected, 1.0, 1e-6) << "detuning " << lw << " lw";
  }
}

TEST(SimOptics, TransmissionOnResonanceAtTheAdcIsTheAnalyticTmax) {
  const CavityOptions o = quiet_options();
  Cavity cav(o, kSeed);
  hold_at(cav, 0.0, 40.0);
  const gl::sim::AdcFrame f = cav.step(0);
  EXPECT_NEAR(f.trans * cav.adc_volts_per_code(), cav.analytic_trans_max_V(),
              cav.adc_volts_per_code());
  EXPECT_GT(cav.analytic_trans_max_V(), 5.5);  // 6.0 V documented (docs/cavity-model.md)
  EXPECT_LT(cav.analytic_trans_max_V(), 6.5);
}

TEST(SimOptics, StaticPdhFollowsBlackFormulaWithBothSidebands) {
  const CavityOptions o = quiet_options();
  Cavity cav(o, kSeed);
  const auto& k = cav.optics();
  const double beat = std::sqrt(k.carrier_power_W * k.sideband_power_W);
  for (double lw : {0.0, 0.1, -0.3, 0.5, -1.0, 3.0, -10.4, 10.4, 40.0}) {
    const double x = lw * line_width_m(o) - 2.0 * o.wavelength_m / 2.0;
    hold_at(cav, x, 40.0);
    const double phi = gl::sim::round_trip_phase(x, o.wavelength_m);
    const double expected =
        beat * gl::sim::pdh_error_normalised(phi, k.theta_mod_rad, k.mirrors, k.demod_phase_rad);
    EXPECT_NEAR(cav.signals().pdh_error_W, expected, 1e-6 * beat) << "detuning " << lw << " lw";
  }
}

TEST(SimOptics, OpticalGainHMatchesAnalyticPdhSlope) {
  const CavityOptions o = quiet_options();
  Cavity cav(o, kSeed);
  const auto& k = cav.optics();
  const double beat = std::sqrt(k.carrier_power_W * k.sideband_power_W);
  const double k_phase = 4.0 * kPi / o.wavelength_m;
  // Closed form with both sidebands.
  const double h =
      o.pdh_gain_V_per_W * beat *
      std::fabs(gl::sim::pdh_error_slope(k.theta_mod_rad, k.mirrors, k.demod_phase_rad)) * k_phase;
  // The absolute demodulation phase is the one of maximum slope.
  for (double d : {-0.01, 0.01}) {
    EXPECT_LT(
        std::fabs(gl::sim::pdh_error_slope(k.theta_mod_rad, k.mirrors, k.demod_phase_rad + d)),
        std::fabs(gl::sim::pdh_error_slope(k.theta_mod_rad, k.mirrors, k.demod_phase_rad)));
  }
  EXPECT_NEAR(cav.analytic_pdh_gain_V_per_m() / h, 1.0, 1e-12);
  // Far-sideband limit (sidebands fully reflected): 4 sqrt(PcPs) d Im F / d phi. The default
  // sidebands sit 10 line widths off resonance, so this holds to about 1 %.
  const double h_far =
      o.pdh_gain_V_per_W * beat * 4.0 * gl::sim::pdh_shape_slope(k.mirrors) * k_phase;
  EXPECT_NEAR(cav.analytic_pdh_gain_V_per_m() / h_far, 1.0, 0.03);
  // The simulated detector output around resonance: slope = +H.
  const double dx = 0.01 * line_width_m(o);
  hold_at(cav, -dx, 40.0);
  const double v_minus = cav.signals().pdh_V;
  hold_at(cav, dx, 40.0);
  const double v_plus = cav.signals().pdh_V;
  EXPECT_NEAR((v_plus - v_minus) / (2.0 * dx) / cav.analytic_pdh_gain_V_per_m(), 1.0, 1e-3);
}

TEST(SimOptics, DemodulationPhaseScalesTheSlopeByItsCosine) {
  CavityOptions o = quiet_options();
  const double h0 = Cavity(o, kSeed).analytic_pdh_gain_V_per_m();
  o.demod_phase_rad = 0.6;
  const double h1 = Cavity(o, kSeed).analytic_pdh_gain_V_per_m();
  EXPECT_NEAR(h1 / h0, std::cos(0.6), 1e-9);
}

TEST(SimOptics, RingDownDecaysWithTheStorageTimeOfFinesseAndLength) {
  const CavityOptions o = quiet_options();
  Cavity cav(o, kSeed);
  hold_at(cav, 0.0, 40.0);
  cav.set_input_enabled(false);
  // Fit ln P(t) = ln P0 - 2 t / tau over three storage times.
  const int n = static_cast<int>(3.0 * cav.storage_time_s() * o.sample_rate_hz);
  double st = 0, sy = 0, stt = 0, sty = 0;
  for (int i = 1; i <= n; ++i) {
    cav.step(0);
    const double t = i / o.sample_rate_hz;
    const double y = std::log(cav.signals().trans_power_W);
    st += t;
    sy += y;
    stt += t * t;
    sty += t * y;
  }
  const double slope = (n * sty - st * sy) / (n * stt - st * st);
  const double tau_fit = -2.0 / slope;
  const auto& m = cav.optics().mirrors;
  const double tau_exact = -(2.0 * o.length_m / kC) / std::log(m.r1 * m.r2);
  EXPECT_NEAR(tau_fit / tau_exact, 1.0, 5e-3);
  // And the textbook value from finesse and length, 2 L F / (pi c) = 0.318 ms.
  EXPECT_NEAR(tau_fit / (2.0 * o.length_m * o.finesse / (kPi * kC)), 1.0, 1e-2);
}

TEST(SimOptics, RingingAfterAConstantSpeedPassageChirpsAtTheDopplerRate) {
  CavityOptions o = quiet_options();
  // Weak sidebands: their own (static) resonances, 10.4 line widths from the carrier's, would
  // otherwise add transmission peaks inside the analysed window.
  o.modulation_depth_rad = 0.01;
  Cavity cav(o, kSeed);
  const double v = 20e-6;
  const double x0 = -20.0 * line_width_m(o);
  cav.set_imposed_motion(ImposedMotion{x0, v, 0.0});
  cav.settle_optics();
  const double fs = o.sample_rate_hz;
  const double t_pass = -x0 / v;
  const int n = static_cast<int>((t_pass + 1.4e-3) * fs);
  std::vector<double> p(n);
  for (int i = 0; i < n; ++i) {
    cav.step(0);
    p[i] = cav.signals().trans_power_W;
  }
  // Local minima of P(t), refined by a parabola, in 0.3 .. 1.2 ms after the passage.
  std::vector<double> tmin;
  for (int i = 1; i + 1 < n; ++i) {
    const double t = (i + 1) / fs - t_pass;
    if (t < 0.3e-3 || t > 1.2e-3) continue;
    if (p[i] < p[i - 1] && p[i] <= p[i + 1]) {
      const double den = p[i - 1] - 2.0 * p[i] + p[i + 1];
      const double off = den > 0 ? 0.5 * (p[i - 1] - p[i + 1]) / den : 0.0;
      tmin.push_back(t + off / fs);
    }
  }
  ASSERT_GE(tmin.size(), 8u);
  // Instantaneous frequency 1 / period at mid-period; least-squares line f = rate t + f0.
  double st = 0, sf = 0, stt = 0, stf = 0;
  const auto m = static_cast<double>(tmin.size() - 1);
  for (std::size_t i = 0; i + 1 < tmin.size(); ++i) {
    const double t = 0.5 * (tmin[i] + tmin[i + 1]);
    const double f = 1.0 / (tmin[i + 1] - tmin[i]);
    st += t;
    sf += f;
    stt += t * t;
    stf += t * f;
  }
  const double rate = (m * stf - st * sf) / (m * stt - st * st);
  const double doppler_rate = kC * v / (o.length_m * o.wavelength_m);  // 1.88e7 Hz/s
  EXPECT_NEAR(rate / doppler_rate, 1.0, 0.03);
}
