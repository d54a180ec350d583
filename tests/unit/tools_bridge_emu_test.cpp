// The emulated bridge's firmware rules (tools/guidelock-bridge-emu/bridge.hpp), driven directly
// with frames: HELLO while idle; CONFIG start answered by a streaming HELLO and one ADC block per
// tick with contiguous sample indices; a DAC block applied exactly from its sample index; a late
// block dropped and reported; a missing block output as zero (or held after a DAC_HOLD block,
// at most kMaxHoldSamples, and ended by a DAC block or a lost frame), and the host reported gone
// after the timeout; an impossible configuration refused; corrupted host bytes reported.
#include <gtest/gtest.h>

#include <vector>

#include "rt/dsk/protocol.hpp"
#include "tools/guidelock-bridge-emu/bridge.hpp"

namespace gl::tools::bridge {
namespace {

namespace dsk = rt::dsk;

constexpr int kBlock = 20;
constexpr int kLead = 40;
constexpr std::uint32_t kTimeout = 100;

struct Harness {
  explicit Harness(BridgeOptions o = {}) : bridge(sim::CavityOptions{}, 1, o) {}
  Bridge bridge;
  dsk::Parser from_bridge;
  std::uint16_t seq = 0;

  void send(std::span<const std::uint8_t> f) { bridge.receive(f); }
  void config(std::uint8_t command, int block = kBlock, int lead = kLead,
              std::uint32_t timeout = kTimeout) {
    std::vector<std::uint8_t> b(dsk::kMaxFrameBytes);
    const dsk::Config c{static_cast<std::uint16_t>(block), static_cast<std::uint16_t>(lead),
                        timeout, command};
    b.resize(dsk::encode_config(b, seq++, 0, c));
    send(b);
  }
  void dac(std::uint64_t at, std::int16_t value, int n = kBlock,
           dsk::FrameType type = dsk::FrameType::kDac) {
    dac(at, std::vector<std::int16_t>(static_cast<std::size_t>(n), value), type);
  }
  void dac(std::uint64_t at, const std::vector<std::int16_t>& codes,
           dsk::FrameType type = dsk::FrameType::kDac) {
    std::vector<std::uint8_t> b(dsk::kMaxFrameBytes);
    b.resize(dsk::encode_dac(b, seq++, at, codes, type));
    send(b);
  }
  // Frames the bridge sent since the last call.
  std::vector<dsk::Frame> drain() {
    from_bridge.feed(bridge.output());
    bridge.discard_output();
    std::vector<dsk::Frame> out;
    dsk::Frame f;
    while (from_bridge.next(f) == dsk::ParseEvent::kFrame) out.push_back(f);
    return out;
  }
  std::vector<dsk::ErrorReport> errors() {
    std::vector<dsk::ErrorReport> out;
    for (const auto& f : drain()) {
      dsk::ErrorReport e;
      if (f.header.type == dsk::FrameType::kError && dsk::decode_error(f.payload, e))
        out.push_back(e);
    }
    return out;
  }
};

TEST(BridgeEmu, SaysHelloWhileIdleAndStreamsAfterConfigStart) {
  Harness h;
  for (int i = 0; i < 1000; ++i) h.bridge.advance();  // 1000 idle ticks of 20 samples = 0.1 s
  auto frames = h.drain();
  ASSERT_FALSE(frames.empty());
  EXPECT_EQ(frames[0].header.type, dsk::FrameType::kHello);
  dsk::Hello hello;
  ASSERT_TRUE(dsk::decode_hello(frames[0].payload, hello));
  EXPECT_EQ(hello.flags & dsk::kHelloStreaming, 0U);
  EXPECT_EQ(hello.sample_rate_hz, 200000U);

  h.config(dsk::kConfigStart);
  frames = h.drain();
  ASSERT_EQ(frames.size(), 1U);
  ASSERT_TRUE(dsk::decode_hello(frames[0].payload, hello));
  EXPECT_NE(hello.flags & dsk::kHelloStreaming, 0U);
  EXPECT_EQ(hello.block_size, kBlock);
  EXPECT_EQ(hello.dac_lead_samples, kLead);

  std::uint64_t expect = h.bridge.sample_index();
  std::uint16_t last_seq = frames[0].header.seq;
  for (int i = 0; i < 50; ++i) EXPECT_EQ(h.bridge.advance(), kBlock);
  for (const auto& f : h.drain()) {
    EXPECT_EQ(f.header.seq, static_cast<std::uint16_t>(last_seq + 1));
    last_seq = f.header.seq;
    if (f.header.type != dsk::FrameType::kAdc) continue;
    EXPECT_EQ(f.header.sample_index, expect);
    EXPECT_EQ(f.payload.size(), dsk::adc_payload_bytes(kBlock));
    expect += kBlock;
  }
}

TEST(BridgeEmu, AppliesADacBlockExactlyFromItsIndex) {
  Harness h;
  h.config(dsk::kConfigStart);
  h.bridge.advance();
  const std::uint64_t first = h.bridge.sample_index() - kBlock;  // the block just sent
  const std::uint64_t at = first + kBlock + kLead;               // what the host asks for
  // A different value per sample (1000 + i at at + i), so the value output at a tick's last
  // sample tells which sample of the block landed there: off by k samples, it would end on
  // 1000 + kBlock - 1 - k, or on zero (no value) for an early start.
  std::vector<std::int16_t> codes(kBlock);
  for (int i = 0; i < kBlock; ++i)
    codes[static_cast<std::size_t>(i)] = static_cast<std::int16_t>(1000 + i);
  h.dac(at, codes);
  // The ticks before `at` output zero; the tick holding at .. at + kBlock - 1 ends on the last.
  while (h.bridge.sample_index() + kBlock <= at) {
    h.bridge.advance();
    EXPECT_EQ(h.bridge.dac_output(), 0) << "applied before its index";
  }
  ASSERT_EQ(h.bridge.sample_index(), at) << "the next tick starts at the apply index";
  h.bridge.advance();
  EXPECT_EQ(h.bridge.dac_output(), 1000 + kBlock - 1);
  h.bridge.advance();
  EXPECT_EQ(h.bridge.dac_output(), 0) << "a sample without a value is output as zero";
  EXPECT_EQ(h.bridge.counters().dac_blocks, 1U);
  EXPECT_TRUE(h.errors().empty());
}

TEST(BridgeEmu, DropsAndReportsALateBlock) {
  Harness h;
  h.config(dsk::kConfigStart);
  for (int i = 0; i < 5; ++i) h.bridge.advance();
  h.drain();
  const std::uint64_t past = h.bridge.sample_index() - 1;
  h.dac(past, 999);
  const auto errs = h.errors();
  ASSERT_EQ(errs.size(), 1U);
  EXPECT_EQ(errs[0].code, dsk::ErrorCode::kLateDac);
  EXPECT_EQ(errs[0].index, past);
  h.bridge.advance();
  EXPECT_EQ(h.bridge.dac_output(), 0);
  EXPECT_EQ(h.bridge.counters().heartbeat.late_dac_blocks, 1U);
}

TEST(BridgeEmu, OutputsZeroWithoutAValueAndReportsTheTimeout) {
  Harness h;
  h.config(dsk::kConfigStart);
  const std::uint64_t at = h.bridge.sample_index();
  h.dac(at, 500);
  h.bridge.advance();  // applies the block [at, at + 20)
  EXPECT_EQ(h.bridge.dac_output(), 500);
  h.drain();
  // No more DAC blocks: zero at once (a held value would stretch a pulse), no report until the
  // timeout, then one report at the sample kTimeout after the last value.
  h.bridge.advance();
  EXPECT_EQ(h.bridge.dac_output(), 0);
  EXPECT_TRUE(h.errors().empty());
  for (int i = 0; i < static_cast<int>(kTimeout / kBlock) + 2; ++i) h.bridge.advance();
  const auto errs = h.errors();
  ASSERT_EQ(errs.size(), 1U);
  EXPECT_EQ(errs[0].code, dsk::ErrorCode::kDacTimeout);
  EXPECT_EQ(errs[0].index, at + kBlock - 1 + kTimeout + 1);
  EXPECT_EQ(h.bridge.counters().heartbeat.dac_timeouts, 1U);
  // DAC blocks back: applied again.
  h.dac(h.bridge.sample_index(), -200);
  h.bridge.advance();
  EXPECT_EQ(h.bridge.dac_output(), -200);
}

// After a DAC_HOLD block (a servo's drive) a gap is filled with its last value, up to the
// timeout; then zero and the timeout report, as after a DAC block. A DAC block after it drops
// the hold again.
TEST(BridgeEmu, HoldsTheLastValueOfADacHoldBlockOverAGapUntilTheTimeout) {
  Harness h;
  h.config(dsk::kConfigStart);
  std::uint64_t at = h.bridge.sample_index();
  std::vector<std::int16_t> codes(kBlock, 300);
  codes.back() = 321;  // the last value is the one held
  h.dac(at, codes, dsk::FrameType::kDacHold);
  h.bridge.advance();
  EXPECT_EQ(h.bridge.dac_output(), 321);
  h.drain();
  const int ticks_to_timeout = static_cast<int>(kTimeout / kBlock);  // 5 ticks: 100 samples
  for (int i = 0; i < ticks_to_timeout; ++i) {
    h.bridge.advance();
    EXPECT_EQ(h.bridge.dac_output(), 321) << "not held over the gap, tick " << i;
  }
  EXPECT_TRUE(h.errors().empty());
  EXPECT_EQ(h.bridge.counters().heartbeat.held_samples, kTimeout);
  h.bridge.advance();
  EXPECT_EQ(h.bridge.dac_output(), 0) << "held beyond the timeout";
  const auto errs = h.errors();
  ASSERT_EQ(errs.size(), 1U);
  EXPECT_EQ(errs[0].code, dsk::ErrorCode::kDacTimeout);

  at = h.bridge.sample_index();
  h.dac(at, -40, kBlock, dsk::FrameType::kDacHold);
  h.dac(at + kBlock, 55, kBlock, dsk::FrameType::kDac);
  h.bridge.advance();
  EXPECT_EQ(h.bridge.dac_output(), -40);
  h.bridge.advance();
  EXPECT_EQ(h.bridge.dac_output(), 55);
  h.bridge.advance();
  EXPECT_EQ(h.bridge.dac_output(), 0) << "a gap after a DAC block is zero";
}

// A DAC block ends a hold when it arrives, even too late to apply: the host has stopped
// driving the servo (a fault's zeros, the stop ramp), and its lateness must not keep the old
// drive on. So does any sign that a host frame was lost (it may have been those zeros): a
// corrupted frame, a sequence gap, a frame of another version. DAC_HOLD values already
// scheduled are still applied at their index, but the gap after them is zero.
TEST(BridgeEmu, ALateDacBlockOrALostFrameEndsTheHoldOfWhatIsScheduled) {
  enum class Event { kLateDac, kCorrupted, kSequenceGap, kOtherVersion };
  for (const Event ev :
       {Event::kLateDac, Event::kCorrupted, Event::kSequenceGap, Event::kOtherVersion}) {
    SCOPED_TRACE(static_cast<int>(ev));
    Harness h;
    h.config(dsk::kConfigStart);
    const std::uint64_t at = h.bridge.sample_index();
    h.dac(at, 250, kBlock, dsk::FrameType::kDacHold);
    h.dac(at + kBlock, 260, kBlock, dsk::FrameType::kDacHold);  // scheduled one block ahead
    h.bridge.advance();
    ASSERT_EQ(h.bridge.dac_output(), 250);
    std::vector<std::int16_t> zeros(kBlock, 0);
    std::vector<std::uint8_t> b(dsk::kMaxFrameBytes);
    switch (ev) {
      case Event::kLateDac:
        h.dac(h.bridge.sample_index() - kBlock, 0);  // dropped as late, and reported
        break;
      case Event::kCorrupted:
        b.resize(dsk::encode_dac(b, h.seq++, at + 2 * kBlock, zeros));
        b[20] ^= 0x01;
        h.send(b);
        break;
      case Event::kSequenceGap:  // a DAC_HOLD block far ahead, after a frame that never came
        h.seq++;
        h.dac(at + 20 * kBlock, 270, kBlock, dsk::FrameType::kDacHold);
        break;
      case Event::kOtherVersion:
        b.resize(dsk::encode_dac(b, h.seq++, at + 2 * kBlock, zeros));
        ASSERT_TRUE(dsk::set_frame_version(b, 2));
        h.send(b);
        break;
    }
    h.bridge.advance();
    EXPECT_EQ(h.bridge.dac_output(), 260) << "a scheduled value is still applied";
    h.bridge.advance();
    EXPECT_EQ(h.bridge.dac_output(), 0) << "held after the event";
  }
}

// However long the DAC timeout, a hold lasts at most kMaxHoldSamples.
TEST(BridgeEmu, TheHoldLastsAtMostItsLimitWhateverTheTimeout) {
  Harness h;
  h.config(dsk::kConfigStart, kBlock, kLead, 20 * dsk::kMaxHoldSamples);
  h.dac(h.bridge.sample_index(), 99, kBlock, dsk::FrameType::kDacHold);
  h.bridge.advance();
  ASSERT_EQ(h.bridge.dac_output(), 99);
  for (std::uint32_t s = 0; s < dsk::kMaxHoldSamples; s += kBlock) {
    h.bridge.advance();
    ASSERT_EQ(h.bridge.dac_output(), 99) << "hold ended early, " << s << " samples into the gap";
  }
  h.bridge.advance();
  EXPECT_EQ(h.bridge.dac_output(), 0) << "held beyond kMaxHoldSamples";
  EXPECT_TRUE(h.errors().empty()) << "the DAC timeout is far away";
}

// A bridge built without the hold says so in HELLO (the host then sends DAC blocks only) and
// ignores DAC_HOLD frames.
TEST(BridgeEmu, WithoutTheHoldItSaysSoAndIgnoresDacHoldBlocks) {
  BridgeOptions o;
  o.holds = false;
  Harness h(o);
  h.config(dsk::kConfigStart);
  auto frames = h.drain();
  ASSERT_EQ(frames.size(), 1U);
  dsk::Hello hello;
  ASSERT_TRUE(dsk::decode_hello(frames[0].payload, hello));
  EXPECT_EQ(hello.flags & dsk::kHelloHolds, 0U);
  h.dac(h.bridge.sample_index(), 77, kBlock, dsk::FrameType::kDacHold);
  h.bridge.advance();
  EXPECT_EQ(h.bridge.dac_output(), 0);
  EXPECT_EQ(h.bridge.counters().dac_blocks, 0U);

  Harness holding;
  holding.config(dsk::kConfigStart);
  frames = holding.drain();
  ASSERT_EQ(frames.size(), 1U);
  ASSERT_TRUE(dsk::decode_hello(frames[0].payload, hello));
  EXPECT_NE(hello.flags & dsk::kHelloHolds, 0U);
}

TEST(BridgeEmu, RefusesAConfigurationItCannotRun) {
  Harness h;
  h.config(dsk::kConfigStart, dsk::kMaxBlockSize + 1);
  auto errs = h.errors();
  ASSERT_EQ(errs.size(), 1U);
  EXPECT_EQ(errs[0].code, dsk::ErrorCode::kUnsupportedConfig);
  EXPECT_EQ(errs[0].detail, 1U);
  EXPECT_FALSE(h.bridge.streaming());
  h.config(dsk::kConfigStart, kBlock, 5000);
  errs = h.errors();
  ASSERT_EQ(errs.size(), 1U);
  EXPECT_EQ(errs[0].detail, 2U);
}

TEST(BridgeEmu, ReportsCorruptedHostFrames) {
  Harness h;
  h.config(dsk::kConfigStart);
  h.drain();
  std::vector<std::int16_t> codes(kBlock, 1);
  std::vector<std::uint8_t> b(dsk::kMaxFrameBytes);
  b.resize(dsk::encode_dac(b, h.seq++, h.bridge.sample_index() + 100, codes));
  b[30] ^= 0x10;
  h.send(b);
  const auto errs = h.errors();
  ASSERT_EQ(errs.size(), 1U);
  EXPECT_EQ(errs[0].code, dsk::ErrorCode::kCrc);
  EXPECT_EQ(h.bridge.counters().heartbeat.crc_errors, 1U);
}

// A plant set apart from [sim] whose light level drifts (--plant KEY*=FACTOR@SECONDS): the
// emulated cavity follows the ramp on its own clock, idle ticks included, as the host never knows.
TEST(Bridge, APlantsLightLevelDriftsOnTheBridgesClock) {
  const sim::CavityOptions nominal;
  const sim::Plant plant =
      sim::make_plant(nominal, {sim::parse_plant_change("laser_power_W*=0.5@0.1")});
  Bridge b(plant, 1);
  const double t0 = b.cavity().analytic_trans_max_V();
  std::uint64_t simulated = 0;
  while (simulated < 10000) simulated += static_cast<std::uint64_t>(b.advance());  // 50 ms idle
  const double half = b.cavity().analytic_trans_max_V() / t0;
  EXPECT_NEAR(half, 0.75, 0.01) << "halfway down the ramp to x0.5";
  while (simulated < 30000) simulated += static_cast<std::uint64_t>(b.advance());
  EXPECT_NEAR(b.cavity().analytic_trans_max_V() / t0, 0.5, 1e-9) << "at its end, and held";
}

}  // namespace
}  // namespace gl::tools::bridge
