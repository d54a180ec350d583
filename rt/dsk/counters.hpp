// Relaxed counters and the clock conversion, shared by the link (dsk_link.cpp) and the RT stream
// (dsk_backend.cpp) of DskBackend. Internal to rt/dsk.
#pragma once

#include <atomic>
#include <cmath>
#include <cstdint>

namespace gl::rt::dsk {

inline std::int64_t to_ns(double s) noexcept {
  return static_cast<std::int64_t>(std::llround(s * 1e9));
}

// Relaxed single-writer counters: a load and a store, no locked instruction.
inline void bump(std::atomic<std::uint64_t>& c, std::uint64_t by = 1) noexcept {
  c.store(c.load(std::memory_order_relaxed) + by, std::memory_order_relaxed);
}
inline void set(std::atomic<std::uint64_t>& c, std::uint64_t v) noexcept {
  c.store(v, std::memory_order_relaxed);
}
inline std::uint64_t get(const std::atomic<std::uint64_t>& c) noexcept {
  return c.load(std::memory_order_relaxed);
}

}  // namespace gl::rt::dsk
