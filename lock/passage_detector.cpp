#include "lock/passage_detector.hpp"

#include <algorithm>
#include <cmath>

namespace gl::lock {

double PassageDetector::pdh_at(double t) const noexcept {
  const double base = std::floor(t);
  const auto i = static_cast<std::int64_t>(base);
  const double frac = t - base;
  const double a = pdh_[static_cast<std::size_t>(i % kHistory)];
  const double b = pdh_[static_cast<std::size_t>((i + 1) % kHistory)];
  return a + frac * (b - a);
}

// Scans back from the crossing to the transmission's last rise through `level` (linear
// interpolation between the two samples): at most the history's length, once per passage.
double PassageDetector::rise_to(double t_cross, double level) const noexcept {
  const auto i = static_cast<std::int64_t>(std::floor(t_cross));
  const auto at = [&](std::int64_t k) {
    return static_cast<double>(trans_[static_cast<std::size_t>(k % kTransHistory)]);
  };
  const std::int64_t oldest = std::max(n_last_ - kTransHistory + 1, history_from_);
  if (i < oldest + 1 || at(i) < level) return std::numeric_limits<double>::quiet_NaN();
  for (std::int64_t k = i; k > oldest; --k) {
    const double below = at(k - 1);
    if (below < level) {
      const double above = at(k);
      const double t_level = static_cast<double>(k - 1) + (level - below) / (above - below);
      return t_cross - t_level;
    }
  }
  return std::numeric_limits<double>::quiet_NaN();
}

PassageDetector::Event PassageDetector::update(std::int64_t n, double pdh_V,
                                               double trans_V) noexcept {
  const bool consecutive = n == n_last_ + 1;
  pdh_[static_cast<std::size_t>(n % kHistory)] = pdh_V;
  trans_[static_cast<std::size_t>(n % kTransHistory)] = static_cast<float>(trans_V);
  if (!consecutive) history_from_ = n;
  n_last_ = n;
  if (!consecutive) {  // a gap in the input: a slope across it would be wrong
    pending_ = false;
    slope_done_ = false;
  }

  Event event = Event::kNone;

  // The window: hysteresis on the transmitted power.
  if (!in_window_ && trans_V > o_.threshold_V) {
    in_window_ = true;
    window_peak_ = trans_V;
  } else if (in_window_ && trans_V < o_.exit_V && !pending_) {
    in_window_ = false;
  }
  if (in_window_ && trans_V > window_peak_) window_peak_ = trans_V;

  // A zero crossing inside the window, between sample n-1 and n.
  if (in_window_ && !pending_ && consecutive && n - last_accepted_ > o_.holdoff &&
      ((prev_pdh_ < 0.0 && pdh_V >= 0.0) || (prev_pdh_ > 0.0 && pdh_V <= 0.0))) {
    const double frac = prev_pdh_ / (prev_pdh_ - pdh_V);  // in [0, 1]
    passage_ = Passage{};
    passage_.t_cross = static_cast<double>(n - 1) + frac;
    const int rising = pdh_V > prev_pdh_ ? 1 : -1;
    passage_.direction = rising * o_.pdh_sign;
    passage_.t_peak_V = window_peak_;
    pending_ = true;
    last_accepted_ = n;
    event = Event::kCrossing;
  } else if (pending_) {
    if (trans_V > passage_.t_peak_V) passage_.t_peak_V = trans_V;
    const double half = 0.5 * o_.slope_span;
    const double t_late = passage_.t_cross + half;
    // The slope as soon as its later point is in; the peak when its window has passed.
    if (!slope_done_ && static_cast<double>(n) >= std::ceil(t_late)) {
      const double s_late = pdh_at(t_late);
      const double s_early = pdh_at(passage_.t_cross - half);
      passage_.slope_V_per_s = (s_late - s_early) / (o_.slope_span / o_.sample_rate_hz);
      slope_done_ = true;
    }
    if (slope_done_ && static_cast<double>(n) >= passage_.t_cross + o_.peak_window) {
      passage_.n_measured = n;
      passage_.clipped = o_.clip_V > 0.0 && passage_.t_peak_V >= o_.clip_V;
      passage_.rise_samples = rise_to(passage_.t_cross, 0.5 * passage_.t_peak_V);
      pending_ = false;
      slope_done_ = false;
      window_peak_ = trans_V;  // a later crossing in the same window starts its own peak
      if (in_window_ && trans_V < o_.exit_V) in_window_ = false;
      event = Event::kMeasured;
    }
  }
  prev_pdh_ = pdh_V;
  return event;
}

}  // namespace gl::lock
