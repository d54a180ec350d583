// What a Command looked like on the wire, beyond what its C struct can say.
//
// The C mapping of an IDL string is a NUL-terminated char*, so a string that arrives with a NUL
// inside ("guided2\0xyz", a cavity "arm1\0evil") would silently become its first part. The
// serialized form has each string's true length: embedded_nul() walks a serialized Command
// (XCDR1 or XCDR2, either byte order, as Cyclone's dds_takecdr hands it over, with its 4-byte
// encapsulation header) and names the first string member whose length disagrees with its C
// string. The walk follows the IDL's Command member by member; tests/unit/idl_wire_test.cpp checks
// it against Cyclone's own serializer, so a change of the type that is not mirrored here fails.
#pragma once

#include <cstddef>
#include <optional>
#include <span>
#include <string>

namespace gl::dds {

enum class WireCheck {
  kClean,      // every string is what its C string says
  kNul,        // a string has a NUL inside it (`member` names it)
  kMalformed,  // the bytes do not walk as a Command (not expected after Cyclone read them)
};

struct WireFinding {
  WireCheck check = WireCheck::kClean;
  std::string member;  // "strategy", "settings[3].name", ...
};

WireFinding check_command_strings(std::span<const unsigned char> serialized);

}  // namespace gl::dds
