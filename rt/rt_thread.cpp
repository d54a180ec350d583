#include "rt/rt_thread.hpp"

namespace gl::rt {

bool RtSetupReport::all_granted() const noexcept {
  for (const Grant* g :
       {&memory_lock, &heap_prefault, &dma_latency, &priority, &affinity, &stack_prefault}) {
    if (g->requested && !g->granted) return false;
  }
  return true;
}

RtThread::RtThread(Loop& loop) : loop_(loop) {}

RtThread::~RtThread() {
  request_stop();
  join();
}

const RtSetupReport& RtThread::start() {
  const LoopOptions& o = loop_.options();
  if (o.lock_memory) report_.memory_lock = lock_memory();
  report_.heap_prefault = prefault_heap(static_cast<std::size_t>(o.prefault_heap_kib) * 1024);
  if (o.hold_dma_latency) report_.dma_latency = dma_.acquire();

  stop_.store(false, std::memory_order_release);
  running_.store(true, std::memory_order_release);
  thread_ = std::thread([this] { body(); });
  // Setup handshake: the thread's own steps are reported before it runs its first block. A
  // short spin-sleep, not a condition variable, keeps the thread's side free of locks.
  while (!reported_.load(std::memory_order_acquire)) std::this_thread::yield();
  return report_;
}

void RtThread::body() {
  const LoopOptions& o = loop_.options();
  block_signals();
  tid_.store(current_tid(), std::memory_order_release);
  report_.affinity = set_affinity(o.cpu);
  report_.priority = set_fifo_priority(o.rt_priority);
  report_.stack_prefault = prefault_stack(static_cast<std::size_t>(o.prefault_stack_kib) * 1024);
  reported_.store(true, std::memory_order_release);

  loop_.run(stop_);
  running_.store(false, std::memory_order_release);
}

void RtThread::join() {
  if (thread_.joinable()) thread_.join();
  dma_.release();
}

}  // namespace gl::rt
