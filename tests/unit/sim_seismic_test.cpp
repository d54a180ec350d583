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

// The Welch estimate against a design ASD, averaged over bands of 1/4 decade from 0.1 Hz to
// 100 Hz: ~80 segments x >= 10 bins give a relative PSD scatter below 4 %; tolerance 10 % in ASD.
template <class Asd>
void expect_asd_matches(const gl::sim::Psd& psd, Asd design_asd) {
  for (double f0 = 0.1; f0 < 100.0; f0 *= std::pow(10.0, 0.25)) {
    const double f1 = f0 * std::pow(10.0, 0.25);
    double est = 0, des = 0;
    int bins = 0;
    for (std::size_t k = 1; k < psd.f_hz.size(); ++k) {
      if (psd.f_hz[k] < f0 || psd.f_hz[k] >= f1) continue;
      est += psd.psd[k];
      const double a = design_asd(psd.f_hz[k]);
      des += a * a;
      ++bins;
    }
    ASSERT_GE(bins, 10);
    EXPECT_NEAR(std::sqrt(est / des), 1.0, 0.10) << "band " << f0 << " Hz, seed " << kSeed;
  }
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
  // The effective motion: the own and the reference cavity's, independent, added in power.
  const SeismicParams p;
  EXPECT_NEAR(m.design_rms_v_m_s(),
              p.velocity_rms_m_s * std::sqrt(1.0 + p.reference_level * p.reference_level), 1e-12);
}

TEST(SimSeismic, WelchAsdMatchesTheDesignCurveWithin10Percent) {
  const double fs = 1000.0;
  SeismicModel m(SeismicParams{}, fs, kSeed);
  const int seg = 1 << 17;
  std::vector<double> x(static_cast<std::size_t>(seg) * 40);
  for (auto& xi : x) xi = m.next();
  const gl::sim::Psd psd = gl::sim::welch(x, fs, seg);
  ASSERT_GE(psd.segments, 75);
  expect_asd_matches(psd, [&m](double f) { return m.design_asd_m_rtHz(f); });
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
  EXPECT_GT(r.passages.count, 1000);
  // Rayleigh-distributed passage speeds (Rice): mean sigma_v sqrt(pi/2) (stated within 10 %).
  EXPECT_NEAR(r.passages.all.mean_m_s / (r.v_rms_m_s * std::sqrt(std::numbers::pi / 2.0)), 1.0, 0.1)
      << "seed " << kSeed;
  // A random moment falls more often in the long dwells before slow passages.
  EXPECT_LT(r.passages.first_after_random_moment.mean_m_s, 0.9 * r.passages.all.mean_m_s)
      << "seed " << kSeed;
}

// The laser follows a second cavity: the effective motion is this cavity's own minus the
// reference's, and the reference is an independent realisation of the same model. With the same
// seed, the own motion is the stream a model without reference draws (its noise stream is the
// same), so eff + ref must equal that model's motion to rounding, sample by sample.
TEST(SimSeismic, TheEffectiveMotionIsTheOwnMinusAnIndependentReferenceOfTheSameModel) {
  const double fs = 1000.0;
  SeismicParams with_ref;
  with_ref.reference_level = 1.0;
  SeismicParams alone = with_ref;
  alone.reference_level = 0.0;
  SeismicModel eff(with_ref, fs, kSeed);
  SeismicModel own(alone, fs, kSeed);
  EXPECT_NEAR(eff.design_rms_v_m_s() / own.design_rms_v_m_s(), std::sqrt(2.0), 1e-12);
  EXPECT_EQ(own.reference_state().x_m, 0.0);
  const int n = 3000000;  // 3000 s
  double svv = 0, soo = 0, srr = 0, sor = 0;
  for (int i = 0; i < n; ++i) {
    eff.next();
    own.next();
    const auto r = eff.reference_state();
    ASSERT_NEAR(eff.state().x_m + r.x_m, own.state().x_m, 1e-12 * own.design_rms_x_m())
        << "sample " << i << " seed " << kSeed;
    ASSERT_NEAR(eff.state().v_m_s + r.v_m_s, own.state().v_m_s, 1e-12 * own.design_rms_v_m_s())
        << "sample " << i;
    soo += own.state().v_m_s * own.state().v_m_s;
    srr += r.v_m_s * r.v_m_s;
    sor += own.state().v_m_s * r.v_m_s;
    svv += eff.state().v_m_s * eff.state().v_m_s;
  }
  // Independent: the correlation of the two velocities is zero within its scatter (~120
  // independent stretches of the 0.25 Hz microseism: sigma ~ 0.09; 3.5 sigma).
  EXPECT_LT(std::fabs(sor / std::sqrt(soo * srr)), 0.3) << "seed " << kSeed;
  // The reference has the same level, and the effective rms is sqrt(2) times the own one (the
  // rms scatter of RecordRmsMatchesTheDesignRms).
  EXPECT_NEAR(std::sqrt(srr / n) / own.design_rms_v_m_s(), 1.0, 0.18) << "seed " << kSeed;
  EXPECT_NEAR(std::sqrt(svv / n) / eff.design_rms_v_m_s(), 1.0, 0.18) << "seed " << kSeed;
}

