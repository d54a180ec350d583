// Logging what remote peers send, without letting them write the log: strings escaped and
// bounded, repeated lines summed (a flood of bad commands is one line per second, not ten
// thousand), and Cyclone DDS's own warnings (a sample it could not read, an oversized one)
// routed through the same limits. None of this is real-time code.
#pragma once

#include <chrono>
#include <cstddef>
#include <cstdint>
#include <mutex>
#include <string>
#include <string_view>

#include <spdlog/spdlog.h>

namespace gl::daemon {

// A string from a remote peer, fit for one log line: bytes outside printable ASCII (a newline
// would forge a line, an escape sequence would drive the terminal) become \xNN, a backslash
// \\; at most `max` characters of the input are shown, then how many more there were. An empty
// string reads "" (the two quotes, so that it is seen).
std::string printable(std::string_view text, std::size_t max = 80);

// For a line of the daemon's own that may hold a peer's strings, some of them escaped already
// by printable(): control and non-ASCII bytes become \xNN, a backslash stays as it is (so that
// an escape already made reads the same, and none is doubled). At most `max` bytes.
std::string printable_line(std::string_view text, std::size_t max = 1000);

// Lines of one kind, at most one per period: the first goes out at once; the rest are counted
// and summed by flush() into one line ("N more <kind> in the last 1.0 s; the last: ...").
// Thread-safe.
class LogLimiter {
 public:
  using Clock = std::chrono::steady_clock;
  explicit LogLimiter(std::string kind,
                      std::chrono::milliseconds period = std::chrono::milliseconds(1000));

  void log(spdlog::level::level_enum level, std::string line, Clock::time_point now = Clock::now());
  // The summary of what was held back, once the period is over (or now, with `force`).
  void flush(Clock::time_point now = Clock::now(), bool force = false);

  std::uint64_t logged() const;
  std::uint64_t held_back() const;

 private:
  void flush_locked(Clock::time_point now);

  const std::string kind_;
  const std::chrono::milliseconds period_;
  mutable std::mutex mutex_;
  Clock::time_point window_end_{};
  std::uint64_t pending_ = 0;
  spdlog::level::level_enum pending_level_ = spdlog::level::info;
  std::string last_;
  std::uint64_t logged_ = 0;
  std::uint64_t held_back_ = 0;
};

// Cyclone DDS's log (its errors and warnings: a sample that could not be deserialized, one over
// Internal/MaxSampleSize, a socket error) into spdlog, escaped and limited like the rest, for as
// long as the object lives. One per process.
class DdsLogSink {
 public:
  DdsLogSink();
  ~DdsLogSink();
  DdsLogSink(const DdsLogSink&) = delete;
  DdsLogSink& operator=(const DdsLogSink&) = delete;

  void flush(LogLimiter::Clock::time_point now = LogLimiter::Clock::now(), bool force = false);

 private:
  LogLimiter limiter_{"DDS warnings"};
};

}  // namespace gl::daemon
