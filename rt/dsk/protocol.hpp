// The DSK6713IF bridge protocol (docs/dsk-bridge-protocol.md): frame layout, encoders, payload
// decoders and a resynchronising stream parser.
//
// Pure code: no I/O, no allocation, no exceptions. The same functions run on the host's RT
// thread (rt/dsk/dsk_backend.cpp), in the bridge emulator (tools/guidelock-bridge-emu) and in
// the fuzz target; the protocol is small enough to implement on the C6713 in the same shape.
//
// Every frame:
//   offset  size  field
//   0       2     sync 0xA5 0x5A
//   2       1     protocol version (kProtocolVersion)
//   3       1     frame type (FrameType)
//   4       2     sequence number, per direction, +1 per frame, wraps
//   6       2     payload length [bytes], <= kMaxPayloadBytes
//   8       8     sample index (ADC: of the first sample; DAC: at which to apply the first value;
//                 other types: the sender's current sample index)
//   16      n     payload
//   16+n    4     CRC-32 (IEEE 802.3) of bytes 2 .. 16+n-1
// All fields little-endian (the C6713's default). Bytes 0-7 keep this layout in every version,
// so a frame of another version is still delimited and its CRC checked: a version mismatch is
// told apart from corruption.
#pragma once

#include <array>
#include <cstddef>
#include <cstdint>
#include <span>
#include <string_view>

#include "rt/backend.hpp"

