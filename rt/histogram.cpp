#include "rt/histogram.hpp"

namespace gl::rt {

void LatencyHistogram::clear() noexcept {
  for (auto& b : bins_) b.store(0, std::memory_order_relaxed);
  overflow_.store(0, std::memory_order_relaxed);
  count_.store(0, std::memory_order_relaxed);
  max_ns_.store(0, std::memory_order_relaxed);
}

Percentiles LatencyHistogram::percentiles() const noexcept {
  Percentiles p;
  std::array<std::uint64_t, kBins> snap{};
  std::uint64_t total = 0;
  for (std::size_t i = 0; i < kBins; ++i) {
    snap[i] = bins_[i].load(std::memory_order_relaxed);
    total += snap[i];
  }
  const std::uint64_t over = overflow_.load(std::memory_order_relaxed);
  total += over;
  p.count = total;
  p.max_us = static_cast<double>(max_ns_.load(std::memory_order_relaxed)) / 1000.0;
  if (total == 0) return p;

  // The bin in which the cumulative count first reaches q * total (at least one sample).
  const auto bin_of = [&](double q) {
    auto need = static_cast<std::uint64_t>(q * static_cast<double>(total));
    if (need == 0) need = 1;
    std::uint64_t cum = 0;
    for (std::size_t i = 0; i < kBins; ++i) {
      cum += snap[i];
      if (cum >= need) return static_cast<double>(i);
    }
    return static_cast<double>(kBins);
  };
  p.p50_us = bin_of(0.50);
  p.p99_us = bin_of(0.99);
  p.p999_us = bin_of(0.999);
  return p;
}

}  // namespace gl::rt
