#include "rt/loop.hpp"

#include "rt/clock.hpp"

#include <time.h>

#include <algorithm>
#include <cmath>
#include <stdexcept>

#include <fmt/format.h>

namespace gl::rt {
namespace {

std::int16_t to_code(double volts, double codes_per_volt) noexcept {
  const double c = std::nearbyint(volts * codes_per_volt);
  if (std::isnan(c)) return 0;  // never full scale (the controller faults on it first)
  if (c < -32768.0) return -32768;
  if (c > 32767.0) return 32767;
  return static_cast<std::int16_t>(c);
}

const LoopOptions& checked(const LoopOptions& o) {
  ConfigErrors errors = validate(o);
  if (!errors.empty()) throw ConfigException(prefixed(std::move(errors), "loop."));
  return o;
}

}  // namespace

int required_output_latency(const LoopOptions& options, const BackendInfo& info) noexcept {
  return options.block_size + info.converter_latency_samples;
}

ConfigErrors check_consistency(const LoopOptions& options, const BackendInfo& info,
                               const lock::ControllerOptions& controller) {
  ConfigErrors errors;
  if (controller.sample_rate_hz != info.sample_rate_hz) {
    errors.push_back({"lock.sample_rate_hz",
                      fmt::format("{:g} Hz differs from the {} backend's sample rate; it must be "
                                  "{:g} Hz",
                                  controller.sample_rate_hz, info.name, info.sample_rate_hz)});
  }
  const int need = required_output_latency(options, info);
  if (controller.output_latency_samples != need) {
    errors.push_back(
        {"lock.output_latency_samples",
         fmt::format("{} samples does not match the loop; it must be {} (loop.block_size {} + "
                     "the {} backend's converter latency {})",
                     controller.output_latency_samples, need, options.block_size, info.name,
                     info.converter_latency_samples)});
  }
  // The controller's authority (and a_act, checked against it) must be one the DAC can give:
  // beyond its full scale every pulse would be clipped without a word.
  if (info.dac_codes_per_volt > 0.0) {
    const double full_scale_V = 32768.0 / info.dac_codes_per_volt;
    if (controller.output_limit_V > full_scale_V * (1.0 + 1e-9)) {
      errors.push_back({"lock.dac_limit_V",
                        fmt::format("{:g} V is beyond the {} backend's DAC full scale; at most "
                                    "{:g} V",
                                    controller.output_limit_V, info.name, full_scale_V)});
    }
  }
  return errors;
}

Loop::Loop(const LoopOptions& options, const lock::ControllerConfig& config, Backend& backend)
    : options_(checked(options)),
      backend_(backend),
      info_((backend.configure(options_.block_size), backend.info())),
      controller_(config),
      adc_(static_cast<std::size_t>(options_.block_size)),
      dac_(static_cast<std::size_t>(options_.block_size), 0),
      volts_per_code_(info_.adc_volts_per_code),
      codes_per_volt_(info_.dac_codes_per_volt),
      history_(options_.history_samples, options_.block_size) {
  // Full scales of 16-bit converters between 10 mV and 1 kV: anything else is a unit mix-up
  // or a broken device report (an infinite or tiny scale would saturate every command).
  const double adc_fs_V = 32768.0 * volts_per_code_;
  const double dac_fs_V = 32768.0 / codes_per_volt_;
  const auto plausible = [](double v) { return std::isfinite(v) && v >= 0.01 && v <= 1000.0; };
  if (!plausible(adc_fs_V) || !plausible(dac_fs_V)) {
    throw ConfigException(
        "daemon.backend",
        fmt::format("the {} backend reports converter scales {:g} V/code (ADC) and {:g} code/V "
                    "(DAC), full scales {:g} V and {:g} V; each full scale must be within [0.01, "
                    "1000] V",
                    info_.name, volts_per_code_, codes_per_volt_, adc_fs_V, dac_fs_V));
  }
  ConfigErrors errors = check_consistency(options_, info_, config.options);
  if (!errors.empty()) throw ConfigException(std::move(errors));
  controller_.set_adc_full_scale(adc_fs_V);
  last_state_ = controller_.state();
  publish();
}

bool Loop::ensure_started() noexcept {
  if (started_) return true;
  const BackendStatus s = backend_.start();
  if (s != BackendStatus::kOk) {
    ++backend_errors_;
    log(LogCode::kBackendError, static_cast<std::int64_t>(s));
    enter_safe_state(lock::FaultCode::kBackend);
    publish();
    return false;
  }
  started_ = true;
  return true;
}

std::int64_t Loop::run_blocks(std::int64_t n) noexcept {
  if (!ensure_started()) return 0;
  for (std::int64_t i = 0; i < n; ++i) {
    const std::int64_t t0 = now_ns();
    cycle();
    last_exec_ns_ = now_ns() - t0 - (info_.paces_loop ? last_read_ns_ : 0);
    exec_hist_.record(last_exec_ns_);
    publish();
  }
  return n;
}

void Loop::ramp_down_and_stop() noexcept {
  if (!started_) return;
  ramping_ = true;
  const double samples = options_.ramp_down_s * info_.sample_rate_hz;
  ramp_step_ = samples >= 1.0 ? 1.0 / samples : 1.0;
  while (output_scale_ > 0.0) run_blocks(1);
  finish_stop();
}

void Loop::finish_stop() noexcept {
  controller_.disarm();
  // One block of zeros, so the device holds zero whatever it does after stop().
  std::fill(dac_.begin(), dac_.end(), std::int16_t{0});
  backend_.write_block(dac_, GapPolicy::kZero);
  backend_.stop();
  started_ = false;
  log(LogCode::kRampDone);
  log(LogCode::kStopped);
  publish();
}

void Loop::account(const Schedule::Step& step, bool held_before) noexcept {
  if (step.late_blocks == 0) return;
  ++overruns_;
  if (step.missed == 0) {
    log(LogCode::kLateBlocks, step.late_blocks);
    return;
  }
  missed_ += static_cast<std::uint64_t>(step.missed);
  ++reanchors_;
  log(LogCode::kMissedBlocks, step.missed, static_cast<std::int64_t>(missed_));
  if (step.missed <= options_.missed_block_limit) return;
  // A loop that was driving the mirror (pulsing, catching, locked, damping...) cannot trust what
  // it measured or planned across the stall: safe state, latched fault. One whose output was
  // zero and held (idle, armed and waiting, resting, lost) lost no force and no plan: the stall
  // is counted and logged, a passage half seen before it is forgotten, and no fault latches.
  // The stall lies between the block before it and the one just run (which applied the
  // commands queued meanwhile): held means held at zero in both.
  const bool held = held_before && controller_.holding_zero() && !last_block_drove_;
  if (held && !safe_) {
    // A stall between two wake-ups was told to the detector before the block (run()); one within
    // the block just run is told now, before the next.
    controller_.samples_lost();
    log(LogCode::kIdleStall, step.missed);
    return;
  }
  enter_safe_state(lock::FaultCode::kOverrun);
}

void Loop::run(const std::atomic<bool>& stop) noexcept {
  if (!ensure_started()) {
    // Nothing can be read or written; wait for the stop like a faulted loop would.
    while (!stop.load(std::memory_order_acquire)) sleep_until_ns(now_ns() + 10'000'000);
    return;
  }
  Clocking clocking = Clocking::kRealTime;
  if (info_.paces_loop) {
    clocking = Clocking::kBackend;
  } else if (options_.pacing == Pacing::kFreeRun) {
    clocking = Clocking::kFreeRun;
  }
  log(LogCode::kStarted, options_.block_size, static_cast<std::int64_t>(clocking));

  const auto period_ns = static_cast<std::int64_t>(
      std::llround(static_cast<double>(options_.block_size) * 1e9 / info_.sample_rate_hz));
  Schedule schedule(period_ns, options_.max_late_blocks);
  schedule.anchor(now_ns());

  for (;;) {
    if (!ramping_ && stop.load(std::memory_order_acquire)) {
      ramping_ = true;
      const double samples = options_.ramp_down_s * info_.sample_rate_hz;
      ramp_step_ = samples >= 1.0 ? 1.0 / samples : 1.0;
    }
    if (ramping_ && output_scale_ <= 0.0) break;
    if (stall_.load(std::memory_order_relaxed)) {
      // Test hook: behave like a hung cycle (no blocks, no heartbeat) until stopped.
      while (!stop.load(std::memory_order_acquire)) sleep_until_ns(now_ns() + 10'000'000);
      break;
    }
    if (stats_reset_.load(std::memory_order_relaxed) &&
        stats_reset_.exchange(false, std::memory_order_acq_rel)) {
      wake_hist_.clear();
      exec_hist_.clear();
      overruns_ = missed_ = reanchors_ = 0;
    }

    std::int64_t wake = 0;
    if (clocking == Clocking::kRealTime) {
      sleep_until_ns(schedule.deadline_ns());
      wake = now_ns();
      last_wake_ns_ = wake - schedule.deadline_ns();
      wake_hist_.record(last_wake_ns_);
    } else {
      wake = now_ns();
    }
    const bool held_before = controller_.holding_zero() && !last_block_drove_;
    // Woken after a stall beyond missed_block_limit: the samples of the missed blocks are lost,
    // and the passage detector must not join the ones before to the block about to run.
    if (clocking == Clocking::kRealTime &&
        wake - schedule.deadline_ns() > period_ns * (options_.missed_block_limit + 1)) {
      controller_.samples_lost();
    }
    cycle();
    const std::int64_t end = now_ns();
    last_exec_ns_ = end - wake - (clocking == Clocking::kBackend ? last_read_ns_ : 0);
    exec_hist_.record(last_exec_ns_);
    if (clocking == Clocking::kRealTime) account(schedule.after_block(end), held_before);
    publish();
  }
  finish_stop();
}

GapPolicy Loop::gap_policy() const noexcept {
  // The linear servo's drive is held over a gap; pulses, zeros and the stop ramp are not.
  if (safe_ || ramping_) return GapPolicy::kZero;
  const lock::State s = controller_.state();
  return s == lock::State::kLocked || s == lock::State::kCatching ? GapPolicy::kHold
                                                                  : GapPolicy::kZero;
}

void Loop::cycle() noexcept {
  apply_commands();

  const std::int64_t t_read = now_ns();
  const BackendStatus rs = backend_.read_block(adc_);
  last_read_ns_ = now_ns() - t_read;
  if (rs != BackendStatus::kOk) {
    ++backend_errors_;
    enter_safe_state(lock::FaultCode::kBackend);
    std::fill(adc_.begin(), adc_.end(), AdcFrame{});
  }

  const int decimation = options_.telemetry_decimation;
  const bool keep_history = history_.enabled();
  bool drove = false;
  for (std::size_t i = 0; i < adc_.size(); ++i) {
    const double pdh_V = adc_[i].pdh * volts_per_code_;
    const double trans_V = adc_[i].trans * volts_per_code_;
    const std::int64_t n = controller_.sample_index();
    double out_V = controller_.update(pdh_V, trans_V);
    if (safe_) out_V = 0.0;
    if (ramping_) {
      output_scale_ = std::max(0.0, output_scale_ - ramp_step_);
      out_V *= output_scale_;
    }
    dac_[i] = to_code(out_V, codes_per_volt_);
    drove |= dac_[i] != 0;
    const lock::State s = controller_.state();

    if (keep_history) {
      history_.put(
          n, FullRateSample{static_cast<float>(pdh_V), static_cast<float>(trans_V),
                            static_cast<float>(out_V), static_cast<std::uint8_t>(s),
                            controller_.marks(), safe_ ? FullRateSample::kSafe : std::uint16_t{0}});
    }
    if (decimation > 0) {
      const double v[3] = {pdh_V, trans_V, out_V};
      Window& w = window_;
      if (decimation_phase_ == 0) {
        for (int k = 0; k < 3; ++k) w.sum[k] = w.min[k] = w.max[k] = v[k];
      } else {
        for (int k = 0; k < 3; ++k) {
          w.sum[k] += v[k];
          w.min[k] = std::min(w.min[k], v[k]);
          w.max[k] = std::max(w.max[k], v[k]);
        }
      }
      if (++decimation_phase_ >= decimation) {
        decimation_phase_ = 0;
        const double inv = 1.0 / decimation;
        TelemetryFrame f{n,        w.sum[0] * inv, w.sum[1] * inv, w.sum[2] * inv,
                         s,        w.min[0],       w.max[0],       w.min[1],
                         w.max[1], w.min[2],       w.max[2]};
        rings_.telemetry.push_from_rt(f);
      }
    }
    if (sample_hook_) {
      sample_hook_(TelemetryFrame{n, pdh_V, trans_V, out_V, s, pdh_V, pdh_V, trans_V, trans_V,
                                  out_V, out_V});
    }
    if (s != last_state_) {
      log(LogCode::kStateChanged, static_cast<std::int64_t>(last_state_),
          static_cast<std::int64_t>(s));
      last_state_ = s;
    }
  }
  if (keep_history) history_.publish(controller_.sample_index());

  last_block_drove_ = drove;

  const BackendStatus ws = backend_.write_block(dac_, gap_policy());
  if (ws != BackendStatus::kOk) {
    ++backend_errors_;
    enter_safe_state(lock::FaultCode::kBackend);
  }
  // One log event when the backend starts failing (or fails differently), one when it works
  // again: a device that is gone fails every block, and the log must stay readable.
  const BackendStatus now = rs != BackendStatus::kOk ? rs : ws;
  if (now != BackendStatus::kOk) {
    ++failed_blocks_;
    if (now != last_backend_status_) log(LogCode::kBackendError, static_cast<std::int64_t>(now));
  } else if (last_backend_status_ != BackendStatus::kOk) {
    log(LogCode::kBackendRecovered, failed_blocks_);
    failed_blocks_ = 0;
  }
  last_backend_status_ = now;

  lock::AttemptRecord r;
  while (controller_.pop_record(r)) rings_.records.push_from_rt(r);
  heartbeat_.store(heartbeat_.load(std::memory_order_relaxed) + 1, std::memory_order_release);
}

void Loop::apply_commands() noexcept {
  // A command is executed only when its result has room: with the results ring full it waits
  // in its own ring for a later block, so no executed command goes unanswered. (This thread is
  // the results' only producer: the room it sees cannot shrink before its push.)
  constexpr std::size_t kResults = decltype(rings_.results)::kCapacity;
  Command c;
  while (rings_.results.size() < kResults && rings_.commands.pop_in_rt(c)) {
    const CommandResult r = execute(c);
    rings_.results.push_from_rt(r);
  }
}

CommandResult Loop::execute(const Command& c) noexcept {
  using lock::CommandStatus;
  CommandStatus st = CommandStatus::kOk;
  switch (c.kind) {
    case CommandKind::kArm:
      st = safe_ ? CommandStatus::kRejectedInFault : controller_.arm(c.strategy, c.ratio, c.mode);
      break;
    case CommandKind::kDisarm:
      st = controller_.disarm();
      break;
    case CommandKind::kAbort:
      st = controller_.abort();
      break;
    case CommandKind::kRelease:
      st = controller_.release();
      break;
    case CommandKind::kResetFault:
      st = controller_.reset_fault();
      if (st == CommandStatus::kOk) safe_ = false;
      break;
    case CommandKind::kApplyConfig: {
      const lock::ControllerOptions& o = c.config.options;
      // The same rule check_consistency() enforces at setup, without its strings.
      if (o.sample_rate_hz != info_.sample_rate_hz ||
          o.output_latency_samples != required_output_latency(options_, info_)) {
        st = CommandStatus::kInvalidArgument;
      } else {
        st = controller_.apply(c.config);
      }
      break;
    }
    case CommandKind::kFault:
      enter_safe_state(lock::FaultCode::kCommanded);
      break;
    case CommandKind::kForgetTracked:
      controller_.forget_scale();
      break;
  }
  CommandResult r;
  r.id = c.id;
  r.kind = c.kind;
  r.status = st;
  r.state = controller_.state();
  r.sample = controller_.sample_index();
  r.config_revision = controller_.config().revision;
  return r;
}

void Loop::enter_safe_state(lock::FaultCode code) noexcept {
  if (!safe_) log(LogCode::kSafeState, static_cast<std::int64_t>(code));
  safe_ = true;
  controller_.fault(code);
}

void Loop::log(LogCode code, std::int64_t a, std::int64_t b, double value) noexcept {
  rings_.log.push_from_rt(LogEvent{code, controller_.sample_index(), a, b, value});
}

void Loop::publish() noexcept {
  LoopStatus s;
  s.cycles = heartbeat_.load(std::memory_order_relaxed);
  s.sample = controller_.sample_index();
  s.time_s = controller_.time_s();
  s.state = controller_.state();
  s.fault = controller_.fault_code();
  s.strategy = controller_.strategy();
  s.mode = controller_.mode();
  s.armed = controller_.armed();
  s.safe_state = safe_;
  s.ratio = controller_.ratio();
  s.config_revision = controller_.config().revision;
  s.counters = controller_.counters();
  s.tracked = controller_.tracked();
  s.overruns = overruns_;
  s.missed_blocks = missed_;
  s.reanchors = reanchors_;
  s.wake_latency_ns = last_wake_ns_;
  s.exec_time_ns = last_exec_ns_;
  s.backend_errors = backend_errors_;
  s.backend_status = last_backend_status_;
  s.telemetry_dropped = rings_.telemetry.dropped();
  s.records_dropped = rings_.records.dropped();
  s.log_dropped = rings_.log.dropped();
  s.results_dropped = rings_.results.dropped();
  status_.store(s);
}

std::string_view to_string(CommandKind k) noexcept {
  const auto i = static_cast<std::size_t>(k);
  return i < kCommandKindNames.size() ? kCommandKindNames[i] : std::string_view("unknown");
}

}  // namespace gl::rt
