// Mechanics and converters of the simulated cavity (sim/cavity.hpp, sim/converters.hpp): the
// suspension and coil-driver transfer functions against their closed forms, the one sample of
// converter latency, the full-range calibration of the actuator, ADC clipping and quantisation,
// bit-for-bit reproducibility of the full model from its seed, the seismic motion pausing under
// an imposed trajectory, and an allocation-free step().
#include <atomic>
#include <cmath>
#include <complex>
#include <cstdlib>
#include <new>
#include <numbers>

#include <gtest/gtest.h>

#include "sim/cavity.hpp"
#include "sim/converters.hpp"

namespace {

std::atomic<bool> g_count_allocations{false};
std::atomic<long> g_allocations{0};

}  // namespace

// GCC pairs malloc/free across the replaced operators and warns; the pairing is correct.
#pragma GCC diagnostic ignored "-Wmismatched-new-delete"
void* operator new(std::size_t n) {
  if (g_count_allocations.load(std::memory_order_relaxed)) ++g_allocations;
  if (void* p = std::malloc(n == 0 ? 1 : n)) return p;
  throw std::bad_alloc();
}
void operator delete(void* p) noexcept { std::free(p); }
void operator delete(void* p, std::size_t) noexcept { std::free(p); }

namespace {

using gl::sim::Cavity;
using gl::sim::CavityOptions;

constexpr std::uint64_t kSeed = 777;
constexpr double kTwoPi = 2.0 * std::numbers::pi;

CavityOptions still_options() {
  CavityOptions o;
  o.seismic_enabled = false;
  return o;
}

// Drives a sinusoidal DAC of amplitude `volts` at f_hz, skips `settle_s`, then returns the
// complex amplitude of `observe()` over a whole number of periods, per DAC volt, referred to the
// DAC value given (so it includes the latency).
template <class Observe>
std::complex<double> response(Cavity& cav, double f_hz, double volts, double settle_s, int periods,
                              Observe observe) {
  const double fs = cav.options().sample_rate_hz;
  const auto n_settle = static_cast<long>(settle_s * fs);
  const auto n = static_cast<long>(std::lround(periods * fs / f_hz));
  std::complex<double> acc = 0.0;
  std::complex<double> ref = 0.0;
  for (long i = 0; i < n_settle + n; ++i) {
    const double t = static_cast<double>(i) / fs;
    const double u = volts * std::sin(kTwoPi * f_hz * t);
    const auto code = static_cast<std::int16_t>(std::lround(u * cav.dac_codes_per_volt()));
    cav.step(code);
    if (i >= n_settle) {
      const std::complex<double> e = std::polar(1.0, -kTwoPi * f_hz * t);
      acc += observe(cav) * e;
      ref += (code / cav.dac_codes_per_volt()) * e;
    }
  }
  return acc / ref;
}

}  // namespace

TEST(SimMechanics, SuspensionAndCoilDriverFollowTheirTransferFunctions) {
  const CavityOptions o = still_options();
  const double a_per_V = o.actuator_N_per_V / o.mirror_mass_kg;
  const double w0 = kTwoPi * o.pendulum_hz;
  for (double f : {0.3, 1.0, 3.0, 20.0}) {
    Cavity cav(o, kSeed);
    const auto h = response(cav, f, 1.0, 25.0, f < 1 ? 3 : 10,
                            [](const Cavity& c) { return c.truth().x_total_m; });
    const double w = kTwoPi * f;
    const std::complex<double> coil = 1.0 / std::complex<double>(1.0, f / o.coil_driver_pole_hz);
    // Latency: the DAC value acts one sample later, held over that sample (1.5 samples delay).
    const std::complex<double> delay = std::polar(1.0, -w * 1.5 / o.sample_rate_hz);
    const std::complex<double> expected =
        a_per_V * coil * delay / std::complex<double>(w0 * w0 - w * w, w * w0 / o.pendulum_q);
    EXPECT_NEAR(std::abs(h) / std::abs(expected), 1.0, 0.01) << f << " Hz";
    EXPECT_NEAR(std::arg(h / expected), 0.0, 0.01) << f << " Hz";
  }
}

TEST(SimMechanics, CoilDriverRollsOffAsOnePole) {
  const CavityOptions o = still_options();
  const double a_per_V = o.actuator_N_per_V / o.mirror_mass_kg;
  for (double ratio : {0.01, 1.0, 10.0}) {
    Cavity cav(o, kSeed);
    const double f = ratio * o.coil_driver_pole_hz;
    const auto h =
        response(cav, f, 1.0, 0.01, 50, [](const Cavity& c) { return c.truth().a_act_m_s2; });
    EXPECT_NEAR(std::abs(h) / a_per_V, 1.0 / std::sqrt(1.0 + ratio * ratio), 0.01) << f << " Hz";
  }
}

