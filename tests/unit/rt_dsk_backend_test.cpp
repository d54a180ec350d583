// The dsk backend's DAC frames against a minimal bridge on a pty (tests/unit/support/
// fast_bridge.hpp): a block the loop lets the device hold over a gap (GapPolicy::kHold, a
// linear servo's drive) goes out as DAC_HOLD, but only to a bridge whose HELLO says it applies
// those (kHelloHolds); every other block, and every block to a bridge without the flag, as DAC.
#include <gtest/gtest.h>

#include <chrono>
#include <cstdint>
#include <thread>
#include <vector>

#include "rt/dsk/dsk_backend.hpp"
#include "tests/unit/support/fast_bridge.hpp"

namespace gl::rt {
namespace {

using gl::test::FastBridge;

struct Sent {
  std::uint64_t hold_asked = 0, zero_asked = 0;  // write_block() calls that sent a frame
  std::uint64_t dac = 0, dac_hold = 0;           // frames the bridge received, by type
};

Sent run_blocks_against(bool bridge_holds) {
  FastBridge bridge(bridge_holds);
  DskOptions o;
  o.device = bridge.slave_path();
  o.read_timeout_s = 0.5;  // the fake bridge's thread may be descheduled on a loaded host
  DskBackend backend(o);
  backend.configure(FastBridge::kBlock);
  std::vector<AdcFrame> adc(FastBridge::kBlock);
  std::vector<std::int16_t> dac(FastBridge::kBlock, 5);
  Sent s;
  if (backend.start() != BackendStatus::kOk) return s;
  for (int i = 0; i < 300; ++i) {
    if (backend.read_block(adc) != BackendStatus::kOk) continue;
    const GapPolicy gap = i % 3 == 0 ? GapPolicy::kHold : GapPolicy::kZero;
    if (backend.write_block(dac, gap) != BackendStatus::kOk) continue;
    ++(gap == GapPolicy::kHold ? s.hold_asked : s.zero_asked);
  }
  // Every frame read back by the bridge before the link closes.
  const auto deadline = std::chrono::steady_clock::now() + std::chrono::seconds(5);
  while (bridge.dac_frames() + bridge.dac_hold_frames() < s.hold_asked + s.zero_asked &&
         std::chrono::steady_clock::now() < deadline) {
    std::this_thread::sleep_for(std::chrono::milliseconds(1));
  }
  s.dac = bridge.dac_frames();
  s.dac_hold = bridge.dac_hold_frames();
  backend.stop();
  return s;
}

TEST(DskBackend, SendsAServosBlocksAsDacHoldToABridgeThatHoldsThem) {
  const Sent s = run_blocks_against(true);
  ASSERT_GE(s.hold_asked, 50U);
  ASSERT_GE(s.zero_asked, 100U);
  EXPECT_EQ(s.dac_hold, s.hold_asked);
  EXPECT_EQ(s.dac, s.zero_asked);
}

TEST(DskBackend, SendsOnlyDacBlocksToABridgeThatDoesNotHold) {
  const Sent s = run_blocks_against(false);
  ASSERT_GE(s.hold_asked, 50U);
  EXPECT_EQ(s.dac_hold, 0U) << "DAC_HOLD sent to a bridge that did not announce it";
  EXPECT_EQ(s.dac, s.hold_asked + s.zero_asked);
}

}  // namespace
}  // namespace gl::rt
