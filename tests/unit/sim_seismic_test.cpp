// The seismic free-motion model (sim/seismic.hpp), its random numbers (sim/rng.hpp: Gaussian
// moments and tails, the block generator equal to the one-at-a-time one) and the
// residual study (sim/residual_study.hpp): the Welch ASD of a long record matches the design
// curve, the rms of displacement, velocity and acceleration match the design's integrals, v and
// a are the derivatives of x, the held-noise blocks are the exact discretisation at the noise
// rate and lie on the exact solution inside, a seed reproduces a run bit for bit, and the residual
// study reports R2 ~ dt^1.5 at short dt. The spectral tests run the model at 1 kHz: the shaping
// filter is discretised exactly for any rate, so the design (rate-independent) is what is tested.
#include <algorithm>
#include <cmath>
#include <limits>
#include <numbers>
#include <vector>

#include <gtest/gtest.h>

#include "sim/cavity_options.hpp"
#include "sim/residual_study.hpp"
#include "sim/rng.hpp"
#include "sim/seismic.hpp"
#include "sim/spectrum.hpp"

namespace {

using gl::sim::SeismicModel;
using gl::sim::SeismicParams;

constexpr std::uint64_t kSeed = 20240601;
constexpr double kTwoPi = 2.0 * std::numbers::pi;

// Integral of (2 pi f)^(2k) ASD^2 over log-spaced frequencies (trapezoid on ln f).
double design_moment(const SeismicModel& m, int k) {
  const int n = 200000;
  const double l0 = std::log(1e-5), l1 = std::log(1e4);
  double sum = 0.0;
  for (int i = 0; i <= n; ++i) {
    const double f = std::exp(l0 + (l1 - l0) * i / n);
    const double w = (i == 0 || i == n) ? 0.5 : 1.0;
    const double a = m.design_asd_m_rtHz(f);
    sum += w * a * a * std::pow(kTwoPi * f, 2 * k) * f;
  }
  return sum * (l1 - l0) / n;
}

}  // namespace

TEST(SimRng, NormalDeviatesHaveGaussianMomentsAndTails) {
  gl::sim::Xoshiro256ss g(kSeed);
  const int n = 2000000;
  double s1 = 0, s2 = 0, s4 = 0;
  int beyond3 = 0;
  for (int i = 0; i < n; ++i) {
    const double z = gl::sim::standard_normal(g);
    s1 += z;
    s2 += z * z;
    s4 += z * z * z * z;
    if (std::fabs(z) > 3.0) ++beyond3;
  }
  EXPECT_NEAR(s1 / n, 0.0, 5.0 / std::sqrt(n)) << "seed " << kSeed;
  EXPECT_NEAR(s2 / n, 1.0, 5.0 * std::sqrt(2.0 / n)) << "seed " << kSeed;
  EXPECT_NEAR(s4 / n, 3.0, 5.0 * std::sqrt(96.0 / n)) << "seed " << kSeed;
  // P(|z| > 3) = 0.0026998.
  EXPECT_NEAR(static_cast<double>(beyond3) / n, 0.0026998, 5.0 * std::sqrt(0.0027 / n))
      << "seed " << kSeed;
}

TEST(SimRng, NormalStreamDrawsTheSequenceOfStandardNormalBitForBit) {
  // The block generator only changes when deviates are drawn, not which: past several block
  // boundaries, with single and paired draws mixed so that pairs also straddle a boundary.
  gl::sim::Xoshiro256ss g(kSeed, 3);
  gl::sim::NormalStream s(kSeed, 3);
  for (int i = 0; i < 5 * gl::sim::NormalStream::kBlock; ++i) {
    if (i % 7 == 3) {
      const auto p = s.next2();
      ASSERT_EQ(p[0], gl::sim::standard_normal(g)) << "draw " << i;
      ASSERT_EQ(p[1], gl::sim::standard_normal(g)) << "draw " << i;
    } else {
      ASSERT_EQ(s.next(), gl::sim::standard_normal(g)) << "draw " << i;
    }
  }
}