namespace gl::rt::dsk {

inline constexpr std::uint8_t kSync0 = 0xA5;
inline constexpr std::uint8_t kSync1 = 0x5A;
inline constexpr std::uint8_t kProtocolVersion = 1;
inline constexpr std::size_t kHeaderBytes = 16;
inline constexpr std::size_t kCrcBytes = 4;
inline constexpr std::size_t kMaxPayloadBytes = 1024;
inline constexpr std::size_t kMaxFrameBytes = kHeaderBytes + kMaxPayloadBytes + kCrcBytes;
inline constexpr int kMaxBlockSize = 256;  // ADC payload 4 bytes per sample

enum class FrameType : std::uint8_t {
  kHello = 0x01,      // bridge -> host: capabilities and the running configuration
  kConfig = 0x02,     // host -> bridge: block size, DAC lead and timeout, start/stop
  kAdc = 0x10,        // bridge -> host: one block of (PDH, transmission) samples
  kDac = 0x11,        // host -> bridge: one block of DAC codes, applied from the header's index
  kDacHold = 0x12,    // host -> bridge: a DAC block of a linear servo's drive: over a gap right
                      // after it the bridge holds its last value (only if HELLO says kHelloHolds)
  kHeartbeat = 0x20,  // bridge -> host: its counters, every 100 ms
  kError = 0x30,      // bridge -> host: something went wrong (ErrorCode)
};

std::string_view to_string(FrameType t) noexcept;

// Payload sizes (ADC and DAC depend on the block size).
inline constexpr std::size_t kHelloBytes = 32;
inline constexpr std::size_t kConfigBytes = 12;
inline constexpr std::size_t kHeartbeatBytes = 24;
inline constexpr std::size_t kErrorBytes = 16;
constexpr std::size_t adc_payload_bytes(int block_size) noexcept {
  return 4 * static_cast<std::size_t>(block_size);
}
constexpr std::size_t dac_payload_bytes(int block_size) noexcept {
  return 2 * static_cast<std::size_t>(block_size);
}
constexpr std::size_t frame_bytes(std::size_t payload) noexcept {
  return kHeaderBytes + payload + kCrcBytes;
}

struct Header {
  std::uint8_t version = kProtocolVersion;
  FrameType type = FrameType::kHeartbeat;
  std::uint16_t seq = 0;
  std::uint16_t length = 0;  // payload bytes
  std::uint64_t sample_index = 0;
};

// HELLO: sent by the bridge every 100 ms while not streaming, and once in answer to each CONFIG.
struct Hello {
  std::uint16_t firmware_version = 0;
  std::uint16_t max_block_size = 0;       // [samples]
  std::uint32_t sample_rate_hz = 0;       // ADC/DAC sample clock [Hz]
  std::uint16_t block_size = 0;           // running block size [samples]; 0 = not streaming
  std::uint8_t adc_channels = 2;          // PDH, transmission
  std::uint8_t dac_channels = 1;          // the coil driver
  std::uint16_t dac_latency_samples = 0;  // DAC pipeline: applied value to analog output [samples]
  std::uint16_t dac_lead_samples = 0;     // accepted lead (CONFIG) [samples]
  std::uint32_t dac_timeout_samples = 0;  // accepted timeout (CONFIG) [samples]
  float adc_volts_per_code = 0.0F;        // [V/code]
  float dac_volts_per_code = 0.0F;        // [V/code]
  std::uint32_t flags = 0;                // kHelloStreaming, kHelloHolds
};
inline constexpr std::uint32_t kHelloStreaming = 1U << 0;
// The bridge applies kDacHold blocks: a sample without a value after one is output as that
// block's last value (at most kMaxHoldSamples, and never beyond the DAC timeout), not as zero.
// Constant: set in every HELLO, idle or streaming. Without it the host sends kDac only (a
// bridge that does not know kDacHold would skip those blocks as bad headers).
inline constexpr std::uint32_t kHelloHolds = 1U << 1;
// The longest a bridge holds a DAC_HOLD value over a gap, whatever the DAC timeout and the
// sample rate (5 ms at 200 kHz). The hold also ends, for the values already scheduled too, when
// any kDac (0x11) block arrives (even late: the host has stopped driving the servo) and when a
// host frame may have been lost (CRC error, bad header, sequence gap, another version).
inline constexpr std::uint32_t kMaxHoldSamples = 1000;

// CONFIG: the host asks the bridge to stream (or stop). The bridge answers with HELLO (the
// accepted values) or ERROR kUnsupportedConfig.
struct Config {
  std::uint16_t block_size = 0;           // [samples], 1..max_block_size
  std::uint16_t dac_lead_samples = 0;     // DAC of the ADC block starting at n applies at
                                          // n + block_size + dac_lead_samples
  std::uint32_t dac_timeout_samples = 0;  // no DAC block for this long: output zero
  std::uint8_t command = 0;               // kConfigStop or kConfigStart
};
inline constexpr std::uint8_t kConfigStop = 0;
inline constexpr std::uint8_t kConfigStart = 1;

// HEARTBEAT: the bridge's cumulative counters since its last CONFIG start.
struct Heartbeat {
  std::uint32_t frames_received = 0;  // valid frames from the host
  std::uint32_t crc_errors = 0;       // corrupted frames from the host
  std::uint32_t bytes_discarded = 0;  // bytes skipped while resynchronising
  std::uint32_t late_dac_blocks = 0;  // DAC blocks that arrived after their index
  std::uint32_t held_samples = 0;     // samples without a DAC value (output zero, or held)
  std::uint32_t dac_timeouts = 0;     // times the output was zeroed for lack of DAC blocks
};

enum class ErrorCode : std::uint16_t {
  kCrc = 1,                // detail: bytes discarded
  kLateDac = 2,            // index: the late block's apply index; detail: samples late
  kDacTimeout = 3,         // index: sample from which the output is zero
  kUnsupportedConfig = 4,  // detail: 1 block size, 2 lead, 3 timeout, 4 command
  kVersionMismatch = 5,    // detail: the version received
  kSequenceGap = 6,        // detail: frames missing between the host's DAC blocks
  kAdcOverflow = 7,        // the bridge could not send ADC blocks in time; detail: blocks lost
  kEarlyDac = 8,           // a DAC block too far ahead to schedule; index: its apply index
};
std::string_view to_string(ErrorCode c) noexcept;

struct ErrorReport {
  ErrorCode code = ErrorCode::kCrc;
  std::uint32_t detail = 0;
  std::uint64_t index = 0;
};

// --- encoding: each writes one whole frame into `out` and returns its size, or 0 when `out` is
// too small or the arguments are out of the protocol's range. ------------------------------
std::size_t encode_frame(std::span<std::uint8_t> out, const Header& h,
                         std::span<const std::uint8_t> payload) noexcept;
std::size_t encode_adc(std::span<std::uint8_t> out, std::uint16_t seq, std::uint64_t first_index,
                       std::span<const AdcFrame> samples) noexcept;
// type: kDac or kDacHold (anything else: 0).
std::size_t encode_dac(std::span<std::uint8_t> out, std::uint16_t seq, std::uint64_t apply_index,
                       std::span<const std::int16_t> codes,
                       FrameType type = FrameType::kDac) noexcept;
std::size_t encode_hello(std::span<std::uint8_t> out, std::uint16_t seq, std::uint64_t index,
                         const Hello& h) noexcept;
std::size_t encode_config(std::span<std::uint8_t> out, std::uint16_t seq, std::uint64_t index,
                          const Config& c) noexcept;
std::size_t encode_heartbeat(std::span<std::uint8_t> out, std::uint16_t seq, std::uint64_t index,
                             const Heartbeat& h) noexcept;
std::size_t encode_error(std::span<std::uint8_t> out, std::uint16_t seq, std::uint64_t index,
                         const ErrorReport& e) noexcept;
// Rewrites the version byte of one whole encoded frame and its CRC (so that only the version
// differs: the bridge emulator's --wrong-version). False, and nothing written, if `frame` is
// not exactly a frame of the length its header gives.
bool set_frame_version(std::span<std::uint8_t> frame, std::uint8_t version) noexcept;

// --- decoding payloads: false when the payload has the wrong size for its type -------------
bool decode_adc(std::span<const std::uint8_t> payload, std::span<AdcFrame> out) noexcept;
bool decode_dac(std::span<const std::uint8_t> payload, std::span<std::int16_t> out) noexcept;
bool decode_hello(std::span<const std::uint8_t> payload, Hello& out) noexcept;
bool decode_config(std::span<const std::uint8_t> payload, Config& out) noexcept;
bool decode_heartbeat(std::span<const std::uint8_t> payload, Heartbeat& out) noexcept;
bool decode_error(std::span<const std::uint8_t> payload, ErrorReport& out) noexcept;

std::uint32_t crc32(std::span<const std::uint8_t> bytes) noexcept;

// A frame as the parser hands it out; `payload` points into the parser's buffer and is valid
// until the next call of any non-const parser function.
struct Frame {
  Header header;
  std::span<const std::uint8_t> payload;
};

enum class ParseEvent : std::uint8_t {
  kNeedMore,         // no complete frame buffered
  kFrame,            // `out` holds a valid frame of this protocol version
  kCrcError,         // a delimited frame failed its CRC; skipped, resynchronising
  kBadHeader,        // a sync word followed by an impossible header; skipped
  kVersionMismatch,  // a frame with a valid CRC but another version (out.header has it)
};
std::string_view to_string(ParseEvent e) noexcept;

struct ParserCounters {
  std::uint64_t frames = 0;
  std::uint64_t crc_errors = 0;
  std::uint64_t bad_headers = 0;
  std::uint64_t version_mismatches = 0;
  std::uint64_t bytes_discarded = 0;  // bytes skipped while looking for a sync word
};

// A byte-stream parser with a fixed buffer. Feed it what the link delivered (or read straight
// into write_area() and commit()); next() then returns one event per call. After corruption it
// skips to the next sync word whose header is plausible: at most one frame is lost per
// corruption, and no byte is ever read outside the buffered data.
class Parser {
 public:
  static constexpr std::size_t kCapacity = 4 * kMaxFrameBytes;

