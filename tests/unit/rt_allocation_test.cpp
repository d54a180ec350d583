// No allocation and no lock on the real-time path: every allocation entry point of the process
// (malloc and its relatives, which Eigen and operator new both end in) and every way to take a
// pthread lock (mutexes, which std::mutex ends in, and read-write locks) is interposed with a
// counting version, and the loop runs 10^5 blocks on the simulated backend with the controller
// armed (guided2), after a warm-up that stands for READY. Counted twice: the synchronous free
// run the studies use, and the RT thread itself (free-run pacing, so the test does not take
// 10 s). While counting, the test's main thread only sleeps. The RT thread's voluntary context
// switches are counted too where other threads run beside it: a wait of any kind (a futex, a
// blocking call) shows there.
#include <gtest/gtest.h>

#include <algorithm>
#include <atomic>
#include <chrono>
#include <cstdint>
#include <cstdlib>
#include <memory>
#include <mutex>
#include <new>
#include <thread>

#include "rt/dsk/dsk_backend.hpp"
#include "rt/loop.hpp"
#include "rt/rt_thread.hpp"
#include "rt/sim/sim_backend.hpp"
#include "rt/thread_setup.hpp"
#include "snapshot/taker.hpp"
#include "tests/unit/support/daemon_config.hpp"
#include "tests/unit/support/fast_bridge.hpp"
#include "tests/unit/support/temp_dir.hpp"

#include <pthread.h>
#include <sys/syscall.h>
#include <unistd.h>

#include <filesystem>

namespace {

std::atomic<bool> g_counting{false};
std::atomic<std::uint64_t> g_allocations{0};
std::atomic<std::uint64_t> g_locks{0};
thread_local bool t_counting = false;  // count this thread only (other threads may allocate)
// With g_counting: count only the thread of this id, when set (the RT thread, while another
// thread that allocates runs beside it).
std::atomic<pid_t> g_only_tid{0};
thread_local pid_t t_tid = 0;

void count(std::atomic<std::uint64_t>& counter = g_allocations) noexcept {
  if (g_counting.load(std::memory_order_relaxed)) {
    const pid_t only = g_only_tid.load(std::memory_order_relaxed);
    if (only != 0) {
      if (t_tid == 0) t_tid = static_cast<pid_t>(::syscall(SYS_gettid));
      if (t_tid != only) return;
    }
    counter.fetch_add(1, std::memory_order_relaxed);
  } else if (t_counting) {
    counter.fetch_add(1, std::memory_order_relaxed);
  }
}

// Both counters back to zero.
void reset_counters() noexcept {
  g_allocations = 0;
  g_locks = 0;
}

}  // namespace

extern "C" {
void* __libc_malloc(std::size_t);
void* __libc_calloc(std::size_t, std::size_t);
void* __libc_realloc(void*, std::size_t);
void* __libc_memalign(std::size_t, std::size_t);

void* malloc(std::size_t n) {
  count();
  return __libc_malloc(n);
}
void* calloc(std::size_t n, std::size_t s) {
  count();
  return __libc_calloc(n, s);
}
void* realloc(void* p, std::size_t n) {
  count();
  return __libc_realloc(p, n);
}
void* memalign(std::size_t a, std::size_t n) {
  count();
  return __libc_memalign(a, n);
}
void* aligned_alloc(std::size_t a, std::size_t n) {
  count();
  return __libc_memalign(a, n);
}
int posix_memalign(void** out, std::size_t a, std::size_t n) {
  count();
  *out = __libc_memalign(a, n);
  return *out == nullptr ? ENOMEM : 0;
}

#if defined(__x86_64__) && defined(__GLIBC__)
#define GL_COUNT_LOCKS 1
// The locks, forwarded to glibc's own aliases of the same functions (exported only as compat
// symbols, so bound by version).
int gl_real_mutex_lock(pthread_mutex_t*);
int gl_real_mutex_trylock(pthread_mutex_t*);
int gl_real_rwlock_rdlock(pthread_rwlock_t*);
int gl_real_rwlock_wrlock(pthread_rwlock_t*);
__asm__(".symver gl_real_mutex_lock, __pthread_mutex_lock@GLIBC_2.2.5");
__asm__(".symver gl_real_mutex_trylock, __pthread_mutex_trylock@GLIBC_2.2.5");
__asm__(".symver gl_real_rwlock_rdlock, __pthread_rwlock_rdlock@GLIBC_2.2.5");
__asm__(".symver gl_real_rwlock_wrlock, __pthread_rwlock_wrlock@GLIBC_2.2.5");
int pthread_mutex_lock(pthread_mutex_t* m) {
  count(g_locks);
  return gl_real_mutex_lock(m);
}
int pthread_mutex_trylock(pthread_mutex_t* m) {
  count(g_locks);
  return gl_real_mutex_trylock(m);
}
int pthread_rwlock_rdlock(pthread_rwlock_t* l) {
  count(g_locks);
  return gl_real_rwlock_rdlock(l);
}
int pthread_rwlock_wrlock(pthread_rwlock_t* l) {
  count(g_locks);
  return gl_real_rwlock_wrlock(l);
}
#endif
}

