// The controller's states as the interface carries them: Status.state names one, Telemetry's
// `state` octet and a snapshot's state column (an HDF5 enumeration) give its index here. The one
// list of them: lock/ runs the state machine on this enumeration, and every reader of an index
// (guidelockctl, the console's metrics and page, the snapshot file) takes the names from it
// (tests/unit/interface_states_test.cpp). Header only, below lock/ and clients/.
#pragma once

#include <array>
#include <cstddef>
#include <cstdint>
#include <optional>
#include <string_view>

namespace gl {

enum class State : std::uint8_t {
  kIdle,          // output zero, not armed
  kArmed,         // waiting for a passage
  kFirstPassage,  // crossed the resonance; tau1 force on, velocity measurement completing
  kReturning,     // tau1: constant force towards the resonance, waiting for the return
  kPulse1,        // tau2: force towards the resonance the cavity just left
  kPulse2,        // tau3: force of the opposite sign, arriving at the resonance at -D |v0|
  kCoasting,      // after tau3 with no force, waiting for the cavity to come back
  kCatching,      // servo on, waiting for the success criterion
  kLocked,        // servo holding the cavity on resonance
  kLost,          // lock or catch lost without recovery (recover_timeout_s 0): zero, re-armed
  kResting,       // force released after a lock or a deceleration trial; re-arms when done
  kFault,         // output zero until reset
  // After a failed attempt that applied force, a lost lock or a failed catch: braking pulses at
  // every passage faster than recover_speed_m_s, until one is not (then armed), or
  // recover_timeout_s.
  kDamping,
};

inline constexpr std::size_t kStateCount = static_cast<std::size_t>(State::kDamping) + 1;

// By index: the names Status.state, the clients and the snapshot file use.
inline constexpr std::array<std::string_view, kStateCount> kStateNames = {
    "idle",     "armed",  "first_passage", "returning", "pulse1", "pulse2", "coasting",
    "catching", "locked", "lost",          "resting",   "fault",  "damping"};

// The name of a state's index, "unknown" for one beyond the list (a newer daemon's).
constexpr std::string_view state_name(std::size_t index) noexcept {
  return index < kStateCount ? kStateNames[index] : std::string_view("unknown");
}
constexpr std::string_view state_name(State s) noexcept {
  return state_name(static_cast<std::size_t>(s));
}
constexpr std::optional<State> parse_state(std::string_view name) noexcept {
  for (std::size_t i = 0; i < kStateCount; ++i)
    if (kStateNames[i] == name) return static_cast<State>(i);
  return std::nullopt;
}

}  // namespace gl
