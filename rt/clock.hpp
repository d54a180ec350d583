// The monotonic clock in nanoseconds and absolute sleeps on it: the one time base of the loop,
// the dsk backend and the bridge emulator. Real-time safe: clock_gettime is a vDSO call, nothing
// allocates or locks.
#pragma once

#include <time.h>

#include <cerrno>
#include <cstdint>

namespace gl::rt {

inline constexpr std::int64_t kNsPerS = 1'000'000'000;

// CLOCK_MONOTONIC now [ns].
inline std::int64_t now_ns() noexcept {
  timespec ts{};
  clock_gettime(CLOCK_MONOTONIC, &ts);
  return static_cast<std::int64_t>(ts.tv_sec) * kNsPerS + ts.tv_nsec;
}

inline timespec to_timespec(std::int64_t ns) noexcept {
  timespec ts{};
  ts.tv_sec = static_cast<time_t>(ns / kNsPerS);
  ts.tv_nsec = static_cast<long>(ns % kNsPerS);
  return ts;
}

// Sleeps until t_ns on CLOCK_MONOTONIC; false if a signal interrupted it first.
inline bool sleep_until_ns_or_signal(std::int64_t t_ns) noexcept {
  const timespec ts = to_timespec(t_ns);
  return clock_nanosleep(CLOCK_MONOTONIC, TIMER_ABSTIME, &ts, nullptr) != EINTR;
}

// Sleeps until t_ns on CLOCK_MONOTONIC, resuming after signals.
inline void sleep_until_ns(std::int64_t t_ns) noexcept {
  while (!sleep_until_ns_or_signal(t_ns)) {
  }
}

}  // namespace gl::rt
