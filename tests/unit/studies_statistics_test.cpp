// The offline quantile: linear interpolation between order statistics.
#include "studies/statistics.hpp"

#include <gtest/gtest.h>

#include <cmath>
#include <vector>

namespace gl::studies {
namespace {

TEST(Quantile, InterpolatesBetweenOrderStatisticsOfTheSortedSample) {
  const std::vector<double> v = {4.0, 1.0, 3.0, 2.0};  // sorted: 1 2 3 4, positions 0..3
  EXPECT_EQ(quantile(v, 0.0), 1.0);
  EXPECT_EQ(quantile(v, 1.0), 4.0);
  EXPECT_DOUBLE_EQ(quantile(v, 0.5), 2.5);    // position 1.5
  EXPECT_DOUBLE_EQ(quantile(v, 0.25), 1.75);  // position 0.75
  EXPECT_DOUBLE_EQ(quantile(v, 0.95), 3.85);  // position 2.85
  EXPECT_EQ(median({5.0, 1.0, 3.0}), 3.0);
  EXPECT_EQ(median({7.0}), 7.0);
  EXPECT_TRUE(std::isnan(quantile({}, 0.5)));
  // Outside [0, 1] the extremes, not a read past the end.
  EXPECT_EQ(quantile(v, 2.0), 4.0);
  EXPECT_EQ(quantile(v, -1.0), 1.0);
}

}  // namespace
}  // namespace gl::studies
