// The host's checks of the bridge's HELLO and of its refusal of a CONFIG, one refusal each.
#include "rt/dsk/hello_check.hpp"

#include <gtest/gtest.h>

#include <string>

namespace gl::rt::dsk {
namespace {

// A bridge that streams what the host asked for: 200 kHz, block 20, lead 60, timeout 100.
Hello streaming_hello() {
  Hello h;
  h.max_block_size = 256;
  h.sample_rate_hz = 200000;
  h.block_size = 20;
  h.dac_latency_samples = 1;
  h.dac_lead_samples = 60;
  h.dac_timeout_samples = 100;
  h.adc_volts_per_code = 10.0F / 32768;
  h.dac_volts_per_code = 10.0F / 32768;
  h.flags = kHelloStreaming | kHelloHolds;
  return h;
}

HelloExpectation asked(const Hello* first = nullptr) {
  HelloExpectation x;
  x.device = "/dev/ttyX";
  x.config = Config{20, 60, 100, kConfigStart};
  x.first = first;
  return x;
}

// The refusal, keyed "dsk", which must name the device and contain `what`.
void expect_refused(const Hello& h, const HelloExpectation& x, const std::string& what) {
  const auto r = check_hello(h, x);
  ASSERT_TRUE(r.has_value()) << "accepted, expected: " << what;
  EXPECT_EQ(r->key, "dsk") << r->message;
  EXPECT_NE(r->message.find("/dev/ttyX"), std::string::npos) << r->message;
  EXPECT_NE(r->message.find(what), std::string::npos) << r->message;
}

TEST(DskHello, TheBridgeTheHostAskedForIsAccepted) {
  EXPECT_FALSE(check_hello(streaming_hello(), asked()).has_value());
  const Hello first = streaming_hello();
  EXPECT_FALSE(check_hello(streaming_hello(), asked(&first)).has_value());  // a reconnection
  // Stopped (the first handshake): the stream's settings are not compared.
  Hello idle = streaming_hello();
  idle.block_size = 0;
  idle.flags = kHelloHolds;
  HelloExpectation x = asked();
  x.config.command = kConfigStop;
  EXPECT_FALSE(check_hello(idle, x).has_value());
}

TEST(DskHello, OtherChannelCountsAreRefused) {
  Hello h = streaming_hello();
  h.adc_channels = 4;
  expect_refused(h, asked(), "has 4 ADC and 1 DAC channels; guidelock needs 2 ADC");
  h = streaming_hello();
  h.dac_channels = 2;
  expect_refused(h, asked(), "has 2 ADC and 2 DAC channels");
}

TEST(DskHello, AZeroRateOrANonPositiveScaleIsRefused) {
  Hello h = streaming_hello();
  h.sample_rate_hz = 0;
  expect_refused(h, asked(), "all must be positive");
  h = streaming_hello();
  h.adc_volts_per_code = 0.0F;
  expect_refused(h, asked(), "all must be positive");
  h = streaming_hello();
  h.dac_volts_per_code = -1.0F;
  expect_refused(h, asked(), "all must be positive");
}

TEST(DskHello, ABlockLargerThanTheBridgeCanDoIsRefusedNamingTheLoopKey) {
  Hello h = streaming_hello();
  h.max_block_size = 16;
  const auto r = check_hello(h, asked());
  ASSERT_TRUE(r.has_value());
  EXPECT_EQ(r->key, "loop.block_size");
  EXPECT_EQ(r->message, "20 is more than the bridge on /dev/ttyX can do (16 samples)");
}

TEST(DskHello, ABridgeThatChangedSinceStartIsRefusedOnReconnection) {
  const Hello first = streaming_hello();
  Hello h = streaming_hello();
  h.sample_rate_hz = 100000;
  expect_refused(h, asked(&first), "changed since start (sample rate 200000 -> 100000 Hz");
  h = streaming_hello();
  h.dac_latency_samples = 3;
  expect_refused(h, asked(&first), "DAC latency 1 -> 3 samples");
  h = streaming_hello();
  h.adc_volts_per_code *= 2;
  expect_refused(h, asked(&first), "restart guidelockd");
  h = streaming_hello();
  h.flags = kHelloStreaming;  // no longer holds
  expect_refused(h, asked(&first), "restart guidelockd");
  // The same HELLO at the first connection is fine: nothing to compare with.
  h = streaming_hello();
  h.sample_rate_hz = 100000;
  EXPECT_FALSE(check_hello(h, asked()).has_value());
}

TEST(DskHello, AStreamOtherThanTheOneAskedForIsRefused) {
  Hello h = streaming_hello();
  h.dac_lead_samples = 40;
  expect_refused(h, asked(),
                 "runs block size 20, DAC lead 40, DAC timeout 100 samples; asked "
                 "for 20, 60, 100");
  h = streaming_hello();
  h.block_size = 10;
  expect_refused(h, asked(), "runs block size 10");
  h = streaming_hello();
  h.dac_timeout_samples = 7;
  expect_refused(h, asked(), "DAC timeout 7 samples");
}

TEST(DskHello, AnUnsupportedConfigReportNamesTheFieldTheBridgeRefused) {
  const Config c{20, 60, 100, kConfigStart};
  ErrorReport e;
  e.code = ErrorCode::kUnsupportedConfig;
  e.detail = 2;
  const auto r = config_refusal(e, "/dev/ttyX", c);
  ASSERT_TRUE(r.has_value());
  EXPECT_EQ(r->key, "dsk");
  EXPECT_EQ(r->message,
            "the bridge on /dev/ttyX refuses the DAC lead (block size 20, DAC lead 60 samples, "
            "DAC timeout 100 samples)");
  e.detail = 99;  // out of the table: said as unknown, not read past
  EXPECT_NE(config_refusal(e, "/dev/ttyX", c)->message.find("refuses the ?"), std::string::npos);
  e.code = ErrorCode::kCrc;  // any other report is not a refusal
  EXPECT_FALSE(config_refusal(e, "/dev/ttyX", c).has_value());
}

}  // namespace
}  // namespace gl::rt::dsk