TEST(SimMechanics, DacValueActsFromTheNextSampleOn) {
  Cavity cav(still_options(), kSeed);
  cav.step(0);
  cav.step(3277);
  EXPECT_EQ(cav.truth().a_act_m_s2, 0.0);
  cav.step(3277);
  EXPECT_GT(cav.truth().a_act_m_s2, 0.0);
}

// Freely decaying states reach exact zeros, never subnormal numbers (whose arithmetic is many
// times slower): the coil driver after the DAC returns to zero, the field after the laser is
// switched off.
TEST(SimMechanics, DecayingStatesEndAtZeroNotInSubnormals) {
  Cavity cav(CavityOptions{}, kSeed);
  for (int i = 0; i < 2000; ++i) cav.step(1000);
  ASSERT_GT(cav.truth().a_act_m_s2, 0.0);
  for (int i = 0; i < 100000; ++i) {  // 0.5 s: ~100 e-folds beyond the subnormal range
    cav.step(0);
    ASSERT_NE(std::fpclassify(cav.truth().a_act_m_s2), FP_SUBNORMAL) << "sample " << i;
  }
  EXPECT_EQ(cav.truth().a_act_m_s2, 0.0);

  CavityOptions dark;
  dark.shot_noise = false;
  dark.trans_noise_V_rtHz = 0.0;
  dark.pdh_noise_V_rtHz = 0.0;
  Cavity ring(dark, kSeed);
  ring.set_input_enabled(false);
  for (int i = 0; i < 200000; ++i) {  // 1 s: the field falls by e^-3000
    ring.step(0);
    ASSERT_NE(std::fpclassify(ring.signals().trans_power_W), FP_SUBNORMAL) << "sample " << i;
    ASSERT_NE(std::fpclassify(ring.signals().trans_V), FP_SUBNORMAL) << "sample " << i;
  }
  EXPECT_EQ(ring.signals().trans_power_W, 0.0);
  EXPECT_EQ(ring.signals().trans_V, 0.0);
}

TEST(SimMechanics, FullScaleDacGivesTheFullRangeAcceleration) {
  const CavityOptions o = still_options();
  Cavity cav(o, kSeed);
  for (int i = 0; i < 2000; ++i) cav.step(32767);
  EXPECT_NEAR(cav.truth().a_act_m_s2, 1800e-6 * 32767.0 / 32768.0, 1e-12);
  for (int i = 0; i < 2000; ++i) cav.step(-32768);
  EXPECT_NEAR(cav.truth().a_act_m_s2, -1800e-6, 1e-12);
  EXPECT_NEAR(cav.dac_codes_per_volt(), 32768.0 / o.dac_range_V, 1e-9);
}

TEST(SimConverters, AdcRoundsToTheNearestCodeAndClipsAtFullScale) {
  const double per_V = 32768.0 / 10.0;
  const double lsb = 1.0 / per_V;
  EXPECT_EQ(gl::sim::adc_code(0.0, per_V), 0);
  EXPECT_EQ(gl::sim::adc_code(0.49 * lsb, per_V), 0);
  EXPECT_EQ(gl::sim::adc_code(0.51 * lsb, per_V), 1);
  EXPECT_EQ(gl::sim::adc_code(-1.51 * lsb, per_V), -2);
  EXPECT_EQ(gl::sim::adc_code(1234.4 * lsb, per_V), 1234);
  EXPECT_EQ(gl::sim::adc_code(9.9999, per_V), 32767);
  EXPECT_EQ(gl::sim::adc_code(10.0, per_V), 32767);
  EXPECT_EQ(gl::sim::adc_code(50.0, per_V), 32767);
  EXPECT_EQ(gl::sim::adc_code(-10.0, per_V), -32768);
  EXPECT_EQ(gl::sim::adc_code(-1e9, per_V), -32768);
  // Quantisation error is at most half a code over the range.
  for (double v = -9.99; v < 9.99; v += 0.0137) {
    EXPECT_LE(std::fabs(gl::sim::adc_code(v, per_V) * lsb - v), 0.5 * lsb + 1e-15);
  }
}

TEST(SimConverters, CavityAdcFrameIsTheQuantisedDetectorOutput) {
  Cavity cav(CavityOptions{}, kSeed);
  for (int i = 0; i < 5000; ++i) {
    const auto f = cav.step(0);
    ASSERT_EQ(f.trans, gl::sim::adc_code(cav.signals().trans_V, 1.0 / cav.adc_volts_per_code()));
    ASSERT_EQ(f.pdh, gl::sim::adc_code(cav.signals().pdh_V, 1.0 / cav.adc_volts_per_code()));
  }
}

