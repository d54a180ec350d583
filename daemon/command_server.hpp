// guidelockd's command server: turns each Command an operator's client sends into an rt::Command
// for the RT loop or into a reason it is refused, and answers it (ACCEPTED or REJECTED at once,
// then COMPLETED or REJECTED when the loop has done it). It knows no DDS entity: what comes in is
// the Command as the topic carries it (with what the walk of its bytes found), what
// goes out are the acks it hands to `send_ack`, the commands it pushes through `push` and the
// answers it takes through `pop_result`, so that everything it decides is unit-tested without a
// participant (tests/unit/daemon_command_server_test.cpp). DdsBridge connects it to the topics.
//
// What it decides: commands that cannot be answered (a NUL inside the client or cavity, another
// cavity, a client id out of bounds) are logged, not executed; a repeated (client, correlation)
// is answered again with the answer it had, not executed again (ClientTable, bounded); a command
// past the client's deadline is refused; ARM's strategy, mode and ratio, and a SET's settings as
// a whole (apply_settings, the loop's consistency, the servo design), are checked before the loop
// sees them; a set waits for the previous one, so that two cannot build on the same revision.
// It also holds the parameter set in force and where each value came from (Parameter.source).
//
// Threads: handle() and poll() run on one thread, the bridge's command thread, which is thereby
// the only producer of the loop's command ring and the only consumer of its results. parameters()
// and answer_later() may be called from any thread.
#pragma once

#include <array>
#include <atomic>
#include <chrono>
#include <cstdint>
#include <functional>
#include <map>
#include <mutex>
#include <optional>
#include <span>
#include <string>
#include <string_view>
#include <utility>
#include <vector>

#include "daemon/client_table.hpp"
#include "daemon/log.hpp"
#include "idl/guidelock.h"
#include "idl/wire.hpp"
#include "lock/controller.hpp"
#include "rt/backend.hpp"
#include "rt/messages.hpp"
#include "rt/options.hpp"
#include "setup/config.hpp"
#include "snapshot/taker.hpp"

namespace gl::daemon {

// Applies `settings` (name = value) to copies of the option sets and checks the result as a
// whole; on success the copies replace the originals. Names are the keys of
// lock::controller_params() and lock::servo_params(), optionally prefixed "lock." / "servo.".
// Returns every error (nothing applied when any).
ConfigErrors apply_settings(const std::vector<std::pair<std::string, double>>& settings,
                            lock::ControllerOptions& lock_options,
                            lock::ServoOptions& servo_options);

// One answer to one command, as the CommandAck topic carries it.
struct Ack {
  std::string client;
  std::uint64_t correlation = 0;
  gl_msg_AckStatus status = gl_msg_ACCEPTED;
  std::string reason;  // at most 255 characters (cut with a pointer to the log)
  lock::State state = lock::State::kIdle;
  std::uint32_t revision = 0;
};

// The parameter set in force: what Parameters publishes and a snapshot records.
struct ParameterSet {
  lock::ControllerOptions lock;
  lock::ServoOptions servo;
  std::uint32_t revision = 0;
  std::map<std::string, std::string, std::less<>> sources;  // by key: default, file, ...
};

class CommandServer {
 public:
  // Who sent a command that is still to be answered.
  struct Requester {
    std::string client;
    std::uint64_t correlation = 0;
    gl_msg_CommandKind kind = gl_msg_DISARM;
  };

  // What the server reaches outside itself. `status`, `push` and `pop_result` are the loop's
  // status snapshot and its rings; `send_ack` writes one ack.
  struct Io {
    std::function<rt::LoopStatus()> status;
    std::function<bool(const rt::Command&)> push;
    std::function<bool(rt::CommandResult&)> pop_result;
    std::function<void(const Ack&)> send_ack;
  };

  // The daemon's snapshots, for SNAPSHOT and FETCH_SNAPSHOT (absent: [daemon] snapshots = false,
  // both are refused saying so). `request` queues a snapshot (or says why not), `find` gives a
  // file's path (empty: none), `fetch` queues a fetch (or says why not); each finished request
  // or fetch comes back through answer_later().
  struct Snapshots {
    std::function<std::optional<std::string>(std::uint64_t tag)> request;
    std::function<std::string(const std::string& id)> find;
    std::function<std::optional<std::string>(const Requester& who, const std::string& id,
                                             const std::string& path)>
        fetch;
  };

  // `config` and `running` are the configuration the loop was built with (the cavity, the bounds
  // on what clients make it remember: [daemon] max_clients and duplicate_window; the parameter
  // set in force, its revision and the values' sources); `backend` is the loop's backend,
  // against which a set is checked.
  CommandServer(const setup::Config& config, const lock::ControllerConfig& running,
                const rt::BackendInfo& backend, Io io);

