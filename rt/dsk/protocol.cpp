#include "rt/dsk/protocol.hpp"

#include <algorithm>
#include <bit>
#include <cstring>

#include <boost/crc.hpp>

namespace gl::rt::dsk {
namespace {

// Little-endian field access, independent of the host's byte order.
void put_u16(std::uint8_t* p, std::uint16_t v) noexcept {
  p[0] = static_cast<std::uint8_t>(v);
  p[1] = static_cast<std::uint8_t>(v >> 8);
}
void put_u32(std::uint8_t* p, std::uint32_t v) noexcept {
  for (int i = 0; i < 4; ++i) p[i] = static_cast<std::uint8_t>(v >> (8 * i));
}
void put_u64(std::uint8_t* p, std::uint64_t v) noexcept {
  for (int i = 0; i < 8; ++i) p[i] = static_cast<std::uint8_t>(v >> (8 * i));
}
void put_f32(std::uint8_t* p, float v) noexcept { put_u32(p, std::bit_cast<std::uint32_t>(v)); }

std::uint16_t get_u16(const std::uint8_t* p) noexcept {
  return static_cast<std::uint16_t>(p[0] | (p[1] << 8));
}
std::uint32_t get_u32(const std::uint8_t* p) noexcept {
  std::uint32_t v = 0;
  for (int i = 0; i < 4; ++i) v |= static_cast<std::uint32_t>(p[i]) << (8 * i);
  return v;
}
std::uint64_t get_u64(const std::uint8_t* p) noexcept {
  std::uint64_t v = 0;
  for (int i = 0; i < 8; ++i) v |= static_cast<std::uint64_t>(p[i]) << (8 * i);
  return v;
}
float get_f32(const std::uint8_t* p) noexcept { return std::bit_cast<float>(get_u32(p)); }

// Whether a header of this protocol version can be real: a known type with its payload size.
bool plausible_v1(FrameType t, std::size_t length) noexcept {
  switch (t) {
    case FrameType::kHello:
      return length == kHelloBytes;
    case FrameType::kConfig:
      return length == kConfigBytes;
    case FrameType::kHeartbeat:
      return length == kHeartbeatBytes;
    case FrameType::kError:
      return length == kErrorBytes;
    case FrameType::kAdc:
      return length >= adc_payload_bytes(1) && length <= adc_payload_bytes(kMaxBlockSize) &&
             length % 4 == 0;
    case FrameType::kDac:
    case FrameType::kDacHold:
      return length >= dac_payload_bytes(1) && length <= dac_payload_bytes(kMaxBlockSize) &&
             length % 2 == 0;
  }
  return false;
}

// Another version: only the stable part (bytes 0-7) is known. Versions 2..15 are the ones a
// future bridge may speak; anything else after a sync word is corruption.
bool plausible_other_version(std::uint8_t version, std::size_t length) noexcept {
  return version >= 2 && version <= 15 && length <= kMaxPayloadBytes;
}

template <std::size_t N>
std::size_t encode_fixed(std::span<std::uint8_t> out, FrameType type, std::uint16_t seq,
                         std::uint64_t index, const std::array<std::uint8_t, N>& payload) noexcept {
  Header h;
  h.type = type;
  h.seq = seq;
  h.length = static_cast<std::uint16_t>(N);
  h.sample_index = index;
  return encode_frame(out, h, payload);
}

}  // namespace

std::uint32_t crc32(std::span<const std::uint8_t> bytes) noexcept {
  boost::crc_32_type crc;
  crc.process_bytes(bytes.data(), bytes.size());
  return crc.checksum();
}

std::size_t encode_frame(std::span<std::uint8_t> out, const Header& h,
                         std::span<const std::uint8_t> payload) noexcept {
  if (payload.size() > kMaxPayloadBytes || payload.size() != h.length) return 0;
  const std::size_t n = frame_bytes(payload.size());
  if (out.size() < n) return 0;
  std::uint8_t* p = out.data();
  p[0] = kSync0;
  p[1] = kSync1;
  p[2] = h.version;
  p[3] = static_cast<std::uint8_t>(h.type);
  put_u16(p + 4, h.seq);
  put_u16(p + 6, h.length);
  put_u64(p + 8, h.sample_index);
  if (!payload.empty()) std::memcpy(p + kHeaderBytes, payload.data(), payload.size());
  put_u32(p + kHeaderBytes + payload.size(), crc32({p + 2, kHeaderBytes - 2 + payload.size()}));
  return n;
}

bool set_frame_version(std::span<std::uint8_t> frame, std::uint8_t version) noexcept {
  if (frame.size() < frame_bytes(0)) return false;
  std::uint8_t* p = frame.data();
  const std::size_t len = get_u16(p + 6);
  if (frame.size() != frame_bytes(len)) return false;
  p[2] = version;
  put_u32(p + kHeaderBytes + len, crc32({p + 2, kHeaderBytes - 2 + len}));
  return true;
}

std::size_t encode_adc(std::span<std::uint8_t> out, std::uint16_t seq, std::uint64_t first_index,
                       std::span<const AdcFrame> samples) noexcept {
  if (samples.empty() || samples.size() > static_cast<std::size_t>(kMaxBlockSize)) return 0;
  const std::size_t len = adc_payload_bytes(static_cast<int>(samples.size()));
  const std::size_t n = frame_bytes(len);
  if (out.size() < n) return 0;
  // The payload is written in place, then the header and CRC around it.
  std::uint8_t* q = out.data() + kHeaderBytes;
  for (const AdcFrame& s : samples) {
    put_u16(q, static_cast<std::uint16_t>(s.pdh));
    put_u16(q + 2, static_cast<std::uint16_t>(s.trans));
    q += 4;
  }
  Header h;
  h.type = FrameType::kAdc;
  h.seq = seq;
  h.length = static_cast<std::uint16_t>(len);
  h.sample_index = first_index;
  return encode_frame(out, h, {out.data() + kHeaderBytes, len});
}

std::size_t encode_dac(std::span<std::uint8_t> out, std::uint16_t seq, std::uint64_t apply_index,
                       std::span<const std::int16_t> codes, FrameType type) noexcept {
  if (type != FrameType::kDac && type != FrameType::kDacHold) return 0;
  if (codes.empty() || codes.size() > static_cast<std::size_t>(kMaxBlockSize)) return 0;
  const std::size_t len = dac_payload_bytes(static_cast<int>(codes.size()));
  if (out.size() < frame_bytes(len)) return 0;
  std::uint8_t* q = out.data() + kHeaderBytes;
  for (const std::int16_t c : codes) {
    put_u16(q, static_cast<std::uint16_t>(c));
    q += 2;
  }
  Header h;
  h.type = type;
  h.seq = seq;
  h.length = static_cast<std::uint16_t>(len);
  h.sample_index = apply_index;
  return encode_frame(out, h, {out.data() + kHeaderBytes, len});
}

std::size_t encode_hello(std::span<std::uint8_t> out, std::uint16_t seq, std::uint64_t index,
                         const Hello& h) noexcept {
  std::array<std::uint8_t, kHelloBytes> p{};
  put_u16(&p[0], h.firmware_version);
  put_u16(&p[2], h.max_block_size);
  put_u32(&p[4], h.sample_rate_hz);
  put_u16(&p[8], h.block_size);
  p[10] = h.adc_channels;
  p[11] = h.dac_channels;
  put_u16(&p[12], h.dac_latency_samples);
  put_u16(&p[14], h.dac_lead_samples);
  put_u32(&p[16], h.dac_timeout_samples);
  put_f32(&p[20], h.adc_volts_per_code);
  put_f32(&p[24], h.dac_volts_per_code);
  put_u32(&p[28], h.flags);
  return encode_fixed(out, FrameType::kHello, seq, index, p);
}

std::size_t encode_config(std::span<std::uint8_t> out, std::uint16_t seq, std::uint64_t index,
                          const Config& c) noexcept {
  std::array<std::uint8_t, kConfigBytes> p{};
  put_u16(&p[0], c.block_size);
  put_u16(&p[2], c.dac_lead_samples);
  put_u32(&p[4], c.dac_timeout_samples);
  p[8] = c.command;
  return encode_fixed(out, FrameType::kConfig, seq, index, p);
}

std::size_t encode_heartbeat(std::span<std::uint8_t> out, std::uint16_t seq, std::uint64_t index,
                             const Heartbeat& h) noexcept {
  std::array<std::uint8_t, kHeartbeatBytes> p{};
  put_u32(&p[0], h.frames_received);
  put_u32(&p[4], h.crc_errors);
  put_u32(&p[8], h.bytes_discarded);
  put_u32(&p[12], h.late_dac_blocks);
  put_u32(&p[16], h.held_samples);
  put_u32(&p[20], h.dac_timeouts);
  return encode_fixed(out, FrameType::kHeartbeat, seq, index, p);
}

std::size_t encode_error(std::span<std::uint8_t> out, std::uint16_t seq, std::uint64_t index,
                         const ErrorReport& e) noexcept {
  std::array<std::uint8_t, kErrorBytes> p{};
  put_u16(&p[0], static_cast<std::uint16_t>(e.code));
  put_u32(&p[4], e.detail);
  put_u64(&p[8], e.index);
  return encode_fixed(out, FrameType::kError, seq, index, p);
}

bool decode_adc(std::span<const std::uint8_t> payload, std::span<AdcFrame> out) noexcept {
  if (payload.size() != adc_payload_bytes(static_cast<int>(out.size()))) return false;
  const std::uint8_t* q = payload.data();
  for (AdcFrame& s : out) {
    s.pdh = static_cast<std::int16_t>(get_u16(q));
    s.trans = static_cast<std::int16_t>(get_u16(q + 2));
    q += 4;
  }
  return true;
}

bool decode_dac(std::span<const std::uint8_t> payload, std::span<std::int16_t> out) noexcept {
  if (payload.size() != dac_payload_bytes(static_cast<int>(out.size()))) return false;
  const std::uint8_t* q = payload.data();
  for (std::int16_t& c : out) {
    c = static_cast<std::int16_t>(get_u16(q));
    q += 2;
  }
  return true;
}

bool decode_hello(std::span<const std::uint8_t> payload, Hello& h) noexcept {
  if (payload.size() != kHelloBytes) return false;
  const std::uint8_t* p = payload.data();
  h.firmware_version = get_u16(p);
  h.max_block_size = get_u16(p + 2);
  h.sample_rate_hz = get_u32(p + 4);
  h.block_size = get_u16(p + 8);
  h.adc_channels = p[10];
  h.dac_channels = p[11];
  h.dac_latency_samples = get_u16(p + 12);
  h.dac_lead_samples = get_u16(p + 14);
  h.dac_timeout_samples = get_u32(p + 16);
  h.adc_volts_per_code = get_f32(p + 20);
  h.dac_volts_per_code = get_f32(p + 24);
  h.flags = get_u32(p + 28);
  return true;
}

bool decode_config(std::span<const std::uint8_t> payload, Config& c) noexcept {
  if (payload.size() != kConfigBytes) return false;
  const std::uint8_t* p = payload.data();
  c.block_size = get_u16(p);
  c.dac_lead_samples = get_u16(p + 2);
  c.dac_timeout_samples = get_u32(p + 4);
  c.command = p[8];
  return true;
}

bool decode_heartbeat(std::span<const std::uint8_t> payload, Heartbeat& h) noexcept {
  if (payload.size() != kHeartbeatBytes) return false;
  const std::uint8_t* p = payload.data();
  h.frames_received = get_u32(p);
  h.crc_errors = get_u32(p + 4);
  h.bytes_discarded = get_u32(p + 8);
  h.late_dac_blocks = get_u32(p + 12);
  h.held_samples = get_u32(p + 16);
  h.dac_timeouts = get_u32(p + 20);
  return true;
}

bool decode_error(std::span<const std::uint8_t> payload, ErrorReport& e) noexcept {
  if (payload.size() != kErrorBytes) return false;
  const std::uint8_t* p = payload.data();
  e.code = static_cast<ErrorCode>(get_u16(p));
  e.detail = get_u32(p + 4);
  e.index = get_u64(p + 8);
  return true;
}

// --- parser ---------------------------------------------------------------------------------

std::size_t Parser::feed(std::span<const std::uint8_t> bytes) noexcept {
  const std::span<std::uint8_t> room = write_area();
  const std::size_t n = std::min(room.size(), bytes.size());
  if (n > 0) std::memcpy(room.data(), bytes.data(), n);
  commit(n);
  return n;
}

std::span<std::uint8_t> Parser::write_area() noexcept {
  compact();
  return {buf_.data() + end_, kCapacity - end_};
}

void Parser::commit(std::size_t n) noexcept { end_ = std::min(kCapacity, end_ + n); }

void Parser::reset() noexcept { begin_ = end_ = 0; }

void Parser::compact() noexcept {
  if (begin_ == 0) return;
  const std::size_t n = end_ - begin_;
  if (n > 0) std::memmove(buf_.data(), buf_.data() + begin_, n);
  begin_ = 0;
  end_ = n;
}

void Parser::skip(std::size_t n) noexcept {
  begin_ += n;
  counters_.bytes_discarded += n;
}

ParseEvent Parser::next(Frame& out) noexcept {
  for (;;) {
    // Find a sync word at begin_.
    const std::uint8_t* d = buf_.data();
    std::size_t i = begin_;
    while (i + 1 < end_ && !(d[i] == kSync0 && d[i + 1] == kSync1)) ++i;
    if (i > begin_) skip(i - begin_);
    if (end_ - begin_ < kHeaderBytes) {
      // Keep a lone trailing 0xA5: it may be the first half of the next sync word.
      if (end_ - begin_ == 1 && d[begin_] != kSync0) skip(1);
      return ParseEvent::kNeedMore;
    }
    const std::uint8_t* h = d + begin_;
    const std::uint8_t version = h[2];
    const std::uint8_t type = h[3];
    const std::size_t length = get_u16(h + 6);
    const bool plausible = version == kProtocolVersion
                               ? plausible_v1(static_cast<FrameType>(type), length)
                               : plausible_other_version(version, length);
    if (!plausible) {
      ++counters_.bad_headers;
      skip(1);
      return ParseEvent::kBadHeader;
    }
    const std::size_t n = frame_bytes(length);
    if (end_ - begin_ < n) {
      // A plausible header whose frame cannot fit the buffer cannot happen (kCapacity holds
      // four of the largest), so this only waits for the rest of the frame.
      return ParseEvent::kNeedMore;
    }
    const std::uint32_t want = get_u32(h + kHeaderBytes + length);
    if (crc32({h + 2, kHeaderBytes - 2 + length}) != want) {
      ++counters_.crc_errors;
      skip(1);  // rescan from the next byte: the real next frame may start inside this one
      return ParseEvent::kCrcError;
    }
    out.header.version = version;
    out.header.type = static_cast<FrameType>(type);
    out.header.seq = get_u16(h + 4);
    out.header.length = static_cast<std::uint16_t>(length);
    out.header.sample_index = get_u64(h + 8);
    out.payload = {h + kHeaderBytes, length};
    begin_ += n;
    if (version != kProtocolVersion) {
      ++counters_.version_mismatches;
      return ParseEvent::kVersionMismatch;
    }
    ++counters_.frames;
    return ParseEvent::kFrame;
  }
}

LinkBudget link_budget(double sample_rate_hz, int block_size, double baud) noexcept {
  LinkBudget b;
  const double frames_per_s = sample_rate_hz / block_size;
  const auto adc = static_cast<double>(frame_bytes(adc_payload_bytes(block_size)));
  const auto dac = static_cast<double>(frame_bytes(dac_payload_bytes(block_size)));
  b.adc_bytes_per_s = adc * frames_per_s;
  b.dac_bytes_per_s = dac * frames_per_s;
  b.adc_baud = 10.0 * b.adc_bytes_per_s;
  b.dac_baud = 10.0 * b.dac_bytes_per_s;
  if (baud > 0.0) {
    b.adc_frame_time_s = 10.0 * adc / baud;
    b.dac_frame_time_s = 10.0 * dac / baud;
  }
  return b;
}

std::string_view to_string(FrameType t) noexcept {
  switch (t) {
    case FrameType::kHello:
      return "hello";
    case FrameType::kConfig:
      return "config";
    case FrameType::kAdc:
      return "adc";
    case FrameType::kDac:
      return "dac";
    case FrameType::kDacHold:
      return "dac_hold";
    case FrameType::kHeartbeat:
      return "heartbeat";
    case FrameType::kError:
      return "error";
  }
  return "unknown";
}

std::string_view to_string(ErrorCode c) noexcept {
  switch (c) {
    case ErrorCode::kCrc:
      return "crc";
    case ErrorCode::kLateDac:
      return "late_dac";
    case ErrorCode::kDacTimeout:
      return "dac_timeout";
    case ErrorCode::kUnsupportedConfig:
      return "unsupported_config";
    case ErrorCode::kVersionMismatch:
      return "version_mismatch";
    case ErrorCode::kSequenceGap:
      return "sequence_gap";
    case ErrorCode::kAdcOverflow:
      return "adc_overflow";
    case ErrorCode::kEarlyDac:
      return "early_dac";
  }
  return "unknown";
}

std::string_view to_string(ParseEvent e) noexcept {
  switch (e) {
    case ParseEvent::kNeedMore:
      return "need_more";
    case ParseEvent::kFrame:
      return "frame";
    case ParseEvent::kCrcError:
      return "crc_error";
    case ParseEvent::kBadHeader:
      return "bad_header";
    case ParseEvent::kVersionMismatch:
      return "version_mismatch";
  }
  return "unknown";
}

}  // namespace gl::rt::dsk
