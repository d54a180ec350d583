// The absolute time grid of real-time pacing and its overrun policy, as pure arithmetic on
// nanosecond timestamps (no clock inside, so tests feed it any timeline).
//
// Deadlines lie on anchor + k * period. After each block the loop reports the time it finished;
// the schedule advances to the next deadline and classifies the lateness:
//   on time         the next deadline is still ahead: sleep until it;
//   late (catch up) up to max_late_blocks deadlines have passed: run at once, without sleeping,
//                   until the grid is caught up (each such block counts as an overrun);
//   missed          more deadlines have passed: they are counted as missed and the grid is
//                   re-anchored one period after now.
// Real-time safe: integer arithmetic only.
#pragma once

#include <cstdint>

namespace gl::rt {

class Schedule {
 public:
  struct Step {
    std::int64_t late_blocks = 0;  // deadlines already passed when the block finished
    std::int64_t missed = 0;       // of those, skipped by a re-anchor (0 when caught up)
  };

  Schedule(std::int64_t period_ns, int max_late_blocks) noexcept
      : period_ns_(period_ns), max_late_(max_late_blocks) {}

  // The first deadline is one period after `now_ns`.
  void anchor(std::int64_t now_ns) noexcept { next_ns_ = now_ns + period_ns_; }

  // The deadline the loop should sleep until.
  std::int64_t deadline_ns() const noexcept { return next_ns_; }

  // After a block finished at `now_ns`: advance to the next deadline and classify.
  Step after_block(std::int64_t now_ns) noexcept {
    // The block just run was for next_ns_; the next one is one period later.
    next_ns_ += period_ns_;
    Step s;
    if (now_ns <= next_ns_) return s;
    s.late_blocks = (now_ns - next_ns_) / period_ns_ + 1;
    if (s.late_blocks > max_late_) {
      s.missed = s.late_blocks;
      next_ns_ = now_ns + period_ns_;
    }
    return s;
  }

  std::int64_t period_ns() const noexcept { return period_ns_; }

 private:
  std::int64_t period_ns_;
  int max_late_;
  std::int64_t next_ns_ = 0;
};

}  // namespace gl::rt