  void attach_snapshots(Snapshots snapshots) { snapshots_ = std::move(snapshots); }

  // One command as the topic delivered it, and what the walk of its serialized form found
  // (dds::check_command_strings: a NUL inside a string, or bytes that do not walk).
  void handle(const gl_msg_Command& c, const dds::WireFinding& wire_check);

  // Answers what the loop and the snapshot and fetch threads finished, and flushes the rate-
  // limited log lines (`final`: everything still summed).
  void poll(bool final = false);

  // True while a command waits for the loop's answer (the caller looks more often then).
  bool waiting() const noexcept { return !pending_.empty(); }

  // The answer to a snapshot request (`tag` as given to Snapshots::request, `who` empty) or to
  // a fetch (`tag` 0, `who` set), sent by the next poll(). Any thread.
  void answer_later(std::uint64_t tag, const Requester& who, bool ok, std::string reason);

  // The parameter set in force. With `mark_published`, the change flag is cleared. Any thread.
  ParameterSet parameters(bool mark_published = false);
  bool parameters_changed();  // since the last parameters(true); any thread

  struct Incoming;
  // How the server takes one kind of command (command_server.cpp, rows()): the RT loop's
  // command, the handler that parses and checks it (returns the refusal, or nothing), and the
  // refusal when the controller finds it not applicable ({name} and {state} filled in).
  using Handler = std::optional<std::string> (CommandServer::*)(Incoming&);
  struct Row {
    gl_msg_CommandKind kind;
    std::optional<rt::CommandKind> rt_kind;  // none: not for the RT loop (the handler answers)
    Handler handler;
    std::string_view not_applicable;
  };
  static const std::array<Row, 9>& rows();
  static const Row* row(gl_msg_CommandKind kind);  // nullptr: not a kind the IDL has

  std::uint64_t commands_received() const noexcept { return commands_; }
  // Commands that could not be answered (no usable client id or cavity): logged only.
  std::uint64_t commands_unanswerable() const noexcept { return unanswerable_; }

 private:
  struct Pending {
    Requester who;
    bool has_config = false;
    lock::ControllerOptions lock_options;
    lock::ServoOptions servo_options;
  };
  struct Later {
    std::uint64_t tag = 0;
    Requester who;
    bool ok = false;
    std::string reason;
  };

 public:
  // A command being handled: the handler fills the loop's command and what to remember, or
  // answers it itself (answered: not for the loop).
  struct Incoming {
    const gl_msg_Command& c;
    const std::string& client;
    const rt::LoopStatus& status;
    rt::Command cmd;
    Pending pending;
    bool answered = false;
  };

 private:
  std::optional<std::string> to_loop(Incoming& in);  // nothing to parse
  std::optional<std::string> parse_arm(Incoming& in);
  std::optional<std::string> parse_set(Incoming& in);
  std::optional<std::string> snapshot_or_fetch(Incoming& in);

  void ack(const std::string& client, std::uint64_t correlation, gl_msg_AckStatus status,
           const std::string& reason, lock::State state, std::uint32_t revision);
  void reject(const gl_msg_Command& c, const std::string& client, const rt::LoopStatus& status,
              const std::string& why);
  bool duplicate(const std::string& client, std::uint64_t correlation);
  void handle_result(const rt::CommandResult& r);
  // Answers the loop's results until no parameter set is pending; false after `timeout`.
  bool settle_pending_sets(std::chrono::microseconds timeout);
  void answer_finished();

  const std::string cavity_;
  rt::LoopOptions loop_options_;
  rt::BackendInfo backend_;
  Io io_;
  std::optional<Snapshots> snapshots_;

  // The parameter set in force (command thread; read by any thread under mutex_).
  std::mutex mutex_;
  ParameterSet in_force_;
  bool parameters_changed_ = true;

  std::uint32_t next_id_ = 1;
  std::map<std::uint32_t, Pending> pending_;              // by rt::Command id
  std::map<std::uint64_t, Requester> snapshot_requests_;  // by tag (a command id)
  // Recent (client, correlation) pairs and the last ack sent, to answer duplicates; bounded
  // ([daemon] max_clients, duplicate_window).
  ClientTable<gl_msg_AckStatus> clients_;
  std::mutex later_mutex_;
  std::vector<Later> later_;  // bounded by the requests and fetches admitted

  // Log lines, at most one a second of each kind (the rest summed).
  LogLimiter log_rejected_{"rejected commands"};
  LogLimiter log_done_{"completed commands"};
  LogLimiter log_noop_{"sets that changed nothing"};  // apart: they cannot hide real ones
  LogLimiter log_refused_{"commands refused by the control loop"};
  LogLimiter log_unanswerable_{"unanswerable commands"};
  std::atomic<std::uint64_t> unanswerable_{0};
  std::atomic<std::uint64_t> commands_{0};
};

}  // namespace gl::daemon
