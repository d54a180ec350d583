// Passage detection and the velocity estimate on the kinematic test cavity (steady-state Airy
// and PDH responses), where every expected value follows from the closed forms of sim/airy.hpp.
//
// Covers: sub-sample crossing time, direction for both signs of H, the slope from two points
// slope_span apart centred on the crossing, the peak transmitted power, the hold-off against
// repeated crossings and a gap in the input.
#include <gtest/gtest.h>

#include <cmath>
#include <utility>

#include "lock/passage_detector.hpp"
#include "lock/planner.hpp"
#include "sim/airy.hpp"
#include "sim/kinematic_cavity.hpp"

namespace gl::lock {
namespace {

constexpr double kFs = 200e3;
constexpr double kH = 1e10;
constexpr double kTmax = 8.0;

PassageDetectorOptions detector_for(double pdh_gain) {
  PassageDetectorOptions o;
  o.threshold_V = 0.03 * kTmax;
  o.exit_V = 0.02 * kTmax;
  o.slope_span = 20;
  o.peak_window = 60;
  o.holdoff = 300;
  o.pdh_sign = pdh_gain > 0 ? 1 : -1;
  o.sample_rate_hz = kFs;
  return o;
}

struct Observed {
  bool crossed = false;
  bool measured = false;
  int crossings = 0;
  Passage at_crossing;
  Passage measured_passage;
  std::int64_t n_crossing = 0;
};

// Drives the detector with a constant-velocity passage crossing x = 0 at t_cross_s.
Observed pass(double v, double t_cross_s, double pdh_gain, double duration_s = 10e-3) {
  sim::KinematicCavityOptions c;
  c.pdh_gain_V_per_m = pdh_gain;
  c.trans_max_V = kTmax;
  c.x0_m = -v * t_cross_s;
  c.v0_m_s = v;
  sim::KinematicCavity cav(c);
  PassageDetector det(detector_for(pdh_gain));
  Observed out;
  const auto n_end = static_cast<std::int64_t>(duration_s * kFs);
  for (std::int64_t n = 0; n < n_end; ++n) {
    const auto s = cav.observe();
    const auto e = det.update(n, s.pdh_V, s.trans_V);
    if (e == PassageDetector::Event::kCrossing) {
      ++out.crossings;
      if (!out.crossed) {
        out.crossed = true;
        out.at_crossing = det.passage();
        out.n_crossing = n;
      }
    } else if (e == PassageDetector::Event::kMeasured && !out.measured) {
      out.measured = true;
      out.measured_passage = det.passage();
    }
    cav.advance(0.0);
  }
  return out;
}

// The slope the two-point rule must give on the steady-state PDH curve.
double expected_slope(double v, double pdh_gain, int span) {
  const auto m = sim::mirrors_for_finesse(500.0);
  const double norm = pdh_gain * 1064e-9 / (4 * M_PI) / sim::pdh_shape_slope(m);
  const double half_s = 0.5 * span / kFs;
  auto s = [&](double x) { return norm * sim::pdh_shape(sim::round_trip_phase(x, 1064e-9), m); };
  return (s(v * half_s) - s(-v * half_s)) / (2 * half_s);
}

TEST(PassageDetector, FindsTheCrossingToAFractionOfASample) {
  for (double t_cross : {2.0e-3, 2.0013e-3, 2.0037e-3}) {
    const Observed o = pass(2e-6, t_cross, kH);
    ASSERT_TRUE(o.crossed);
    EXPECT_NEAR(o.at_crossing.t_cross, t_cross * kFs, 0.01) << "t_cross=" << t_cross;
    EXPECT_EQ(o.crossings, 1);
    // Reported on the first sample at or after the crossing.
    EXPECT_GE(static_cast<double>(o.n_crossing), o.at_crossing.t_cross);
    EXPECT_LE(static_cast<double>(o.n_crossing) - o.at_crossing.t_cross, 1.0);
  }
}

// Samples lost (the loop stalled): a sign change across the gap is no crossing, and a passage
// half seen before it is forgotten. Without gap() the same samples make a crossing.
TEST(PassageDetector, ASignChangeAcrossAGapIsNoCrossing) {
  for (const bool told : {false, true}) {
    PassageDetector det(detector_for(kH));
    // In the window (lit), the PDH negative...
    for (std::int64_t n = 0; n < 10; ++n) det.update(n, -0.5, 0.5 * kTmax);
    if (told) det.gap();
    // ...and positive on the next sample fed (the controller's index is consecutive).
    const auto e = det.update(10, +0.5, 0.5 * kTmax);
    EXPECT_EQ(e == PassageDetector::Event::kCrossing, !told) << (told ? "after gap()" : "no gap");
    if (told) EXPECT_FALSE(det.measurement_pending());
  }
}

TEST(PassageDetector, ReportsTheDirectionForEitherSignOfTheOpticalGain) {
  for (double h : {kH, -kH}) {
    for (double v : {3e-6, -3e-6}) {
      const Observed o = pass(v, 2e-3, h);
      ASSERT_TRUE(o.crossed) << "H=" << h << " v=" << v;
      EXPECT_EQ(o.at_crossing.direction, v > 0 ? 1 : -1) << "H=" << h << " v=" << v;
    }
  }
}

TEST(PassageDetector, MeasuresTheTwoPointSlopeCentredOnTheCrossing) {
  for (double v : {0.3e-6, 1e-6, 4.5e-6, 10e-6}) {
    const Observed o = pass(v, 2.0021e-3, kH);
    ASSERT_TRUE(o.measured) << "v=" << v;
    const double expected = expected_slope(v, kH, 20);
    // Linear interpolation between samples bounds the error by the curvature over a sample.
    EXPECT_NEAR(o.measured_passage.slope_V_per_s, expected, 2e-3 * std::fabs(expected))
        << "v=" << v;
    // The steady-state response underestimates fast passages: the reason for Section 3's
    // correction on a real cavity.
    if (v >= 4e-6) {
      EXPECT_LT(o.measured_passage.slope_V_per_s, 0.95 * kH * v);
    }
    if (v <= 0.3e-6) {
      EXPECT_NEAR(o.measured_passage.slope_V_per_s, kH * v, 0.01 * kH * v);
    }
  }
}

TEST(PassageDetector, TakesThePeakOfThePassage) {
  const Observed o = pass(1e-6, 2.0025e-3, kH);
  ASSERT_TRUE(o.measured);
  // The sample nearest the crossing is half a sample (2.5 pm at 1 um/s) from resonance.
  const auto m = sim::mirrors_for_finesse(500.0);
  const double nearest = kTmax * sim::airy_normalised(sim::round_trip_phase(2.5e-12, 1064e-9), m);
  EXPECT_NEAR(o.measured_passage.t_peak_V, nearest, 1e-9);
  EXPECT_LE(o.measured_passage.t_peak_V, kTmax);
}

TEST(PassageDetector, IgnoresRepeatedCrossingsWithinTheHoldoff) {
  // A noisy slow crossing: add a small dither that makes the PDH cross zero several times.
  PassageDetector det(detector_for(kH));
  int crossings = 0;
  for (std::int64_t n = 0; n < 2000; ++n) {
    const double x = -1e-9 + 1e-12 * static_cast<double>(n);  // 0.2 um/s
    const double dither = 2e-12 * ((n % 2) ? 1.0 : -1.0);
    const double pdh = kH * (x + dither);
    const double trans = kTmax / (1 + (x / 0.53e-9) * (x / 0.53e-9));
    if (det.update(n, pdh, trans) == PassageDetector::Event::kCrossing) ++crossings;
  }
  EXPECT_EQ(crossings, 1);
}

// An abort resets the detector (reset()) while the ringing after a fast passage still crosses
// zero: those crossings inside the hold-off must not become new passages, and a crossing after
// it must.
TEST(PassageDetector, TheHoldoffSurvivesAReset) {
  PassageDetector det(detector_for(kH));
  const auto sample = [](std::int64_t n, int sign) {
    // A slow dithered crossing at n = 1000 (0.2 um/s), as in the test above, mirrored by sign.
    const double x = sign * (-1e-9 + 1e-12 * static_cast<double>(n % 2000));
    const double dither = 2e-12 * ((n % 2) ? 1.0 : -1.0);
    return std::pair{kH * (x + dither), kTmax / (1 + (x / 0.53e-9) * (x / 0.53e-9))};
  };
  std::int64_t first = -1;
  std::int64_t n = 0;
  for (; n < 1200 && first < 0; ++n) {
    const auto [pdh, trans] = sample(n, 1);
    if (det.update(n, pdh, trans) == PassageDetector::Event::kCrossing) first = n;
  }
  ASSERT_GE(first, 0);
  det.reset();  // what Controller::abort_attempt() does
  int within = 0;
  for (; n < first + 300; ++n) {  // the dither crosses zero again every few samples
    const auto [pdh, trans] = sample(n, 1);
    if (det.update(n, pdh, trans) == PassageDetector::Event::kCrossing) ++within;
  }
  EXPECT_EQ(within, 0) << "a crossing inside the hold-off after a reset";
  // After the hold-off the next crossing (2000 samples on, the other way) is a passage.
  int after = 0;
  for (; n < 4000; ++n) {
    const auto [pdh, trans] = sample(n, n < 2000 ? 1 : -1);
    if (det.update(n, pdh, trans) == PassageDetector::Event::kCrossing) ++after;
  }
  EXPECT_EQ(after, 1);
}

TEST(PassageDetector, DropsAMeasurementAcrossAGapInTheInput) {
  PassageDetector det(detector_for(kH));
  bool measured = false;
  for (std::int64_t n = 0; n < 1000; ++n) {
    if (n == 405) n += 3;  // three samples never arrive, right after the crossing
    const double x = -2e-9 + 5e-12 * static_cast<double>(n);
    const double trans = kTmax / (1 + (x / 0.53e-9) * (x / 0.53e-9));
    if (det.update(n, kH * x, trans) == PassageDetector::Event::kMeasured) measured = true;
  }
  EXPECT_FALSE(measured);
}

TEST(VelocityEstimate, IsExactForSlowSteadyStatePassages) {
  const Observed o = pass(0.2e-6, 2e-3, kH);
  ASSERT_TRUE(o.measured);
  const VelocityCalibration cal{kH, kTmax, 1.4, 1.0};
  const double v = cal.estimate(o.measured_passage.slope_V_per_s, o.measured_passage.t_peak_V);
  EXPECT_NEAR(v, 0.2e-6, 0.005 * 0.2e-6);
}

}  // namespace
}  // namespace gl::lock
