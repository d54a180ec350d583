// What crosses the rings between the real-time loop and the rest of the process. Every type is
// trivially copyable (checked below), so a hand-off is a copy into a preallocated slot.
#pragma once

#include <array>
#include <cstdint>
#include <string_view>
#include <type_traits>

#include "lock/controller.hpp"
#include "lock/types.hpp"
#include "rt/backend.hpp"

namespace gl::rt {

// --- in: commands --------------------------------------------------------------------------

enum class CommandKind : std::uint8_t {
  kArm,  // strategy, ratio, mode
  kDisarm,
  kAbort,
  kRelease,
  kResetFault,   // also leaves the loop's safe state
  kApplyConfig,  // config: a prepared parameter set, applied between blocks
  kFault,        // forces the safe state (operators, tests)
  // The tracked detector scale back to the configured values (lock::Controller::forget_scale).
  kForgetTracked,
};
inline constexpr std::array<std::string_view, 8> kCommandKindNames = {
    "arm", "disarm", "abort", "release", "reset_fault", "apply_config", "fault", "forget_tracked"};
static_assert(kCommandKindNames.size() == static_cast<std::size_t>(CommandKind::kForgetTracked) + 1,
              "a name for every command kind");

std::string_view to_string(CommandKind k) noexcept;

struct Command {
  std::uint32_t id = 0;  // correlation id, echoed in the CommandResult
  CommandKind kind = CommandKind::kDisarm;
  lock::Strategy strategy = lock::Strategy::kModel;  // kArm
  lock::Mode mode = lock::Mode::kLock;               // kArm
  double ratio = 0.1;                                // kArm: requested D [1]
  lock::ControllerConfig config{};                   // kApplyConfig
};

struct CommandResult {
  std::uint32_t id = 0;
  CommandKind kind = CommandKind::kDisarm;
  lock::CommandStatus status = lock::CommandStatus::kOk;
  lock::State state = lock::State::kIdle;  // controller state right after the command
  std::int64_t sample = 0;                 // sample index at which it was applied
  std::uint32_t config_revision = 0;       // revision in force after the command
};

// --- out: telemetry, log events --------------------------------------------------------------

// One decimated frame: the mean, minimum and maximum of every channel over the frame's window
// of `telemetry_decimation` samples, which ends with `sample`. The mean is the anti-aliasing
// (a boxcar, half a window of delay); the extremes keep what the mean smooths away, so that a
// pulse as short as one sample still shows in the stream. A per-sample frame (the studies'
// sample hook) has min = mean = max.
struct TelemetryFrame {
  std::int64_t sample = 0;  // controller sample index of the window's last sample
  double pdh_V = 0.0;
  double trans_V = 0.0;
  double out_V = 0.0;  // command written to the DAC (after the stop ramp, before quantisation)
  lock::State state = lock::State::kIdle;  // at the window's last sample
  double pdh_min_V = 0.0;
  double pdh_max_V = 0.0;
  double trans_min_V = 0.0;
  double trans_max_V = 0.0;
  double out_min_V = 0.0;
  double out_max_V = 0.0;
};

// Events the RT thread reports; formatted into log lines by the non-RT side (daemon/).
enum class LogCode : std::uint8_t {
  kStarted,           // a = block size, b = pacing (0 real time, 1 free run, 2 backend)
  kStateChanged,      // a = from, b = to (lock::State)
  kLateBlocks,        // a = blocks late, caught up without skipping
  kMissedBlocks,      // a = blocks missed, b = total missed; the grid was re-anchored
  kSafeState,         // a = lock::FaultCode; output forced to zero
  kBackendError,      // a = BackendStatus of the failed read or write (first of a run of failures)
  kBackendRecovered,  // a = consecutive blocks that had failed
  kRampDone,          // stop ramp finished, output zero
  kStopped,
  // A stall beyond missed_block_limit while the output was zero and held (idle, armed and
  // waiting, resting, lost; nothing driven): counted in the overruns, no fault. a = blocks missed.
  kIdleStall,
};

struct LogEvent {
  LogCode code = LogCode::kStarted;
  std::int64_t sample = 0;  // controller sample index when it happened
  std::int64_t a = 0;
  std::int64_t b = 0;
  double value = 0.0;
};

// --- out: the status snapshot (seqlock) ------------------------------------------------------

struct LoopStatus {
  std::uint64_t cycles = 0;  // blocks run since start (the heartbeat)
  std::int64_t sample = 0;   // controller sample index
  double time_s = 0.0;       // controller time [s]
  lock::State state = lock::State::kIdle;
  lock::FaultCode fault = lock::FaultCode::kNone;
  lock::Strategy strategy = lock::Strategy::kModel;
  lock::Mode mode = lock::Mode::kLock;
  bool armed = false;
  bool safe_state = false;  // the loop forces zero output (overrun, backend fault, command)
  double ratio = 0.0;
  std::uint32_t config_revision = 0;
  lock::Counters counters{};
  lock::TrackedScale tracked{};  // the detectors' scale as the controller tracks it
  // Timing (real-time pacing only; zero in free run).
  std::uint64_t overruns = 0;       // blocks that started after their deadline
  std::uint64_t missed_blocks = 0;  // grid slots skipped when re-anchoring
  std::uint64_t reanchors = 0;
  std::int64_t wake_latency_ns = 0;  // last cycle
  std::int64_t exec_time_ns = 0;     // last cycle
  std::uint64_t backend_errors = 0;
  BackendStatus backend_status = BackendStatus::kOk;  // of the latest block (read, then write)
  // Ring drops since start.
  std::uint64_t telemetry_dropped = 0;
  std::uint64_t records_dropped = 0;
  std::uint64_t log_dropped = 0;
  std::uint64_t results_dropped = 0;
};

static_assert(std::is_trivially_copyable_v<Command>);
static_assert(std::is_trivially_copyable_v<CommandResult>);
static_assert(std::is_trivially_copyable_v<TelemetryFrame>);
static_assert(std::is_trivially_copyable_v<LogEvent>);
static_assert(std::is_trivially_copyable_v<LoopStatus>);
static_assert(std::is_trivially_copyable_v<lock::AttemptRecord>);

}  // namespace gl::rt
