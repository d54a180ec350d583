// The detectors' scale as the controller tracks it (docs/method.md, Section 13), studied on the
// simulated cavity through the real loop: the controller idle (its tracking runs in every state),
// the plant set apart from the controller's model and its light level drifting as the setup says
// (StudySetup::drift: a step, a ramp). What it reports:
//   - every passage the tracking took, its own estimates of T_max and H against the plant's truth
//     at that moment, with the speed its rise gives: the single-passage errors by speed;
//   - the tracked (filtered) T_max, H and offsets against the truth every 10 ms: their rms and
//     largest error, and after a change of the light level the time they take to be within
//     1 % and 0.1 % of the new truth, H 1 % and 0.3 % (the tracking's time constant).
//
// Offline code: allocates.
#pragma once

#include <cstdint>
#include <vector>

#include "studies/campaign.hpp"

namespace gl::studies {

struct ScaleStudyOptions {
  double duration_s = 60.0;  // simulated time [s]
  // A change of the light level at this time [s] (the setup's drift makes it), from which the
  // settling times are measured; negative: none.
  double change_at_s = -1.0;
};

struct ScalePassage {
  double t_s = 0.0;              // when it was measured [s]
  double speed_m_s = 0.0;        // from its rise
  double trans_max_error = 0.0;  // its own T_max over the truth, minus 1
  double pdh_gain_error = 0.0;   // its own H over the truth, minus 1 (NaN without curve1)
};

struct ScaleTrackPoint {
  double t_s = 0.0;
  double trans_max_truth_V = 0.0, trans_max_V = 0.0;
  double pdh_gain_truth_V_per_m = 0.0, pdh_gain_V_per_m = 0.0;
  double trans_offset_truth_V = 0.0, trans_offset_V = 0.0;
  double pdh_offset_truth_V = 0.0, pdh_offset_V = 0.0;
};

struct ScaleStudyResult {
  std::vector<ScalePassage> passages;
  std::vector<ScaleTrackPoint> track;  // every 10 ms
  std::uint64_t refused = 0;           // measurements the tracking refused
  // After change_at_s: the first time from which T_max stays within 1 % and 0.1 % of the truth,
  // and H within 1 % and 0.3 % (its spread from passage to passage is ~0.1 %), measured from the
  // change [s]; NaN when never (or no change).
  double trans_max_settle_1pc_s = 0.0, trans_max_settle_01pc_s = 0.0;
  double pdh_gain_settle_1pc_s = 0.0, pdh_gain_settle_03pc_s = 0.0;
};

ScaleStudyResult scale_study(const StudySetup& setup, const ScaleStudyOptions& options,
                             std::uint64_t seed);

// The servo's loop gain as the plant has it: the model strategy locks the setup's plant, holds
// the lock `locked_s` (the calibration line measures |G| at the design's unity gain frequency
// every line_average_s), and the unity gain frequency follows from that measurement and the
// design's open-loop shape, |G(f)| = g |G_design(f)|, where g is the measured |G| at the line
// over the design's there (the plant's poles as the model has them).
struct LoopGainResult {
  bool locked = false;
  double line_hz = 0.0;            // the line: the design's unity gain frequency [Hz]
  double loop_gain_at_line = 0.0;  // |G| measured there [1]
  double ugf_hz = 0.0;             // the loop's unity gain frequency it implies [Hz]
  double design_ugf_hz = 0.0;      // the design's [Hz]
  double pdh_gain_tracked_V_per_m = 0.0, pdh_gain_truth_V_per_m = 0.0;
  double actuator_ratio = 1.0;  // as the line measured it
  std::uint64_t lines = 0;      // line measurements in the lock
};
LoopGainResult loop_gain_study(const StudySetup& setup, double locked_s, std::uint64_t seed);

}  // namespace gl::studies