TEST(SimSeismic, DesignRmsEqualsIntegralsOfTheDesignAsd) {
  const SeismicModel m(SeismicParams{}, 1000.0, kSeed);
  EXPECT_NEAR(std::sqrt(design_moment(m, 0)) / m.design_rms_x_m(), 1.0, 2e-3);
  EXPECT_NEAR(std::sqrt(design_moment(m, 1)) / m.design_rms_v_m_s(), 1.0, 2e-3);
  EXPECT_NEAR(std::sqrt(design_moment(m, 2)) / m.design_rms_a_m_s2(), 1.0, 2e-3);
  EXPECT_NEAR(m.design_rms_v_m_s(), SeismicParams{}.velocity_rms_m_s, 1e-12);
}

TEST(SimSeismic, WelchAsdMatchesTheDesignCurveWithin10Percent) {
  const double fs = 1000.0;
  SeismicModel m(SeismicParams{}, fs, kSeed);
  const int seg = 1 << 17;
  std::vector<double> x(static_cast<std::size_t>(seg) * 40);
  for (auto& xi : x) xi = m.next();
  const gl::sim::Psd psd = gl::sim::welch(x, fs, seg);
  ASSERT_GE(psd.segments, 75);
  // Average over bands of 1/4 decade from 0.1 Hz to 100 Hz: ~80 segments x >= 10 bins give a
  // relative PSD scatter below 4 %; tolerance 10 % in ASD.
  for (double f0 = 0.1; f0 < 100.0; f0 *= std::pow(10.0, 0.25)) {
    const double f1 = f0 * std::pow(10.0, 0.25);
    double est = 0, des = 0;
    int bins = 0;
    for (std::size_t k = 1; k < psd.f_hz.size(); ++k) {
      if (psd.f_hz[k] < f0 || psd.f_hz[k] >= f1) continue;
      est += psd.psd[k];
      const double a = m.design_asd_m_rtHz(psd.f_hz[k]);
      des += a * a;
      ++bins;
    }
    ASSERT_GE(bins, 10);
    EXPECT_NEAR(std::sqrt(est / des), 1.0, 0.10) << "band " << f0 << " Hz, seed " << kSeed;
  }
}

TEST(SimSeismic, RecordRmsMatchesTheDesignRms) {
  const double fs = 1000.0;
  SeismicModel m(SeismicParams{}, fs, kSeed);
  const int n = 3000000;  // 3000 s, ~120 correlation times of the 0.25 Hz, Q 10 microseism
  double sx = 0, sv = 0, sa = 0;
  for (int i = 0; i < n; ++i) {
    m.next();
    sx += m.state().x_m * m.state().x_m;
    sv += m.state().v_m_s * m.state().v_m_s;
    sa += m.state().a_m_s2 * m.state().a_m_s2;
  }
  // Statistical scatter of an rms over ~120 independent stretches: ~6 %; tolerance 3 sigma.
  EXPECT_NEAR(std::sqrt(sx / n) / m.design_rms_x_m(), 1.0, 0.18) << "seed " << kSeed;
  EXPECT_NEAR(std::sqrt(sv / n) / m.design_rms_v_m_s(), 1.0, 0.18) << "seed " << kSeed;
  EXPECT_NEAR(std::sqrt(sa / n) / m.design_rms_a_m_s2(), 1.0, 0.10) << "seed " << kSeed;
}

TEST(SimSeismic, VelocityAndAccelerationAreDerivativesOfDisplacement) {
  const double fs = 200e3;
  SeismicModel m(SeismicParams{}, fs, kSeed);
  std::vector<SeismicModel::State> s(20001);
  for (auto& si : s) {
    m.next();
    si = m.state();
  }
  for (std::size_t i = 1; i + 1 < s.size(); i += 997) {
    const double v_fd = (s[i + 1].x_m - s[i - 1].x_m) * fs / 2.0;
    EXPECT_NEAR(v_fd, s[i].v_m_s, 1e-6 * m.design_rms_v_m_s());
    const double a_fd = (s[i + 1].v_m_s - s[i - 1].v_m_s) * fs / 2.0;
    // a is Brownian-like at short times (jerk white), so its central difference is rougher.
    EXPECT_NEAR(a_fd, s[i].a_m_s2, 1e-2 * m.design_rms_a_m_s2());
  }
}

