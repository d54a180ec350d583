// The daemon's snapshot thread (daemon/snapshots.hpp) over a real loop and a directory that
// fails: what it logs, and that it goes on.
#include "daemon/snapshots.hpp"

#include <gtest/gtest.h>

#include <chrono>
#include <filesystem>
#include <mutex>
#include <string>
#include <thread>
#include <vector>

#include "tests/unit/support/captured_log.hpp"
#include "tests/unit/support/rt_test_backends.hpp"
#include "tests/unit/support/temp_dir.hpp"

namespace gl::daemon {
namespace {

using namespace std::chrono_literals;
using gl::testing::Captured;

// The snapshot thread's account of a directory that goes away (a full disk fails the same way):
// the first failure is one error line, the rest are counted and not logged, the RT loop and
// every other snapshot go on, and writing again is said once.
TEST(SnapshotService, AFailingDirectoryIsReportedOnceAndWritingAgainIsSaid) {
  const gl::testing::TempDir tmp("snapshot-service");
  const std::filesystem::path& dir = tmp.path;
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
  std::filesystem::remove_all(dir);  // the directory goes away
  take(5);
  std::filesystem::create_directories(dir / "files");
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
}

}  // namespace
}  // namespace gl::daemon
