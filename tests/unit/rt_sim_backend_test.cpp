// The simulated backend (rt/sim/sim_backend.hpp): lockstep with the loop (the block written at
// one cycle drives the cavity, sample by sample, during the next read), the resulting
// block + 1 sample latency from a controller output to the force on the mirror, the converter
// scales it reports, and its refusal of wrongly sized blocks.
#include "rt/sim/sim_backend.hpp"

#include <gtest/gtest.h>

#include <cstdint>
#include <vector>

namespace gl::rt {
namespace {

constexpr int kBlock = 20;
constexpr std::uint64_t kSeed = 7;

sim::CavityOptions quiet_cavity() {
  sim::CavityOptions o;
  o.seismic_enabled = false;
  return o;
}

TEST(SimBackend, DrivesTheCavityWithTheBlockWrittenOneCycleEarlier) {
  SimBackend b(quiet_cavity(), kSeed);
  b.configure(kBlock);
  ASSERT_EQ(b.start(), BackendStatus::kOk);
  std::vector<std::int16_t> seen;
  b.set_step_observer(
      [&](const sim::Truth&, const AdcFrame&, std::int16_t dac) { seen.push_back(dac); });
  std::vector<AdcFrame> frames(kBlock);
  ASSERT_EQ(b.read_block(frames), BackendStatus::kOk);
  std::vector<std::int16_t> out(kBlock);
  for (int i = 0; i < kBlock; ++i) out[i] = static_cast<std::int16_t>(i + 1);
  ASSERT_EQ(b.write_block(out, GapPolicy::kZero), BackendStatus::kOk);
  ASSERT_EQ(b.read_block(frames), BackendStatus::kOk);
  ASSERT_EQ(seen.size(), 2U * kBlock);
  for (int i = 0; i < kBlock; ++i) {
    EXPECT_EQ(seen[i], 0) << "sample " << i;
    EXPECT_EQ(seen[kBlock + i], i + 1) << "sample " << kBlock + i;
  }
  EXPECT_EQ(b.health().blocks_read, 2U);
  EXPECT_EQ(b.health().blocks_written, 1U);
}

TEST(SimBackend, AnOutputReachesTheMirrorOneBlockPlusOneSampleLater) {
  SimBackend b(quiet_cavity(), kSeed);
  b.configure(kBlock);
  b.start();
  std::vector<double> a_act;
  b.set_step_observer(
      [&](const sim::Truth& t, const AdcFrame&, std::int16_t) { a_act.push_back(t.a_act_m_s2); });
  constexpr int kOutputSample = 5;  // the controller's output for sample 5 of block 0
  std::vector<AdcFrame> frames(kBlock);
  b.read_block(frames);
  std::vector<std::int16_t> out(kBlock, 0);
  out[kOutputSample] = 3000;
  b.write_block(out, GapPolicy::kZero);
  b.read_block(frames);
  std::fill(out.begin(), out.end(), std::int16_t{0});
  b.write_block(out, GapPolicy::kZero);
  b.read_block(frames);
  int first = -1;
  for (int i = 0; i < static_cast<int>(a_act.size()); ++i) {
    if (a_act[i] != 0.0) {
      first = i;
      break;
    }
  }
  EXPECT_EQ(first, kOutputSample + b.info().converter_latency_samples + kBlock);
  EXPECT_EQ(b.info().converter_latency_samples, 1);
}

TEST(SimBackend, ReportsTheCavitysConverterScales) {
  SimBackend b(quiet_cavity(), kSeed);
  const BackendInfo i = b.info();
  EXPECT_EQ(i.name, "sim");
  EXPECT_DOUBLE_EQ(i.sample_rate_hz, 200e3);
  EXPECT_DOUBLE_EQ(i.adc_volts_per_code, b.cavity().adc_volts_per_code());
  EXPECT_DOUBLE_EQ(i.dac_codes_per_volt, b.cavity().dac_codes_per_volt());
  EXPECT_FALSE(i.paces_loop);
}

TEST(SimBackend, RefusesBlocksOfAnotherSizeAndCountsTheError) {
  SimBackend b(quiet_cavity(), kSeed);
  b.configure(kBlock);
  b.start();
  std::vector<AdcFrame> frames(kBlock + 1);
  EXPECT_EQ(b.read_block(frames), BackendStatus::kWrongSize);
  EXPECT_EQ(b.health().errors, 1U);
  EXPECT_EQ(b.health().last_error, BackendStatus::kWrongSize);
}

TEST(SimBackend, RejectsInvalidCavityOptionsNamingTheKey) {
  sim::CavityOptions o;
  o.finesse = -1.0;
  try {
    SimBackend b(o, kSeed);
    FAIL() << "expected an error";
  } catch (const std::invalid_argument& e) {
    EXPECT_NE(std::string(e.what()).find("sim.finesse"), std::string::npos) << e.what();
  }
}

}  // namespace
}  // namespace gl::rt
