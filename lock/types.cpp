#include "lock/types.hpp"

#include <array>

namespace gl::lock {
namespace {

template <class E, std::size_t N>
std::string_view name_of(E e, const std::array<std::string_view, N>& names) noexcept {
  const auto i = static_cast<std::size_t>(e);
  return i < N ? names[i] : std::string_view("unknown");
}

constexpr std::array<std::string_view, 4> kStrategies = {"none", "guided1", "guided2", "model"};
constexpr std::array<std::string_view, 2> kModes = {"lock", "decel"};
constexpr std::array<std::string_view, 4> kOutcomes = {"locked", "decel_measured", "aborted",
                                                       "declined"};
constexpr std::array<std::string_view, kAbortReasonCount> kReasons = {"none",
                                                                      "measurement_invalid",
                                                                      "speed_too_high",
                                                                      "accel_out_of_range",
                                                                      "plan_not_finite",
                                                                      "plan_too_late",
                                                                      "sequence_too_long",
                                                                      "no_return",
                                                                      "unexpected_passage",
                                                                      "no_terminal_passage",
                                                                      "catch_failed",
                                                                      "command",
                                                                      "fault"};
constexpr std::array<std::string_view, 6> kFaults = {
    "none", "input_not_finite", "backend", "overrun", "commanded", "output_not_finite"};
constexpr std::array<std::string_view, 4> kCommandStatuses = {"ok", "rejected_in_fault",
                                                              "invalid_argument", "not_applicable"};

}  // namespace

std::string_view to_string(Strategy s) noexcept { return name_of(s, kStrategies); }
std::string_view to_string(Mode m) noexcept { return name_of(m, kModes); }
std::string_view to_string(State s) noexcept { return state_name(s); }
std::string_view to_string(Outcome o) noexcept { return name_of(o, kOutcomes); }
std::string_view to_string(AbortReason r) noexcept { return name_of(r, kReasons); }
std::string_view to_string(FaultCode f) noexcept { return name_of(f, kFaults); }
std::string_view to_string(CommandStatus c) noexcept { return name_of(c, kCommandStatuses); }

std::optional<Strategy> parse_strategy(std::string_view s) noexcept {
  for (std::size_t i = 0; i < kStrategies.size(); ++i) {
    if (kStrategies[i] == s) return static_cast<Strategy>(i);
  }
  return std::nullopt;
}

std::optional<Mode> parse_mode(std::string_view s) noexcept {
  for (std::size_t i = 0; i < kModes.size(); ++i) {
    if (kModes[i] == s) return static_cast<Mode>(i);
  }
  return std::nullopt;
}

}  // namespace gl::lock
