// A DDS client of one cavity's guidelockd: sends commands and waits for their acknowledgement,
// reads Status, Parameters, LockEvents and Telemetry. Used by guidelockctl and the benchmarks.
// Not real-time code.
#pragma once

#include <chrono>
#include <cmath>
#include <cstdint>
#include <optional>
#include <string>
#include <string_view>
#include <utility>
#include <vector>

#include "idl/dds.hpp"

namespace gl::client {

// guidelockctl's exit codes (documented in its --help and the README).
enum Exit : int {
  kOk = 0,
  kUsage = 2,         // the command line was wrong (nothing was sent)
  kRejected = 3,      // the daemon rejected the command (reason printed)
  kTimeout = 4,       // the daemon is there but did not answer in time
  kNoDaemon = 5,      // no daemon for that cavity answered within the timeout
  kDdsError = 6,      // DDS could not be set up
  kNotPermitted = 7,  // DDS Security refused this participant the topic
  kRtStalled = 8,     // status: the daemon answers but its RT loop is stalled (Status.rt_alive)
  kOutputError = 9,   // the output could not be written (telemetry --csv: a full disk, EIO)
};

struct Ack {
  gl_msg_AckStatus status = gl_msg_REJECTED;
  std::string reason;
  std::string state;
  std::uint32_t param_revision = 0;
};

struct CommandSpec {
  gl_msg_CommandKind kind = gl_msg_DISARM;
  std::string strategy;                                  // ARM
  std::string mode;                                      // ARM
  double ratio = NAN;                                    // ARM; NaN: the daemon's default
  std::vector<std::pair<std::string, double>> settings;  // SET_PARAMETERS
  std::string snapshot;                                  // FETCH_SNAPSHOT: the id
  // The deadline the command carries (Command.valid_until_ns); by default the client's own,
  // set by send() from its timeout.
  std::optional<std::chrono::system_clock::time_point> valid_until;
};

// The deadline send() gives a command it waits `timeout` for: the daemon executes nothing
// after it, and it comes early enough (a fifth of the wait, at most 1 s) that an acceptance
// just before it still reaches the client.
std::chrono::system_clock::time_point command_deadline(std::chrono::system_clock::time_point sent,
                                                       std::chrono::milliseconds timeout);

struct CommandOutcome {
  int exit = kOk;
  std::optional<Ack> accepted;  // the ACCEPTED ack, if one came
  std::optional<Ack> final;     // COMPLETED or REJECTED
  std::chrono::nanoseconds to_accepted{0};
  std::chrono::nanoseconds to_final{0};
  int resends = 0;      // the command written again for want of any answer (see send())
  std::string message;  // for the user when exit != kOk
};

class Client {
 public:
  // `client_id` empty: host name (shortened to fit), process id and a random suffix; a given id
  // longer than the topic's 64 characters is std::invalid_argument. With `security.enabled` the
  // participant uses DDS Security (dds::SecurityError when a file is unusable; dds::Error with
  // DDS_RETCODE_NOT_ALLOWED_BY_SECURITY when the permissions do not grant publishing Command).
  Client(std::string cavity, std::string client_id = {}, const dds::SecurityOptions& security = {});

  const std::string& cavity() const noexcept { return cavity_; }
  const std::string& id() const noexcept { return id_; }
  dds::Participant& participant() noexcept { return participant_; }

  // Waits until the daemon's Command reader is matched; false on timeout.
  bool wait_for_daemon(std::chrono::milliseconds timeout);

  // Sends one command (a fresh correlation id unless given) and waits for its final ack.
  CommandOutcome send(const CommandSpec& spec, std::chrono::milliseconds timeout,
                      std::optional<std::uint64_t> correlation = std::nullopt);

 private:
  // The next ack for `correlation` (in arrival order), or nullopt at the deadline.
  std::optional<Ack> wait_ack(std::uint64_t correlation,
                              std::chrono::steady_clock::time_point deadline);

  std::string cavity_;
  std::string id_;
  bool secure_ = false;  // DDS Security on (the no-daemon message hints at it when off)
  dds::Participant participant_;
  dds::Writer<gl_msg_Command> commands_;
  dds::Reader<gl_msg_CommandAck> acks_;
  dds::WaitSet waitset_;
  std::uint64_t next_correlation_;
  std::vector<std::pair<std::uint64_t, Ack>> early_;  // acks taken, not yet consumed
};

// A snapshot file fetched from the daemon (FETCH_SNAPSHOT): its bytes, as the daemon's
// SnapshotData pieces carried them, and the final ack.
struct FetchOutcome {
  int exit = kOk;
  std::string message;               // for the user when exit != kOk
  std::vector<unsigned char> bytes;  // the whole file when exit == kOk
  std::size_t pieces = 0;
  std::chrono::nanoseconds elapsed{0};
};

// Fetches snapshot `id` through `client`: subscribes to SnapshotData first (it is volatile),
// sends FETCH_SNAPSHOT, and collects the pieces addressed to that command until they cover the
// file. kTimeout when they do not arrive within `timeout`; kRejected with the daemon's reason.
FetchOutcome fetch_snapshot(Client& client, const std::string& id,
                            std::chrono::milliseconds timeout);

// The default client id on `host`: host-pid-rand, the host name shortened so that the id fits
// the topic's 64 characters (a longer id would come back truncated in the acks, never matching).
std::string client_id_for(std::string_view host);

// Empty if `spec` fits the Command topic's bounds (at most gl_msg_MAX_SETTINGS settings, keys,
// strategy and mode within their string bounds), else what does not fit and the limit. send()
// checks it first and sends nothing (kUsage) rather than truncating a key or failing in DDS.
std::string command_fit_error(const CommandSpec& spec);

// Why a client may have found no daemon, for its message: a daemon with DDS Security on is
// invisible to a client without it (protected discovery). Empty for a secured client.
std::string no_daemon_hint(bool secured);

// What a client that discovered no daemon of `cavity` within `timeout_s` says and exits with:
// kNoDaemon with the DDS configuration in use and the --secure hint, unless a guidelockd of that
// cavity runs on this host nonetheless (idl/presence.hpp): then kTimeout ("there but not
// answering"), saying whether it is stopped.
struct NotFound {
  int exit = kNoDaemon;
  std::string message;  // without the program's name
};
NotFound not_found(const std::string& cavity, double timeout_s, bool secured);

// A set that names one parameter twice ("ratio=0.1 lock.ratio=0.2"): an error text, or empty.
std::string duplicate_setting_error(const std::vector<std::pair<std::string, double>>& settings);

// Parses "key=value" (value a number, SI units); nullopt with `error` set otherwise.
std::optional<std::pair<std::string, double>> parse_setting(const std::string& text,
                                                            std::string& error);

}  // namespace gl::client
