// The lock-free SPSC ring (rt/spsc_ring.hpp): FIFO order, capacity and the drop counter on a
// full ring, index wrap-around, and a two-thread stress run in which every value arrives once
// and in order (run it under the TSan preset for the memory-ordering half of the claim).
#include "rt/spsc_ring.hpp"

#include <gtest/gtest.h>

#include <cstdint>
#include <thread>

namespace gl::rt {
namespace {

TEST(SpscRing, PopsInPushOrder) {
  SpscRing<int, 8> ring;
  for (int i = 0; i < 5; ++i) ASSERT_TRUE(ring.try_push(i));
  EXPECT_EQ(ring.size(), 5U);
  for (int i = 0; i < 5; ++i) {
    int v = -1;
    ASSERT_TRUE(ring.try_pop(v));
    EXPECT_EQ(v, i);
  }
  int v = 0;
  EXPECT_FALSE(ring.try_pop(v));
  EXPECT_TRUE(ring.empty());
}

TEST(SpscRing, RefusesAndCountsPushesWhenFullKeepingTheOldest) {
  SpscRing<int, 4> ring;
  for (int i = 0; i < 4; ++i) ASSERT_TRUE(ring.try_push(i));
  EXPECT_FALSE(ring.try_push(99));
  EXPECT_FALSE(ring.try_push(100));
  EXPECT_EQ(ring.dropped(), 2U);
  int v = -1;
  ASSERT_TRUE(ring.try_pop(v));
  EXPECT_EQ(v, 0);
  EXPECT_TRUE(ring.try_push(4));
  EXPECT_EQ(ring.dropped(), 2U);
}

TEST(SpscRing, WrapsAroundManyTimes) {
  SpscRing<std::uint32_t, 4> ring;
  for (std::uint32_t i = 0; i < 1000; ++i) {
    ASSERT_TRUE(ring.try_push(i));
    std::uint32_t v = 0;
    ASSERT_TRUE(ring.try_pop(v));
    ASSERT_EQ(v, i);
  }
}

TEST(SpscRing, DeliversEveryValueOnceAndInOrderAcrossTwoThreads) {
  constexpr std::uint64_t kCount = 200000;
  SpscRing<std::uint64_t, 64> ring;
  std::thread producer([&] {
    for (std::uint64_t i = 0; i < kCount;) {
      if (ring.try_push(i)) ++i;
    }
  });
  std::uint64_t expected = 0;
  while (expected < kCount) {
    std::uint64_t v = 0;
    if (ring.try_pop(v)) {
      ASSERT_EQ(v, expected);
      ++expected;
    }
  }
  producer.join();
  EXPECT_TRUE(ring.empty());
}

TEST(RingDirections, NameTheRealTimeSideAndShareTheDropCounter) {
  RtToNonRt<int, 2> out;
  EXPECT_TRUE(out.push_from_rt(1));
  EXPECT_TRUE(out.push_from_rt(2));
  EXPECT_FALSE(out.push_from_rt(3));
  EXPECT_EQ(out.dropped(), 1U);
  int v = 0;
  EXPECT_TRUE(out.pop_outside_rt(v));
  EXPECT_EQ(v, 1);

  NonRtToRt<int, 2> in;
  EXPECT_TRUE(in.push_to_rt(7));
  EXPECT_TRUE(in.pop_in_rt(v));
  EXPECT_EQ(v, 7);
}

}  // namespace
}  // namespace gl::rt
