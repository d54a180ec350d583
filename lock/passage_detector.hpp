// Resonance passage detection (docs/method.md Section 3).
//
// A passage is recognised from the transmitted power rising above a threshold (the window) and
// the PDH signal crossing zero inside it. The detector reports two events per passage:
//   kCrossing   on the first sample after the zero crossing: crossing time (sub-sample,
//               linear interpolation) and direction are known, so force can switch at once;
//   kMeasured   once the slope (two PDH values slope_span apart, centred on the crossing,
//               each interpolated) and the peak transmitted power (from the window's opening to
//               peak_window after the crossing) are known, with the passage's rise: the time from
//               the transmission's rise through half that peak to the crossing (RiseCurve), which
//               does not depend on the light level.
// Velocity follows from these with VelocityCalibration::estimate().
//
// Pure, real-time safe: fixed history, no allocation.
#pragma once

#include <array>
#include <cmath>
#include <cstdint>
#include <limits>

namespace gl::lock {

struct Passage {
  double t_cross = 0.0;         // crossing time [sample index, fractional]
  int direction = 0;            // sign of dx/dt at the crossing (+1 / -1), from the PDH sign and H
  double slope_V_per_s = 0.0;   // dS_PDH/dt at the crossing [V/s]
  double t_peak_V = 0.0;        // highest transmitted-power sample of the passage [V]
  std::int64_t n_measured = 0;  // sample at which the measurement completed
  // From the transmission's last rise through t_peak_V / 2 before the crossing to the crossing
  // [samples, fractional]; NaN when that rise lies beyond the transmission's history or the
  // transmission was not above half its peak at the crossing.
  double rise_samples = std::numeric_limits<double>::quiet_NaN();
  bool clipped = false;  // t_peak_V reached clip_V: the peak is not measured
};

struct PassageDetectorOptions {
  double threshold_V = 0.24;  // window opens above this transmitted power [V]
  double exit_V = 0.16;       // window closes below this [V]
  int slope_span = 20;        // samples between the slope points (even)
  int peak_window = 60;       // samples after the crossing searched for the peak
  int holdoff = 300;          // samples after an accepted crossing during which no other is
  int pdh_sign = 1;           // sign of H: direction = sign(dS/dt) * pdh_sign
  double sample_rate_hz = 200e3;
  double clip_V = 0.0;  // a peak at or above this was clipped by the ADC [V]; 0: not checked
};

class PassageDetector {
 public:
  enum class Event : std::uint8_t { kNone, kCrossing, kMeasured };

  static constexpr int kHistory = 256;  // PDH history [samples]; > slope_span + 2
  // Transmission history [samples]: the rise of passages down to ~0.05 um/s on the default
  // cavity (2 ms at 0.2 um/s), to ~0.5 um/s on one of a tenth of its finesse.
  static constexpr int kTransHistory = 2048;

  PassageDetector() = default;
  explicit PassageDetector(const PassageDetectorOptions& o) noexcept : o_(o) {}

  void configure(const PassageDetectorOptions& o) noexcept {
    o_ = o;
    reset();
    last_accepted_ = kNever;
  }
  // New window levels and clip level (the tracked T_max moved), keeping the passage in progress.
  void set_levels(double threshold_V, double exit_V, double clip_V) noexcept {
    o_.threshold_V = threshold_V;
    o_.exit_V = exit_V;
    o_.clip_V = clip_V;
  }
  const PassageDetectorOptions& options() const noexcept { return o_; }
  // Forgets any passage in progress (not the PDH history, and not the hold-off after the last
  // accepted crossing: the ringing after a fast passage crosses zero again within it, and an
  // abort must not turn those crossings into new passages).
  void reset() noexcept {
    in_window_ = false;
    pending_ = false;
    slope_done_ = false;
    window_peak_ = 0.0;
  }

  // Samples were lost before the next one (the loop stalled): forgets the passage in progress,
  // and nothing seen before is joined to what follows (no crossing, no slope across the gap).
  void gap() noexcept {
    reset();
    n_last_ = kNever;
  }

  // Feeds sample n (consecutive indices). Returns the event completed by this sample.
  Event update(std::int64_t n, double pdh_V, double trans_V) noexcept;

  // The passage of the last kCrossing (partially filled) or kMeasured (complete) event.
  const Passage& passage() const noexcept { return passage_; }
  bool in_window() const noexcept { return in_window_; }
  bool measurement_pending() const noexcept { return pending_; }

 private:
  static constexpr std::int64_t kNever = INT64_MIN / 2;
  double pdh_at(double t) const noexcept;  // linear interpolation in the history
  double rise_to(double t_cross, double level) const noexcept;

  PassageDetectorOptions o_{};
  std::array<double, kHistory> pdh_{};
  std::array<float, kTransHistory> trans_{};
  std::int64_t n_last_ = kNever;
  std::int64_t history_from_ = 0;  // first sample of the consecutive run the histories hold
  double prev_pdh_ = 0.0;
  bool in_window_ = false;
  bool pending_ = false;  // crossing seen, measurement not complete
  bool slope_done_ = false;
  std::int64_t last_accepted_ = kNever;
  double window_peak_ = 0.0;  // peak of T since the window opened
  Passage passage_{};
};

}  // namespace gl::lock