namespace gl::rt {
namespace {

constexpr std::int64_t kWarmupBlocks = 2000;
constexpr std::int64_t kCountedBlocks = 100000;
constexpr std::uint64_t kSeed = 3;

struct Rig {
  std::unique_ptr<SimBackend> backend;
  std::unique_ptr<Loop> loop;
};

Rig make_rig(Pacing pacing, std::int64_t history_samples = 0) {
  Rig r;
  r.backend = std::make_unique<SimBackend>(sim::CavityOptions{}, kSeed);
  LoopOptions lo;
  lo.history_samples = history_samples;
  lo.pacing = pacing;
  lo.rt_priority = 0;
  lo.lock_memory = false;
  lo.hold_dma_latency = false;
  lo.prefault_heap_kib = 0;
  lock::ControllerOptions co;
  co.pdh_gain_V_per_m = r.backend->cavity().analytic_pdh_gain_V_per_m();
  co.trans_max_V = r.backend->cavity().analytic_trans_max_V();
  r.loop = std::make_unique<Loop>(lo, lock::prepare(co, lock::ServoOptions{}), *r.backend);
  r.loop->controller().arm(lock::Strategy::kGuided2, 0.1, lock::Mode::kLock);
  return r;
}

TEST(RealTimePath, SynchronousFreeRunAllocatesNothingOverAHundredThousandBlocks) {
  Rig r = make_rig(Pacing::kFreeRun);
  r.loop->run_blocks(kWarmupBlocks);
  reset_counters();
  g_counting = true;
  r.loop->run_blocks(kCountedBlocks);
  g_counting = false;
  EXPECT_EQ(g_allocations.load(), 0U) << "seed " << kSeed;
  EXPECT_EQ(g_locks.load(), 0U) << "a lock was taken on the real-time path";
  EXPECT_GT(r.loop->status().counters.attempts, 0U) << "the controller path was not exercised";
}

// The rarer RT paths too: every command kind the loop executes (a parameter set, prepared
// outside as the daemon does), a forced fault (the safe state, as a backend error enters it)
// and its reset, and the stop ramp with its final zero block.
TEST(RealTimePath, CommandsFaultsAndTheStopRampAllocateNothing) {
  Rig r = make_rig(Pacing::kFreeRun);
  r.loop->run_blocks(kWarmupBlocks);
  lock::ControllerOptions changed = r.loop->controller().config().options;
  changed.ratio = 0.3;
  Command apply;
  apply.kind = CommandKind::kApplyConfig;
  apply.config = lock::prepare(changed, lock::ServoOptions{}, 1);
  const auto simple = [](CommandKind k) {
    Command c;
    c.kind = k;
    c.strategy = lock::Strategy::kGuided2;
    c.ratio = 0.1;
    return c;
  };
  const Command sequence[] = {apply,
                              simple(CommandKind::kDisarm),
                              simple(CommandKind::kArm),
                              simple(CommandKind::kAbort),
                              simple(CommandKind::kRelease),
                              simple(CommandKind::kFault),
                              simple(CommandKind::kArm),  // refused in fault
                              simple(CommandKind::kResetFault),
                              simple(CommandKind::kArm)};
  reset_counters();
  g_counting = true;
  std::uint32_t id = 0;
  for (Command c : sequence) {
    c.id = ++id;
    r.loop->rings().commands.push_to_rt(c);
    r.loop->run_blocks(50);
    CommandResult res;
    while (r.loop->rings().results.pop_outside_rt(res)) {
    }
  }
  r.loop->run_blocks(2000);
  r.loop->ramp_down_and_stop();
  g_counting = false;
  EXPECT_EQ(g_allocations.load(), 0U) << "seed " << kSeed;
  EXPECT_EQ(g_locks.load(), 0U) << "a lock was taken on the real-time path";
  EXPECT_EQ(r.loop->controller().config().options.ratio, 0.3) << "the set was applied";
  EXPECT_GE(r.loop->status().counters.faults, 1U) << "the fault path ran";
}

TEST(RealTimePath, TheRtThreadAllocatesNothingAfterReady) {
  Rig r = make_rig(Pacing::kFreeRun);
  RtThread thread(*r.loop);
  thread.start();
  while (r.loop->heartbeat() < static_cast<std::uint64_t>(kWarmupBlocks)) {
    std::this_thread::sleep_for(std::chrono::milliseconds(1));
  }
  reset_counters();
  g_counting = true;
  const std::uint64_t target = r.loop->heartbeat() + kCountedBlocks;
  while (r.loop->heartbeat() < target) std::this_thread::sleep_for(std::chrono::milliseconds(1));
  g_counting = false;
  thread.request_stop();
  thread.join();
  EXPECT_EQ(g_allocations.load(), 0U) << "seed " << kSeed;
  EXPECT_EQ(g_locks.load(), 0U) << "a lock was taken on the real-time path";
}

// Snapshots on: the RT thread keeps the full-rate history while another thread takes snapshots
// of a continuous stream of events (a request every 5 ms, besides every attempt's end), copying
// windows out of the history and writing HDF5 files. Counted on the RT thread alone: no
// allocation, and no voluntary context switch (it never waited for anything: free-run pacing
// has no sleep, so a wait could only be a lock or a blocking call).
TEST(RealTimePath, TheRtThreadNeitherAllocatesNorWaitsWhileSnapshotsAreTaken) {
  snapshot::TakerOptions to;
  to.pre_s = 0.01;
  to.post_s = 0.005;
  to.max_pending = 1000;
  const gl::testing::TempDir tmp("rt-alloc-snapshots");
  const std::filesystem::path& dir = tmp.path;
  to.store = {dir.string(), 50, 1LL << 30};
  Rig r = make_rig(Pacing::kFreeRun, snapshot::history_samples(to, 200000.0));
  snapshot::Taker taker(r.loop->history(), r.loop->backend_info().sample_rate_hz, to);
  RtThread thread(*r.loop);
  thread.start();
  while (r.loop->heartbeat() < static_cast<std::uint64_t>(kWarmupBlocks)) {
    std::this_thread::sleep_for(std::chrono::milliseconds(1));
  }
  const pid_t rt = thread.tid();
  const ThreadCounters before = read_thread_counters(rt);
  reset_counters();
  g_only_tid = rt;
  g_counting = true;
  const std::uint64_t target = r.loop->heartbeat() + kCountedBlocks;
  std::uint64_t requests = 0, written = 0;
  while (r.loop->heartbeat() < target) {
    snapshot::Event e;
    e.sample = r.loop->history().end();
    if (!taker.add(e)) ++requests;
    lock::AttemptRecord rec;
    while (r.loop->rings().records.pop_outside_rt(rec)) {
      if (auto a = taker.event_for(rec)) taker.add(std::move(*a));
    }
    for (const auto& d : taker.poll()) written += d.ok ? 1 : 0;
    std::this_thread::sleep_for(std::chrono::milliseconds(5));
  }
  g_counting = false;
  g_only_tid = 0;
  const ThreadCounters after = read_thread_counters(rt);
  thread.request_stop();
  thread.join();
  EXPECT_EQ(g_allocations.load(), 0U) << "seed " << kSeed;
  EXPECT_EQ(g_locks.load(), 0U) << "a lock was taken on the real-time path";
  ASSERT_TRUE(before.valid && after.valid);
  EXPECT_EQ(after.voluntary_switches, before.voluntary_switches) << "the RT thread waited";
  EXPECT_GT(requests, 10U);
  EXPECT_GT(written, 10U) << "the snapshots were not taken: nothing was measured";
}

// The detectors' scale tracked on the RT thread (docs/method.md, Section 13), every path of it:
// passages on a plant whose light level drifts (the backend's set_light_level every block), dark
// stretches, the lock's regression and the calibration line, a release and a forget command,
// while the main thread reads the tracked values from the status seqlock. Counted on the RT
// thread alone: no allocation and no voluntary context switch (no lock taken, nothing waited for).
TEST(RealTimePath, TheTrackedScaleAllocatesNothingAndTakesNoLock) {
  LoopOptions lo;
  lo.pacing = Pacing::kFreeRun;
  lo.rt_priority = 0;
  lo.lock_memory = false;
  lo.hold_dma_latency = false;
  lo.prefault_heap_kib = 0;
  lo.telemetry_decimation = 0;
  SimBackend nominal(sim::CavityOptions{}, kSeed);
  const lock::ControllerConfig config = gl::testing::controller_as_daemon(nominal, lo);
  SimBackend backend(
      sim::make_plant(sim::CavityOptions{}, {sim::parse_plant_change("laser_power_W*=0.8@5")}),
      kSeed);
  Loop loop(lo, config, backend);
  loop.controller().arm(lock::Strategy::kModel, 0.1, lock::Mode::kLock);
  RtThread thread(loop);
  thread.start();
  while (loop.heartbeat() < static_cast<std::uint64_t>(kWarmupBlocks)) {
    std::this_thread::sleep_for(std::chrono::milliseconds(1));
  }
  const pid_t rt = thread.tid();
  const ThreadCounters before = read_thread_counters(rt);
  reset_counters();
  g_only_tid = rt;
  g_counting = true;
  const std::uint64_t target = loop.heartbeat() + kCountedBlocks;
  std::uint32_t id = 0;
  bool released = false, forgot = false;
  std::uint64_t lines = 0, chunks = 0, passages = 0;
  double locked_at = -1.0;
  while (loop.heartbeat() < target) {
    const LoopStatus st = loop.status();
    lines = std::max(lines, st.tracked.lines);
    chunks = std::max(chunks, st.tracked.lock_chunks);
    passages = std::max(passages, st.tracked.passages);
    if (st.state == lock::State::kLocked && locked_at < 0.0) locked_at = st.time_s;
    Command c;
    if (!released && locked_at >= 0.0 && st.time_s > locked_at + 1.5) {
      c.kind = CommandKind::kRelease;
      c.id = ++id;
      released = loop.rings().commands.push_to_rt(c);
    } else if (released && !forgot && st.state == lock::State::kResting) {
      c.kind = CommandKind::kForgetTracked;
      c.id = ++id;
      forgot = loop.rings().commands.push_to_rt(c);
    }
    CommandResult res;
    while (loop.rings().results.pop_outside_rt(res)) {
    }
    lock::AttemptRecord rec;
    while (loop.rings().records.pop_outside_rt(rec)) {
    }
    std::this_thread::sleep_for(std::chrono::microseconds(200));
  }
  g_counting = false;
  g_only_tid = 0;
  const ThreadCounters after = read_thread_counters(rt);
  thread.request_stop();
  thread.join();
  EXPECT_EQ(g_allocations.load(), 0U) << "seed " << kSeed;
  EXPECT_EQ(g_locks.load(), 0U) << "a lock was taken on the real-time path";
  ASSERT_TRUE(before.valid && after.valid);
  EXPECT_EQ(after.voluntary_switches, before.voluntary_switches) << "the RT thread waited";
  EXPECT_TRUE(released && forgot) << "locked " << (locked_at >= 0.0);
  EXPECT_GT(passages, 0U);
  EXPECT_GT(chunks, 0U);
  EXPECT_GT(lines, 0U) << "the calibration line did not measure: the path was not exercised";
}

// The dsk backend's RT calls over a real pty, fed at full speed by a fake bridge thread (which
// allocates, and is not counted: only this thread is).
TEST(RealTimePath, TheDskBackendAllocatesNothingPerBlock) {
  gl::test::FastBridge bridge;
  DskOptions o;
  o.device = bridge.slave_path();
  o.read_timeout_s = 0.5;  // the fake bridge's thread may be descheduled on a loaded host
  DskBackend backend(o);
  backend.configure(gl::test::FastBridge::kBlock);
  std::vector<AdcFrame> adc(gl::test::FastBridge::kBlock);
  std::vector<std::int16_t> dac(gl::test::FastBridge::kBlock, 7);
  ASSERT_EQ(backend.start(), BackendStatus::kOk);
  // Both kinds of DAC frame, as the loop sends them (pulses, then a servo's drive).
  const auto gap = [](int i) { return i % 2 == 0 ? GapPolicy::kZero : GapPolicy::kHold; };
  for (int i = 0; i < 200; ++i) {  // warm-up: the handshake's answer, first blocks
    backend.read_block(adc);
    backend.write_block(dac, gap(i));
  }
  const std::uint64_t errors_before = backend.health().errors;
  std::uint64_t ok = 0;
  reset_counters();
  t_counting = true;
  for (int i = 0; i < 20000; ++i) {
    if (backend.read_block(adc) == BackendStatus::kOk) ++ok;
    backend.write_block(dac, gap(i));
  }
  t_counting = false;
  backend.stop();
  EXPECT_EQ(g_allocations.load(), 0U);
  EXPECT_EQ(g_locks.load(), 0U) << "a lock was taken on the real-time path";
  EXPECT_EQ(ok, 20000U) << "blocks failed: the path measured was not the normal one";
  EXPECT_EQ(backend.health().errors, errors_before);
}

TEST(RealTimePath, TheCountersSeeAnAllocationAndALock) {
#ifndef GL_COUNT_LOCKS
  GTEST_SKIP() << "locks are counted on x86-64 glibc only (its compat symbols)";
#endif
  reset_counters();
  std::mutex m;
  g_counting = true;
  auto* p = new int(3);
  { const std::lock_guard<std::mutex> g(m); }
  g_counting = false;
  delete p;
  EXPECT_GE(g_allocations.load(), 1U);
  EXPECT_GE(g_locks.load(), 1U) << "std::mutex does not reach the interposed pthread_mutex_lock";
}

}  // namespace
}  // namespace gl::rt
