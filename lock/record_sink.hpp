// A fixed-capacity FIFO of attempt records inside the controller (single thread). The loop
// drains it into its lock-free ring every block; when it is full the oldest record is kept and
// the new one counted as dropped, so a stalled reader never costs memory or time.
#pragma once

#include <array>
#include <cstddef>

#include "lock/types.hpp"

namespace gl::lock {

class RecordSink {
 public:
  static constexpr std::size_t kCapacity = 64;

  // False (and nothing stored) when full.
  bool push(const AttemptRecord& r) noexcept {
    if (size_ == kCapacity) return false;
    buf_[(head_ + size_) % kCapacity] = r;
    ++size_;
    return true;
  }

  bool pop(AttemptRecord& out) noexcept {
    if (size_ == 0) return false;
    out = buf_[head_];
    head_ = (head_ + 1) % kCapacity;
    --size_;
    return true;
  }

  std::size_t size() const noexcept { return size_; }

 private:
  std::array<AttemptRecord, kCapacity> buf_{};
  std::size_t head_ = 0;
  std::size_t size_ = 0;
};

}  // namespace gl::lock