TEST(SimSeismic, SameSeedReproducesTheRunBitForBit) {
  SeismicModel a(SeismicParams{}, 200e3, kSeed);
  SeismicModel b(SeismicParams{}, 200e3, kSeed);
  SeismicModel c(SeismicParams{}, 200e3, kSeed + 1);
  bool differs = false;
  for (int i = 0; i < 100000; ++i) {
    const double xa = a.next();
    ASSERT_EQ(xa, b.next()) << "sample " << i;
    differs |= xa != c.next();
  }
  EXPECT_TRUE(differs);
}

// The noise is held over `hold` samples: the states at the block boundaries are exactly those
// of the model discretised at the noise rate (same seed, same matrices, same deviates).
TEST(SimSeismic, BlockBoundariesAreTheExactDiscretisationAtTheNoiseRate) {
  SeismicParams p;
  p.noise_rate_hz = 20e3;
  SeismicModel fast(p, 200e3, kSeed);
  SeismicModel slow(p, 20e3, kSeed);
  ASSERT_EQ(fast.hold(), 10);
  ASSERT_EQ(slow.hold(), 1);
  for (int block = 0; block < 20000; ++block) {
    ASSERT_EQ(fast.state().x_m, slow.state().x_m) << "block " << block;
    ASSERT_EQ(fast.state().v_m_s, slow.state().v_m_s) << "block " << block;
    ASSERT_EQ(fast.state().a_m_s2, slow.state().a_m_s2) << "block " << block;
    for (int k = 0; k < fast.hold(); ++k) fast.next();
    slow.next();
  }
}

// Inside a block the input is constant and the motion analytic: the samples must lie on the
// exact solution through the two boundary states. The quintic Hermite interpolant of (x, v, a)
// at the boundaries is that solution to |x^(6)| T^6 / 46080, far below hold_error_bound(); the
// cubic one of (v, a) to |x^(5)| T^4 / 384, which is 7 % of the v bound at this hold (the
// bound is x^(5) (39/40 T)^4 / 24): hence 1.1 times the bound for v. Plus the rounding of x
// and v themselves.
TEST(SimSeismic, SamplesInsideABlockLieOnTheExactHeldInputSolution) {
  SeismicParams p;
  p.noise_rate_hz = 5e3;  // long blocks (40 samples): the largest truncation
  const double fs = 200e3;
  SeismicModel fast(p, fs, kSeed);
  SeismicModel slow(p, fs / fast.hold(), kSeed);
  const double t_block = fast.hold() / fs;
  const auto bound = fast.hold_error_bound();
  ASSERT_GT(bound.x_m, 0.0);
  double worst_x = 0.0, worst_v = 0.0;
  for (int block = 0; block < 2000; ++block) {
    const SeismicModel::State s0 = slow.state();
    slow.next();
    const SeismicModel::State s1 = slow.state();
    for (int k = 1; k < fast.hold(); ++k) {
      fast.next();
      const double s = static_cast<double>(k) / fast.hold();
      const double s2 = s * s, s3 = s2 * s, s4 = s3 * s, s5 = s4 * s;
      const double T = t_block;
      const double hx = s0.x_m * (1 - 10 * s3 + 15 * s4 - 6 * s5) +
                        T * s0.v_m_s * (s - 6 * s3 + 8 * s4 - 3 * s5) +
                        T * T * s0.a_m_s2 * 0.5 * (s2 - 3 * s3 + 3 * s4 - s5) +
                        s1.x_m * (10 * s3 - 15 * s4 + 6 * s5) +
                        T * s1.v_m_s * (-4 * s3 + 7 * s4 - 3 * s5) +
                        T * T * s1.a_m_s2 * 0.5 * (s3 - 2 * s4 + s5);
      const double hv = s0.v_m_s * (1 - 3 * s2 + 2 * s3) + T * s0.a_m_s2 * (s - 2 * s2 + s3) +
                        s1.v_m_s * (3 * s2 - 2 * s3) + T * s1.a_m_s2 * (s3 - s2);
      const double ex = std::fabs(fast.state().x_m - hx);
      const double ev = std::fabs(fast.state().v_m_s - hv);
      const double round_x = 16.0 * std::numeric_limits<double>::epsilon() * std::fabs(s0.x_m);
      const double round_v =
          16.0 * std::numeric_limits<double>::epsilon() * fast.design_rms_v_m_s();
      ASSERT_LE(ex, bound.x_m + round_x) << "block " << block << " sample " << k;
      ASSERT_LE(ev, 1.1 * bound.v_m_s + round_v) << "block " << block << " sample " << k;
      worst_x = std::max(worst_x, ex);
      worst_v = std::max(worst_v, ev);
    }
    fast.next();  // the boundary: exact (BlockBoundariesAreTheExactDiscretisationAtTheNoiseRate)
    ASSERT_EQ(fast.state().x_m, s1.x_m) << "block " << block;
  }
  // The polynomial is not a straight line: a linear interpolation between the boundaries would
  // be off by ~a T^2 / 8 (1e-15 m here), far beyond the bound.
  EXPECT_LT(worst_x, 1e-3 * fast.design_rms_a_m_s2() * t_block * t_block / 8.0);
  EXPECT_LT(worst_v, 1e-3 * fast.design_rms_a_m_s2() * t_block);
}

