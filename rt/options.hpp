// Options of the real-time loop and of its thread ([loop] in the configuration file).
#pragma once

#include <cstdint>
#include <optional>
#include <span>
#include <string_view>

#include "params/param_table.hpp"

namespace gl::rt {

enum class Pacing : std::uint8_t {
  kRealTime,  // clock_nanosleep(TIMER_ABSTIME) on an absolute grid of block periods
  kFreeRun,   // as fast as possible (offline studies, tests)
};

std::string_view to_string(Pacing p) noexcept;
std::optional<Pacing> parse_pacing(std::string_view s) noexcept;  // "realtime" | "freerun"

struct LoopOptions {
  // --- the loop ---------------------------------------------------------------------------
  int block_size = 20;  // samples per block [samples]; [1, 4096]; 20 = 100 us at 200 kHz
  Pacing pacing = Pacing::kRealTime;  // ignored when the backend paces the loop itself
  int max_late_blocks = 3;  // K: late blocks caught up before re-anchoring [blocks]; [0, 1000]
  int missed_block_limit = 1000;  // one stall missing more blocks -> safe state [blocks]; [0, 1e9]
  int telemetry_decimation = 20;  // one telemetry frame every this many samples (20: 10 kHz at
                                  // 200 kHz), 0 = none; [0, 1e6]
  double ramp_down_s = 20e-3;     // output ramped to zero over this on stop [s]; [0, 10]
  // Full-rate samples kept for snapshots (rt/sample_history.hpp), 0 = none; [0, 2^26]. Not a
  // [loop] key: guidelockd derives it from its [snapshot] window, a study sets it directly.
  std::int64_t history_samples = 0;

  // --- the real-time thread ---------------------------------------------------------------
  int rt_priority = 80;     // SCHED_FIFO priority of the RT thread, 0 = normal; [0, 99]
  int cpu = -1;             // CPU the RT thread is pinned to, -1 = any; [-1, 1023]
  bool lock_memory = true;  // mlockall(MCL_CURRENT | MCL_FUTURE) before starting
  // Heap touched and kept (malloc trim off) [KiB]; [0, 1048576]. It must cover the daemon's
  // high-water heap, DDS included (bench/soak: past 8 MiB when a reliable reader lags).
  int prefault_heap_kib = 16384;
  int prefault_stack_kib = 256;  // RT thread stack touched at start [KiB]; [0, 4096]
  bool hold_dma_latency = true;  // hold /dev/cpu_dma_latency at 0 us while running
};

// The keys of [loop]: numbers, booleans and the text `pacing`.
std::span<const Param<LoopOptions>> loop_params();

ConfigErrors validate(const LoopOptions& o);

}  // namespace gl::rt
