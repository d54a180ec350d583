// The two arithmetic paths of the simulated cavity (docs/simulator.md, Arithmetic): step() runs the
// fused multiply-add copy exactly when portable_arithmetic is off and it is available, and the
// two copies compute the same model: over seconds of the full model (seismic passages through
// resonance, an actuator drive, detector noise) they differ by rounding only, with the same ADC
// codes to within one code, while they are really two different computations.
#include <algorithm>
#include <cmath>
#include <cstdint>
#include <cstdlib>
#include <numbers>

#include <gtest/gtest.h>

#include "sim/cavity.hpp"

namespace {

using gl::sim::Cavity;
using gl::sim::CavityOptions;

// Independently of sim/cavity.cpp: the processor has FMA, and this build contracts a * b + c
// where FMA code may be generated (it does not at -O0, the sanitizer presets' Debug).
#if defined(__x86_64__) && defined(__GNUC__) && !defined(__clang__)
[[gnu::target("avx2,fma"), gnu::optimize("fp-contract=fast"), gnu::noinline]] double fma_probe(
    double a, double b, double c) {
  return a * b + c;
}
bool fused_arithmetic_available() {
  if (!__builtin_cpu_supports("avx2") || !__builtin_cpu_supports("fma")) return false;
  volatile double a = 1.0 + 0x1p-30, b = 1.0 - 0x1p-30, c = -1.0;
  return fma_probe(a, b, c) == -0x1p-60;
}
#else
bool fused_arithmetic_available() { return false; }
#endif

TEST(SimArithmetic, FusedPathRunsExactlyWhenAllowedAndAvailable) {
  CavityOptions o;
  EXPECT_EQ(Cavity(o, 1).fused_multiply_add(), fused_arithmetic_available());
  o.portable_arithmetic = true;
  EXPECT_FALSE(Cavity(o, 1).fused_multiply_add());
}

TEST(SimArithmetic, FusedAndPortablePathsDifferByRoundingOnly) {
  if (!fused_arithmetic_available()) {
    GTEST_SKIP() << "no fused path here (no FMA, or an unoptimised build): one path only";
  }
  const CavityOptions o;  // the full model: seismic motion, detector noise, converters
  constexpr std::uint64_t kSeed = 4242;
  CavityOptions po = o;
  po.portable_arithmetic = true;
  Cavity fused(o, kSeed);
  Cavity portable(po, kSeed);
  ASSERT_TRUE(fused.fused_multiply_add());

  // 2 s, with a 37 Hz drive of a quarter of the DAC range so that the actuator, the coil driver
  // and the suspension all carry signal; the seismic motion sweeps the length through several
  // resonances in that time.
  const double fs = o.sample_rate_hz;
  const auto n = static_cast<long>(2.0 * fs);
  const double lambda = o.wavelength_m;
  double max_dx = 0.0, max_dtrans = 0.0, max_dpdh = 0.0, max_trans = 0.0, max_pdh = 0.0;
  int max_dcode = 0;
  long code_diffs = 0, resonances = 0, bit_diffs = 0;
  double last_x = fused.truth().x_m;
  for (long i = 0; i < n; ++i) {
    const double t = static_cast<double>(i) / fs;
    const auto dac = static_cast<std::int16_t>(
        std::lround(8192.0 * std::sin(2.0 * std::numbers::pi * 37.0 * t)));
    const gl::sim::AdcFrame a = fused.step(dac);
    const gl::sim::AdcFrame b = portable.step(dac);
    const int dcode = std::max(std::abs(a.pdh - b.pdh), std::abs(a.trans - b.trans));
    max_dcode = std::max(max_dcode, dcode);
    code_diffs += dcode != 0;
    const auto& sa = fused.signals();
    const auto& sb = portable.signals();
    const double x = fused.truth().x_total_m;
    max_dx = std::max(max_dx, std::fabs(x - portable.truth().x_total_m));
    max_dtrans = std::max(max_dtrans, std::fabs(sa.trans_power_W - sb.trans_power_W));
    max_dpdh = std::max(max_dpdh, std::fabs(sa.pdh_error_W - sb.pdh_error_W));
    max_trans = std::max(max_trans, std::fabs(sa.trans_power_W));
    max_pdh = std::max(max_pdh, std::fabs(sa.pdh_error_W));
    bit_diffs += sa.pdh_V != sb.pdh_V;
    const double xw = fused.truth().x_m;
    resonances += (last_x < 0.0) != (xw < 0.0) && std::fabs(xw - last_x) < 0.25 * lambda;
    last_x = xw;
  }
  // The run covers what the model is for: passages through resonance with signal on every
  // detector.
  EXPECT_GE(resonances, 2);
  EXPECT_GT(max_trans, 0.1 * fused.analytic_trans_max_V() / o.trans_gain_V_per_W);
  // Really two computations: the detector voltages differ in their last bits.
  EXPECT_GT(bit_diffs, n / 2);
  // Rounding only: one rounding is 1.1e-16 relative. The length (the suspension's recursion,
  // the seismic samples inside a hold block) differs by a few tens of ulp of x (~1e-20 m, 1e-13
  // rad of phase); the stored phasor random-walks by ~1e-16 rad per sample in each path
  // (cavity.hpp), and the finesse amplifies phase differences in the fields by ~2F/pi = 300.
  // The bounds leave a factor of at least 30 to that and sit 3e4 times below one ADC code
  // (3e-5 of the range): the length to 1e-11 rad of phase, the optical signals to 1e-9 of
  // their peaks, the codes to one code.
  EXPECT_LT(max_dx * 4.0 * std::numbers::pi / lambda, 1e-11);
  EXPECT_LT(max_dtrans, 1e-9 * max_trans);
  EXPECT_LT(max_dpdh, 1e-9 * max_pdh);
  EXPECT_LE(max_dcode, 1);
  EXPECT_LE(code_diffs, n / 100000);
}

// prepare_next() also runs outside step() (set_input_enabled(), the imposed-motion calls): it
// must run in step()'s arithmetic there too, or a call that changes nothing would change the
// rounding of the samples after it.
TEST(SimArithmetic, ANoOpCallBetweenStepsLeavesTheRunBitForBit) {
  for (const bool portable : {false, true}) {
    CavityOptions o;
    o.portable_arithmetic = portable;
    Cavity a(o, 99), b(o, 99);
    for (int i = 0; i < 50000; ++i) {
      if (i == 20000) b.set_input_enabled(true);  // on already: changes nothing
      const gl::sim::AdcFrame fa = a.step(static_cast<std::int16_t>(i % 7 * 300));
      const gl::sim::AdcFrame fb = b.step(static_cast<std::int16_t>(i % 7 * 300));
      ASSERT_EQ(fa.pdh, fb.pdh) << "sample " << i << (portable ? " portable" : " fused");
      ASSERT_EQ(a.signals().pdh_V, b.signals().pdh_V) << "sample " << i;
      ASSERT_EQ(a.signals().trans_power_W, b.signals().trans_power_W) << "sample " << i;
    }
  }
}

}  // namespace
