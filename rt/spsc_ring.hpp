// Fixed-capacity lock-free single-producer/single-consumer rings: the only way data crosses
// between the real-time thread and the rest of the process.
//
// SpscRing<T, N> is the mechanism: N slots (a power of two), one producer thread, one consumer
// thread, acquire/release on two cache-line-separated indices, a drop counter for pushes that
// found the ring full. Nothing blocks, nothing allocates after construction, every operation is
// O(1) and noexcept, so both ends are real-time safe.
//
// The two directions name the real-time side in their methods, so a call site says which thread
// it runs on:
//   RtToNonRt<T, N>   push_from_rt()  / pop_outside_rt()   telemetry, records, log events, acks
//   NonRtToRt<T, N>   push_to_rt()    / pop_in_rt()        commands and parameter sets
#pragma once

#include <array>
#include <atomic>
#include <cstddef>
#include <cstdint>
#include <new>
#include <type_traits>

namespace gl::rt {

// Destructive interference size: not every libstdc++ exports the constant without a warning, and
// 64 bytes is right for every x86-64 and most ARM64 parts this runs on.
inline constexpr std::size_t kCacheLine = 64;

template <class T, std::size_t N>
class SpscRing {
  static_assert(N >= 2 && (N & (N - 1)) == 0, "capacity must be a power of two");
  static_assert(std::is_trivially_copyable_v<T>, "ring elements are copied as PODs");

 public:
  static constexpr std::size_t kCapacity = N;

  // Producer side. False (and the drop counter incremented) when the ring is full.
  bool try_push(const T& value) noexcept {
    const std::uint64_t head = head_.load(std::memory_order_relaxed);
    if (head - tail_cache_ == N) {
      tail_cache_ = tail_.load(std::memory_order_acquire);
      if (head - tail_cache_ == N) {
        dropped_.store(dropped_.load(std::memory_order_relaxed) + 1, std::memory_order_relaxed);
        return false;
      }
    }
    slots_[head & (N - 1)] = value;
    head_.store(head + 1, std::memory_order_release);
    return true;
  }

  // Consumer side. False when the ring is empty.
  bool try_pop(T& out) noexcept {
    const std::uint64_t tail = tail_.load(std::memory_order_relaxed);
    if (tail == head_cache_) {
      head_cache_ = head_.load(std::memory_order_acquire);
      if (tail == head_cache_) return false;
    }
    out = slots_[tail & (N - 1)];
    tail_.store(tail + 1, std::memory_order_release);
    return true;
  }

  // Either side; a snapshot that may be stale by the time it is used.
  std::size_t size() const noexcept {
    return static_cast<std::size_t>(head_.load(std::memory_order_acquire) -
                                    tail_.load(std::memory_order_acquire));
  }
  bool empty() const noexcept { return size() == 0; }

  // Pushes refused because the ring was full, since construction. Written by the producer only.
  std::uint64_t dropped() const noexcept { return dropped_.load(std::memory_order_relaxed); }

 private:
  // Producer-owned line: its index and its cached view of the consumer's index.
  alignas(kCacheLine) std::atomic<std::uint64_t> head_{0};
  std::uint64_t tail_cache_ = 0;
  std::atomic<std::uint64_t> dropped_{0};
  // Consumer-owned line.
  alignas(kCacheLine) std::atomic<std::uint64_t> tail_{0};
  std::uint64_t head_cache_ = 0;
  alignas(kCacheLine) std::array<T, N> slots_{};
};

// Data leaving the real-time thread.
template <class T, std::size_t N>
class RtToNonRt {
 public:
  static constexpr std::size_t kCapacity = N;
  bool push_from_rt(const T& v) noexcept { return ring_.try_push(v); }
  bool pop_outside_rt(T& out) noexcept { return ring_.try_pop(out); }
  std::size_t size() const noexcept { return ring_.size(); }
  std::uint64_t dropped() const noexcept { return ring_.dropped(); }

 private:
  SpscRing<T, N> ring_;
};

// Data entering the real-time thread.
template <class T, std::size_t N>
class NonRtToRt {
 public:
  static constexpr std::size_t kCapacity = N;
  bool push_to_rt(const T& v) noexcept { return ring_.try_push(v); }
  bool pop_in_rt(T& out) noexcept { return ring_.try_pop(out); }
  std::size_t size() const noexcept { return ring_.size(); }
  std::uint64_t dropped() const noexcept { return ring_.dropped(); }

 private:
  SpscRing<T, N> ring_;
};

}  // namespace gl::rt
