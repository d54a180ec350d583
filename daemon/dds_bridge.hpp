// The DDS side of guidelockd: the participant and its topics, joining the command server
// (daemon/command_server.hpp: what each Command becomes, and its CommandAck) and the publisher
// (daemon/publisher.hpp: Telemetry, LockEvent, Status, Parameters) to them, and the snapshots'
// topics (SnapshotList, SnapshotData). Everything here runs on normal-priority threads; the RT
// loop is reached only through its rings and its status snapshot.
//
// Threads: a command thread of its own waits on the Command reader (and the loop's results
// every millisecond) and runs the command server there, which makes it the only producer of
// the command ring and the only consumer of the results ring. A fetch thread sends snapshot
// files. The supervisor's thread calls on_record(), on_telemetry() and poll() (the publisher).
#pragma once

#include <sys/types.h>

#include <atomic>
#include <chrono>
#include <condition_variable>
#include <cstdint>
#include <deque>
#include <mutex>
#include <set>
#include <string>
#include <thread>

#include "daemon/command_server.hpp"
#include "daemon/publisher.hpp"
#include "idl/dds.hpp"
#include "idl/security.hpp"
#include "rt/loop.hpp"
#include "setup/config.hpp"
#include "snapshot/taker.hpp"

namespace gl::daemon {

// The publisher's options (cavity, RT thread, Status rate and liveness, telemetry batch) and the
// rest of the DDS side's.
struct DdsBridgeOptions : PublisherOptions {
  dds::SecurityOptions security;  // DDS Security (off by default)
  // Bounds on what clients create ([daemon] keys of the same names, setup/options.hpp; the
  // command server takes max_clients and duplicate_window from the configuration itself).
  int ack_history = 1024;
  int ack_replay = 64;
  int command_queue = 256;
  int snapshot_fetches = 4;  // [daemon] snapshot_fetches
};

class SnapshotService;

// With security on: every file checked (dds::verify_security_files), a problem as one error
// keyed "dds.<file key>" naming the file and the reason. Nothing when security is off.
ConfigErrors check_dds_security(const dds::SecurityOptions& security);

class DdsBridge {
 public:
  // `config` is the configuration the loop runs with and `running` the controller configuration
  // it was built with (the current parameter set, revision running.revision). Creates the
  // participant and all entities; throws gl::dds::Error naming the failed call.
  DdsBridge(rt::Loop& loop, const setup::Config& config, const lock::ControllerConfig& running,
            DdsBridgeOptions options);
  ~DdsBridge();  // stops the command thread

  // The daemon's snapshots (absent: [daemon] snapshots = false, SNAPSHOT and FETCH_SNAPSHOT
  // are rejected saying so). Before start(); `service` outlives the bridge's threads.
  void attach_snapshots(SnapshotService* service);

  void start();  // the command thread; publishes the initial Parameters and Status
  void stop();

  // The snapshot thread: a snapshot was written, lost or failed (SnapshotService's on_done).
  void on_snapshot_done(const snapshot::Done& d);
  // The parameter set in force, as a snapshot records it (any thread).
  snapshot::Context snapshot_context();

  // Supervisor thread.
  void on_record(const lock::AttemptRecord& r) { publisher_.on_record(r); }
  void on_telemetry(const rt::TelemetryFrame& f) { publisher_.on_telemetry(f); }
  void poll(std::chrono::steady_clock::time_point now);
  void set_ready() noexcept { publisher_.set_ready(); }

  // Counters for the summary and tests.
  std::uint64_t commands_received() const noexcept { return server_.commands_received(); }
  std::uint64_t write_errors() const noexcept { return errors_.total(); }
  // Commands that could not be answered (no usable client id or cavity): logged only.
  std::uint64_t commands_unanswerable() const noexcept { return server_.commands_unanswerable(); }

 private:
  struct Fetch {
    CommandServer::Requester who;
    std::string id;
    std::string path;
  };

  struct Transfer;  // a fetch being sent (dds_bridge.cpp)
  void command_thread();
  void fetch_thread();
  void send_ack(const Ack& a);
  void publish_snapshot_list();

  rt::Loop& loop_;
  DdsBridgeOptions options_;

  dds::Participant participant_;
  WriteErrors errors_;
  dds::Writer<gl_msg_CommandAck> acks_;
  dds::Writer<gl_msg_SnapshotList> snapshot_list_;
  dds::Reader<gl_msg_Command> commands_reader_;
  dds::WaitSet waitset_;
  CommandServer server_;
  Publisher publisher_;

  // Snapshots: fetches waiting for the fetch thread (bounded: options_.snapshot_fetches).
  SnapshotService* snapshots_ = nullptr;
  std::mutex fetch_mutex_;
  std::condition_variable fetch_wake_;
  std::deque<Fetch> fetches_;
  std::size_t active_fetches_ = 0;          // taken from fetches_, being sent
  std::set<std::string> fetching_clients_;  // of the waiting and active fetches
  std::thread fetch_thread_;
  std::atomic<bool> snapshot_list_dirty_{true};
  std::chrono::steady_clock::time_point next_snapshot_list_{};

  std::atomic<bool> stop_{false};
  std::atomic<bool> fetch_stop_{false};  // set first: the fetch thread stops before the command one
  std::thread thread_;
};

}  // namespace gl::daemon
