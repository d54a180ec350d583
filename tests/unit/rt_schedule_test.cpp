// The absolute grid and the overrun policy (rt/schedule.hpp), on synthetic timelines (no clock):
// deadlines stay on the grid whatever the wake-up jitter, up to K late blocks are caught up
// without skipping, and a longer stall is counted as missed blocks and re-anchors the grid.
#include "rt/schedule.hpp"

#include <gtest/gtest.h>

namespace gl::rt {
namespace {

constexpr std::int64_t kPeriod = 100'000;  // 100 us
constexpr int kMaxLate = 3;

TEST(Schedule, DeadlinesStayOnTheAbsoluteGridWhateverTheJitter) {
  Schedule s(kPeriod, kMaxLate);
  s.anchor(1'000'000);
  EXPECT_EQ(s.deadline_ns(), 1'100'000);
  // Blocks finish at varying times within their period.
  for (int k = 1; k <= 5; ++k) {
    const std::int64_t finished = s.deadline_ns() + 10'000 * k;
    const Schedule::Step step = s.after_block(finished);
    EXPECT_EQ(step.late_blocks, 0);
    EXPECT_EQ(s.deadline_ns(), 1'000'000 + (k + 1) * kPeriod);
  }
}

TEST(Schedule, CatchesUpUpToMaxLateBlocksWithoutSkipping) {
  Schedule s(kPeriod, kMaxLate);
  s.anchor(0);
  // The block due at 100 us finishes at 350 us: the deadlines at 200 and 300 us have passed.
  Schedule::Step step = s.after_block(350'000);
  EXPECT_EQ(step.late_blocks, 2);
  EXPECT_EQ(step.missed, 0);
  EXPECT_EQ(s.deadline_ns(), 200'000);  // run at once for the 200 us slot
  step = s.after_block(360'000);        // quick block: the 300 us slot is still late
  EXPECT_EQ(step.late_blocks, 1);
  EXPECT_EQ(s.deadline_ns(), 300'000);
  step = s.after_block(370'000);  // caught up: next deadline 400 us is ahead
  EXPECT_EQ(step.late_blocks, 0);
  EXPECT_EQ(s.deadline_ns(), 400'000);
}

TEST(Schedule, CountsMissedBlocksAndReanchorsBeyondMaxLateBlocks) {
  Schedule s(kPeriod, kMaxLate);
  s.anchor(0);
  // The block due at 100 us finishes at 1.05 ms: deadlines 200 .. 1000 us (9) have passed.
  const Schedule::Step step = s.after_block(1'050'000);
  EXPECT_EQ(step.late_blocks, 9);
  EXPECT_EQ(step.missed, 9);
  EXPECT_EQ(s.deadline_ns(), 1'150'000);  // one period after now
}

TEST(Schedule, ExactlyOnTheNextDeadlineIsNotLate) {
  Schedule s(kPeriod, 0);
  s.anchor(0);
  EXPECT_EQ(s.after_block(200'000).late_blocks, 0);
}

}  // namespace
}  // namespace gl::rt
