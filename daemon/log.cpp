#include "daemon/log.hpp"

#include <dds/dds.h>

#include <fmt/format.h>

namespace gl::daemon {

std::string printable(std::string_view text, std::size_t max) {
  if (text.empty()) return "\"\"";
  std::string out;
  const std::size_t n = text.size() < max ? text.size() : max;
  for (std::size_t i = 0; i < n; ++i) {
    const auto c = static_cast<unsigned char>(text[i]);
    if (c == '\\') {
      out += "\\\\";
    } else if (c < 0x20 || c >= 0x7f) {
      out += fmt::format("\\x{:02x}", c);
    } else {
      out += static_cast<char>(c);
    }
  }
  if (text.size() > n) out += fmt::format(" (and {} more bytes)", text.size() - n);
  return out;
}

std::string printable_line(std::string_view text, std::size_t max) {
  std::string out;
  const std::size_t n = text.size() < max ? text.size() : max;
  for (std::size_t i = 0; i < n; ++i) {
    const auto c = static_cast<unsigned char>(text[i]);
    if (c < 0x20 || c >= 0x7f) {
      out += fmt::format("\\x{:02x}", c);
    } else {
      out += static_cast<char>(c);
    }
  }
  if (text.size() > n) out += fmt::format(" (and {} more bytes)", text.size() - n);
  return out;
}

LogLimiter::LogLimiter(std::string kind, std::chrono::milliseconds period)
    : kind_(std::move(kind)), period_(period) {}

void LogLimiter::log(spdlog::level::level_enum level, std::string line, Clock::time_point now) {
  std::lock_guard<std::mutex> g(mutex_);
  if (now >= window_end_) {
    flush_locked(now);
    window_end_ = now + period_;
    ++logged_;
    spdlog::log(level, "{}", line);
    return;
  }
  ++pending_;
  ++held_back_;
  if (level > pending_level_ || pending_ == 1) pending_level_ = level;
  last_ = std::move(line);
}

void LogLimiter::flush(Clock::time_point now, bool force) {
  std::lock_guard<std::mutex> g(mutex_);
  if (pending_ == 0 || (!force && now < window_end_)) return;
  flush_locked(now);
}

void LogLimiter::flush_locked(Clock::time_point now) {
  if (pending_ == 0) return;
  const double span = std::chrono::duration<double>(period_).count();
  spdlog::log(pending_level_,
              "{} more {} in the last {:.1f} s (only one a second is logged); the "
              "last: {}",
              pending_, kind_, span, last_);
  pending_ = 0;
  last_.clear();
  pending_level_ = spdlog::level::info;
  window_end_ = now + period_;
}

std::uint64_t LogLimiter::logged() const {
  std::lock_guard<std::mutex> g(mutex_);
  return logged_;
}

std::uint64_t LogLimiter::held_back() const {
  std::lock_guard<std::mutex> g(mutex_);
  return held_back_;
}

namespace {

void dds_log_write(void* arg, const dds_log_data_t* d) {
  auto* limiter = static_cast<LogLimiter*>(arg);
  std::string_view msg(d->message, d->size);
  while (!msg.empty() && (msg.back() == '\n' || msg.back() == ' ')) msg.remove_suffix(1);
  if (msg.empty()) return;
  const auto level =
      (d->priority & (DDS_LC_ERROR | DDS_LC_FATAL)) != 0 ? spdlog::level::err : spdlog::level::warn;
  // Cyclone's text names the topic and type of a sample it could not read; it never reached
  // the daemon, so no ack can answer it (see the IDL's Command).
  limiter->log(level, "dds (Cyclone): " + printable(msg, 400));
}

}  // namespace

DdsLogSink::DdsLogSink() {
  dds_set_log_mask(DDS_LC_ERROR | DDS_LC_WARNING | DDS_LC_FATAL);
  dds_set_log_sink(&dds_log_write, &limiter_);
}

DdsLogSink::~DdsLogSink() { dds_set_log_sink(nullptr, nullptr); }

void DdsLogSink::flush(LogLimiter::Clock::time_point now, bool force) {
  limiter_.flush(now, force);
}

}  // namespace gl::daemon
