// Latency histograms in 1 us bins, as cyclictest keeps them, written by the real-time thread
// every cycle and read at any time by others.
//
// Bins are relaxed atomics written only by the one recording thread (a load and a store, no
// read-modify-write), so recording is a few instructions and a reader always sees a consistent
// count per bin. Values at or beyond kBins us land in an overflow bin; the exact maximum is kept
// in nanoseconds.
//
// Percentiles follow cyclictest's histogram convention: the value reported for a percentile is
// the 1 us bin (floor of the latency in us) in which the cumulative count first reaches it, so
// the daemon's figures and cyclictest's are comparable bin for bin.
#pragma once

#include <array>
#include <atomic>
#include <cstddef>
#include <cstdint>

namespace gl::rt {

struct Percentiles {
  double p50_us = 0.0;
  double p99_us = 0.0;
  double p999_us = 0.0;
  double max_us = 0.0;
  std::uint64_t count = 0;
};

class LatencyHistogram {
 public:
  static constexpr std::size_t kBins = 10000;  // 0 .. 9999 us, then overflow

  // Recording thread only. Real-time safe. Negative values (a clock read before the deadline,
  // impossible with TIMER_ABSTIME but cheap to guard) count as zero.
  void record(std::int64_t ns) noexcept {
    if (ns < 0) ns = 0;
    const auto us = static_cast<std::size_t>(ns / 1000);
    auto& bin = us < kBins ? bins_[us] : overflow_;
    bin.store(bin.load(std::memory_order_relaxed) + 1, std::memory_order_relaxed);
    if (ns > max_ns_.load(std::memory_order_relaxed)) {
      max_ns_.store(ns, std::memory_order_relaxed);
    }
    count_.store(count_.load(std::memory_order_relaxed) + 1, std::memory_order_relaxed);
  }

  // Recording thread only, while no reader depends on continuity (start of a measurement).
  void clear() noexcept;

  // Any thread. Not real-time safe in the sense of cost: walks every bin.
  Percentiles percentiles() const noexcept;

  std::uint64_t count() const noexcept { return count_.load(std::memory_order_relaxed); }
  std::int64_t max_ns() const noexcept { return max_ns_.load(std::memory_order_relaxed); }
  std::uint64_t bin(std::size_t us) const noexcept {
    return us < kBins ? bins_[us].load(std::memory_order_relaxed)
                      : overflow_.load(std::memory_order_relaxed);
  }

 private:
  std::array<std::atomic<std::uint64_t>, kBins> bins_{};
  std::atomic<std::uint64_t> overflow_{0};
  std::atomic<std::uint64_t> count_{0};
  std::atomic<std::int64_t> max_ns_{0};
};

}  // namespace gl::rt
