// The command kinds of the Command topic (guidelock.idl, CommandKind) as operators name them:
// one row per kind, which the daemon's command table (CommandServer::rows()) extends with how
// it executes each, and from which the clients take their names, the "valid:" lists and the
// help of the commands without arguments. Adding a command: its IDL enumerator, a row here, a
// row and a handler in the daemon's table (and the loop's, if the RT loop executes it).
#pragma once

#include <array>
#include <string>
#include <string_view>

#include "idl/guidelock.h"

namespace gl::dds {

struct CommandKindInfo {
  gl_msg_CommandKind kind;
  std::string_view name;      // as guidelockctl, the console and the daemon's log name it
  std::string_view idl_name;  // the enumerator
  std::string_view help;      // one line: what it does
  bool simple;                // no arguments: `guidelockctl NAME` sends it
  bool console;               // the console's operator buttons may send it
};

// In the order operators meet them (the clients' help and "valid:" lists); the enumerators' own
// order is the IDL's.
inline constexpr std::array<CommandKindInfo, 9> kCommandKinds = {{
    {gl_msg_ARM, "arm", "ARM", "arm the guided lock", false, true},
    {gl_msg_DISARM, "disarm", "DISARM", "stop trying; output zero", true, true},
    {gl_msg_ABORT, "abort", "ABORT", "end the attempt in progress and re-arm", true, true},
    {gl_msg_RELEASE, "release", "RELEASE", "release a held lock; re-arm after the rest", true,
     true},
    {gl_msg_FORGET_TRACKED, "forget", "FORGET_TRACKED",
     "forget the tracked detector scale (T_max, H, the offsets, the loop's gain) and its kept "
     "copy: the tracking starts again from the configured values",
     true, false},
    {gl_msg_RESET_FAULT, "reset", "RESET_FAULT", "leave the fault state", true, true},
    {gl_msg_SET_PARAMETERS, "set", "SET_PARAMETERS", "change parameters (KEY=VALUE ...)", false,
     false},
    {gl_msg_SNAPSHOT, "snapshot", "SNAPSHOT", "take a full-rate snapshot now", false, false},
    {gl_msg_FETCH_SNAPSHOT, "fetch_snapshot", "FETCH_SNAPSHOT", "send a snapshot file", false,
     false},
}};

// The row of a kind, or nullptr for a value the enumeration does not have.
constexpr const CommandKindInfo* find_command(gl_msg_CommandKind kind) noexcept {
  for (const auto& c : kCommandKinds)
    if (c.kind == kind) return &c;
  return nullptr;
}
constexpr const CommandKindInfo* find_command(std::string_view name) noexcept {
  for (const auto& c : kCommandKinds)
    if (c.name == name) return &c;
  return nullptr;
}
constexpr std::string_view command_name(gl_msg_CommandKind kind) noexcept {
  const auto* c = find_command(kind);
  return c != nullptr ? c->name : std::string_view("unknown");
}

// "a, b, c": the names of the rows `pick` accepts, in the table's order.
template <class Pick>
std::string command_list(Pick pick) {
  std::string out;
  for (const auto& c : kCommandKinds) {
    if (!pick(c)) continue;
    if (!out.empty()) out += ", ";
    out += c.name;
  }
  return out;
}

// "ARM, DISARM, ...": every enumerator, in the IDL's order.
inline std::string command_enumerators() {
  std::string out;
  for (int k = 0; k < static_cast<int>(kCommandKinds.size()); ++k) {
    const auto* c = find_command(static_cast<gl_msg_CommandKind>(k));
    if (c == nullptr) continue;
    if (!out.empty()) out += ", ";
    out += c->idl_name;
  }
  return out;
}

}  // namespace gl::dds
