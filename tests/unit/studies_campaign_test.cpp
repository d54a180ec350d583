// The statistics campaigns of studies/campaign.hpp: small seeded campaigns with the
// real control core, loop and simulated backend, checked against what the method predicts, and
// the independence of a campaign's result from the number of worker threads.
//
// What the method predicts, and so what is asserted:
//   - guided2 with a (nearly) exact velocity estimator brings the cavity back reversed with
//     |v_d / v0| near D; the band is Section 7's error propagation at the estimator's own
//     systematic error, measured here with the campaign's calibration sweep. The cavity for
//     that test has finesse 50 (storage time 32 us), where the estimator is within about 1 %
//     below 4 um/s and the passage detector's lag is small, so the test isolates the method.
//   - plain acquisition (none) catches a passage only below the capture speed
//     v_max = sqrt(lambda a_max / F) (Section 1), about 2 um/s. A trial arms at a random moment
//     of the free motion, so its first attempt meets the first passage after a random moment:
//     its capture probability is at most the share of those passages below 2 um/s (> v_max),
//     ~17 % at the default plant, taken from the free motion alone (the residual study);
//     guided2 slows the passages it attempts and succeeds at its first attempt far more often.
#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>

#include "sim/residual_study.hpp"
#include "studies/campaign.hpp"
#include "studies/mc_study.hpp"

