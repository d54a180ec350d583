// The real-time loop: one block per cycle, per-sample control inside the block.
//
// A cycle: apply the commands waiting in the inbound ring (between blocks, so a parameter set
// takes effect atomically), read one block of ADC frames from the backend, convert codes to
// volts, run Controller::update() per sample, convert the commands to DAC codes (rounded,
// clamped to int16), write the block, then hand off attempt records, telemetry, log events and
// the status snapshot through the outbound rings, and advance the heartbeat.
//
// Two pacings through the same cycle:
//   run(stop)        the RT thread's driver: real time (clock_nanosleep TIMER_ABSTIME on an
//                    absolute grid, overrun policy of rt/schedule.hpp) or free run, as
//                    LoopOptions::pacing says; a backend that paces itself is never slept for;
//   run_blocks(n),   synchronous free run on the caller's thread, no threads and no RT setup:
//   run_until(pred)  what offline studies and tests use.
//
// Threading: construct on a normal thread (allocates, may throw). Afterwards every member
// function is real-time safe (noexcept, no allocation, no locks, no system calls other than the
// sleep and the backend's I/O) and belongs to the one thread that runs the loop, except the
// ring ends marked for the other side, status(), heartbeat(), stats histograms and
// request_stall_for_test(), which any thread may use.
#pragma once

#include <atomic>
#include <cstdint>
#include <functional>
#include <vector>

#include "lock/controller.hpp"
#include "rt/backend.hpp"
#include "rt/histogram.hpp"
#include "rt/messages.hpp"
#include "rt/options.hpp"
#include "rt/sample_history.hpp"
#include "rt/schedule.hpp"
#include "rt/seqlock.hpp"
#include "rt/spsc_ring.hpp"

namespace gl::rt {

// The hand-offs of one loop. Capacities are fixed; every ring counts its drops.
struct LoopRings {
  NonRtToRt<Command, 16> commands;
  RtToNonRt<CommandResult, 16> results;
  RtToNonRt<lock::AttemptRecord, 64> records;
  RtToNonRt<TelemetryFrame, 1 << 15> telemetry;  // 0.16 s of per-sample frames at 200 kHz
  RtToNonRt<LogEvent, 256> log;
};

// The output latency, in samples, the controller must be configured with for this loop and
// backend: one block plus the backend's converter latency.
int required_output_latency(const LoopOptions& options, const BackendInfo& info) noexcept;

// Every inconsistency between the loop, the backend and a controller configuration (keys
// "lock.sample_rate_hz", "lock.output_latency_samples"), with the value each must have.
ConfigErrors check_consistency(const LoopOptions& options, const BackendInfo& info,
                               const lock::ControllerOptions& controller);

class Loop {
 public:
  // Validates `options`, configures `backend` for the block size and checks that `config` fits
  // both (check_consistency); throws std::invalid_argument naming the setting and the value it
  // must have. The backend must outlive the loop.
  Loop(const LoopOptions& options, const lock::ControllerConfig& config, Backend& backend);

  // --- synchronous free run (offline studies, tests) ---------------------------------------
  // Starts the backend on first use. Returns the number of blocks run (fewer than asked only
  // when the backend failed to start).
  std::int64_t run_blocks(std::int64_t n) noexcept;

  // Runs blocks until `done(loop)` is true (checked after each block) or `max_blocks` have run.
  // Returns whether `done` became true.
  template <class Pred>
  bool run_until(Pred&& done, std::int64_t max_blocks) noexcept(noexcept(done(*this))) {
    for (std::int64_t i = 0; i < max_blocks; ++i) {
      if (run_blocks(1) != 1) return false;
      if (done(*this)) return true;
    }
    return false;
  }

  // Ramps the output to zero over ramp_down_s (free run), disarms and stops the backend.
  void ramp_down_and_stop() noexcept;

  // --- the RT thread's driver --------------------------------------------------------------
  // Runs paced blocks until `stop` is set, then ramps the output to zero (on the same grid),
  // disarms and stops the backend.
  void run(const std::atomic<bool>& stop) noexcept;

  // Test hook (guidelockd --test-stall-after): the paced loop stops running blocks (and so
  // stops the heartbeat) until stopped, as a hung RT thread would. Any thread.
  void request_stall_for_test() noexcept { stall_.store(true, std::memory_order_relaxed); }

