#include "daemon/log.hpp"
#include "daemon/snapshots.hpp"

#include <gtest/gtest.h>
#include <unistd.h>

#include <filesystem>
#include <mutex>
#include <thread>

#include <spdlog/sinks/ringbuffer_sink.h>
#include "tests/unit/rt_test_backends.hpp"

#include <memory>
#include <string>
#include <vector>

namespace gl::daemon {
namespace {

using namespace std::chrono_literals;
using Clock = LogLimiter::Clock;

// Captures what spdlog's default logger writes while it lives.
class Captured {
 public:
  Captured() : sink_(std::make_shared<spdlog::sinks::ringbuffer_sink_mt>(1000)) {
    previous_ = spdlog::default_logger();
    auto logger = std::make_shared<spdlog::logger>("captured", sink_);
    logger->set_pattern("%l %v");
    logger->set_level(spdlog::level::trace);
    spdlog::set_default_logger(logger);
  }
  ~Captured() { spdlog::set_default_logger(previous_); }
  std::vector<std::string> lines() { return sink_->last_formatted(); }

 private:
  std::shared_ptr<spdlog::sinks::ringbuffer_sink_mt> sink_;
  std::shared_ptr<spdlog::logger> previous_;
};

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

namespace gl::daemon {
namespace {

using namespace std::chrono_literals;

// The snapshot thread's account of a directory that goes away (a full disk fails the same way):
// the first failure is one error line, the rest are counted and not logged, the RT loop and
// every other snapshot go on, and writing again is said once.
TEST(SnapshotService, AFailingDirectoryIsReportedOnceAndWritingAgainIsSaid) {
  namespace fs = std::filesystem;
  const fs::path dir =
      fs::temp_directory_path() / ("gl-snapshot-service-" + std::to_string(::getpid()));
  fs::remove_all(dir);
  rt::testing::ScriptedBackend backend;
  rt::LoopOptions lo;
  lo.pacing = rt::Pacing::kFreeRun;
  lo.rt_priority = 0;
  lo.lock_memory = false;
  lo.hold_dma_latency = false;
  lo.prefault_heap_kib = 0;
  snapshot::TakerOptions to;
  to.pre_s = 0.001;
  to.post_s = 0.001;
  to.store.dir = (dir / "files").string();
  lo.history_samples = snapshot::history_samples(to, 200e3);
  lock::ControllerOptions co;
  co.output_latency_samples = lo.block_size + 1;
  rt::Loop loop(lo, lock::prepare(co, lock::ServoOptions{}), backend);
  std::mutex m;
  std::vector<snapshot::Done> done;
  Captured log;
  SnapshotService service(loop, to, nullptr, [&](const snapshot::Done& d) {
    std::lock_guard<std::mutex> g(m);
    done.push_back(d);
  });
  service.start();
  const auto take = [&](int n) {
    std::size_t before;
    {
      std::lock_guard<std::mutex> g(m);
      before = done.size();
    }
    for (int i = 0; i < n; ++i) {
      loop.run_blocks(20);
      ASSERT_FALSE(service.request(static_cast<std::uint64_t>(i + 1)).has_value());
      loop.run_blocks(40);  // the window after it
      for (int k = 0; k < 500; ++k) {
        {
          std::lock_guard<std::mutex> g(m);
          if (done.size() > before + static_cast<std::size_t>(i)) break;
        }
        std::this_thread::sleep_for(2ms);
      }
    }
  };
  take(1);
  fs::remove_all(dir);  // the directory goes away
  take(5);
  fs::create_directories(dir / "files");
  take(1);
  service.stop();
  ASSERT_EQ(done.size(), 7U);
  EXPECT_TRUE(done[0].ok) << done[0].error;
  for (int i = 1; i <= 5; ++i) EXPECT_FALSE(done[i].ok) << i;
  EXPECT_TRUE(done[6].ok) << done[6].error;
  EXPECT_EQ(service.counters().failed, 5U);
  EXPECT_EQ(service.counters().taken, 2U);
  int errors = 0, again = 0;
  for (const auto& l : log.lines()) {
    if (l.find("could not be written") != std::string::npos) ++errors;
    if (l.find("writing works again after 5 failed") != std::string::npos) ++again;
  }
  EXPECT_EQ(errors, 1) << "one line for the run of failures";
  EXPECT_EQ(again, 1);
  fs::remove_all(dir);
}

}  // namespace
}  // namespace gl::daemon