TEST(SimCavity, SameSeedReproducesTheAdcStreamBitForBit) {
  Cavity a(CavityOptions{}, kSeed);
  Cavity b(CavityOptions{}, kSeed);
  Cavity c(CavityOptions{}, kSeed + 1);
  bool differs = false;
  for (int i = 0; i < 200000; ++i) {
    const auto code = static_cast<std::int16_t>((i / 1000) % 7 * 100);
    const auto fa = a.step(code);
    const auto fb = b.step(code);
    const auto fc = c.step(code);
    ASSERT_EQ(fa.pdh, fb.pdh) << "sample " << i << " seed " << kSeed;
    ASSERT_EQ(fa.trans, fb.trans) << "sample " << i;
    ASSERT_EQ(a.truth().x_total_m, b.truth().x_total_m) << "sample " << i;
    differs |= fa.pdh != fc.pdh || a.truth().x_total_m != c.truth().x_total_m;
  }
  EXPECT_TRUE(differs);
}

// The free motion is the stand-alone model's bit for bit, before, during (paused) and after an
// imposed trajectory.
TEST(SimCavity, ImposedMotionPausesTheSeismicMotionWhichResumesWhereItStopped) {
  {
    const CavityOptions o;  // seismic on, no actuation: the length is the free motion alone
    Cavity cav(o, kSeed);
    const double tolerance = 0.0;
    gl::sim::SeismicModel ref(gl::sim::seismic_params(o), o.sample_rate_hz, kSeed);
    for (int i = 0; i < 1000; ++i) {
      cav.step(0);
      ref.next();
      ASSERT_LE(std::fabs(cav.truth().x_total_m - ref.state().x_m), tolerance)
          << "sample " << i << " seed " << kSeed;
    }
    // truth() follows each switch at once, before any step.
    cav.set_imposed_motion(gl::sim::ImposedMotion{1e-9, 1e-6, 2e-6});
    EXPECT_EQ(cav.truth().x_total_m, o.length_offset_m + 1e-9);
    EXPECT_EQ(cav.truth().v_m_s, 1e-6);
    EXPECT_EQ(cav.truth().a_own_m_s2, 2e-6);
    for (int i = 0; i < 500; ++i) cav.step(0);
    cav.clear_imposed_motion();
    EXPECT_LE(std::fabs(cav.truth().x_total_m - ref.state().x_m), tolerance);
    EXPECT_NEAR(cav.truth().v_m_s, ref.state().v_m_s, 1e3 * tolerance);
    EXPECT_NEAR(cav.truth().a_own_m_s2, ref.state().a_m_s2, 1e6 * tolerance);
    for (int i = 0; i < 1000; ++i) {
      cav.step(0);
      ref.next();
      ASSERT_LE(std::fabs(cav.truth().x_total_m - ref.state().x_m), tolerance)
          << "sample " << i << " after the pause";
    }
  }
}

// The actuator pushes only the acquired cavity's mirror: under a strong drive the free motion
// (the own seismic motion minus the reference cavity's) is bit for bit that of an undriven cavity
// with the same seed, and the drive shows in the actuated part alone.
TEST(SimCavity, TheActuatorMovesTheAcquiredMirrorButNotTheFreeMotionOrTheReference) {
  CavityOptions o;
  ASSERT_GT(o.reference_cavity_level, 0.0);
  Cavity driven(o, kSeed);
  Cavity quiet(o, kSeed);
  double largest_push = 0.0;
  for (int i = 0; i < 200000; ++i) {
    const auto code = static_cast<std::int16_t>((i / 5000) % 2 == 0 ? 20000 : -20000);
    driven.step(code);
    quiet.step(0);
    ASSERT_EQ(driven.truth().x_free_m, quiet.truth().x_free_m) << "sample " << i;
    ASSERT_EQ(quiet.truth().x_actuated_m, 0.0) << "sample " << i;
    largest_push = std::max(largest_push, std::fabs(driven.truth().x_actuated_m));
  }
  // 1100 um/s^2 for 25 ms moves the mirror by ~0.1 um (a_act t^2 / 8 per half period).
  EXPECT_GT(largest_push, 1e-8);
}

TEST(SimCavity, StepDoesNotAllocate) {
  Cavity cav(CavityOptions{}, kSeed);
  g_allocations = 0;
  g_count_allocations = true;
  for (int i = 0; i < 100000; ++i) cav.step(static_cast<std::int16_t>(i % 1000));
  g_count_allocations = false;
  EXPECT_EQ(g_allocations.load(), 0);
}

TEST(SimCavity, TruthPositionIsWrappedToTheNearestResonance) {
  Cavity cav(CavityOptions{}, kSeed);
  const double half = cav.options().wavelength_m / 2.0;
  for (int i = 0; i < 200000; ++i) {
    cav.step(0);
    const auto& t = cav.truth();
    ASSERT_LE(std::fabs(t.x_m), half / 2.0 + 1e-18);
    ASSERT_NEAR(std::remainder(t.x_total_m - t.x_m, half), 0.0, 1e-15);
  }
}
