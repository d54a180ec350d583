#include "daemon/supervisor.hpp"

#include <cmath>
#include <thread>

#include <fmt/format.h>
#include <spdlog/spdlog.h>

#include <cstring>

namespace gl::daemon {
namespace {

// The backend's own account of its last failure, for the log line: " (the device hung up ...:
// Input/output error)", or nothing when the backend does not say.
std::string backend_cause(const rt::BackendHealth& h) {
  if (h.last_cause == nullptr) return {};
  if (h.last_cause_errno == 0) return fmt::format(" ({})", h.last_cause);
  return fmt::format(" ({}: {})", h.last_cause, std::strerror(h.last_cause_errno));
}

using std::chrono::duration;
using std::chrono::duration_cast;

// NaN-aware fixed formatting with a scale (e.g. m/s -> um/s).
std::string num(double v, double scale, int decimals) {
  if (!std::isfinite(v)) return "-";
  return fmt::format("{:.{}f}", v * scale, decimals);
}

std::string_view state_name(std::int64_t s) { return lock::to_string(static_cast<lock::State>(s)); }

}  // namespace

std::string format_record(const std::string& cavity, const lock::AttemptRecord& r) {
  std::string outcome(lock::to_string(r.outcome));
  if (r.outcome == lock::Outcome::kAborted || r.outcome == lock::Outcome::kDeclined)
    outcome += fmt::format(" ({})", lock::to_string(r.reason));
  // A declined passage started no sequence and has no attempt number.
  const std::string what =
      r.attempt == 0 ? std::string("passage") : fmt::format("attempt {}", r.attempt);
  return fmt::format(
      "[{}] {}: {} strategy={} mode={} D={} v1={} um/s v2={} um/s Tpk1={} Tpk2={} "
      "a0={} um/s^2 tau1={} ms tau2={} ms tau3={} ms vd={} um/s t_start={} s t_end={} s",
      cavity, what, outcome, lock::to_string(r.strategy), lock::to_string(r.mode),
      num(r.ratio, 1.0, 2), num(r.v1_m_s, 1e6, 3), num(r.v2_m_s, 1e6, 3),
      num(r.t_peak_ratio1, 1.0, 3), num(r.t_peak_ratio2, 1.0, 3), num(r.a0_m_s2, 1e6, 1),
      num(r.tau1_s, 1e3, 2), num(r.tau2_s, 1e3, 2), num(r.tau3_s, 1e3, 2), num(r.vd_m_s, 1e6, 3),
      num(r.t_start_s, 1.0, 4), num(r.t_end_s, 1.0, 4));
}

Supervisor::Supervisor(rt::Loop& loop, const Notifier& notifier, SupervisorOptions options,
                       Hooks hooks)
    : loop_(loop), notifier_(notifier), options_(std::move(options)), hooks_(std::move(hooks)) {
  const Clock::time_point now = Clock::now();
  started_ = now;
  last_advance_ = now;
  next_ping_ = now;
  next_status_ = now + duration_cast<Clock::duration>(duration<double>(options_.status_interval_s));
}

void Supervisor::poll(Clock::time_point now) {
  drain();
  flush_missed(now, false);
  flush_backend(now, false);
  const rt::LoopStatus s = loop_.status();
  update_readiness(s, now);
  update_watchdog(now);
  update_service_status(s);
  if (options_.test_stall_after_s >= 0.0 && !stall_requested_ &&
      now - started_ >= duration<double>(options_.test_stall_after_s)) {
    spdlog::warn("[{}] test hook: stalling the RT loop now (--test-stall-after {} s)",
                 options_.cavity, options_.test_stall_after_s);
    loop_.request_stall_for_test();
    stall_requested_ = true;
  }
  if (options_.status_interval_s > 0.0 && now >= next_status_) {
    log_status(s);
    next_status_ =
        now + duration_cast<Clock::duration>(duration<double>(options_.status_interval_s));
  }
  if (hooks_.on_poll) hooks_.on_poll(now);
}

void Supervisor::final_pass(Clock::time_point now) {
  drain();
  flush_missed(now, true);
  flush_backend(now, true);
  if (hooks_.on_poll) hooks_.on_poll(now);
}

void Supervisor::run(const rt::RtThread& thread, const std::function<bool()>& stop,
                     std::chrono::milliseconds period) {
  while (!stop() && thread.running()) {
    poll(Clock::now());
    std::this_thread::sleep_for(period);
  }
  poll(Clock::now());
  flush_missed(Clock::now(), true);
  flush_backend(Clock::now(), true);
}

void Supervisor::drain() {
  auto& rings = loop_.rings();
  rt::LogEvent e;
  while (rings.log.pop_outside_rt(e)) {
    log_event(e);
    if (hooks_.on_log) hooks_.on_log(e);
  }
  rt::CommandResult r;
  while (options_.drain_results && rings.results.pop_outside_rt(r)) {
    const auto level =
        r.status == lock::CommandStatus::kOk ? spdlog::level::info : spdlog::level::warn;
    spdlog::log(level, "[{}] command {} (id {}): {}, state {}", options_.cavity,
                rt::to_string(r.kind), r.id, lock::to_string(r.status), lock::to_string(r.state));
    if (hooks_.on_result) hooks_.on_result(r);
  }
  lock::AttemptRecord rec;
  while (rings.records.pop_outside_rt(rec)) {
    ++records_;
    if (rec.outcome == lock::Outcome::kLocked) {
      ++locks_;
      last_lock_ = rec;
    }
    spdlog::info("{}", format_record(options_.cavity, rec));
    if (hooks_.on_record) hooks_.on_record(rec);
  }
  rt::TelemetryFrame f;
  while (rings.telemetry.pop_outside_rt(f)) {
    ++telemetry_;
    if (hooks_.on_telemetry) hooks_.on_telemetry(f);
  }
}

void Supervisor::log_event(const rt::LogEvent& e) {
  const double t = static_cast<double>(e.sample) / loop_.backend_info().sample_rate_hz;
  const std::string& c = options_.cavity;
  switch (e.code) {
    case rt::LogCode::kStarted: {
      static constexpr std::string_view kPacing[] = {"real time", "free run", "backend clock"};
      spdlog::info("[{}] RT loop running: {} samples per block, pacing {}", c, e.a,
                   kPacing[std::min<std::int64_t>(e.b, 2)]);
      break;
    }
    case rt::LogCode::kStateChanged:
      spdlog::debug("[{}] t={:.4f} s state {} -> {}", c, t, state_name(e.a), state_name(e.b));
      break;
    case rt::LogCode::kLateBlocks:
      spdlog::debug("[{}] t={:.4f} s block finished {} deadline(s) late; catching up", c, t, e.a);
      break;
    case rt::LogCode::kMissedBlocks:
      // Stalls come in bursts on a loaded machine: one line per second at most (flush_missed).
      ++missed_stalls_;
      missed_pending_ += static_cast<std::uint64_t>(e.a);
      missed_total_ = static_cast<std::uint64_t>(e.b);
      break;
    case rt::LogCode::kIdleStall:
      // Counted with the missed blocks (flush_missed); said once per report that no fault
      // followed, so that an operator reading "missed" does not look for one.
      ++idle_stalls_pending_;
      break;
    case rt::LogCode::kSafeState:
      spdlog::error("[{}] t={:.4f} s SAFE STATE: output forced to zero, state fault ({})", c, t,
                    lock::to_string(static_cast<lock::FaultCode>(e.a)));
      break;
    case rt::LogCode::kBackendError:
      // A flaky link fails and recovers many times a second: the first failure is logged at
      // once, the rest summed into one line per second at most (flush_backend).
      if (Clock::now() >= next_backend_log_) {
        spdlog::error("[{}] t={:.4f} s backend error: {}{}", c, t,
                      rt::to_string(static_cast<rt::BackendStatus>(e.a)),
                      backend_cause(loop_.backend().health()));
        next_backend_log_ = Clock::now() + std::chrono::seconds(1);
      } else {
        ++backend_runs_pending_;
        backend_last_error_ = static_cast<rt::BackendStatus>(e.a);
      }
      break;
    case rt::LogCode::kBackendRecovered:
      backend_failed_pending_ += static_cast<std::uint64_t>(e.a);
      backend_recovered_ = true;
      break;
    case rt::LogCode::kRampDone:
      spdlog::info("[{}] output ramped to zero", c);
      break;
    case rt::LogCode::kStopped:
      spdlog::info("[{}] RT loop stopped", c);
      break;
  }
}

void Supervisor::flush_backend(Clock::time_point now, bool force) {
  if ((backend_runs_pending_ == 0 && !backend_recovered_) || (!force && now < next_backend_log_))
    return;
  if (backend_runs_pending_ > 0) {
    spdlog::error(
        "[{}] backend: {} more failure(s) (last: {}{}); {} failed block(s) in all since "
        "the last report",
        options_.cavity, backend_runs_pending_, rt::to_string(backend_last_error_),
        backend_cause(loop_.backend().health()), backend_failed_pending_);
  } else {
    spdlog::warn(
        "[{}] backend working again after {} failed block(s); a fault stays latched "
        "until reset",
        options_.cavity, backend_failed_pending_);
  }
  backend_runs_pending_ = 0;
  backend_failed_pending_ = 0;
  backend_recovered_ = false;
  next_backend_log_ = now + std::chrono::seconds(1);
}

void Supervisor::flush_missed(Clock::time_point now, bool force) {
  if (missed_stalls_ == 0 || (!force && now < next_missed_log_)) return;
  spdlog::warn(
      "[{}] missed {} blocks in {} stall(s) since the last report ({} in total); time "
      "grid re-anchored{}",
      options_.cavity, missed_pending_, missed_stalls_, missed_total_,
      idle_stalls_pending_ > 0
          ? fmt::format("; {} of them beyond missed_block_limit while the output was held at zero: "
                        "counted, no fault",
                        idle_stalls_pending_)
          : std::string());
  idle_stalls_pending_ = 0;
  missed_stalls_ = 0;
  missed_pending_ = 0;
  next_missed_log_ = now + std::chrono::seconds(1);
}

void Supervisor::update_readiness(const rt::LoopStatus& s, Clock::time_point now) {
  (void)now;
  // A good block finished before its next deadline (not an overrun). READY waits for
  // ready_cycles of them; not necessarily in a row, so a shared, noisy host still comes up. The
  // controller's own state (even the safe state) does not delay READY: the service is up and
  // reports it (STATUS=, the log), and a restart would not cure it.
  const std::uint64_t good = s.cycles > s.overruns ? s.cycles - s.overruns : 0;
  if (!ready_ && good >= static_cast<std::uint64_t>(options_.ready_cycles)) {
    ready_ = true;
    sd_status_ =
        service_status(options_.cavity, s, last_lock_ ? &*last_lock_ : nullptr, stalled_reported_);
    notifier_.send("READY=1\nSTATUS=" + sd_status_);
    spdlog::info("[{}] ready: {} good blocks run", options_.cavity, options_.ready_cycles);
    if (hooks_.on_ready) hooks_.on_ready();
  }
}

// Every change of the service's state reaches systemd (after READY, which carries the first).
void Supervisor::update_service_status(const rt::LoopStatus& s) {
  if (!ready_) return;
  std::string text =
      service_status(options_.cavity, s, last_lock_ ? &*last_lock_ : nullptr, stalled_reported_);
  if (text == sd_status_) return;
  sd_status_ = std::move(text);
  notifier_.send("STATUS=" + sd_status_);
}

std::string service_status(const std::string& cavity, const rt::LoopStatus& s,
                           const lock::AttemptRecord* last_lock, bool rt_stalled) {
  if (rt_stalled) {
    return fmt::format("cavity {}: RT LOOP STALLED (no heartbeat), state as it stalled: {}", cavity,
                       lock::to_string(s.state));
  }
  if (s.state == lock::State::kFault) {
    return fmt::format("cavity {}: FAULT {}: output held at zero until `guidelockctl reset`",
                       cavity, lock::to_string(s.fault));
  }
  if (s.state == lock::State::kLocked && last_lock != nullptr) {
    return fmt::format("cavity {}: locked (attempt {}, {:.2f} s from its first passage), {}",
                       cavity, last_lock->attempt, last_lock->t_end_s - last_lock->t_start_s,
                       lock::to_string(last_lock->strategy));
  }
  if (s.state == lock::State::kLocked) return fmt::format("cavity {}: locked", cavity);
  if (!s.armed) {
    return fmt::format("cavity {}: idle, not armed ({} locks, {} lock losses)", cavity,
                       s.counters.locks, s.counters.lock_losses);
  }
  return fmt::format("cavity {}: acquiring ({}, {}), {} attempts so far", cavity,
                     lock::to_string(s.strategy), lock::to_string(s.mode), s.counters.attempts);
}

void Supervisor::update_watchdog(Clock::time_point now) {
  const std::uint64_t hb = loop_.heartbeat();
  if (hb != last_heartbeat_) {
    last_heartbeat_ = hb;
    last_advance_ = now;
    if (stalled_reported_) {
      spdlog::warn("[{}] RT heartbeat advancing again; watchdog pings resumed", options_.cavity);
      stalled_reported_ = false;
    }
  }
  const bool alive = now - last_advance_ < duration<double>(options_.heartbeat_timeout_s);
  if (!alive) {
    if (!stalled_reported_) {
      spdlog::error("[{}] RT heartbeat stalled for more than {} s; withholding watchdog pings",
                    options_.cavity, options_.heartbeat_timeout_s);
      stalled_reported_ = true;
    }
    return;
  }
  const auto timeout = notifier_.watchdog_timeout();
  if (!timeout || now < next_ping_) return;
  if (notifier_.send("WATCHDOG=1")) ++pings_;
  next_ping_ = now + *timeout / 2;
}

void Supervisor::log_status(const rt::LoopStatus& s) const {
  const rt::Percentiles w = loop_.wake_latency().percentiles();
  const rt::Percentiles x = loop_.exec_time().percentiles();
  spdlog::info(
      "[{}] status: t={:.1f} s state {}{} attempts {} locks {} losses {} | wake p99 {:.0f} us max "
      "{:.1f} us, exec p99 {:.0f} us max {:.1f} us, overruns {} missed {} | drops tel {} rec {} "
      "log {}",
      options_.cavity, s.time_s, lock::to_string(s.state), s.armed ? " (armed)" : "",
      s.counters.attempts, s.counters.locks, s.counters.lock_losses, w.p99_us, w.max_us, x.p99_us,
      x.max_us, s.overruns, s.missed_blocks, s.telemetry_dropped, s.records_dropped, s.log_dropped);
}

void Supervisor::log_summary() {
  flush_missed(Clock::now(), true);
  flush_backend(Clock::now(), true);
  log_status(loop_.status());
}

}  // namespace gl::daemon