TEST(SimSeismic, TheReferenceCavityMotionHasTheModelsSpectrum) {
  const double fs = 1000.0;
  SeismicParams p;
  p.reference_level = 0.7;
  SeismicModel m(p, fs, kSeed);
  SeismicParams alone = p;
  alone.reference_level = 0.0;
  const SeismicModel single(alone, fs, kSeed);
  const int seg = 1 << 17;
  std::vector<double> x(static_cast<std::size_t>(seg) * 40);
  for (auto& xi : x) {
    m.next();
    xi = m.reference_state().x_m;
  }
  const gl::sim::Psd psd = gl::sim::welch(x, fs, seg);
  // The design is the single cavity's shape scaled by the level.
  for (const double f : {0.1, 1.0, 10.0})
    EXPECT_NEAR(m.reference_asd_m_rtHz(f) / (0.7 * single.design_asd_m_rtHz(f)), 1.0, 1e-12);
  expect_asd_matches(psd, [&m](double f) { return m.reference_asd_m_rtHz(f); });
}

// The first-passage statistic on a motion whose passages are known: the length moves at v1 for
// t1, then at v2 for t2, repeatedly. Every passage of a stretch at speed v follows a gap of
// d / v (d = lambda/2), so the all-passage mean is (t1 v1^2 + t2 v2^2) / (t1 v1 + t2 v2) and the
// mean of the first passage after a random moment is the time average (t1 v1 + t2 v2) /
// (t1 + t2). (The gap that straddles a change of speed, at most d / v1 = 0.53 s per 100 s cycle,
// moves up to 0.5 % of the weight: the tolerances.) The second is also checked against its
// definition: random moments, the next passage.
TEST(SimResidualStudy, FirstPassageAfterARandomMomentIsTheGapWeightedStatistic) {
  const double half = 532e-9, fs = 1000.0, dt = 1.0 / fs;
  const double v1 = 1e-6, t1 = 80.0, v2 = 8e-6, t2 = 20.0;
  std::vector<double> x, v;
  double pos = 0.25 * half;  // off the lattice, so no passage falls on a sample
  for (int cycle = 0; cycle < 20; ++cycle) {
    for (const auto& [speed, dur] : {std::pair{v1, t1}, std::pair{v2, t2}}) {
      const auto steps = static_cast<int>(std::lround(dur * fs));
      for (int i = 0; i < steps; ++i) {
        x.push_back(pos);
        v.push_back(speed);
        pos += speed * dt;
      }
    }
  }
  const auto p = gl::sim::find_passages(x, v, dt, half);
  // Every crossing of the lattice is found once.
  EXPECT_EQ(static_cast<double>(p.t_s.size()), std::floor((pos - v2 * dt) / half));
  const auto s = gl::sim::passage_statistics(p.t_s, p.speed_m_s);
  EXPECT_NEAR(s.all.mean_m_s, (t1 * v1 * v1 + t2 * v2 * v2) / (t1 * v1 + t2 * v2), 0.01e-6);
  EXPECT_NEAR(s.first_after_random_moment.mean_m_s, (t1 * v1 + t2 * v2) / (t1 + t2), 0.04e-6);
  EXPECT_NEAR(s.all.fraction_below_2um_s, t1 * v1 / (t1 * v1 + t2 * v2), 0.01);
  EXPECT_NEAR(s.first_after_random_moment.fraction_below_2um_s, t1 / (t1 + t2), 0.01);
  EXPECT_EQ(s.all.p99_m_s, v2);
  EXPECT_EQ(s.first_after_random_moment.p95_m_s, v2);

  // The definition: the speed of the first passage after moments drawn uniformly between the
  // first and the last passage.
  gl::sim::Xoshiro256ss g(kSeed);
  const int draws = 200000;
  double sum = 0;
  for (int i = 0; i < draws; ++i) {
    const double u = p.t_s.front() + g.uniform() * (p.t_s.back() - p.t_s.front());
    const auto k = std::upper_bound(p.t_s.begin(), p.t_s.end(), u) - p.t_s.begin();
    sum += p.speed_m_s[static_cast<std::size_t>(k)];
  }
  // Scatter of the mean: the speed is v1 or v2 with probability 0.8 / 0.2, sigma 2.8 um/s.
  EXPECT_NEAR(sum / draws, s.first_after_random_moment.mean_m_s,
              5.0 * 2.8e-6 / std::sqrt(static_cast<double>(draws)))
      << "seed " << kSeed;
}
