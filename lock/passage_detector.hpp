// Resonance passage detection (docs/method.md Section 3).
//
// A passage is recognised from the transmitted power rising above a threshold (the window) and
// the PDH signal crossing zero inside it. The detector reports two events per passage:
//   kCrossing   on the first sample after the zero crossing: crossing time (sub-sample,
//               linear interpolation) and direction are known, so force can switch at once;
//   kMeasured   once the slope (two PDH values slope_span apart, centred on the crossing,
//               each interpolated) and the peak transmitted power (from the window's opening to
//               peak_window after the crossing) are known.
// Velocity follows from these with VelocityCalibration::estimate().
//
// Pure, real-time safe: fixed history, no allocation.
#pragma once

#include <array>
#include <cmath>
#include <cstdint>

namespace gl::lock {

struct Passage {
  double t_cross = 0.0;         // crossing time [sample index, fractional]
  int direction = 0;            // sign of dx/dt at the crossing (+1 / -1), from the PDH sign and H
  double slope_V_per_s = 0.0;   // dS_PDH/dt at the crossing [V/s]
  double t_peak_V = 0.0;        // highest transmitted-power sample of the passage [V]
  std::int64_t n_measured = 0;  // sample at which the measurement completed
};

struct PassageDetectorOptions {
  double threshold_V = 0.24;  // window opens above this transmitted power [V]
  double exit_V = 0.16;       // window closes below this [V]
  int slope_span = 20;        // samples between the slope points (even)
  int peak_window = 60;       // samples after the crossing searched for the peak
  int holdoff = 300;          // samples after an accepted crossing during which no other is
  int pdh_sign = 1;           // sign of H: direction = sign(dS/dt) * pdh_sign
  double sample_rate_hz = 200e3;
};

class PassageDetector {
 public:
  enum class Event : std::uint8_t { kNone, kCrossing, kMeasured };

  static constexpr int kHistory = 256;  // PDH history [samples]; > slope_span + 2

  PassageDetector() = default;
  explicit PassageDetector(const PassageDetectorOptions& o) noexcept : o_(o) {}

  void configure(const PassageDetectorOptions& o) noexcept {
    o_ = o;
    reset();
    last_accepted_ = kNever;
  }
  // Forgets any passage in progress (not the PDH history, and not the hold-off after the last
  // accepted crossing: the ringing after a fast passage crosses zero again within it, and an
  // abort must not turn those crossings into new passages).
  void reset() noexcept {
    in_window_ = false;
    pending_ = false;
    slope_done_ = false;
    window_peak_ = 0.0;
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

  PassageDetectorOptions o_{};
  std::array<double, kHistory> pdh_{};
  std::int64_t n_last_ = kNever;
  double prev_pdh_ = 0.0;
  bool in_window_ = false;
  bool pending_ = false;  // crossing seen, measurement not complete
  bool slope_done_ = false;
  std::int64_t last_accepted_ = kNever;
  double window_peak_ = 0.0;  // peak of T since the window opened
  Passage passage_{};
};

}  // namespace gl::lock