namespace gl::studies {
namespace {

constexpr std::uint64_t kSeed = 20240601;

std::vector<DecelTrial> decel_campaign(const StudySetup& setup, const DecelOptions& o,
                                       std::size_t n, int threads) {
  return run_trials<DecelTrial>(n,
                                [&](std::size_t i) {
                                  DecelTrial t = run_decel_trial(setup, o, trial_seed(kSeed, i));
                                  t.index = i;
                                  return t;
                                },
                                {threads, false, ""});
}

std::vector<LockTrial> lock_campaign(const StudySetup& setup, const LockOptions& o, std::size_t n) {
  return run_trials<LockTrial>(n,
                               [&](std::size_t i) {
                                 LockTrial t = run_lock_trial(setup, o, trial_seed(kSeed, i));
                                 t.index = i;
                                 return t;
                               },
                               {0, false, ""});
}

const StudySetup& default_setup() {
  static const StudySetup s = make_setup(sim::CavityOptions{}, SetupOptions{});
  return s;
}

TEST(TrialSeed, DistinctForNeighbouringIndicesAndBases) {
  EXPECT_NE(trial_seed(1, 0), trial_seed(1, 1));
  EXPECT_NE(trial_seed(1, 0), trial_seed(2, 0));
  EXPECT_EQ(trial_seed(7, 3), trial_seed(7, 3));
}

TEST(Campaign, ResultDoesNotDependOnThreadCount) {
  const DecelOptions o{lock::Strategy::kGuided2, 0.1, 20.0, {}};
  const auto one = decel_campaign(default_setup(), o, 4, 1);
  const auto two = decel_campaign(default_setup(), o, 4, 2);
  ASSERT_EQ(one.size(), two.size());
  for (std::size_t i = 0; i < one.size(); ++i) {
    EXPECT_EQ(one[i].seed, two[i].seed);
    EXPECT_EQ(one[i].measured, two[i].measured) << "trial " << i;
    EXPECT_EQ(one[i].attempts, two[i].attempts) << "trial " << i;
    EXPECT_EQ(one[i].record.vd_m_s, two[i].record.vd_m_s) << "trial " << i;
    EXPECT_EQ(one[i].vd_true_m_s, two[i].vd_true_m_s) << "trial " << i;
  }
}

TEST(Decel, TruthAgreesWithTheDaemonsMeasurementAtTheTerminalPassage) {
  // The truth is read at the simulator's own crossing: the daemon's estimate must agree with
  // it to the estimator's accuracy (its calibration sweep), so the clocks line up.
  const auto trials =
      decel_campaign(default_setup(), {lock::Strategy::kGuided2, 0.3, 20.0, {}}, 4, 0);
  for (const auto& t : trials) {
    ASSERT_TRUE(t.measured) << "seed " << t.seed;
    ASSERT_TRUE(std::isfinite(t.vd_true_m_s)) << "seed " << t.seed;
    EXPECT_GT(t.record.vd_m_s * t.vd_true_m_s, 0.0) << "seed " << t.seed;
    EXPECT_NEAR(t.record.vd_m_s / t.vd_true_m_s, 1.0, 0.25) << "seed " << t.seed;
    EXPECT_NEAR(t.record.v2_m_s / t.v0_true_m_s, 1.0, default_setup().fit.max_abs_error + 0.05)
        << "seed " << t.seed;
    // The detector sees the crossing late (build-up of the field, 100-300 us); the controller
    // moves its crossing times back by the calibrated lag, so what remains is the scatter of
    // the lag model over speed (a few tens of microseconds), not the lag itself.
    EXPECT_LT(std::fabs(t.lag2_s), 60e-6) << "seed " << t.seed;
  }
}

TEST(Decel, Guided2ReturnsNearMinusDWhenTheEstimatorIsNearlyExact) {
  sim::CavityOptions cavity;
  cavity.finesse = 50.0;                     // storage time 32 us: a quasi-static passage
  cavity.modulation_frequency_hz = 15.25e6;  // sidebands 30.5 FSR away from the carrier
  SetupOptions so;
  so.calibration = Calibration::kNominal;  // at this finesse T_pk ~ T_max: gamma is moot
  so.fit_v_max_m_s = 8e-6;
  StudySetup setup = make_setup(cavity, so);
  // The method's kinematics with the calibration it was given, which here is exact: the
  // tracking would replace H by one measured through velocity curves that, at this finesse
  // (every peak near T_max), know the speed only to 10 % (its own velocity_error).
  setup.controller.options.track_scale = false;
  const double d = 0.3;
  const auto trials = decel_campaign(setup, {lock::Strategy::kGuided2, d, 30.0, {}}, 8, 0);
  std::vector<double> ratios;
  double worst_over = 0.0, worst_under = 0.0;
  for (const auto& t : trials) {
    if (!t.measured) continue;
    ratios.push_back(t.ratio_true());
    const double e = systematic_error(setup.fit.rows, std::fabs(t.v0_true_m_s));
    worst_over = std::max(worst_over, e);
    worst_under = std::min(worst_under, e);
  }
  ASSERT_GE(ratios.size(), 6u) << "seed " << kSeed;
  // Section 7 at the estimator's worst errors over these speeds, widened by the 3 % random
  // velocity error of Section 9 (the extrapolation's own error is part of what is tested).
  const double lo = section7_exact(d, worst_under - 0.03);
  const double hi = section7_exact(d, worst_over + 0.03);
  std::sort(ratios.begin(), ratios.end());
  const double median = ratios[ratios.size() / 2];
  EXPECT_LT(ratios.back(), 0.0) << "every trial comes back reversed; seed " << kSeed;
  EXPECT_GE(-median, lo) << "seed " << kSeed;
  EXPECT_LE(-median, hi) << "seed " << kSeed;
}

TEST(Lock, NoneSucceedsFarLessOftenThanGuided2) {
  const std::size_t n = 12;
  const auto none =
      summarize(lock_campaign(default_setup(), {lock::Strategy::kNone, 0.1, 120, {}}, n));
  const auto g2 =
      summarize(lock_campaign(default_setup(), {lock::Strategy::kGuided2, 0.1, 120, {}}, n));
  ASSERT_EQ(none.locks, n) << "seed " << kSeed;
  ASSERT_EQ(g2.locks, n) << "seed " << kSeed;
  // Capture probability of plain acquisition (see the top of the file), plus three binomial
  // standard deviations for n locks.
  const sim::CavityOptions c;
  const double a_max = 10.0 * c.actuator_N_per_V / c.mirror_mass_kg;
  const double v_max = std::sqrt(c.wavelength_m * a_max / c.finesse);
  ASSERT_LT(v_max, 2e-6);
  sim::ResidualStudyOptions free_run;
  free_run.duration_s = 300.0;
  const double p = sim::residual_study(c, kSeed, free_run)
                       .passages.first_after_random_moment.fraction_below_2um_s;
  EXPECT_LE(none.first_attempt_fraction, p + 3.0 * std::sqrt(p * (1 - p) / n)) << "seed " << kSeed;
  EXPECT_GE(g2.first_attempt_fraction, none.first_attempt_fraction + 0.3) << "seed " << kSeed;
}

}  // namespace
}  // namespace gl::studies
