// The systemd notification protocol (sd_notify(3)), written directly: one datagram per message
// to the unix socket named by $NOTIFY_SOCKET (a path, or an abstract name starting with '@').
// Without $NOTIFY_SOCKET (not started by systemd) every send is a no-op, so the daemon runs the
// same under a shell.
#pragma once

#include <chrono>
#include <optional>
#include <string>
#include <string_view>

namespace gl::daemon {

class Notifier {
 public:
  // Reads $NOTIFY_SOCKET, $WATCHDOG_USEC and $WATCHDOG_PID (the watchdog applies to this process
  // only when WATCHDOG_PID is unset or names it).
  static Notifier from_environment();

  Notifier() = default;
  ~Notifier();
  Notifier(Notifier&& other) noexcept;
  Notifier& operator=(Notifier&& other) noexcept;
  Notifier(const Notifier&) = delete;
  Notifier& operator=(const Notifier&) = delete;

  bool enabled() const noexcept { return fd_ >= 0; }
  // The watchdog timeout systemd enforces, when it enforces one.
  std::optional<std::chrono::microseconds> watchdog_timeout() const noexcept { return watchdog_; }
  const std::string& socket_path() const noexcept { return path_; }

  // Sends "READY=1", "WATCHDOG=1", "STOPPING=1", "STATUS=..." (newline-separated assignments).
  // False when enabled and the datagram could not be sent.
  bool send(std::string_view message) const noexcept;

 private:
  int fd_ = -1;
  std::string path_;
  std::optional<std::chrono::microseconds> watchdog_;
};

}  // namespace gl::daemon
