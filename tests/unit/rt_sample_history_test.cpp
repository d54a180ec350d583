// The RT loop's full-rate history (rt/sample_history.hpp): a window still held is copied whole;
// one not yet written, overwritten, possibly mid-overwrite or longer than the history is refused.
#include "rt/sample_history.hpp"

#include <gtest/gtest.h>

#include <vector>

#include "tests/unit/support/sample_history.hpp"

namespace gl::rt {
namespace {

using gl::testing::fill;

TEST(SampleHistory, CopiesAWindowThatIsStillHeld) {
  rt::SampleHistory h(1000, 20);
  fill(h, 0, 2500);
  std::vector<rt::FullRateSample> out(300);
  ASSERT_TRUE(h.copy(2100, 300, out.data()));
  for (std::int64_t i = 0; i < 300; ++i) EXPECT_EQ(out[i].pdh_V, static_cast<float>(2100 + i));
  EXPECT_EQ(h.oldest(), 2500 + 20 - 1000);
}

TEST(SampleHistory, RefusesWindowsNotYetWrittenOrOverwritten) {
  rt::SampleHistory h(1000, 20);
  fill(h, 0, 2500);
  std::vector<rt::FullRateSample> out(1000);
  EXPECT_FALSE(h.copy(2400, 200, out.data()));  // ends beyond what was written
  EXPECT_FALSE(h.copy(1500, 100, out.data()));  // overwritten
  EXPECT_FALSE(h.copy(1519, 100, out.data()));  // may be mid-overwrite (the unpublished block)
  EXPECT_TRUE(h.copy(1520, 100, out.data()));
  EXPECT_FALSE(h.copy(1600, 990, out.data()));  // longer than the history can promise
}

}  // namespace
}  // namespace gl::rt
