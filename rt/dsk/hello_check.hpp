// The host's checks of a bridge's HELLO and of its refusal of a CONFIG (docs/dsk-bridge-
// protocol.md, Handshake): pure, so that each refusal has a unit test of its own. The link
// (DskBackend, dsk_link.cpp) runs them on every connection and throws the error as a
// ConfigException.
//
// Setup-time code (the link thread): builds strings. Not for the real-time thread.
#pragma once

#include <optional>
#include <string>
#include <string_view>

#include "params/param_table.hpp"
#include "rt/dsk/protocol.hpp"

namespace gl::rt::dsk {

// What a HELLO is checked against.
struct HelloExpectation {
  std::string_view device;       // for the sentences
  Config config{};               // the CONFIG that was sent: the loop's block size, and whether
                                 // it asked the bridge to stream (command kConfigStart)
  const Hello* first = nullptr;  // the first HELLO since start (a reconnection), or none
};

// Why this HELLO cannot be used (keyed "dsk", or "loop.block_size" for a block the bridge
// cannot do), naming what is wrong and what guidelock needs; nullopt when it can: 2 ADC and 1 DAC
// channel, a positive sample rate and converter scales, a maximum block size of at least the
// loop's, on a reconnection the same rate, scales, DAC latency and holds as the first HELLO, and
// with the stream started the block size, DAC lead and DAC timeout that were asked for.
std::optional<ConfigError> check_hello(const Hello& hello, const HelloExpectation& expected);

// The sentence for an ERROR frame that refuses the CONFIG (ErrorCode::kUnsupportedConfig: its
// detail names the field), or nullopt for any other report.
std::optional<ConfigError> config_refusal(const ErrorReport& report, std::string_view device,
                                          const Config& config);

}  // namespace gl::rt::dsk
