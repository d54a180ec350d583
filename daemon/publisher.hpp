// What guidelockd publishes besides the answers to commands: Telemetry (the loop's frames,
// batched), LockEvent (one per attempt record), Status (on every change and at status_rate_hz,
// with the loop's liveness and latency), Parameters (the set in force, on every change), and a
// watch for a second daemon serving the same cavity. All of it runs on the supervisor's thread
// (on_record, on_telemetry, poll); the RT loop is reached only through its rings, which the
// supervisor drains, and its status snapshot and histograms, which any thread may read.
#pragma once

#include <sys/types.h>

#include <atomic>
#include <chrono>
#include <cstdint>
#include <optional>
#include <string>
#include <vector>

#include "daemon/command_server.hpp"
#include "idl/dds.hpp"
#include "rt/loop.hpp"

namespace gl::daemon {

// Failed DDS writes, counted (the first one logged), from any thread.
class WriteErrors {
 public:
  void count(dds_return_t rc);
  std::uint64_t total() const noexcept { return n_.load(); }

 private:
  std::atomic<std::uint64_t> n_{0};
};

struct PublisherOptions {
  std::string cavity = "arm1";
  pid_t rt_tid = 0;                   // the RT thread, whose page faults Status reports (0: none)
  double status_rate_hz = 5.0;        // periodic Status, besides every change [Hz]
  double heartbeat_timeout_s = 0.25;  // Status.rt_alive false after the heartbeat stalls this long
  int telemetry_batch = 100;          // frames per Telemetry sample [1, 1000]
};

class Publisher {
 public:
  // `server` holds the parameter set in force; `telemetry_decimation` is the loop's
  // ([loop] telemetry_decimation) and `controller_sample_rate_hz` the controller's, which
  // together give the frames' spacing; `backend_name` is the configured backend's. Creates the
  // writers; throws gl::dds::Error naming the failed call.
  Publisher(dds::Participant& participant, PublisherOptions options, rt::Loop& loop,
            int telemetry_decimation, double controller_sample_rate_hz, std::string backend_name,
            CommandServer& server, WriteErrors& errors);

  // Supervisor thread.
  void on_record(const lock::AttemptRecord& r);
  void on_telemetry(const rt::TelemetryFrame& f);
  void poll(std::chrono::steady_clock::time_point now);
  void set_ready() noexcept;  // the supervisor saw READY (baseline of the page-fault count)
  void publish_status(const rt::LoopStatus& s);
  void publish_parameters();

  // This run's random id (in Status, every LockEvent and every snapshot) and the host's name.
  const std::string& boot() const noexcept { return boot_; }
  const std::string& backend_name() const noexcept { return backend_name_; }

 private:
  using Clock = std::chrono::steady_clock;
  void check_peers(Clock::time_point now);

  PublisherOptions options_;
  rt::Loop& loop_;
  std::string backend_name_;
  CommandServer& server_;
  WriteErrors& errors_;
  double sample_rate_hz_ = 0.0;

  dds::Writer<gl_msg_Telemetry> telemetry_;
  dds::Writer<gl_msg_LockEvent> events_;
  dds::Writer<gl_msg_Status> status_;
  dds::Writer<gl_msg_Parameters> parameters_;
  // Every Status of this cavity, ours and any other daemon's: two daemons that started within
  // [daemon] peer_check_s of each other both missed the other; this finds them (check_peers).
  std::optional<dds::Reader<gl_msg_Status>> peers_;  // absent if DDS Security does not grant it
  Clock::time_point next_peer_report_{};

  // Telemetry batch being filled: mean, min and max of each channel.
  std::vector<float> pdh_, trans_, out_;
  std::vector<float> pdh_min_, pdh_max_, trans_min_, trans_max_, out_min_, out_max_;
  std::vector<std::uint8_t> state_;
  std::int64_t batch_first_ = 0;
  std::int64_t last_frame_sample_ = -1;
  std::uint64_t telemetry_seq_ = 0;
  double frame_dt_s_ = 0.0;

  std::string host_;  // gethostname(), published in Status
  std::string boot_;
  Clock::time_point started_;
  // The RT thread's page faults when the loop became ready (baseline of Status' count).
  std::uint64_t faults_at_ready_ = 0;
  bool ready_seen_ = false;
  std::atomic<bool> ready_{false};
  Clock::time_point next_status_{};
  rt::LoopStatus last_status_{};
  bool status_sent_ = false;
  // RT liveness: the heartbeat (LoopStatus::cycles) last seen and when it last advanced.
  std::uint64_t last_cycles_ = 0;
  Clock::time_point cycles_advanced_{};
  bool rt_alive_ = true;
};

}  // namespace gl::daemon
