// The detectors' scale tracked as the cavity runs (lock/scale_tracker.hpp), driven directly with
// synthetic measurements whose answers are known in closed form: a passage of known rise, peak
// and slope under rise curves of a simple form gives T_max and H, combined with the prior as two
// Gaussian estimates; repeated measurements shrink the variance as 1 / (1/p0 + N/r); an outlier
// is refused, three in a row move the level, a level beyond the plausible range never does; the
// offsets come from the darkest block between two carrier passages of one direction and from
// no other stretch; the locked transmission's regression on the PDH signal squared gives the
// line's top exactly; the calibration line measures the loop's gain against the model's plant.
// Also the rise the passage detector measures on a sampled Lorentzian.
#include <gtest/gtest.h>

#include <cmath>
#include <complex>
#include <numbers>

#include "lock/options.hpp"
#include "lock/passage_detector.hpp"
#include "lock/scale_tracker.hpp"

namespace gl::lock {
namespace {

constexpr double kFs = 200e3;
constexpr double kTcfg = 6.0;     // configured T_max [V]
constexpr double kHcfg = 1e10;    // configured H [V/m]
constexpr double kRise_s = 5e-4;  // the synthetic passages' rise

// Rise curves of a simple form: T_pk / T_max = exp(-0.1 + 0.05 u), v = 1 um/s (1 ms / rise),
// u = ln(rise / 1 ms); a flat first-passage velocity curve (correction 1: v = slope / H).
ControllerOptions options() {
  ControllerOptions o;
  o.sample_rate_hz = kFs;
  o.trans_max_V = kTcfg;
  o.pdh_gain_V_per_m = kHcfg;
  RiseCurve r;
  r.ratio[0] = -0.1;
  r.ratio[1] = 0.05;
  r.speed[0] = std::log(1e-6);
  r.speed[1] = -1.0;
  r.u_lo = -4.0;
  r.u_hi = 1.0;
  set_rise_curve(o, r);
  VelocityCurve flat;
  flat.t_lo = -10.0;
  flat.t_hi = 2.0;
  set_first_passage_curve(o, flat);
  o.line_amplitude_V = 0.02;
  o.line_average_s = 0.1;
  return o;
}

double ratio_at(double rise_s) { return std::exp(-0.1 + 0.05 * std::log(rise_s / 1e-3)); }
double speed_at(double rise_s) { return 1e-6 * 1e-3 / rise_s; }

// A passage through a cavity whose T_max and H are these, with the synthetic curves' rise.
Passage passage(double t_max, double h, int direction = 1, double rise_s = kRise_s) {
  Passage p;
  p.direction = direction;
  p.rise_samples = rise_s * kFs;
  p.t_peak_V = t_max * ratio_at(rise_s);
  p.slope_V_per_s = direction * h * speed_at(rise_s);
  return p;
}

ScaleTracker tracker(const ControllerOptions& o) {
  ScaleTracker t;
  t.configure(o, 300.0, 0.0, 0.0, false);
  return t;
}

// Two Gaussian estimates, the prior x0 (variance p0) and the measurement z (r): the posterior.
double combined(double x0, double p0, double z, double r) { return (x0 * r + z * p0) / (p0 + r); }

TEST(ScaleTracker, APassageMeasuresTmaxAndHWhateverTheLightLevel) {
  const ControllerOptions o = options();
  ScaleTracker t = tracker(o);
  EXPECT_EQ(t.state().trans_max_source, ScaleSource::kConfigured);
  const double t_true = 0.7 * kTcfg, h_true = 1.3 * kHcfg;
  const Passage p = passage(t_true, h_true);
  ASSERT_EQ(t.passage(0, p, true), PassageCheck::kMeasured);
  // In the logarithm, the prior (trans_max_error) against one passage: rise_error, and what the
  // offsets' prior error (offset_error_V) does to its peak and to its crossing's time.
  const double offsets = std::pow(o.offset_error_V / p.t_peak_V, 2) +
                         std::pow(o.offset_error_V / (std::fabs(p.slope_V_per_s) * kRise_s), 2);
  const double p0 = o.trans_max_error * o.trans_max_error,
               r = o.rise_error * o.rise_error + offsets;
  EXPECT_NEAR(std::log(t.state().trans_max_V), combined(std::log(kTcfg), p0, std::log(t_true), r),
              1e-12);
  // H: the slope over the rise's speed, weighed by velocity_error, rise_error and the free
  // motion's acceleration over the rise.
  const double v = speed_at(kRise_s);
  const double rh = r + o.velocity_error * o.velocity_error +
                    std::pow(o.free_accel_m_s2 * kRise_s / v, 2);  // r has the offsets' term
  const double ph = o.pdh_gain_error * o.pdh_gain_error;
  EXPECT_NEAR(std::log(t.state().pdh_gain_V_per_m),
              combined(std::log(kHcfg), ph, std::log(h_true), rh), 1e-12);
  EXPECT_EQ(t.state().trans_max_source, ScaleSource::kPassages);
  EXPECT_EQ(t.state().pdh_gain_source, ScaleSource::kPassages);
  // The servo's input is scaled by the configured gain over the tracked one.
  EXPECT_NEAR(t.servo_gain(), kHcfg / t.state().pdh_gain_V_per_m, 1e-12);
}

TEST(ScaleTracker, RepeatedMeasurementsShrinkTheVarianceAsTheirNumber) {
  ControllerOptions o = options();
  o.scale_walk = 1e-6;      // no walk to speak of between them
  o.offset_error_V = 1e-5;  // offsets known: the rise's error alone
  ScaleTracker t = tracker(o);
  const int n = 12;
  for (int i = 0; i < n; ++i) t.passage(i, passage(kTcfg, kHcfg), true);
  const double p0 = o.trans_max_error * o.trans_max_error, r = o.rise_error * o.rise_error;
  const double expected = 1.0 / (1.0 / p0 + n / r);
  EXPECT_NEAR(t.state().trans_max_sigma * t.state().trans_max_sigma, expected, 1e-3 * expected);
  EXPECT_EQ(t.state().passages, static_cast<std::uint64_t>(n));
}

TEST(ScaleTracker, AnOutlierIsRefusedThreeInARowMoveTheLevelAnImplausibleOneNever) {
  ScaleTracker t = tracker(options());
  for (int i = 0; i < 5; ++i) t.passage(i, passage(kTcfg, kHcfg), true);
  const double settled = t.state().trans_max_V;
  EXPECT_EQ(t.passage(10, passage(1.5 * kTcfg, kHcfg), true), PassageCheck::kInconsistent);
  EXPECT_EQ(t.passage(11, passage(1.5 * kTcfg, kHcfg), true), PassageCheck::kInconsistent);
  EXPECT_EQ(t.state().trans_max_V, settled);
  EXPECT_EQ(t.passage(12, passage(1.5 * kTcfg, kHcfg), true), PassageCheck::kMeasured);
  EXPECT_NEAR(t.state().trans_max_V / (1.5 * kTcfg), 1.0, 1e-3) << "the level moved";
  // A sideband's resonance: its peak, for its rise, says a T_max 40 times lower. Never taken.
  for (int i = 0; i < 6; ++i) {
    EXPECT_EQ(t.passage(20 + i, passage(1.5 * kTcfg / 40.0, kHcfg), true),
              PassageCheck::kInconsistent);
  }
  EXPECT_NEAR(t.state().trans_max_V / (1.5 * kTcfg), 1.0, 1e-3);
  EXPECT_EQ(t.state().refused, 8U);
}

TEST(ScaleTracker, NothingIsTakenFromAPassageAForceTouchedOrThatClipped) {
  ScaleTracker t = tracker(options());
  EXPECT_EQ(t.passage(0, passage(4.0, kHcfg), false), PassageCheck::kNotMeasured);
  Passage clipped = passage(4.0, kHcfg);
  clipped.clipped = true;
  EXPECT_EQ(t.passage(1, clipped, true), PassageCheck::kNotMeasured);
  Passage no_rise = passage(4.0, kHcfg);
  no_rise.rise_samples = NAN;
  EXPECT_EQ(t.passage(2, no_rise, true), PassageCheck::kNotMeasured);
  EXPECT_EQ(t.state().trans_max_V, kTcfg);
  ControllerOptions off = options();
  off.track_scale = false;
  ScaleTracker u = tracker(off);
  EXPECT_EQ(u.passage(0, passage(4.0, kHcfg), true), PassageCheck::kNotMeasured);
  EXPECT_EQ(u.servo_gain(), 1.0);
}

// Dark stretches: the darkest 64-sample block between two carrier passages in one direction.
TEST(ScaleTracker, OffsetsComeFromTheDarkestBlockBetweenPassagesOfOneDirection) {
  ScaleTracker t = tracker(options());
  std::int64_t n = 0;
  const auto dark = [&](int blocks, double trans, double pdh) {
    for (int i = 0; i < blocks * ScaleTracker::kDarkBlock; ++i)
      t.dark_sample(n++, pdh, trans, true);
  };
  t.passage(n, passage(kTcfg, kHcfg, +1), false);  // a carrier passage: the first direction
  dark(10, 0.020, 0.003);
  dark(3, 0.012, 0.002);  // the anti-resonance: the darkest
  dark(10, 0.020, 0.003);
  t.passage(n, passage(kTcfg, kHcfg, -1), false);  // turned round: nothing taken
  EXPECT_EQ(t.state().darks, 0U);
  EXPECT_EQ(t.state().trans_offset_V, 0.0);
  dark(10, 0.020, 0.003);
  dark(2, 0.012, 0.002);
  t.dark_sample(n++, 0.0, 5.0, false);  // a bump that is not dark splits no block's count
  dark(10, 0.020, 0.003);
  t.passage(n, passage(kTcfg, kHcfg, -1), false);  // through to the next resonance
  EXPECT_EQ(t.state().darks, 1U);
  // The prior (offset_error_V around 0, walked for n samples by scale_walk x offset_error_V per
  // sqrt(s)) against the block (2e-4 of the span).
  const ControllerOptions o = options();
  const double p0 = o.offset_error_V * o.offset_error_V +
                    std::pow(o.scale_walk * o.offset_error_V, 2) * static_cast<double>(n) / kFs;
  const double r = std::pow(2e-4 * kTcfg, 2);
  EXPECT_NEAR(t.state().trans_offset_V, combined(0.0, p0, 0.012, r), 1e-12);
  EXPECT_NEAR(t.state().pdh_offset_V, combined(0.0, p0, 0.002, r), 1e-12);
  // A sideband's small peak is no carrier passage: it neither ends nor starts a stretch.
  dark(5, 0.015, 0.0025);
  Passage sideband = passage(kTcfg, kHcfg, +1);
  sideband.t_peak_V = 0.03 * kTcfg;
  t.passage(n, sideband, false);
  dark(5, 0.015, 0.0025);
  t.passage(n, passage(kTcfg, kHcfg, -1), false);
  EXPECT_EQ(t.state().darks, 2U);
}

// Locked: T = S (1 - k e^2) over a spread of e. The mean of T is below S; the regression's
// intercept is S.
TEST(ScaleTracker, TheLockGivesTheLinesTopCorrectedForTheResidualMotion) {
  ControllerOptions o = options();
  o.line_amplitude_V = 0.0;
  ScaleTracker t = tracker(o);
  const double s = 4.5, k = 0.05;
  std::int64_t n = 0;
  const int settle = static_cast<int>(ScaleTracker::kLockSettle_s * kFs);
  double sum_t = 0.0;
  for (int i = 0; i < settle + ScaleTracker::kLockChunk; ++i) {
    const double e = 0.3 * std::sin(0.0137 * i);  // up to 0.45 % below the top
    const double trans = s * (1.0 - k * e * e);
    if (i >= settle) sum_t += trans;
    t.locked_sample(n++, e, trans, false, 0.0, 0.0);
  }
  EXPECT_LT(sum_t / ScaleTracker::kLockChunk, s * (1.0 - 1e-3)) << "the test needs a spread";
  EXPECT_NEAR(t.state().trans_max_V / s, 1.0, 1e-7);
  EXPECT_EQ(t.state().trans_max_source, ScaleSource::kLock);
  // A chunk in which the transmission falls by more than 2 % (a lock being lost) is refused.
  for (int i = 0; i < ScaleTracker::kLockChunk; ++i) {
    t.locked_sample(n++, 0.0, i < 1000 ? s : 0.9 * s, false, 0.0, 0.0);
  }
  EXPECT_EQ(t.state().lock_chunks, 1U);
  EXPECT_NEAR(t.state().trans_max_V / s, 1.0, 1e-7);
}

// The line: the output u = line + servo, the servo's part -c times the line (a loop of gain
// c / (1 - c) at the line), and e = rho P u with P the model's plant there. The tracker measures
// |rho| (as the actuator's ratio, H being as configured), arg rho, and the loop's gain.
TEST(ScaleTracker, TheLineMeasuresTheLoopsGainAgainstTheModel) {
  const ControllerOptions o = options();
  const double f = 300.0;
  const std::complex<double> plant = std::polar(0.8, 2.2), rho = std::polar(0.93, 0.05);
  const double c = 0.4;
  const double w = 2.0 * std::numbers::pi * f / kFs;
  const std::complex<double> zr = rho * plant;
  ScaleTracker u;
  u.configure(o, f, plant.real(), plant.imag(), false);
  // The line starts once the lock has settled, at phase 0: A sin(w (n - start)).
  const auto start = static_cast<std::int64_t>(ScaleTracker::kLockSettle_s * kFs);
  for (std::int64_t n = 0; n < static_cast<std::int64_t>(0.6 * kFs); ++n) {
    const double line = u.line_command(n);
    const double phase = w * static_cast<double>(n - start);
    const double out = (1.0 - c) * line;
    // e = Im{zr (1 - c) A e^{i phase}}: the steady response to the output's sine.
    const double e =
        n >= start ? (1.0 - c) * o.line_amplitude_V * std::imag(zr * std::polar(1.0, phase)) : 0.0;
    u.locked_sample(n, e, 5.0, false, -c * line, out);
  }
  ASSERT_GE(u.state().lines, 1U);
  EXPECT_NEAR(u.state().actuator_ratio, std::abs(rho), 2e-3);
  EXPECT_NEAR(u.state().line_phase_deg, std::arg(rho) * 180.0 / std::numbers::pi, 0.2);
  EXPECT_NEAR(u.state().loop_gain_at_line, c / (1.0 - c), 1e-6);
  EXPECT_EQ(u.state().actuator_source, ScaleSource::kLine);
}

TEST(ScaleTracker, ForgetGoesBackToTheConfigurationAndRestoreTakesKeptValues) {
  const ControllerOptions o = options();
  ScaleTracker t = tracker(o);
  t.passage(0, passage(4.0, 1.2e10), true);
  TrackedScale kept = t.state();
  t.forget(10);
  EXPECT_EQ(t.state().trans_max_V, kTcfg);
  EXPECT_EQ(t.state().pdh_gain_V_per_m, kHcfg);
  EXPECT_EQ(t.state().trans_max_source, ScaleSource::kConfigured);
  t.restore(kept, 20);
  EXPECT_NEAR(t.state().trans_max_V, kept.trans_max_V, 1e-12);
  EXPECT_NEAR(t.state().pdh_gain_V_per_m, kept.pdh_gain_V_per_m, 1e-2);
  EXPECT_NEAR(t.state().trans_max_sigma, kept.trans_max_sigma, 1e-12);
  EXPECT_EQ(t.state().trans_max_source, ScaleSource::kRestored);
}

TEST(ScaleTracker, WarnsOfADriftBeyondScaleWarnAndOfAClippedLock) {
  ScaleTracker t = tracker(options());
  t.passage(0, passage(0.8 * kTcfg, kHcfg), true);
  EXPECT_EQ(t.state().warnings, 0) << "20 % is within scale_warn (25 %)";
  t.forget(1);
  t.passage(2, passage(0.7 * kTcfg, kHcfg), true);
  EXPECT_EQ(t.state().warnings, scale_warning::kDrift);
  t.set_clip_level(4.0);
  EXPECT_EQ(t.state().warnings, scale_warning::kDrift | scale_warning::kClipping);
}

// A sampled Lorentzian of half width w samples, its PDH crossing at its centre: the rise from
// half its peak to the crossing is w.
TEST(PassageDetectorRise, IsTheHalfWidthOfAQuasiStaticPassage) {
  for (const double w : {12.5, 40.0, 333.3}) {
    PassageDetectorOptions d;
    d.threshold_V = 0.3;
    d.exit_V = 0.2;
    d.holdoff = 10;
    d.peak_window = 60;
    PassageDetector det(d);
    const double centre = 3000.37, peak = 5.0;
    bool measured = false;
    for (std::int64_t n = 0; n < 6000 && !measured; ++n) {
      const double x = (static_cast<double>(n) - centre) / w;
      const double trans = peak / (1.0 + x * x);
      measured = det.update(n, 0.01 * (static_cast<double>(n) - centre), trans) ==
                 PassageDetector::Event::kMeasured;
    }
    ASSERT_TRUE(measured) << "w " << w;
    EXPECT_NEAR(det.passage().rise_samples, w, 2e-3 * w) << "w " << w;
    EXPECT_FALSE(det.passage().clipped);
  }
}

}  // namespace
}  // namespace gl::lock
