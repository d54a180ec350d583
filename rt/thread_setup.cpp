#include "rt/thread_setup.hpp"

#include <alloca.h>
#include <fcntl.h>
#include <malloc.h>
#include <pthread.h>
#include <sched.h>
#include <signal.h>
#include <sys/mman.h>
#include <sys/resource.h>
#include <unistd.h>

#include <cerrno>
#include <cstdint>
#include <cstdlib>
#include <cstring>
#include <fstream>
#include <sstream>

#include <fmt/format.h>

namespace gl::rt {
namespace {

std::string errno_text(int e) { return fmt::format("{} (errno {})", std::strerror(e), e); }

long page_size() {
  const long p = sysconf(_SC_PAGESIZE);
  return p > 0 ? p : 4096;
}

}  // namespace

Grant lock_memory() {
  Grant g{true, false, {}};
  // Keep freed memory in the heap and never use mmap for large blocks, so what is prefaulted and
  // locked now serves later allocations without new page faults. One arena for every thread:
  // otherwise each thread that allocates (DDS's, the supervisor's) gets an arena of its own,
  // which the prefault does not reach and which, locked, only ever grows: the daemon's RSS
  // crept up by about 3 MiB over its first minutes of heavy DDS traffic (bench/soak). Only
  // non-RT threads allocate, so sharing one lock costs the loop nothing.
  mallopt(M_ARENA_MAX, 1);
  mallopt(M_TRIM_THRESHOLD, -1);
  mallopt(M_MMAP_MAX, 0);
  if (mlockall(MCL_CURRENT | MCL_FUTURE) != 0) {
    const int e = errno;
    rlimit rl{};
    getrlimit(RLIMIT_MEMLOCK, &rl);
    g.detail = fmt::format(
        "mlockall failed: {}; RLIMIT_MEMLOCK is {} bytes (needs "
        "CAP_IPC_LOCK or LimitMEMLOCK=infinity)",
        errno_text(e), static_cast<long long>(rl.rlim_cur));
    return g;
  }
  g.granted = true;
  g.detail = "all current and future memory locked";
  return g;
}

Grant prefault_heap(std::size_t bytes) {
  Grant g{bytes > 0, false, {}};
  if (bytes == 0) return g;
  auto* p = static_cast<volatile char*>(std::malloc(bytes));
  if (p == nullptr) {
    g.detail = fmt::format("cannot allocate {} KiB to prefault", bytes / 1024);
    return g;
  }
  for (std::size_t i = 0; i < bytes; i += static_cast<std::size_t>(page_size())) p[i] = 0;
  std::free(const_cast<char*>(p));
  g.granted = true;
  g.detail = fmt::format("{} KiB of heap touched", bytes / 1024);
  return g;
}

Grant prefault_stack(std::size_t bytes) {
  Grant g{bytes > 0, false, {}};
  if (bytes == 0) return g;
  // The region lives in this frame; its pages stay mapped (and locked) after the return, which
  // is all that matters for the frames the loop will use below the caller.
  constexpr std::size_t kMax = 4096 * 1024;
  if (bytes > kMax) bytes = kMax;
  auto* buf = static_cast<volatile char*>(alloca(bytes));
  for (std::size_t i = 0; i < bytes; i += static_cast<std::size_t>(page_size())) buf[i] = 0;
  g.granted = true;
  g.detail = fmt::format("{} KiB of stack touched", bytes / 1024);
  return g;
}

Grant set_fifo_priority(int priority) {
  Grant g{priority > 0, false, {}};
  if (priority <= 0) {
    g.detail = "normal scheduling requested (rt_priority = 0)";
    return g;
  }
  sched_param sp{};
  sp.sched_priority = priority;
  const int rc = pthread_setschedparam(pthread_self(), SCHED_FIFO, &sp);
  if (rc != 0) {
    rlimit rl{};
    getrlimit(RLIMIT_RTPRIO, &rl);
    g.detail = fmt::format(
        "SCHED_FIFO {} refused: {}; RLIMIT_RTPRIO is {} (needs "
        "CAP_SYS_NICE or LimitRTPRIO)",
        priority, errno_text(rc), static_cast<long long>(rl.rlim_cur));
    return g;
  }
  g.granted = true;
  g.detail = fmt::format("SCHED_FIFO priority {}", priority);
  return g;
}

Grant set_affinity(int cpu) {
  Grant g{cpu >= 0, false, {}};
  if (cpu < 0) {
    g.detail = "no CPU affinity requested (cpu = -1)";
    return g;
  }
  cpu_set_t set;
  CPU_ZERO(&set);
  CPU_SET(static_cast<std::size_t>(cpu), &set);
  const int rc = pthread_setaffinity_np(pthread_self(), sizeof(set), &set);
  if (rc != 0) {
    g.detail = fmt::format("affinity to CPU {} refused: {}; valid CPUs are 0..{}", cpu,
                           errno_text(rc), sysconf(_SC_NPROCESSORS_ONLN) - 1);
    return g;
  }
  g.granted = true;
  g.detail = fmt::format("pinned to CPU {}", cpu);
  return g;
}

void block_signals() {
  sigset_t all;
  sigfillset(&all);
  pthread_sigmask(SIG_BLOCK, &all, nullptr);
}

DmaLatencyHold::~DmaLatencyHold() { release(); }

Grant DmaLatencyHold::acquire() {
  Grant g{true, false, {}};
  release();
  const int fd = ::open("/dev/cpu_dma_latency", O_WRONLY | O_CLOEXEC);
  if (fd < 0) {
    g.detail = fmt::format("cannot open /dev/cpu_dma_latency: {}", errno_text(errno));
    return g;
  }
  const std::int32_t zero = 0;
  if (::write(fd, &zero, sizeof(zero)) != static_cast<ssize_t>(sizeof(zero))) {
    g.detail = fmt::format("cannot write /dev/cpu_dma_latency: {}", errno_text(errno));
    ::close(fd);
    return g;
  }
  fd_ = fd;
  g.granted = true;
  g.detail = "/dev/cpu_dma_latency held at 0 us";
  return g;
}

void DmaLatencyHold::release() noexcept {
  if (fd_ >= 0) ::close(fd_);
  fd_ = -1;
}

pid_t current_tid() noexcept { return static_cast<pid_t>(::gettid()); }

ThreadCounters read_thread_counters(pid_t tid) {
  ThreadCounters c;
  {
    std::ifstream in(fmt::format("/proc/self/task/{}/stat", tid));
    std::string line;
    if (!std::getline(in, line)) return c;
    // Fields after the parenthesised command name (which may contain spaces): state is field 3,
    // minflt 10, majflt 12 (proc(5)).
    const auto close = line.rfind(')');
    if (close == std::string::npos) return c;
    std::istringstream rest(line.substr(close + 2));
    std::string field;
    for (int i = 3; i <= 12 && rest >> field; ++i) {
      if (i == 10) c.minor_faults = std::stoull(field);
      if (i == 12) c.major_faults = std::stoull(field);
    }
  }
  {
    std::ifstream in(fmt::format("/proc/self/task/{}/status", tid));
    std::string key;
    std::uint64_t value = 0;
    std::string line;
    while (std::getline(in, line)) {
      std::istringstream ls(line);
      if (!(ls >> key >> value)) continue;
      if (key == "voluntary_ctxt_switches:") c.voluntary_switches = value;
      if (key == "nonvoluntary_ctxt_switches:") c.involuntary_switches = value;
    }
  }
  c.valid = true;
  return c;
}

}  // namespace gl::rt
