#include "daemon/log.hpp"

#include <gtest/gtest.h>
#include <unistd.h>

#include <filesystem>
#include <mutex>
#include <thread>

#include <spdlog/sinks/ringbuffer_sink.h>
#include "tests/unit/support/captured_log.hpp"

#include <memory>
#include <string>
#include <vector>

namespace gl::daemon {
namespace {

using namespace std::chrono_literals;
using Clock = LogLimiter::Clock;

using gl::testing::Captured;

TEST(LogLimiter, AFloodIsOneLineAtOnceAndOneSumPerPeriod) {
  Captured log;
  LogLimiter limiter("rejected commands", 1000ms);
  const Clock::time_point t0 = Clock::now();
  for (int i = 0; i < 10000; ++i) {
    limiter.log(spdlog::level::warn, "rejected " + std::to_string(i), t0 + i * 50us);
  }
  limiter.flush(t0 + 600ms);  // within the period: nothing yet
  ASSERT_EQ(log.lines().size(), 1U);
  limiter.flush(t0 + 1001ms);
  const auto lines = log.lines();
  ASSERT_EQ(lines.size(), 2U);
  EXPECT_EQ(lines[0], "warning rejected 0\n");
  EXPECT_NE(lines[1].find("9999 more rejected commands in the last 1.0 s"), std::string::npos)
      << lines[1];
  EXPECT_NE(lines[1].find("the last: rejected 9999"), std::string::npos) << lines[1];
  EXPECT_EQ(limiter.logged(), 1U);
  EXPECT_EQ(limiter.held_back(), 9999U);
}

TEST(LogLimiter, LinesAPeriodApartAllGoOutAndNothingIsSummedForThem) {
  Captured log;
  LogLimiter limiter("x", 1000ms);
  const Clock::time_point t0 = Clock::now();
  for (int i = 0; i < 5; ++i) limiter.log(spdlog::level::info, "line", t0 + i * 1001ms);
  limiter.flush(t0 + 10s, true);
  EXPECT_EQ(log.lines().size(), 5U);
}

TEST(LogLimiter, TheSumCarriesTheWorstLevelHeldBack) {
  Captured log;
  LogLimiter limiter("x", 1000ms);
  const Clock::time_point t0 = Clock::now();
  limiter.log(spdlog::level::info, "first", t0);
  limiter.log(spdlog::level::info, "a", t0 + 1ms);
  limiter.log(spdlog::level::err, "b", t0 + 2ms);
  limiter.log(spdlog::level::info, "c", t0 + 3ms);
  limiter.flush(t0, true);
  const auto lines = log.lines();
  ASSERT_EQ(lines.size(), 2U);
  EXPECT_EQ(lines[1].rfind("error 3 more x", 0), 0U) << lines[1];
}

}  // namespace
}  // namespace gl::daemon
