// Real-time hygiene, one step at a time, each reporting whether it was granted: memory locking
// and prefaulting, SCHED_FIFO priority and CPU affinity of the calling thread, and the
// /dev/cpu_dma_latency request. Without privileges every step fails softly (granted = false with
// the reason), so the daemon runs, warning loudly, on a developer's machine.
//
// Setup code (allocates, makes system calls): call before the loop starts, never from it.
// read_thread_counters() is for the non-RT side, observing the RT thread from outside.
#pragma once

#include <sys/types.h>

#include <cstddef>
#include <cstdint>
#include <string>

namespace gl::rt {

struct Grant {
  bool requested = false;
  bool granted = false;
  std::string detail;  // what was done, or why it was refused
};

// Process-wide: mlockall(MCL_CURRENT | MCL_FUTURE) and malloc tuned never to return memory to
// the kernel (so freed heap stays resident and locked), with one arena for every thread (so the
// prefaulted heap serves them all).
Grant lock_memory();

// Process-wide: allocates `bytes`, touches every page, frees it; with lock_memory() the pages
// stay resident for later allocations.
Grant prefault_heap(std::size_t bytes);

// Calling thread: touches `bytes` of stack below the current frame.
Grant prefault_stack(std::size_t bytes);

// Calling thread: SCHED_FIFO at `priority` (1..99).
Grant set_fifo_priority(int priority);

// Calling thread: pinned to `cpu`.
Grant set_affinity(int cpu);

// Calling thread: blocks every signal, so handlers run on other threads.
void block_signals();

// Holds /dev/cpu_dma_latency at 0 us while alive (the PM QoS request lasts while the file is
// open).
class DmaLatencyHold {
 public:
  DmaLatencyHold() = default;
  ~DmaLatencyHold();
  DmaLatencyHold(const DmaLatencyHold&) = delete;
  DmaLatencyHold& operator=(const DmaLatencyHold&) = delete;

  Grant acquire();
  void release() noexcept;

 private:
  int fd_ = -1;
};

// The calling thread's kernel id.
pid_t current_tid() noexcept;

// Page faults and context switches of one thread of this process, from /proc (all zero and
// valid = false when unreadable).
struct ThreadCounters {
  bool valid = false;
  std::uint64_t minor_faults = 0;
  std::uint64_t major_faults = 0;
  std::uint64_t voluntary_switches = 0;
  std::uint64_t involuntary_switches = 0;
};
ThreadCounters read_thread_counters(pid_t tid);

}  // namespace gl::rt