  // Copies as many bytes as fit; returns how many were taken.
  std::size_t feed(std::span<const std::uint8_t> bytes) noexcept;
  // Room to read into directly (compacts first); then commit(n) with the bytes written.
  std::span<std::uint8_t> write_area() noexcept;
  void commit(std::size_t n) noexcept;

  ParseEvent next(Frame& out) noexcept;

  // Drops everything buffered (a new connection).
  void reset() noexcept;

  std::size_t buffered() const noexcept { return end_ - begin_; }
  const ParserCounters& counters() const noexcept { return counters_; }

 private:
  void compact() noexcept;
  void skip(std::size_t n) noexcept;

  std::array<std::uint8_t, kCapacity> buf_{};
  std::size_t begin_ = 0;
  std::size_t end_ = 0;
  ParserCounters counters_{};
};

// Link budget of the stream (docs/dsk-bridge-protocol.md): bytes per second in each direction
// and the serial rate they need with 10 bits per byte (8N1).
struct LinkBudget {
  double adc_bytes_per_s = 0.0;
  double dac_bytes_per_s = 0.0;
  double adc_baud = 0.0;  // [bit/s] on the wire, 8N1
  double dac_baud = 0.0;
  double adc_frame_time_s = 0.0;  // serialisation time of one ADC frame at `baud`
  double dac_frame_time_s = 0.0;
};
LinkBudget link_budget(double sample_rate_hz, int block_size, double baud) noexcept;

}  // namespace gl::rt::dsk
