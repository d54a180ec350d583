// The last few seconds of every sample at the full rate, for snapshots (snapshot/): a circular
// buffer the RT loop writes one sample at a time and any other thread copies windows out of.
//
// Single writer (the loop's thread), any number of readers, neither ever blocks. A sample is
// two 64-bit words stored as relaxed atomics (as in rt/seqlock.hpp), so a reader racing the
// writer reads stale or new words, never a data race; whether a copied window was overwritten
// while it was copied is decided after the copy, from the writer's published position. The
// buffer is allocated (and touched, so locked memory holds it) at construction; afterwards
// nothing allocates.
#pragma once

#include <algorithm>
#include <atomic>
#include <cstdint>
#include <cstring>
#include <memory>
#include <type_traits>

namespace gl::rt {

// One sample as the controller saw and answered it.
struct FullRateSample {
  float pdh_V = 0.0f;
  float trans_V = 0.0f;
  float out_V = 0.0f;       // the command written to the DAC (after the stop ramp, safe state)
  std::uint8_t state = 0;   // lock::State
  std::uint8_t marks = 0;   // lock::mark:: bits of the controller's update
  std::uint16_t flags = 0;  // kSafe: the loop held the output at zero
  static constexpr std::uint16_t kSafe = 1;
};
static_assert(sizeof(FullRateSample) == 16 && std::is_trivially_copyable_v<FullRateSample>);

class SampleHistory {
 public:
  SampleHistory() = default;
  // `capacity` samples (0: no history); the writer publishes at least every `max_unpublished`
  // samples (the loop: once per block), which a reader must assume may be mid-write.
  SampleHistory(std::int64_t capacity, std::int64_t max_unpublished)
      : capacity_(std::max<std::int64_t>(capacity, 0)),
        margin_(std::max<std::int64_t>(max_unpublished, 1)),
        words_(capacity_ > 0 ? std::make_unique<std::atomic<std::uint64_t>[]>(
                                   static_cast<std::size_t>(2 * capacity_))
                             : nullptr) {
    for (std::int64_t i = 0; i < 2 * capacity_; ++i) words_[i].store(0, std::memory_order_relaxed);
  }

  bool enabled() const noexcept { return capacity_ > 0; }
  std::int64_t capacity() const noexcept { return capacity_; }

  // --- the writer (RT thread): samples of consecutive indices, then publish ------------------
  void put(std::int64_t index, const FullRateSample& s) noexcept {
    std::uint64_t w[2];
    std::memcpy(w, &s, sizeof s);
    const std::size_t slot = static_cast<std::size_t>(index % capacity_) * 2;
    words_[slot].store(w[0], std::memory_order_relaxed);
    words_[slot + 1].store(w[1], std::memory_order_relaxed);
  }
  // Every sample below `end` has been put. The fence orders the publication before the stores
  // of the next samples: a reader that copied any of those (an overwrite) sees this end after
  // its own fence, and so refuses the copy.
  void publish(std::int64_t end) noexcept {
    end_.store(end, std::memory_order_release);
    std::atomic_thread_fence(std::memory_order_release);
  }

  // --- readers (any thread) ------------------------------------------------------------------
  // One past the newest sample that may be copied.
  std::int64_t end() const noexcept { return end_.load(std::memory_order_acquire); }
  // The oldest sample that can still be copied now.
  std::int64_t oldest() const noexcept {
    return std::max<std::int64_t>(0, end() + margin_ - capacity_);
  }

  // Copies samples [first, first + n) into out. False (out partly written) when part of the
  // window was not written yet, or was overwritten before or during the copy.
  bool copy(std::int64_t first, std::int64_t n, FullRateSample* out) const noexcept {
    if (capacity_ == 0 || n < 0 || first < 0 || n > capacity_ - margin_) return false;
    if (first + n > end() || first < oldest()) return false;
    for (std::int64_t i = 0; i < n; ++i) {
      const std::size_t slot = static_cast<std::size_t>((first + i) % capacity_) * 2;
      std::uint64_t w[2] = {words_[slot].load(std::memory_order_relaxed),
                            words_[slot + 1].load(std::memory_order_relaxed)};
      std::memcpy(&out[i], w, sizeof w);
    }
    std::atomic_thread_fence(std::memory_order_acquire);
    // The writer may have moved on while we copied: the window's oldest sample must still be
    // beyond what it may have started to overwrite.
    return first >= oldest();
  }

 private:
  std::int64_t capacity_ = 0;
  std::int64_t margin_ = 1;
  std::unique_ptr<std::atomic<std::uint64_t>[]> words_;
  std::atomic<std::int64_t> end_{0};
};

}  // namespace gl::rt
