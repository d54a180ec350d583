// A daemon's presence on this host, apart from DDS: guidelockd listens on the abstract Unix
// socket "@guidelockd/CAVITY" (Linux; it lives in the network namespace and goes with the
// process, so nothing is left behind by a kill). A client that discovered no daemon over DDS asks
// it whether one is there nonetheless, and whether it is stopped (SIGSTOP, a debugger): "there
// but not answering" is then told apart from "not there". Nothing is read or written on the
// socket; the kernel gives the listener's pid (SO_PEERCRED) at connect. A hint, not an
// authentication: any process of the namespace could hold the name first (the daemon then warns).
#pragma once

#include <sys/types.h>

#include <optional>
#include <stdexcept>
#include <string>

namespace gl::presence {

// The name is held by another process of this network namespace.
struct Taken : std::runtime_error {
  using std::runtime_error::runtime_error;
};

// Held by the daemon for its lifetime. Connections are accepted and closed by drain() (the
// daemon's supervisor calls it on every poll), so that clients cannot fill the backlog.
class Listener {
 public:
  // Throws Taken when another process of this network namespace holds the name (a daemon of the
  // same cavity, running or stopped), std::runtime_error naming the socket on any other failure.
  explicit Listener(const std::string& cavity);
  ~Listener();
  Listener(const Listener&) = delete;
  Listener& operator=(const Listener&) = delete;
  void drain() noexcept;

 private:
  int fd_ = -1;
};

struct Local {
  pid_t pid = 0;
  bool stopped = false;     // its /proc state is T (stopped) or t (traced), or its queue is full
  bool queue_full = false;  // connections wait unaccepted: it has not run for a while
  char state = '?';         // the /proc state letter, '?' where it could not be read
};

// The daemon of `cavity` on this host (this network namespace), if one listens.
std::optional<Local> find_local(const std::string& cavity);

// The /proc state letter of a process ('?' when it does not exist or cannot be read).
char process_state(pid_t pid);
// Its command name (/proc/PID/comm), empty when it cannot be read.
std::string process_name(pid_t pid);

// What a client says of a local daemon it could not reach over DDS (one sentence).
std::string describe(const std::string& cavity, const Local& local);

}  // namespace gl::presence
