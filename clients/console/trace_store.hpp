// The console's memory of one cavity's telemetry: the last `capacity` frames (30 s at 10 kHz by
// default), and min/max envelopes of them over buckets of any width, so that a plot decimated to
// its pixels still shows every sample's extremes: each frame carries the extremes of the 200 kHz
// samples of its window, so a 20 us pulse in a 30 s span is one pixel column tall, not gone. Pure:
// no threads, clocks or I/O.
#pragma once

#include <cstddef>
#include <cstdint>
#include <optional>
#include <vector>

namespace gl::console {

// One telemetry frame: the means over its window and, when the daemon sent them, the window's
// extremes (NaN: not sent, the mean stands for both), which the envelopes are made of.
struct TraceSample {
  double t_s;  // controller time
  float pdh_V;
  float trans_V;
  float out_V;
  std::uint8_t state;  // the state's index (interface/states.hpp)
  float pdh_min = kNone, pdh_max = kNone;
  float trans_min = kNone, trans_max = kNone;
  float out_min = kNone, out_max = kNone;
  static constexpr float kNone = __builtin_nanf("");
};

// The extremes of the samples in one bucket [k w, (k + 1) w).
struct Bucket {
  std::int64_t k;  // bucket index: its samples have floor(t / w) == k
  double t_s;      // the time of its first sample
  float pdh_min, pdh_max;
  float trans_min, trans_max;
  float out_min, out_max;
  std::uint8_t state;  // the state of its last sample
};

class TraceStore {
 public:
  // Holds at most `capacity` samples; the memory is taken at the first one.
  explicit TraceStore(std::size_t capacity);

  // Appends one sample; a sample earlier than the last one (a daemon that restarted, whose
  // controller time began again) first clears the store. Returns true when it cleared it.
  bool append(const TraceSample& s);
  void clear() noexcept;

  std::size_t size() const noexcept { return size_; }
  std::size_t capacity() const noexcept { return capacity_; }
  std::optional<double> first_t() const noexcept;
  std::optional<double> last_t() const noexcept;

  // The index of the bucket of width `w_s` that holds time t.
  static std::int64_t bucket_of(double t_s, double w_s) noexcept;

  // Appends to `out` the non-empty buckets of width `w_s` with k0 <= k < k1, in order.
  void envelope(std::int64_t k0, std::int64_t k1, double w_s, std::vector<Bucket>& out) const;

 private:
  const TraceSample& at(std::size_t i) const noexcept;  // i-th oldest
  std::size_t lower_bound(double t_s) const noexcept;   // first i with at(i).t_s >= t_s

  std::size_t capacity_;
  std::vector<TraceSample> buf_;  // allocated at the first sample
  std::size_t head_ = 0;          // where the next sample goes
  std::size_t size_ = 0;
};

}  // namespace gl::console
