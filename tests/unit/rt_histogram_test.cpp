// The latency histogram (rt/histogram.hpp): 1 us bins, percentiles as the bin in which the
// cumulative count first reaches the quantile (cyclictest's convention), the exact maximum, the
// overflow bin, and clearing.
#include "rt/histogram.hpp"

#include <gtest/gtest.h>

namespace gl::rt {
namespace {

TEST(LatencyHistogram, BinsByWholeMicrosecond) {
  LatencyHistogram h;
  h.record(999);
  h.record(1000);
  h.record(1999);
  EXPECT_EQ(h.bin(0), 1U);
  EXPECT_EQ(h.bin(1), 2U);
  EXPECT_EQ(h.count(), 3U);
}

TEST(LatencyHistogram, PercentilesAreTheBinWhereTheCumulativeCountReachesTheQuantile) {
  LatencyHistogram h;
  // 1000 samples: 989 at 3 us, 10 at 20 us, 1 at 55.5 us.
  for (int i = 0; i < 989; ++i) h.record(3'200);
  for (int i = 0; i < 10; ++i) h.record(20'000);
  h.record(55'500);
  const Percentiles p = h.percentiles();
  EXPECT_EQ(p.count, 1000U);
  EXPECT_EQ(p.p50_us, 3.0);
  EXPECT_EQ(p.p99_us, 20.0);   // cumulative 999 >= 990 first at 20 us
  EXPECT_EQ(p.p999_us, 20.0);  // 999 >= 999
  EXPECT_DOUBLE_EQ(p.max_us, 55.5);
}

TEST(LatencyHistogram, CountsValuesBeyondTheLastBinInTheOverflowBinAndKeepsTheExactMax) {
  LatencyHistogram h;
  h.record(50'000'000);  // 50 ms
  EXPECT_EQ(h.bin(LatencyHistogram::kBins), 1U);
  EXPECT_DOUBLE_EQ(h.percentiles().max_us, 50'000.0);
  EXPECT_EQ(h.percentiles().p50_us, static_cast<double>(LatencyHistogram::kBins));
}

TEST(LatencyHistogram, ClearForgetsEverything) {
  LatencyHistogram h;
  h.record(5'000);
  h.clear();
  EXPECT_EQ(h.count(), 0U);
  EXPECT_EQ(h.max_ns(), 0);
  EXPECT_EQ(h.percentiles().p99_us, 0.0);
}

}  // namespace
}  // namespace gl::rt
