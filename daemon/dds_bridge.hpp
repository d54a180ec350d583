// The DDS side of guidelockd: publishes Telemetry, LockEvent, Status and Parameters, takes
// Commands and answers each with CommandAck. Everything here runs on normal-priority threads;
// the RT loop is reached only through its rings and its status snapshot.
//
// Threads: a command thread of its own waits on the Command reader (and the loop's results
// every millisecond), validates each command as a whole, queues it for the RT loop (it is the
// only producer of the command ring) and writes ACCEPTED/REJECTED, then COMPLETED or REJECTED
// when the loop reports the result (it is the only consumer of the results ring). The
// supervisor's thread calls on_record(), on_telemetry() and poll() for the rest.
#pragma once

#include <atomic>
#include <chrono>
#include <condition_variable>
#include <cstdint>
#include <deque>
#include <map>
#include <mutex>
#include <optional>
#include <span>
#include <string>
#include <string_view>
#include <thread>
#include <vector>

#include <toml++/toml.h>

#include "daemon/client_table.hpp"
#include "daemon/log.hpp"
#include "idl/dds.hpp"
#include "rt/loop.hpp"
#include "rt/thread_setup.hpp"
#include "setup/options.hpp"
#include "snapshot/taker.hpp"

namespace gl::daemon {

struct DdsBridgeOptions {
  std::string cavity = "arm1";
  pid_t rt_tid = 0;                   // the RT thread, whose page faults Status reports (0: none)
  double status_rate_hz = 5.0;        // periodic Status, besides every change [Hz]
  double heartbeat_timeout_s = 0.25;  // Status.rt_alive false after the heartbeat stalls this long
  int telemetry_batch = 100;          // frames per Telemetry sample [1, 1000]
  dds::SecurityOptions security;      // DDS Security (off by default)
  // Bounds on what clients create ([daemon] keys of the same names, setup/options.hpp).
  int max_clients = 64;
  int duplicate_window = 256;
  int ack_history = 1024;
  int ack_replay = 64;
  int command_queue = 256;
  int snapshot_fetches = 4;  // [daemon] snapshot_fetches
};

class SnapshotService;

// With security on: every file checked (dds::verify_security_files), a problem as one error
// keyed "dds.<file key>" naming the file and the reason. Nothing when security is off.
ConfigErrors check_dds_security(const dds::SecurityOptions& security);

// Applies `settings` (name = value) to copies of the option sets and checks the result as a
// whole; on success the copies replace the originals. Names are the keys of
// lock::controller_params() and lock::servo_params(), optionally prefixed "lock." / "servo.".
// Returns every error (nothing applied when any).
ConfigErrors apply_settings(const std::vector<std::pair<std::string, double>>& settings,
                            lock::ControllerOptions& lock_options,
                            lock::ServoOptions& servo_options);

class DdsBridge {
 public:
  // `config` is the configuration the loop runs with (its lock and servo sections are the
  // current parameter set, revision config.revision). Creates the participant and all
  // entities; throws gl::dds::Error naming the failed call.
  DdsBridge(rt::Loop& loop, const setup::Config& config, const lock::ControllerConfig& running,
            DdsBridgeOptions options);
  ~DdsBridge();  // stops the command thread

  // The daemon's snapshots (absent: [daemon] snapshots = false, SNAPSHOT and FETCH_SNAPSHOT
  // are rejected saying so). Before start(); `service` outlives the bridge's threads.
  void attach_snapshots(SnapshotService* service) noexcept { snapshots_ = service; }

  void start();  // the command thread; publishes the initial Parameters and Status
  void stop();

  // The snapshot thread: a snapshot was written, lost or failed (SnapshotService's on_done).
  void on_snapshot_done(const snapshot::Done& d);
  // The parameter set in force, as a snapshot records it (any thread).
  snapshot::Context snapshot_context();

  // Supervisor thread.
  void on_record(const lock::AttemptRecord& r);
  void on_telemetry(const rt::TelemetryFrame& f);
  void poll(std::chrono::steady_clock::time_point now);
  void set_ready() noexcept;  // the supervisor saw READY (baseline of the page-fault count)

  // Counters for the summary and tests.
  std::uint64_t commands_received() const noexcept { return commands_; }
  std::uint64_t write_errors() const noexcept { return write_errors_; }
  // Commands that could not be answered (no usable client id or cavity): logged only.
  std::uint64_t commands_unanswerable() const noexcept { return unanswerable_; }

 private:
  struct Pending {
    std::string client;
    std::uint64_t correlation = 0;
    gl_msg_CommandKind kind = gl_msg_DISARM;
    bool has_config = false;
    lock::ControllerOptions lock_options;
    lock::ServoOptions servo_options;
  };

  void command_thread();
  void fetch_thread();
  // Answers what the snapshot and fetch threads finished (command thread).
  void answer_async();
  void handle_snapshot(const gl_msg_Command& c, const std::string& client,
                       const rt::LoopStatus& status);
  void publish_snapshot_list();
  void handle(const gl_msg_Command& c, std::span<const unsigned char> wire);
  void handle_result(const rt::CommandResult& r);
  // Answers the loop's results until no parameter set is pending; false after `timeout`.
  bool settle_pending_sets(std::chrono::microseconds timeout);
  void ack(const std::string& client, std::uint64_t correlation, gl_msg_AckStatus status,
           const std::string& reason, lock::State state, std::uint32_t revision);
  bool duplicate(const std::string& client, std::uint64_t correlation);
  void publish_status(const rt::LoopStatus& s);
  void check_peers(std::chrono::steady_clock::time_point now);
  void publish_parameters();
  void count(dds_return_t rc);

