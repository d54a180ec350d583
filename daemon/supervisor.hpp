// The non-RT side of guidelockd: drains the loop's outbound rings (attempt records, log events,
// command results, telemetry) and turns them into log lines and hand-offs, decides readiness,
// and pings the systemd watchdog only while the RT heartbeat advances.
//
// It runs on the main thread at normal priority, polling every few milliseconds; everything it
// learns from the RT thread comes through the rings and the status snapshot. The DDS bridge
// attaches through the hooks: it receives records and telemetry here. Commands reach the RT
// thread from one producer only, the bridge's command thread (NonRtToRt is single-producer).
#pragma once

#include <chrono>
#include <cstdint>
#include <functional>
#include <optional>
#include <string>

#include "daemon/notify.hpp"
#include "rt/loop.hpp"
#include "rt/rt_thread.hpp"

namespace gl::daemon {

struct SupervisorOptions {
  std::string cavity = "arm1";
  int ready_cycles = 2000;            // good blocks before READY=1 [blocks]
  double heartbeat_timeout_s = 0.25;  // heartbeat older than this: the RT loop counts as stalled
  double status_interval_s = 10.0;    // 0 = no periodic status line
  double test_stall_after_s = -1.0;   // test hook: stall the RT loop after this long, < 0 = never
  // false: another thread (the DDS bridge) is the only consumer of the command-results ring.
  bool drain_results = true;
};

class Supervisor {
 public:
  using Clock = std::chrono::steady_clock;

  struct Hooks {
    std::function<void(const lock::AttemptRecord&)> on_record;
    std::function<void(const rt::CommandResult&)> on_result;
    std::function<void(const rt::TelemetryFrame&)> on_telemetry;
    std::function<void(const rt::LogEvent&)> on_log;  // every log event, after it is logged
    std::function<void()> on_ready;
    std::function<void(Clock::time_point)> on_poll;  // after each pass (status publishing)
  };

  Supervisor(rt::Loop& loop, const Notifier& notifier, SupervisorOptions options, Hooks hooks = {});

  // One pass: drain every ring, update readiness and the watchdog. `now` is injectable so tests
  // do not sleep.
  void poll(Clock::time_point now);
  // The last pass after the RT thread has stopped: drains the rings and reports, but neither
  // pings the watchdog nor changes readiness (STOPPING=1 has been sent).
  void final_pass(Clock::time_point now);

  // Polls every `period` until `stop()` returns true or the RT thread ends.
  void run(const rt::RtThread& thread, const std::function<bool()>& stop,
           std::chrono::milliseconds period = std::chrono::milliseconds(5));

  bool ready() const noexcept { return ready_; }
  std::uint64_t watchdog_pings() const noexcept { return pings_; }
  std::uint64_t records_seen() const noexcept { return records_; }
  std::uint64_t locks_seen() const noexcept { return locks_; }
  std::uint64_t telemetry_frames() const noexcept { return telemetry_; }

  // Logs the final summary (state, counters, timing, drops).
  void log_summary();

 private:
  void drain();
  void log_event(const rt::LogEvent& e);
  void flush_missed(Clock::time_point now, bool force);
  void flush_backend(Clock::time_point now, bool force);
  void update_readiness(const rt::LoopStatus& s, Clock::time_point now);
  void update_watchdog(Clock::time_point now);
  void update_service_status(const rt::LoopStatus& s);
  void log_status(const rt::LoopStatus& s) const;

  rt::Loop& loop_;
  const Notifier& notifier_;
  SupervisorOptions options_;
  Hooks hooks_;

  Clock::time_point started_;
  bool ready_ = false;

  std::uint64_t last_heartbeat_ = 0;
  Clock::time_point last_advance_;
  Clock::time_point next_ping_;
  bool stalled_reported_ = false;
  std::string sd_status_;                         // the STATUS= last sent
  std::optional<lock::AttemptRecord> last_lock_;  // the latest locking attempt
  bool stall_requested_ = false;
  Clock::time_point next_status_;

  std::uint64_t missed_stalls_ = 0;        // re-anchors not yet logged
  std::uint64_t idle_stalls_pending_ = 0;  // of those, beyond the limit while idle (no fault)
  std::uint64_t missed_pending_ = 0;       // their missed blocks
  std::uint64_t missed_total_ = 0;
  Clock::time_point next_missed_log_{};
  // Backend failures summed between log lines (flush_backend).
  std::uint64_t backend_runs_pending_ = 0;
  std::uint64_t backend_failed_pending_ = 0;
  bool backend_recovered_ = false;
  rt::BackendStatus backend_last_error_ = rt::BackendStatus::kOk;
  Clock::time_point next_backend_log_{};

  std::uint64_t pings_ = 0;
  std::uint64_t records_ = 0;
  std::uint64_t locks_ = 0;
  std::uint64_t telemetry_ = 0;
};

// One log line for an attempt record.
std::string format_record(const std::string& cavity, const lock::AttemptRecord& r);

// The service's one-line state for systemd (STATUS=, shown by `systemctl status`): the fault
// loudly, the lock with the attempt that made it, acquisition with its attempt count, or idle.
// `last_lock` is the latest locking attempt's record (nullptr if none); `rt_stalled` when the
// RT heartbeat has stopped. Changes at most once per state class and attempt, not per sample.
std::string service_status(const std::string& cavity, const rt::LoopStatus& s,
                           const lock::AttemptRecord* last_lock, bool rt_stalled);

}  // namespace gl::daemon
