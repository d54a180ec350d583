// The status seqlock (rt/seqlock.hpp): a reader gets back exactly what was stored, and while a
// writer publishes continuously a concurrent reader never sees a torn snapshot.
#include "rt/seqlock.hpp"

#include <gtest/gtest.h>

#include <atomic>
#include <cstdint>
#include <thread>

namespace gl::rt {
namespace {

// Every field equal: a torn read shows up as fields that differ.
struct Snapshot {
  std::uint64_t a = 0;
  std::uint64_t b = 0;
  double c = 0.0;
  std::uint32_t d = 0;
};

TEST(Seqlock, ReturnsWhatWasStored) {
  Seqlock<Snapshot> s;
  s.store({1, 2, 3.5, 4});
  const Snapshot r = s.load();
  EXPECT_EQ(r.a, 1U);
  EXPECT_EQ(r.b, 2U);
  EXPECT_EQ(r.c, 3.5);
  EXPECT_EQ(r.d, 4U);
  EXPECT_EQ(s.version(), 2U);  // the constructor's store and this one
}

TEST(Seqlock, NeverShowsATornSnapshotToAConcurrentReader) {
  Seqlock<Snapshot> s;
  std::atomic<bool> done{false};
  std::thread writer([&] {
    for (std::uint64_t i = 1; i < 200000; ++i) {
      s.store({i, i, static_cast<double>(i), static_cast<std::uint32_t>(i)});
    }
    done.store(true);
  });
  std::uint64_t last = 0;
  while (!done.load()) {
    const Snapshot r = s.load();
    ASSERT_EQ(r.a, r.b);
    ASSERT_EQ(static_cast<double>(r.a), r.c);
    ASSERT_EQ(static_cast<std::uint32_t>(r.a), r.d);
    ASSERT_GE(r.a, last);  // and never goes back in time
    last = r.a;
  }
  writer.join();
}

}  // namespace
}  // namespace gl::rt
