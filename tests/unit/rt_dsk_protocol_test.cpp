// The DSK bridge protocol (rt/dsk/protocol.hpp): every frame type round-trips through its
// encoder, the parser and its decoder; the byte layout is the documented one (a frame built
// by hand from docs/dsk-bridge-protocol.md parses); the parser resynchronises after corruption
// losing only the frames that were hit, tells a foreign version from corruption, and keeps its
// counters; the link budget follows from the frame sizes. Randomised tests print their seed.
#include <gtest/gtest.h>

#include <algorithm>
#include <cstdint>
#include <random>
#include <vector>

#include "rt/dsk/protocol.hpp"

namespace gl::rt::dsk {
namespace {

constexpr int kBlock = 20;

std::vector<std::uint8_t> adc_frame(std::uint16_t seq, std::uint64_t first, int block = kBlock) {
  std::vector<AdcFrame> s(static_cast<std::size_t>(block));
  for (int i = 0; i < block; ++i) {
    s[static_cast<std::size_t>(i)] = AdcFrame{static_cast<std::int16_t>(1000 * i - 7000 + seq),
                                              static_cast<std::int16_t>(-3 * i + seq)};
  }
  std::vector<std::uint8_t> out(kMaxFrameBytes);
  out.resize(encode_adc(out, seq, first, s));
  return out;
}

// Parses everything in `bytes` fed in chunks of `chunk`; returns the ADC frames' sequence
// numbers in order.
std::vector<std::uint16_t> parse_adc_seqs(const std::vector<std::uint8_t>& bytes, Parser& p,
                                          std::size_t chunk) {
  std::vector<std::uint16_t> seqs;
  std::size_t off = 0;
  while (off < bytes.size()) {
    const std::size_t n = std::min(chunk, bytes.size() - off);
    off += p.feed({bytes.data() + off, n});
    Frame f;
    for (ParseEvent e = p.next(f); e != ParseEvent::kNeedMore; e = p.next(f)) {
      if (e == ParseEvent::kFrame && f.header.type == FrameType::kAdc) seqs.push_back(f.header.seq);
    }
  }
  return seqs;
}

TEST(DskProtocol, AdcBlockRoundTripsThroughParser) {
  const std::vector<std::uint8_t> bytes = adc_frame(7, 123456789012345ULL);
  ASSERT_EQ(bytes.size(), frame_bytes(adc_payload_bytes(kBlock)));
  Parser p;
  p.feed(bytes);
  Frame f;
  ASSERT_EQ(p.next(f), ParseEvent::kFrame);
  EXPECT_EQ(f.header.type, FrameType::kAdc);
  EXPECT_EQ(f.header.seq, 7);
  EXPECT_EQ(f.header.sample_index, 123456789012345ULL);
  std::vector<AdcFrame> got(kBlock);
  ASSERT_TRUE(decode_adc(f.payload, got));
  for (int i = 0; i < kBlock; ++i) {
    EXPECT_EQ(got[static_cast<std::size_t>(i)].pdh, 1000 * i - 7000 + 7);
    EXPECT_EQ(got[static_cast<std::size_t>(i)].trans, -3 * i + 7);
  }
  EXPECT_EQ(p.next(f), ParseEvent::kNeedMore);
  EXPECT_EQ(p.counters().frames, 1U);
}

// DAC and DAC_HOLD carry the same payload; only the type tells the bridge what a gap after the
// block may be filled with.
TEST(DskProtocol, DacAndDacHoldBlocksRoundTripWithTheirType) {
  const std::vector<std::int16_t> codes = {32767, -32768, 0, 123};
  for (const FrameType type : {FrameType::kDac, FrameType::kDacHold}) {
    std::vector<std::uint8_t> buf(kMaxFrameBytes);
    buf.resize(encode_dac(buf, 9, 4242, codes, type));
    ASSERT_EQ(buf.size(), frame_bytes(dac_payload_bytes(4)));
    Parser p;
    p.feed(buf);
    Frame f;
    ASSERT_EQ(p.next(f), ParseEvent::kFrame) << to_string(type);
    EXPECT_EQ(f.header.type, type);
    EXPECT_EQ(f.header.sample_index, 4242U);
    std::vector<std::int16_t> got(4);
    ASSERT_TRUE(decode_dac(f.payload, got));
    EXPECT_EQ(got, codes);
  }
}

TEST(DskProtocol, EveryControlFrameRoundTrips) {
  std::vector<std::uint8_t> buf(kMaxFrameBytes);
  Parser p;
  Frame f;

  Hello h;
  h.firmware_version = 3;
  h.max_block_size = 128;
  h.sample_rate_hz = 200000;
  h.block_size = 20;
  h.dac_latency_samples = 1;
  h.dac_lead_samples = 60;
  h.dac_timeout_samples = 200;
  h.adc_volts_per_code = 10.0F / 32768.0F;
  h.dac_volts_per_code = 10.0F / 32767.0F;
  h.flags = kHelloStreaming;
  p.feed({buf.data(), encode_hello(buf, 1, 99, h)});
  ASSERT_EQ(p.next(f), ParseEvent::kFrame);
  Hello h2;
  ASSERT_TRUE(decode_hello(f.payload, h2));
  EXPECT_EQ(h2.max_block_size, 128);
  EXPECT_EQ(h2.sample_rate_hz, 200000U);
  EXPECT_EQ(h2.dac_lead_samples, 60);
  EXPECT_EQ(h2.dac_timeout_samples, 200U);
  EXPECT_EQ(h2.adc_volts_per_code, h.adc_volts_per_code);
  EXPECT_EQ(h2.flags, kHelloStreaming);

  const Config c{40, 100, 1000, kConfigStart};
  p.feed({buf.data(), encode_config(buf, 2, 0, c)});
  ASSERT_EQ(p.next(f), ParseEvent::kFrame);
  Config c2;
  ASSERT_TRUE(decode_config(f.payload, c2));
  EXPECT_EQ(c2.block_size, 40);
  EXPECT_EQ(c2.dac_lead_samples, 100);
  EXPECT_EQ(c2.dac_timeout_samples, 1000U);
  EXPECT_EQ(c2.command, kConfigStart);

  const Heartbeat hb{1, 2, 3, 4, 5, 6};
  p.feed({buf.data(), encode_heartbeat(buf, 3, 5, hb)});
  ASSERT_EQ(p.next(f), ParseEvent::kFrame);
  Heartbeat hb2;
  ASSERT_TRUE(decode_heartbeat(f.payload, hb2));
  EXPECT_EQ(hb2.frames_received, 1U);
  EXPECT_EQ(hb2.dac_timeouts, 6U);

  const ErrorReport e{ErrorCode::kLateDac, 17, 1ULL << 40};
  p.feed({buf.data(), encode_error(buf, 4, 5, e)});
  ASSERT_EQ(p.next(f), ParseEvent::kFrame);
  ErrorReport e2;
  ASSERT_TRUE(decode_error(f.payload, e2));
  EXPECT_EQ(e2.code, ErrorCode::kLateDac);
  EXPECT_EQ(e2.detail, 17U);
  EXPECT_EQ(e2.index, 1ULL << 40);

  const std::vector<std::int16_t> dac = {-32768, -1, 0, 1, 32767};
  p.feed({buf.data(), encode_dac(buf, 5, 4242, dac)});
  ASSERT_EQ(p.next(f), ParseEvent::kFrame);
  EXPECT_EQ(f.header.sample_index, 4242U);
  std::vector<std::int16_t> dac2(dac.size());
  ASSERT_TRUE(decode_dac(f.payload, dac2));
  EXPECT_EQ(dac2, dac);
  // A payload decoded as the wrong size is refused, not read past.
  std::vector<std::int16_t> wrong(dac.size() + 1);
  EXPECT_FALSE(decode_dac(f.payload, wrong));
}

TEST(DskProtocol, HandBuiltFrameOfTheDocumentParses) {
  // docs/dsk-bridge-protocol.md, "Worked example": a DAC block of two samples.
  std::vector<std::uint8_t> b = {0xA5, 0x5A, 0x01, 0x11, 0x34, 0x12, 0x04, 0x00,  // sync .. len
                                 0x10, 0x27, 0,    0,    0,    0,    0,    0,     // index 10000
                                 0xFF, 0x7F, 0x00, 0x80};                         // 32767, -32768
  const std::uint32_t crc = crc32({b.data() + 2, b.size() - 2});
  EXPECT_EQ(crc, 0x07705E27U);  // the CRC the document prints for this frame
  for (int i = 0; i < 4; ++i) b.push_back(static_cast<std::uint8_t>(crc >> (8 * i)));
  Parser p;
  p.feed(b);
  Frame f;
  ASSERT_EQ(p.next(f), ParseEvent::kFrame);
  EXPECT_EQ(f.header.type, FrameType::kDac);
  EXPECT_EQ(f.header.seq, 0x1234);
  EXPECT_EQ(f.header.sample_index, 10000U);
  std::vector<std::int16_t> v(2);
  ASSERT_TRUE(decode_dac(f.payload, v));
  EXPECT_EQ(v[0], 32767);
  EXPECT_EQ(v[1], -32768);
  // CRC-32 (IEEE 802.3) check value of "123456789".
  const std::uint8_t check[] = {'1', '2', '3', '4', '5', '6', '7', '8', '9'};
  EXPECT_EQ(crc32(check), 0xCBF43926U);
}

TEST(DskProtocol, ByteAtATimeAndLargeChunksGiveTheSameFrames) {
  std::vector<std::uint8_t> stream;
  for (std::uint16_t s = 0; s < 200; ++s) {
    const auto f = adc_frame(s, 20ULL * s);
    stream.insert(stream.end(), f.begin(), f.end());
  }
  for (std::size_t chunk : {std::size_t{1}, std::size_t{7}, std::size_t{100}, std::size_t{4096}}) {
    Parser p;
    const auto seqs = parse_adc_seqs(stream, p, chunk);
    ASSERT_EQ(seqs.size(), 200U) << "chunk " << chunk;
    for (std::uint16_t s = 0; s < 200; ++s) EXPECT_EQ(seqs[s], s);
    EXPECT_EQ(p.counters().crc_errors, 0U);
    EXPECT_EQ(p.counters().bytes_discarded, 0U);
  }
}

TEST(DskProtocol, ResynchronisesAfterCorruptionLosingOnlyTheFramesHit) {
  const unsigned seed = 20261214;
  std::mt19937 rng(seed);
  for (int trial = 0; trial < 200; ++trial) {
    std::vector<std::uint8_t> stream;
    std::vector<std::size_t> start;
    for (std::uint16_t s = 0; s < 50; ++s) {
      start.push_back(stream.size());
      const auto f = adc_frame(s, 20ULL * s);
      stream.insert(stream.end(), f.begin(), f.end());
    }
    // Flip one random bit in each of a few random frames.
    std::vector<bool> hit(50, false);
    for (int k = 0; k < 3; ++k) {
      const int victim = std::uniform_int_distribution<int>(0, 49)(rng);
      const std::size_t len = (victim + 1 < 50 ? start[victim + 1] : stream.size()) - start[victim];
      const std::size_t at =
          start[victim] + std::uniform_int_distribution<std::size_t>(0, len - 1)(rng);
      stream[at] ^= static_cast<std::uint8_t>(1U << std::uniform_int_distribution<int>(0, 7)(rng));
      hit[victim] = true;
    }
    Parser p;
    const auto seqs = parse_adc_seqs(stream, p, 64);
    std::vector<std::uint16_t> want;
    for (std::uint16_t s = 0; s < 50; ++s)
      if (!hit[s]) want.push_back(s);
    ASSERT_EQ(seqs, want) << "seed " << seed << " trial " << trial;
    EXPECT_GE(p.counters().crc_errors + p.counters().bad_headers, 1U);
  }
}

TEST(DskProtocol, InsertedAndDeletedBytesCostAtMostTheFramesTouched) {
  const unsigned seed = 7;
  std::mt19937 rng(seed);
  for (int trial = 0; trial < 200; ++trial) {
    std::vector<std::uint8_t> stream;
    for (std::uint16_t s = 0; s < 30; ++s) {
      const auto f = adc_frame(s, 20ULL * s);
      stream.insert(stream.end(), f.begin(), f.end());
    }
    const std::size_t frame = stream.size() / 30;
    const std::size_t at =
        std::uniform_int_distribution<std::size_t>(frame, stream.size() - 2 * frame)(rng);
    if (trial % 2 == 0) {
      stream.erase(stream.begin() + static_cast<std::ptrdiff_t>(at));
    } else {
      stream.insert(stream.begin() + static_cast<std::ptrdiff_t>(at), 0xA5);
    }
    Parser p;
    const auto seqs = parse_adc_seqs(stream, p, 33);
    // At most one frame lost (the one the slip landed in), and the rest in order.
    EXPECT_GE(seqs.size(), 29U) << "seed " << seed << " trial " << trial;
    EXPECT_TRUE(std::is_sorted(seqs.begin(), seqs.end()));
  }
}

TEST(DskProtocol, ForeignVersionIsReportedNotTakenForCorruption) {
  std::vector<std::uint8_t> f = adc_frame(1, 0);
  f[2] = 2;  // version 2, CRC recomputed: a valid frame of another version
  const std::size_t len = f.size() - kHeaderBytes - kCrcBytes;
  const std::uint32_t crc = crc32({f.data() + 2, kHeaderBytes - 2 + len});
  for (int i = 0; i < 4; ++i) f[f.size() - 4 + i] = static_cast<std::uint8_t>(crc >> (8 * i));
  Parser p;
  p.feed(f);
  Frame out;
  EXPECT_EQ(p.next(out), ParseEvent::kVersionMismatch);
  EXPECT_EQ(out.header.version, 2);
  EXPECT_EQ(p.counters().version_mismatches, 1U);
  EXPECT_EQ(p.counters().crc_errors, 0U);
}

TEST(DskProtocol, SetFrameVersionRewritesTheVersionAndItsCrcOnly) {
  const std::vector<std::uint8_t> original = adc_frame(1, 0);
  std::vector<std::uint8_t> f = original;
  ASSERT_TRUE(set_frame_version(f, 2));
  // The frame built by hand in ForeignVersionIsReportedNotTakenForCorruption.
  std::vector<std::uint8_t> expected = original;
  expected[2] = 2;
  const std::size_t len = expected.size() - kHeaderBytes - kCrcBytes;
  const std::uint32_t crc = crc32({expected.data() + 2, kHeaderBytes - 2 + len});
  for (int i = 0; i < 4; ++i)
    expected[expected.size() - 4 + i] = static_cast<std::uint8_t>(crc >> (8 * i));
  EXPECT_EQ(f, expected);
  ASSERT_TRUE(set_frame_version(f, kProtocolVersion));
  EXPECT_EQ(f, original);
  // Not one whole frame: refused, untouched.
  std::vector<std::uint8_t> cut(original.begin(), original.end() - 1);
  const std::vector<std::uint8_t> cut_before = cut;
  EXPECT_FALSE(set_frame_version(cut, 2));
  EXPECT_EQ(cut, cut_before);
  std::vector<std::uint8_t> tiny(kHeaderBytes, 0);
  EXPECT_FALSE(set_frame_version(tiny, 2));
}

TEST(DskProtocol, ImplausibleHeadersAreSkippedWithoutWaiting) {
  // A sync word followed by an unknown type: skipped at once, the real frame behind it parses.
  std::vector<std::uint8_t> s = {0xA5, 0x5A, 0x01, 0x77, 0, 0, 0xFF, 0xFF, 0, 0, 0, 0, 0, 0, 0, 0};
  const auto f = adc_frame(9, 180);
  s.insert(s.end(), f.begin(), f.end());
  Parser p;
  const auto seqs = parse_adc_seqs(s, p, s.size());
  ASSERT_EQ(seqs.size(), 1U);
  EXPECT_EQ(seqs[0], 9);
  EXPECT_EQ(p.counters().bad_headers, 1U);
}

TEST(DskProtocol, EncodersRefuseWhatTheProtocolCannotCarry) {
  std::vector<std::uint8_t> buf(kMaxFrameBytes);
  std::vector<AdcFrame> too_many(kMaxBlockSize + 1);
  EXPECT_EQ(encode_adc(buf, 0, 0, too_many), 0U);
  std::vector<std::int16_t> none;
  EXPECT_EQ(encode_dac(buf, 0, 0, none), 0U);
  std::vector<std::int16_t> codes(4, 1);
  EXPECT_EQ(encode_dac(buf, 0, 0, codes, FrameType::kAdc), 0U) << "a DAC payload as another type";
  std::vector<std::uint8_t> small(10);
  std::vector<AdcFrame> one(1);
  EXPECT_EQ(encode_adc(small, 0, 0, one), 0U);
}

TEST(DskProtocol, LinkBudgetFollowsFromFrameSizes) {
  const LinkBudget b = link_budget(200e3, 20, 12e6);
  // ADC frame 16 + 80 + 4 = 100 bytes, 10 000 per second; DAC 16 + 40 + 4 = 60 bytes.
  EXPECT_DOUBLE_EQ(b.adc_bytes_per_s, 1.0e6);
  EXPECT_DOUBLE_EQ(b.dac_bytes_per_s, 0.6e6);
  EXPECT_DOUBLE_EQ(b.adc_baud, 10.0e6);
  EXPECT_DOUBLE_EQ(b.adc_frame_time_s, 1000.0 / 12e6);
}

}  // namespace
}  // namespace gl::rt::dsk