// At the default noise rate the truncation is below the rounding of x itself (and far below
// anything the optics can see: 1e-12 rad of phase would be 1e-19 m), and below 1e-6 of the rms
// velocity and acceleration, four orders under what the estimator resolves (about 1 %). The
// actual errors inside a block are checked against the bound by
// SamplesInsideABlockLieOnTheExactHeldInputSolution.
TEST(SimSeismic, DefaultHoldTruncationIsBelowTheRoundingOfTheMotion) {
  const SeismicModel m(SeismicParams{}, 200e3, kSeed);
  EXPECT_EQ(m.hold(), 10);
  const auto b = m.hold_error_bound();
  EXPECT_LT(b.x_m, std::numeric_limits<double>::epsilon() * m.design_rms_x_m());
  EXPECT_LT(b.v_m_s, 1e-6 * m.design_rms_v_m_s());
  EXPECT_LT(b.a_m_s2, 1e-6 * m.design_rms_a_m_s2());
}

TEST(SimResidualStudy, ReportsR2GrowingAsDtToTheThreeHalvesAtShortDt) {
  gl::sim::CavityOptions o;
  o.sample_rate_hz = 20e3;  // the free motion has no content near 10 kHz; faster test
  gl::sim::ResidualStudyOptions s;
  s.duration_s = 300.0;
  const auto r = gl::sim::residual_study(o, kSeed, s);
  ASSERT_GE(r.dt_s.size(), 50u);
  EXPECT_NEAR(r.dt_s.front(), 1e-3, 1e-12);
  EXPECT_NEAR(r.dt_s.back(), 1.0, 1e-9);
  EXPECT_NEAR(r.r2_short_slope, 1.5, 0.15) << "seed " << kSeed;
  for (std::size_t i = 0; i < r.dt_s.size() && r.dt_s[i] < 0.3; ++i) {
    EXPECT_LT(r.r2[i], r.r1[i]) << "dt " << r.dt_s[i] << " seed " << kSeed;
  }
  EXPECT_GT(r.passages, 1000);
  // Rayleigh-distributed passage speeds: mean sigma_v sqrt(pi/2) (stated within 10 %).
  EXPECT_NEAR(r.passage_mean_speed_m_s / (r.v_rms_m_s * std::sqrt(std::numbers::pi / 2.0)), 1.0,
              0.1)
      << "seed " << kSeed;
}