  rt::Loop& loop_;
  DdsBridgeOptions options_;
  rt::LoopOptions loop_options_;
  std::string backend_name_;

  dds::Participant participant_;
  dds::Writer<gl_msg_Telemetry> telemetry_;
  dds::Writer<gl_msg_LockEvent> events_;
  dds::Writer<gl_msg_Status> status_;
  // Every Status of this cavity, ours and any other daemon's: two daemons that started within
  // [daemon] peer_check of each other both missed the other; this finds them (check_peers).
  std::optional<dds::Reader<gl_msg_Status>> peers_;  // absent if DDS Security does not grant it
  std::chrono::steady_clock::time_point next_peer_report_{};
  dds::Writer<gl_msg_Parameters> parameters_;
  dds::Writer<gl_msg_CommandAck> acks_;
  dds::Writer<gl_msg_SnapshotList> snapshot_list_;
  dds::Writer<gl_msg_SnapshotData> snapshot_data_;
  dds::Reader<gl_msg_Command> commands_reader_;
  dds::WaitSet waitset_;

  // The parameter set in force and the id of the next command (command thread; read by the
  // supervisor thread for Parameters and Status under mutex_).
  std::mutex mutex_;
  lock::ControllerOptions lock_options_;
  lock::ServoOptions servo_options_;
  std::uint32_t revision_ = 0;
  bool parameters_dirty_ = true;
  // Where each parameter's value comes from (Parameter.source), by key; under mutex_.
  std::map<std::string, std::string, std::less<>> sources_;

  std::uint32_t next_id_ = 1;
  std::map<std::uint32_t, Pending> pending_;  // by rt::Command id
  // Recent (client, correlation) pairs and the last ack sent, to answer duplicates; bounded
  // (options_.max_clients, duplicate_window).
  ClientTable<gl_msg_AckStatus> clients_;
  // Command thread's log lines, at most one a second of each kind (the rest summed).
  LogLimiter log_rejected_{"rejected commands"};
  LogLimiter log_done_{"completed commands"};
  LogLimiter log_noop_{"sets that changed nothing"};  // apart: they cannot hide real ones
  LogLimiter log_refused_{"commands refused by the control loop"};
  LogLimiter log_unanswerable_{"unanswerable commands"};
  std::atomic<std::uint64_t> unanswerable_{0};

  // Snapshots: requests waiting for their file (by tag: a command id), fetches waiting for the
  // fetch thread, and the answers the two threads hand back to the command thread.
  SnapshotService* snapshots_ = nullptr;
  std::map<std::uint64_t, Pending> snapshot_requests_;  // command thread
  struct Fetch {
    Pending who;
    std::string id;
    std::string path;
  };
  struct AsyncAnswer {
    std::uint64_t tag = 0;  // a snapshot request's, or 0 with who set (a fetch)
    Pending who;
    bool ok = false;
    std::string reason;
  };
  std::mutex async_mutex_;
  std::condition_variable fetch_wake_;
  std::deque<Fetch> fetches_;         // bounded: options_.snapshot_fetches
  std::vector<AsyncAnswer> answers_;  // bounded by the requests and fetches admitted
  std::atomic<bool> snapshot_list_dirty_{true};
  std::chrono::steady_clock::time_point next_snapshot_list_{};
  std::thread fetch_thread_;

  // Telemetry batch being filled (supervisor thread): mean, min and max of each channel.
  std::vector<float> pdh_, trans_, out_;
  std::vector<float> pdh_min_, pdh_max_, trans_min_, trans_max_, out_min_, out_max_;
  std::vector<std::uint8_t> state_;
  std::int64_t batch_first_ = 0;
  std::int64_t last_frame_sample_ = -1;
  std::uint64_t telemetry_seq_ = 0;
  double frame_dt_s_ = 0.0;

  std::string host_;  // gethostname(), published in Status
  std::string boot_;  // this run's random id, in Status and every LockEvent
  std::chrono::steady_clock::time_point started_;
  // The RT thread's page faults when the loop became ready (baseline of Status' count).
  std::uint64_t faults_at_ready_ = 0;
  bool ready_seen_ = false;
  bool ready_ = false;
  std::chrono::steady_clock::time_point next_status_{};
  rt::LoopStatus last_status_{};
  bool status_sent_ = false;
  // RT liveness: the heartbeat (LoopStatus::cycles) last seen and when it last advanced.
  std::uint64_t last_cycles_ = 0;
  std::chrono::steady_clock::time_point cycles_advanced_{};
  bool rt_alive_ = true;

  std::atomic<bool> stop_{false};
  std::thread thread_;
  std::atomic<std::uint64_t> commands_{0};
  std::atomic<std::uint64_t> write_errors_{0};
};

}  // namespace gl::daemon
