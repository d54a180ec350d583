#include "daemon/publisher.hpp"

#include <unistd.h>

#include <spdlog/spdlog.h>

#include <algorithm>
#include <cmath>
#include <random>

#include <fmt/format.h>

#include <limits>

#include "config/version.hpp"
#include "daemon/log.hpp"
#include "daemon/tracked_state.hpp"
#include "rt/thread_setup.hpp"

namespace gl::daemon {

void WriteErrors::count(dds_return_t rc) {
  if (rc < 0) {
    if (n_.fetch_add(1) == 0) {
      spdlog::warn("dds: write failed: {} (further failures are only counted)", dds_strretcode(rc));
    }
  }
}

Publisher::Publisher(dds::Participant& participant, PublisherOptions options, rt::Loop& loop,
                     int telemetry_decimation, double controller_sample_rate_hz,
                     std::string backend_name, CommandServer& server, WriteErrors& errors)
    : options_(std::move(options)),
      loop_(loop),
      backend_name_(std::move(backend_name)),
      server_(server),
      errors_(errors),
      sample_rate_hz_(loop.backend_info().sample_rate_hz),
      telemetry_(participant, options_.cavity, dds::Profile::kTelemetry),
      events_(participant, options_.cavity, dds::Profile::kLockEvent),
      status_(participant, options_.cavity, dds::Profile::kStatus),
      parameters_(participant, options_.cavity, dds::Profile::kParameters) {
  const auto batch = static_cast<std::size_t>(options_.telemetry_batch);
  pdh_.reserve(batch);
  trans_.reserve(batch);
  out_.reserve(batch);
  state_.reserve(batch);
  for (auto* v : {&pdh_min_, &pdh_max_, &trans_min_, &trans_max_, &out_min_, &out_max_})
    v->reserve(batch);
  const int decimation = std::max(1, telemetry_decimation);
  frame_dt_s_ = decimation / controller_sample_rate_hz;
  started_ = Clock::now();
  try {
    peers_.emplace(participant, options_.cavity, dds::Profile::kStatus);
  } catch (const dds::Error& e) {
    if (e.code() != DDS_RETCODE_NOT_ALLOWED_BY_SECURITY) throw;
    spdlog::warn(
        "[{}] the daemon's DDS permissions do not grant subscribing to guidelock_v5_Status: a "
        "second "
        "daemon on this cavity will not be reported (re-sign them with guidelock-pki)",
        options_.cavity);
  }
  char host[256] = {};
  if (::gethostname(host, sizeof host - 1) == 0) host_ = host;
  {
    std::random_device rd;
    boot_ = fmt::format("{:08x}{:08x}", rd(), rd());
  }
}

void Publisher::on_record(const lock::AttemptRecord& r) {
  gl_msg_LockEvent e{};
  dds::set_string(e.cavity, options_.cavity);
  e.attempt = r.attempt;
  dds::set_string(e.strategy, lock::to_string(r.strategy));
  dds::set_string(e.mode, lock::to_string(r.mode));
  dds::set_string(e.outcome, lock::to_string(r.outcome));
  dds::set_string(e.reason, lock::to_string(r.reason));
  e.ratio = r.ratio;
  e.v1_m_s = r.v1_m_s;
  e.v2_m_s = r.v2_m_s;
  e.t_peak_ratio1 = r.t_peak_ratio1;
  e.t_peak_ratio2 = r.t_peak_ratio2;
  e.a0_m_s2 = r.a0_m_s2;
  e.tau1_s = r.tau1_s;
  e.tau2_s = r.tau2_s;
  e.tau3_s = r.tau3_s;
  e.vd_m_s = r.vd_m_s;
  e.t_start_s = r.t_start_s;
  e.t_second_s = r.t_second_s;
  e.t_engage_s = r.t_engage_s;
  e.t_end_s = r.t_end_s;
  e.gain_ratio = r.gain_ratio;
  dds::set_string(e.boot, boot_);
  errors_.count(events_.write(e));
}

void Publisher::on_telemetry(const rt::TelemetryFrame& f) {
  // A gap in the frames (ring overflow) ends the batch: batches hold consecutive frames only.
  const bool contiguous =
      pdh_.empty() ||
      f.sample == last_frame_sample_ +
                      static_cast<std::int64_t>(std::lround(frame_dt_s_ * sample_rate_hz_));
  if (!contiguous || static_cast<int>(pdh_.size()) >= options_.telemetry_batch) {
    gl_msg_Telemetry t{};
    dds::set_string(t.cavity, options_.cavity);
    t.seq = telemetry_seq_++;
    t.first_sample = batch_first_;
    t.t0_s = static_cast<double>(batch_first_) / sample_rate_hz_;
    t.dt_s = frame_dt_s_;
    const auto n = static_cast<std::uint32_t>(pdh_.size());
    t.pdh_V = {n, n, pdh_.data(), false};
    t.trans_V = {n, n, trans_.data(), false};
    t.out_V = {n, n, out_.data(), false};
    t.state = {n, n, state_.data(), false};
    t.pdh_min_V = {n, n, pdh_min_.data(), false};
    t.pdh_max_V = {n, n, pdh_max_.data(), false};
    t.trans_min_V = {n, n, trans_min_.data(), false};
    t.trans_max_V = {n, n, trans_max_.data(), false};
    t.out_min_V = {n, n, out_min_.data(), false};
    t.out_max_V = {n, n, out_max_.data(), false};
    if (n > 0) errors_.count(telemetry_.write(t));
    for (auto* v : {&pdh_, &trans_, &out_, &pdh_min_, &pdh_max_, &trans_min_, &trans_max_,
                    &out_min_, &out_max_})
      v->clear();
    state_.clear();
  }
  if (pdh_.empty()) batch_first_ = f.sample;
  pdh_.push_back(static_cast<float>(f.pdh_V));
  trans_.push_back(static_cast<float>(f.trans_V));
  out_.push_back(static_cast<float>(f.out_V));
  state_.push_back(static_cast<std::uint8_t>(f.state));
  pdh_min_.push_back(static_cast<float>(f.pdh_min_V));
  pdh_max_.push_back(static_cast<float>(f.pdh_max_V));
  trans_min_.push_back(static_cast<float>(f.trans_min_V));
  trans_max_.push_back(static_cast<float>(f.trans_max_V));
  out_min_.push_back(static_cast<float>(f.out_min_V));
  out_max_.push_back(static_cast<float>(f.out_max_V));
  last_frame_sample_ = f.sample;
}

void Publisher::set_ready() noexcept { ready_ = true; }

void Publisher::poll(Clock::time_point now) {
  const rt::LoopStatus s = loop_.status();
  if (s.cycles != last_cycles_ || cycles_advanced_ == Clock::time_point{}) {
    last_cycles_ = s.cycles;
    cycles_advanced_ = now;
  }
  const bool alive =
      now - cycles_advanced_ < std::chrono::duration<double>(options_.heartbeat_timeout_s);
  const bool liveness_changed = alive != rt_alive_;
  rt_alive_ = alive;
  const bool changed = !status_sent_ || liveness_changed || s.state != last_status_.state ||
                       s.armed != last_status_.armed || s.safe_state != last_status_.safe_state ||
                       s.config_revision != last_status_.config_revision ||
                       s.backend_status != last_status_.backend_status ||
                       s.counters.attempts != last_status_.counters.attempts ||
                       s.tracked.warnings != last_status_.tracked.warnings;
  if (changed || now >= next_status_) {
    publish_status(s);
    next_status_ =
        now + std::chrono::microseconds(static_cast<std::int64_t>(1e6 / options_.status_rate_hz));
  }
  check_peers(now);
  if (server_.parameters_changed()) publish_parameters();
}

// Another daemon publishing this cavity's Status: logged as an error, at most every 10 s, for
// as long as it lasts (the operator must stop one; clients would see two daemons).
void Publisher::check_peers(Clock::time_point now) {
  if (!peers_) return;
  const auto pid = static_cast<std::uint32_t>(::getpid());
  std::string other;
  peers_->take_each([&](const gl_msg_Status& s, const dds_sample_info_t&) {
    if (s.pid != pid || host_ != s.host)
      other = fmt::format("pid {} on host {}", s.pid, printable(s.host));
  });
  if (other.empty() || now < next_peer_report_) return;
  spdlog::error(
      "[{}] another guidelockd ({}) also serves cavity {}: both answer its commands; stop one",
      options_.cavity, other, options_.cavity);
  next_peer_report_ = now + std::chrono::seconds(10);
}

namespace {

// Status.tracked: the controller's tracked scale, the configured values it drifts from, and the
// warning in words.
void fill_tracked(gl_msg_TrackedScale& out, const lock::TrackedScale& t,
                  const lock::ControllerOptions& configured) {
  out.tracking = t.tracking;
  out.trans_max_V = t.trans_max_V;
  out.trans_max_sigma = t.trans_max_sigma;
  dds::set_string(out.trans_max_source, lock::to_string(t.trans_max_source));
  out.trans_max_configured_V = configured.trans_max_V;
  out.trans_offset_V = t.trans_offset_V;
  out.trans_offset_sigma_V = t.trans_offset_sigma_V;
  out.pdh_offset_V = t.pdh_offset_V;
  out.pdh_offset_sigma_V = t.pdh_offset_sigma_V;
  dds::set_string(out.offset_source, lock::to_string(t.offset_source));
  out.pdh_gain_V_per_m = t.pdh_gain_V_per_m;
  out.pdh_gain_sigma = t.pdh_gain_sigma;
  dds::set_string(out.pdh_gain_source, lock::to_string(t.pdh_gain_source));
  out.pdh_gain_configured_V_per_m = configured.pdh_gain_V_per_m;
  out.actuator_ratio = t.actuator_ratio;
  out.actuator_sigma = t.actuator_sigma;
  dds::set_string(out.actuator_source, lock::to_string(t.actuator_source));
  out.line_hz = t.line_hz;
  out.loop_gain_at_line = t.loop_gain_at_line;
  out.line_phase_deg = t.line_phase_deg;
  out.passages = t.passages;
  out.lock_chunks = t.lock_chunks;
  out.lines = t.lines;
  out.darks = t.darks;
  out.refused = t.refused;
  dds::set_string(out.warning, tracked_warning(t, configured));
}

}  // namespace

void Publisher::publish_status(const rt::LoopStatus& s) {
  gl_msg_Status st{};
  dds::set_string(st.cavity, options_.cavity);
  dds::set_string(st.host, host_);
  st.pid = static_cast<std::uint32_t>(::getpid());
  dds::set_string(st.version, fmt::format("{} (git {})", version(), git_revision()));
  dds::set_string(st.boot, boot_);
  dds::set_string(st.state, lock::to_string(s.state));
  dds::set_string(st.strategy, lock::to_string(s.strategy));
  dds::set_string(st.mode, lock::to_string(s.mode));
  st.armed = s.armed;
  st.locked = s.state == lock::State::kLocked;
  st.safe_state = s.safe_state;
  dds::set_string(st.fault, lock::to_string(s.fault));
  st.ratio = s.ratio;
  st.param_revision = s.config_revision;
  st.attempts = s.counters.attempts;
  st.locks = s.counters.locks;
  st.decel_trials = s.counters.decel_trials;
  st.lock_losses = s.counters.lock_losses;
  st.faults = s.counters.faults;
  // Every abort reason but kNone, so the IDL bound must hold them all.
  static_assert(lock::kAbortReasonCount - 1 <= gl_msg_MAX_REASONS);
  gl_msg_ReasonCount reasons[gl_msg_MAX_REASONS]{};
  std::uint32_t n = 0;
  for (std::size_t i = 1; i < lock::kAbortReasonCount; ++i) {
    dds::set_string(reasons[n].reason, lock::to_string(static_cast<lock::AbortReason>(i)));
    reasons[n].count = s.counters.aborts[i];
    ++n;
  }
  st.aborts = {n, n, reasons, false};
  const auto wake = loop_.wake_latency().percentiles();
  const auto exec = loop_.exec_time().percentiles();
  // Nothing measured is NaN, not 0 us: a loop the device paces (the DSK bridge) has no wake-up
  // of its own to time.
  constexpr double kNaN = std::numeric_limits<double>::quiet_NaN();
  const auto measured = [&](const rt::Percentiles& p, double v) { return p.count > 0 ? v : kNaN; };
  st.loop.wake_latency_p50_us = measured(wake, wake.p50_us);
  st.loop.wake_latency_p99_us = measured(wake, wake.p99_us);
  st.loop.wake_latency_p999_us = measured(wake, wake.p999_us);
  st.loop.wake_latency_max_us = measured(wake, wake.max_us);
  st.loop.exec_time_p99_us = measured(exec, exec.p99_us);
  st.loop.exec_time_p50_us = measured(exec, exec.p50_us);
  st.loop.exec_time_max_us = measured(exec, exec.max_us);
  st.loop.cycles = s.cycles;
  st.loop.overruns = s.overruns;
  st.loop.missed_blocks = s.missed_blocks;
  // Page faults of the RT thread since the daemon became ready (start-up faults are expected;
  // later ones mean memory was not locked or prefaulted).
  if (options_.rt_tid > 0) {
    const rt::ThreadCounters tc = rt::read_thread_counters(options_.rt_tid);
    const std::uint64_t faults = tc.valid ? tc.minor_faults + tc.major_faults : 0;
    if (!ready_seen_ && ready_) {
      faults_at_ready_ = faults;
      ready_seen_ = true;
    }
    st.loop.rt_page_faults =
        ready_seen_ && faults >= faults_at_ready_ ? faults - faults_at_ready_ : 0;
  }
  st.loop.telemetry_dropped = s.telemetry_dropped;
  st.loop.records_dropped = s.records_dropped + s.counters.records_dropped;
  st.loop.log_dropped = s.log_dropped;
  st.loop.results_dropped = s.results_dropped;
  dds::set_string(st.backend, backend_name_);
  const rt::BackendHealth h = loop_.backend().health();
  // The latest block's, not a history: one transient error (a CRC gap the bridge recovered
  // from) must not leave the backend reported bad after it works again.
  st.backend_ok = s.backend_status == rt::BackendStatus::kOk;
  dds::set_string(st.backend_health, rt::health_line(h));
  st.backend_link_up = h.link_up;
  static_assert(rt::BackendHealth::kMaxCounters <= gl_msg_MAX_REASONS);
  gl_msg_ReasonCount backend_counters[rt::BackendHealth::kMaxCounters]{};
  const auto nb = static_cast<std::uint32_t>(h.counter_count);
  for (std::uint32_t i = 0; i < nb; ++i) {
    dds::set_string(backend_counters[i].reason, h.counters[i].name);
    backend_counters[i].count = h.counters[i].value;
  }
  st.backend_counters = {nb, nb, backend_counters, false};
  st.controller_time_s = s.time_s;
  const auto now = Clock::now();
  st.uptime_s = std::chrono::duration<double>(now - started_).count();
  st.rt_alive = rt_alive_;
  st.rt_stalled_s = rt_alive_ ? 0.0 : std::chrono::duration<double>(now - cycles_advanced_).count();
  const lock::ControllerOptions in_force = server_.parameters().lock;
  fill_tracked(st.tracked, s.tracked, in_force);
  errors_.count(status_.write(st));
  last_status_ = s;
  status_sent_ = true;
}

void Publisher::publish_parameters() {
  std::vector<gl_msg_Parameter> items;
  const ParameterSet set = server_.parameters(true);
  {
    // One item per row of each table: the same rows that validate and apply `set`.
    const auto add = [&](const auto& options, const auto& table) {
      for (const auto& p : table) {
        gl_msg_Parameter it{};
        dds::set_string(it.name, p.key);
        it.value = get_param(options, p);
        dds::set_string(it.unit, is_bool(p) ? "bool" : p.unit);  // (value 0 or 1)
        it.min = p.min;
        it.max = p.max;
        const auto src = set.sources.find(p.key);
        dds::set_string(it.source, src != set.sources.end() ? src->second : "default");
        dds::set_string(it.description, p.doc);
        items.push_back(it);
      }
    };
    add(set.lock, lock::controller_params());
    add(set.servo, lock::servo_params());
  }
  gl_msg_Parameters msg{};
  dds::set_string(msg.cavity, options_.cavity);
  msg.revision = set.revision;
  const auto n = static_cast<std::uint32_t>(items.size());
  msg.items = {n, n, items.data(), false};
  errors_.count(parameters_.write(msg));
}

}  // namespace gl::daemon
