#include "idl/presence.hpp"

#include <fcntl.h>
#include <sys/socket.h>
#include <sys/un.h>
#include <unistd.h>

#include <fmt/format.h>

#include <cerrno>
#include <cstddef>
#include <cstring>
#include <fstream>
#include <stdexcept>

namespace gl::presence {
namespace {

// The abstract address (a leading NUL, no file) and its length.
socklen_t address(const std::string& cavity, sockaddr_un& a) {
  std::memset(&a, 0, sizeof a);
  a.sun_family = AF_UNIX;
  const std::string name = "guidelockd/" + cavity;
  const std::size_t n = std::min(name.size(), sizeof a.sun_path - 1);
  std::memcpy(a.sun_path + 1, name.data(), n);
  return static_cast<socklen_t>(offsetof(sockaddr_un, sun_path) + 1 + n);
}

}  // namespace

Listener::Listener(const std::string& cavity) {
  fd_ = ::socket(AF_UNIX, SOCK_STREAM | SOCK_NONBLOCK | SOCK_CLOEXEC, 0);
  if (fd_ < 0) throw std::runtime_error(fmt::format("socket: {}", std::strerror(errno)));
  sockaddr_un a{};
  const socklen_t len = address(cavity, a);
  // A large queue: a stopped daemon accepts nothing, and each client that looks takes a place.
  if (::bind(fd_, reinterpret_cast<const sockaddr*>(&a), len) != 0 || ::listen(fd_, 512) != 0) {
    const int e = errno;
    ::close(fd_);
    fd_ = -1;
    if (e == EADDRINUSE) {
      throw Taken(
          fmt::format("the local presence socket @guidelockd/{} is held by another "
                      "process of this host",
                      cavity));
    }
    throw std::runtime_error(
        fmt::format("the local presence socket @guidelockd/{}: {}", cavity, std::strerror(e)));
  }
}

Listener::~Listener() {
  if (fd_ >= 0) ::close(fd_);
}

void Listener::drain() noexcept {
  for (int i = 0; i < 64; ++i) {
    const int c = ::accept4(fd_, nullptr, nullptr, SOCK_CLOEXEC);
    if (c < 0) return;
    ::close(c);
  }
}

char process_state(pid_t pid) {
  std::ifstream in(fmt::format("/proc/{}/stat", pid));
  std::string stat;
  if (!std::getline(in, stat)) return '?';
  // "PID (COMM) S ...": COMM may hold spaces and parentheses; the state follows the last ')'.
  const auto close = stat.rfind(')');
  if (close == std::string::npos || close + 2 >= stat.size()) return '?';
  return stat[close + 2];
}

std::string process_name(pid_t pid) {
  std::ifstream in(fmt::format("/proc/{}/comm", pid));
  std::string name;
  std::getline(in, name);
  return name;
}

std::optional<Local> find_local(const std::string& cavity) {
  const int fd = ::socket(AF_UNIX, SOCK_STREAM | SOCK_NONBLOCK | SOCK_CLOEXEC, 0);
  if (fd < 0) return std::nullopt;
  sockaddr_un a{};
  const socklen_t len = address(cavity, a);
  std::optional<Local> out;
  // A stopped listener's kernel queue still completes the connection (up to its backlog; a full
  // one answers EAGAIN, which also means someone listens).
  const int rc = ::connect(fd, reinterpret_cast<const sockaddr*>(&a), len);
  if (rc == 0 || errno == EAGAIN) {
    Local l;
    ucred cred{};
    socklen_t clen = sizeof cred;
    if (rc == 0 && ::getsockopt(fd, SOL_SOCKET, SO_PEERCRED, &cred, &clen) == 0) {
      l.pid = cred.pid;
      l.state = process_state(cred.pid);
      l.stopped = l.state == 'T' || l.state == 't';
    } else {
      // The queue is full (EAGAIN): hundreds of connections unaccepted, which a running daemon
      // drains every few milliseconds. Its pid is not to be had this way.
      l.queue_full = true;
      l.stopped = true;
    }
    out = l;
  }
  ::close(fd);
  return out;
}

std::string describe(const std::string& cavity, const Local& l) {
  const std::string who = l.pid > 0 ? fmt::format("guidelockd pid {} of cavity '{}'", l.pid, cavity)
                                    : fmt::format("a guidelockd of cavity '{}'", cavity);
  if (l.queue_full) {
    return fmt::format(
        "{} listens on this host but has accepted nothing for a while (its queue is full): it "
        "is stopped (SIGSTOP, a debugger, a suspended job) or hung; `ps -C guidelockd -o "
        "pid,stat` shows which",
        who);
  }
  if (l.stopped) {
    return fmt::format(
        "{} runs on this host but is stopped (process state {}: SIGSTOP, a debugger or a "
        "suspended job), so it cannot answer; `kill -CONT {}` resumes it",
        who, l.state, l.pid);
  }
  return fmt::format(
      "{} runs on this host (process state {}) but did not answer over DDS: it may still be "
      "starting or be overloaded, or it uses another DDS configuration or domain "
      "(CYCLONEDDS_URI) or DDS Security",
      who, l.state);
}

}  // namespace gl::presence
