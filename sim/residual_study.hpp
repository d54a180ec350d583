// The extrapolation-accuracy study of docs/method.md Section 8 on the simulator's free motion:
// how well the constant-velocity (R1) and constant-acceleration (R2) extrapolations of the
// velocity hold over dt, and the speed statistics at resonance passages. It is the check of the
// seismic calibration targets (docs/cavity-model.md). v0 and a0 are the model's true velocity and
// acceleration: the study is about extrapolation, not estimation.
//
// Pure function: runs the SeismicModel at the cavity's sample rate, decimates to
// `decimated_rate_hz`, and evaluates
//   R_k(dt) = sqrt( sum_i [v_k(dt, t_i) - v(t_i + dt)]^2 / (N v_rms^2) ),
//   v_1 = v(t_i),  v_2 = v(t_i) + a(t_i) dt,
// with t_i slid sample by sample over the record. Allocates; offline code.
#pragma once

#include <cstdint>
#include <vector>

#include "sim/cavity_options.hpp"

namespace gl::sim {

struct ResidualStudyOptions {
  double duration_s = 1000.0;         // free-motion record [s], [10, 1e6]
  double decimated_rate_hz = 1000.0;  // rate of the analysed record [Hz]
  double dt_min_s = 1e-3;             // shortest extrapolation interval [s]
  double dt_max_s = 1.0;              // longest [s]
  int dt_candidates = 100;            // log-spaced, rounded to whole samples, duplicates dropped
};

// Speed statistics of resonance passages, counted in two ways.
struct PassageSpeeds {
  double mean_m_s = 0;
  double p95_m_s = 0;
  double p99_m_s = 0;
  double fraction_below_2um_s = 0;
};
struct PassageStatistics {
  int count = 0;  // passages in the record
  // Every passage counts once.
  PassageSpeeds all;
  // The first passage after a moment drawn uniformly between the record's first and last
  // passage: passage k is that one for every moment in the gap (t_{k-1}, t_k] before it, so it
  // is weighted by that gap. This is what a trial that arms at a random time meets (the method's
  // deceleration test). Slow passages follow long dwells (a turning point near a resonance), so
  // this mean is below the all-passage one.
  PassageSpeeds first_after_random_moment;
};

// Resonance passages of a sampled length record x (velocity v) at interval dt_s: where x
// crosses a multiple of half_wavelength_m between two samples, the time linearly interpolated
// and the speed the mean |v| of the two samples. Pure.
struct Passages {
  std::vector<double> t_s, speed_m_s;
};
Passages find_passages(const std::vector<double>& x_m, const std::vector<double>& v_m_s,
                       double dt_s, double half_wavelength_m);

// The statistics of passages at times t_s (increasing) with speeds speed_m_s (>= 0), both in
// record order; fewer than two passages give NaN everywhere but the count. Pure.
PassageStatistics passage_statistics(const std::vector<double>& t_s,
                                     const std::vector<double>& speed_m_s);

struct ResidualStudyResult {
  std::vector<double> dt_s, r1, r2;
  double x_rms_m = 0, v_rms_m_s = 0, a_rms_m_s2 = 0;
  // Derived features (NaN when not reached within the dt range), by log-log interpolation.
  double dt_r2_eq_0p1_s = 0;  // R2 = 0.1
  double dt_r1_eq_1_s = 0;    // R1 = 1
  double dt_r2_eq_1_s = 0;    // R2 = 1
  double dt_r2_eq_r1_s = 0;   // first dt where R2 >= R1
  double r2_short_slope = 0;  // d log R2 / d log dt fitted over 2 ms .. 20 ms
  // Resonance passages (x crossing a multiple of lambda/2) in the decimated record, the
  // crossing time interpolated linearly between its two samples.
  PassageStatistics passages;
};

// The record is the effective free motion the PDH readout sees: the cavity's own minus the
// reference cavity's (SeismicModel, The reference cavity).
ResidualStudyResult residual_study(const CavityOptions& o, std::uint64_t seed,
                                   const ResidualStudyOptions& s = {});

}  // namespace gl::sim
