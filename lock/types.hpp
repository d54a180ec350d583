// Vocabulary of the control core: strategies, modes, states, outcomes and the attempt record.
// Plain enums and PODs, so they can cross lock-free rings and be copied on the RT path.
#pragma once

#include <array>
#include <cstdint>
#include <limits>
#include <optional>
#include <string_view>

#include "interface/states.hpp"

namespace gl::lock {

// Section 10 of the method: how an attempt brings the cavity back to the resonance.
enum class Strategy : std::uint8_t {
  kNone,     // plain acquisition: the servo is switched on at a passage
  kGuided1,  // constant-velocity guided lock (Camp 1995): pulses planned with a0 = 0
  kGuided2,  // this method: a0 measured from the return time tau1, pulses planned with it
  // The same sequence planned on the controller's model of the suspension and the coil driver
  // (actuated_model.hpp): the pendulum's and the coil's share of the motion taken out of v and
  // a0, tau2 and tau3 solved for the suspended mirror instead of a free mass.
  kModel,
};

enum class Mode : std::uint8_t {
  kLock,   // hand over to the servo when the cavity is back at the resonance
  kDecel,  // deceleration test: no servo; the velocity at the next passage is recorded
};

// The states, with their names and count: the interface's vocabulary (interface/states.hpp).
using State = ::gl::State;
using ::gl::kStateCount;

enum class Outcome : std::uint8_t {
  kLocked,         // success criterion met
  kDecelMeasured,  // deceleration test: terminal velocity measured
  kAborted,        // a sequence was started and given up: see AbortReason
  // A passage the controller looked at but started no sequence for (too fast, unmeasurable, or
  // a sequence that could not end within max_sequence_s): no attempt (the method's count,
  // which counts guided-lock sequences started); the reason says why. Its record has attempt 0.
  kDeclined,
};

enum class AbortReason : std::uint8_t {
  kNone,
  kMeasurementInvalid,  // passage measurement unusable (no peak, inconsistent slope)
  kSpeedTooHigh,        // estimated speed above max_speed_m_s
  kAccelOutOfRange,     // |a0| >= a_act: the pulses cannot be planned
  kPlanNotFinite,       // NaN or infinity in the plan
  kPlanTooLate,         // the first pulse would already be over when the plan is known
  kSequenceTooLong,     // tau1 + tau2 + tau3 beyond max_sequence_s
  kNoReturn,            // the cavity did not come back within the return timeout
  kUnexpectedPassage,   // a passage where none is possible under the plan
  kNoTerminalPassage,   // the cavity did not arrive at the end of the sequence
  kCatchFailed,         // the servo did not meet the success criterion in time
  kCommand,             // disarm or abort command during the attempt
  kFault,               // an external fault (backend, overrun, invalid input)
  kCount,
};

enum class FaultCode : std::uint8_t {
  kNone,
  kInputNotFinite,   // an ADC sample was NaN or infinite
  kBackend,          // the device backend reported a fault
  kOverrun,          // the real-time loop missed too many blocks
  kCommanded,        // a test or operator forced the safe state
  kOutputNotFinite,  // the computed actuator command was NaN or infinite (a diverged servo)
};

enum class CommandStatus : std::uint8_t {
  kOk,
  kRejectedInFault,  // commands other than reset are refused while in fault
  kInvalidArgument,  // a value outside its valid range
  kNotApplicable,    // e.g. release while not locked
};

inline constexpr std::size_t kAbortReasonCount = static_cast<std::size_t>(AbortReason::kCount);

std::string_view to_string(Strategy s) noexcept;
std::string_view to_string(Mode m) noexcept;
std::string_view to_string(State s) noexcept;
std::string_view to_string(Outcome o) noexcept;
std::string_view to_string(AbortReason r) noexcept;
std::string_view to_string(FaultCode f) noexcept;
std::string_view to_string(CommandStatus c) noexcept;
std::optional<Strategy> parse_strategy(std::string_view s) noexcept;
std::optional<Mode> parse_mode(std::string_view s) noexcept;

// Whether the state belongs to an attempt in progress (force may be applied by the plan).
constexpr bool in_attempt(State s) noexcept {
  return s == State::kFirstPassage || s == State::kReturning || s == State::kPulse1 ||
         s == State::kPulse2 || s == State::kCoasting || s == State::kCatching;
}

// What the controller did at one sample (Controller::marks()), as bits: the markers of a
// full-rate snapshot, so that a recording shows what the controller saw and decided, not only
// the signals.
namespace mark {
inline constexpr std::uint8_t kCrossing = 1 << 0;  // the passage detector saw a PDH zero crossing
inline constexpr std::uint8_t kMeasured = 1 << 1;  // ... and finished measuring that passage
// A planned force segment (the tau1 force, a pulse, a glide, a damping pulse) starts or ends
// within the interval this sample's command acts over: the pulse edges of the plan.
inline constexpr std::uint8_t kForceEdge = 1 << 2;
inline constexpr std::uint8_t kServoOn = 1 << 3;  // the servo was engaged
inline constexpr std::uint8_t kRecord = 1 << 4;   // an attempt (or declined passage) ended
}  // namespace mark

// Everything the control core records about one attempt. Times are controller time [s] since
// the controller started (sample index / sample rate); NaN where a quantity was not reached.
struct AttemptRecord {
  static constexpr double kNaN = std::numeric_limits<double>::quiet_NaN();
  std::uint32_t attempt = 0;  // 1-based attempt number since start; 0 for a declined passage
  Strategy strategy = Strategy::kGuided2;
  Mode mode = Mode::kLock;
  Outcome outcome = Outcome::kAborted;
  AbortReason reason = AbortReason::kNone;
  double ratio = kNaN;          // requested D
  double v1_m_s = kNaN;         // velocity at the first passage (signed)
  double v2_m_s = kNaN;         // velocity at the second passage (signed), |v0| of the plan
  double t_peak_ratio1 = kNaN;  // T_pk / T_max at the first passage
  double t_peak_ratio2 = kNaN;  // T_pk / T_max at the second passage
  double a0_m_s2 = kNaN;        // own acceleration used by the plan (0 for guided1)
  double gain_ratio = kNaN;     // actuator gain over the configured one, as the plan took it
                                // from the return (model strategy) [1]
  double tau1_s = kNaN;         // return time, first to second passage
  double tau2_s = kNaN;         // first pulse duration as planned
  double tau3_s = kNaN;         // second pulse duration as planned
  double vd_m_s = kNaN;         // terminal velocity at the final passage (signed), if measured
  double t_start_s = kNaN;      // first passage (zero crossing) time
  double t_second_s = kNaN;     // second passage time
  double t_engage_s = kNaN;     // servo switched on
  double t_end_s = kNaN;        // outcome decided
};

// Counters since start; monotonic.
struct Counters {
  // Guided-lock sequences started (past the first passage's measurement), or for strategy none
  // servo engagements: the method's count of attempts.
  std::uint64_t attempts = 0;
  std::uint64_t declined = 0;  // passages acted on but declined (Outcome::kDeclined)
  std::uint64_t passages = 0;  // resonance passages seen while armed or in an attempt
  std::uint64_t locks = 0;
  std::uint64_t decel_trials = 0;
  std::uint64_t lock_losses = 0;
  std::uint64_t faults = 0;           // latched (a fault that goes on is one)
  std::uint64_t records_dropped = 0;  // attempt records lost because the sink was full
  std::array<std::uint64_t, kAbortReasonCount> aborts{};
};

}  // namespace gl::lock
