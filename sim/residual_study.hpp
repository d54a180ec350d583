// The extrapolation-accuracy study of guided-lock.md Section 8 on the simulator's free motion:
// how well the constant-velocity (R1) and constant-acceleration (R2) extrapolations of the
// velocity hold over dt, and the speed statistics at resonance passages. It is the check of the
// seismic calibration targets (cavity-model.md). v0 and a0 are the model's true velocity and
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

struct ResidualStudyResult {
  std::vector<double> dt_s, r1, r2;
  double x_rms_m = 0, v_rms_m_s = 0, a_rms_m_s2 = 0;
  // Derived features (NaN when not reached within the dt range), by log-log interpolation.
  double dt_r2_eq_0p1_s = 0;  // R2 = 0.1
  double dt_r1_eq_1_s = 0;    // R1 = 1
  double dt_r2_eq_1_s = 0;    // R2 = 1
  double dt_r2_eq_r1_s = 0;   // first dt where R2 >= R1
  double r2_short_slope = 0;  // d log R2 / d log dt fitted over 2 ms .. 20 ms
  // Resonance passages (x crossing a multiple of lambda/2) in the decimated record.
  int passages = 0;
  double passage_mean_speed_m_s = 0;
  double passage_p95_speed_m_s = 0;
  double passage_p99_speed_m_s = 0;
  double passage_fraction_above_2um_s = 0;
};

ResidualStudyResult residual_study(const CavityOptions& o, std::uint64_t seed,
                                   const ResidualStudyOptions& s = {});

}  // namespace gl::sim