  // --- access ------------------------------------------------------------------------------
  lock::Controller& controller() noexcept { return controller_; }
  const lock::Controller& controller() const noexcept { return controller_; }
  Backend& backend() noexcept { return backend_; }
  const BackendInfo& backend_info() const noexcept { return info_; }
  const LoopOptions& options() const noexcept { return options_; }
  LoopRings& rings() noexcept { return rings_; }
  // The full-rate history (LoopOptions::history_samples; disabled when 0). Any thread reads it.
  const SampleHistory& history() const noexcept { return history_; }

  // Any thread.
  LoopStatus status() const noexcept { return status_.load(); }
  std::uint64_t heartbeat() const noexcept { return heartbeat_.load(std::memory_order_acquire); }
  const LatencyHistogram& wake_latency() const noexcept { return wake_hist_; }
  // From the wake-up to the end of the block's work. On a device-paced loop (the backend's
  // read_block() blocks until the device delivers) the wait inside read_block() is not counted:
  // it is the device's pace, not the loop's work.
  const LatencyHistogram& exec_time() const noexcept { return exec_hist_; }

  // Restarts the timing statistics (histograms, overrun counts): call from the loop's thread,
  // or before it starts. Used to measure from READY on.
  void request_stats_reset() noexcept { stats_reset_.store(true, std::memory_order_release); }

  // Offline studies only (never in the daemon): called for every sample with its telemetry
  // frame, independent of the telemetry decimation and ring.
  using SampleHook = std::function<void(const TelemetryFrame&)>;
  void set_sample_hook(SampleHook hook) { sample_hook_ = std::move(hook); }

 private:
  enum class Clocking : std::uint8_t { kRealTime, kFreeRun, kBackend };

  void cycle() noexcept;
  void apply_commands() noexcept;
  CommandResult execute(const Command& c) noexcept;
  // How the device may fill a gap after the block just computed (GapPolicy).
  GapPolicy gap_policy() const noexcept;
  void enter_safe_state(lock::FaultCode code) noexcept;
  void log(LogCode code, std::int64_t a = 0, std::int64_t b = 0, double value = 0.0) noexcept;
  void publish() noexcept;
  bool ensure_started() noexcept;
  void finish_stop() noexcept;
  void account(const Schedule::Step& step, bool held_before) noexcept;

  LoopOptions options_;
  Backend& backend_;
  BackendInfo info_;
  lock::Controller controller_;
  LoopRings rings_;

  std::vector<AdcFrame> adc_;
  std::vector<std::int16_t> dac_;
  double volts_per_code_ = 0.0;
  double codes_per_volt_ = 0.0;

  bool started_ = false;
  bool safe_ = false;
  lock::State last_state_ = lock::State::kIdle;
  bool last_block_drove_ = false;  // the last block wrote a non-zero code to the DAC
  std::int64_t decimation_phase_ = 0;
  // The telemetry window being summed (mean, extremes of every channel).
  struct Window {
    double sum[3] = {0.0, 0.0, 0.0};
    double min[3] = {0.0, 0.0, 0.0};
    double max[3] = {0.0, 0.0, 0.0};
  } window_;
  SampleHistory history_;

  // Stop ramp: output scale steps down by ramp_step_ per sample once ramping_.
  bool ramping_ = false;
  double output_scale_ = 1.0;
  double ramp_step_ = 1.0;

  // Timing statistics.
  LatencyHistogram wake_hist_;
  LatencyHistogram exec_hist_;
  std::uint64_t overruns_ = 0;
  std::uint64_t missed_ = 0;
  std::uint64_t reanchors_ = 0;
  std::int64_t last_wake_ns_ = 0;
  std::int64_t last_exec_ns_ = 0;
  std::int64_t last_read_ns_ = 0;  // the time read_block() took in the last cycle
  std::uint64_t backend_errors_ = 0;
  BackendStatus last_backend_status_ = BackendStatus::kOk;
  std::int64_t failed_blocks_ = 0;  // consecutive blocks with a backend error

  Seqlock<LoopStatus> status_;
  std::atomic<std::uint64_t> heartbeat_{0};
  std::atomic<bool> stall_{false};
  std::atomic<bool> stats_reset_{false};
  SampleHook sample_hook_;
};

}  // namespace gl::rt
