// The real-time thread: real-time hygiene, then Loop::run() until stopped.
//
// start() does the process-wide steps on the calling (normal) thread (mlockall, heap prefault,
// /dev/cpu_dma_latency), then creates the thread, which blocks signals, sets its own SCHED_FIFO
// priority and CPU affinity (so no other thread inherits them), prefaults its stack and reports
// back before running the loop. Every step is reported; none is fatal, so the daemon runs without
// privileges (and says so loudly).
#pragma once

#include <sys/types.h>

#include <atomic>
#include <thread>

#include "rt/loop.hpp"
#include "rt/thread_setup.hpp"

namespace gl::rt {

struct RtSetupReport {
  Grant memory_lock;
  Grant heap_prefault;
  Grant dma_latency;
  Grant priority;        // on the RT thread
  Grant affinity;        // on the RT thread
  Grant stack_prefault;  // on the RT thread
  // Whether every requested step was granted.
  bool all_granted() const noexcept;
};

class RtThread {
 public:
  // The loop must outlive the thread. Options are the loop's own (loop.options()).
  explicit RtThread(Loop& loop);
  ~RtThread();  // stops and joins
  RtThread(const RtThread&) = delete;
  RtThread& operator=(const RtThread&) = delete;

  // Sets up and starts the thread; returns once it reported its setup (before its first block).
  const RtSetupReport& start();

  // Asks the loop to ramp down and stop; join() waits for it. Any thread, idempotent.
  void request_stop() noexcept { stop_.store(true, std::memory_order_release); }
  void join();

  bool running() const noexcept { return running_.load(std::memory_order_acquire); }
  pid_t tid() const noexcept { return tid_.load(std::memory_order_acquire); }
  const RtSetupReport& report() const noexcept { return report_; }

 private:
  void body();

  Loop& loop_;
  RtSetupReport report_;
  DmaLatencyHold dma_;
  std::thread thread_;
  std::atomic<bool> stop_{false};
  std::atomic<bool> running_{false};
  std::atomic<bool> reported_{false};
  std::atomic<pid_t> tid_{0};
};

}  // namespace gl::rt
