#include "rt/options.hpp"

#include <fmt/format.h>

#include <array>

namespace gl::rt {
namespace {

using P = Param<LoopOptions>;
using O = LoopOptions;

const std::array kParams = {
    P{"block_size", "samples", "samples per block (one wake-up of the loop)", &O::block_size, 1,
      4096},
    P{"max_late_blocks", "blocks", "late blocks caught up before missed blocks are counted",
      &O::max_late_blocks, 0, 1000},
    P{"missed_block_limit", "blocks", "a stall missing more blocks puts the loop in the safe state",
      &O::missed_block_limit, 0, 1e9},
    P{"telemetry_decimation", "samples", "one telemetry frame every this many samples, 0 = none",
      &O::telemetry_decimation, 0, 1e6},
    P{"ramp_down_s", "s", "output ramped to zero over this on stop", &O::ramp_down_s, 0.0, 10.0,
      "ramp_down"},
    P{"rt_priority", "1", "SCHED_FIFO priority of the RT thread, 0 = normal scheduling",
      &O::rt_priority, 0, 99},
    P{"cpu", "1", "CPU the RT thread is pinned to, -1 = no affinity", &O::cpu, -1, 1023},
    P{"lock_memory", "", "mlockall all current and future memory", &O::lock_memory, 0, 1},
    P{"prefault_heap_kib", "KiB", "heap touched and kept before starting", &O::prefault_heap_kib, 0,
      1048576},
    P{"prefault_stack_kib", "KiB", "RT thread stack touched at start", &O::prefault_stack_kib, 0,
      4096},
    P{"hold_dma_latency", "", "hold /dev/cpu_dma_latency at 0 us while running",
      &O::hold_dma_latency, 0, 1},
    P{"pacing", "", "real time on an absolute grid, or free run",
      TextField<O>{"realtime or freerun",
                   [](LoopOptions& o, std::string_view v) {
                     const auto p = parse_pacing(v);
                     if (!p) return false;
                     o.pacing = *p;
                     return true;
                   },
                   [](const LoopOptions& o) { return std::string(to_string(o.pacing)); }}},
};

}  // namespace

std::span<const Param<LoopOptions>> loop_params() { return kParams; }

ConfigErrors validate(const LoopOptions& o) {
  ConfigErrors errors;
  check_ranges(o, loop_params(), errors);
  if (o.history_samples < 0 || o.history_samples > (std::int64_t{1} << 26)) {
    errors.push_back({"history_samples", fmt::format("{} samples is out of range; valid: [0, {}]",
                                                     o.history_samples, std::int64_t{1} << 26)});
  }
  if (o.history_samples > 0 && o.history_samples < 4 * static_cast<std::int64_t>(o.block_size)) {
    errors.push_back({"history_samples",
                      fmt::format("{} samples is shorter than 4 blocks of {}; at least {} (or 0)",
                                  o.history_samples, o.block_size, 4 * o.block_size)});
  }
  return errors;
}

std::string_view to_string(Pacing p) noexcept {
  switch (p) {
    case Pacing::kRealTime:
      return "realtime";
    case Pacing::kFreeRun:
      return "freerun";
  }
  return "unknown";
}

std::optional<Pacing> parse_pacing(std::string_view s) noexcept {
  if (s == "realtime") return Pacing::kRealTime;
  if (s == "freerun") return Pacing::kFreeRun;
  return std::nullopt;
}

}  // namespace gl::rt
