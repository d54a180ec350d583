// A test's way to fill the RT loop's full-rate history (rt/sample_history.hpp) as the loop does:
// sample i with values that say which sample it is, published a block at a time.
#pragma once

#include <cstdint>

#include "rt/sample_history.hpp"

namespace gl::testing {

inline rt::FullRateSample sample_for(std::int64_t i) {
  rt::FullRateSample s;
  s.pdh_V = static_cast<float>(i);
  s.trans_V = static_cast<float>(-i);
  s.out_V = static_cast<float>(i % 7);
  s.state = static_cast<std::uint8_t>(i % 13);
  s.marks = static_cast<std::uint8_t>(i % 32);
  return s;
}

inline void fill(rt::SampleHistory& h, std::int64_t from, std::int64_t to,
                 std::int64_t block = 20) {
  for (std::int64_t i = from; i < to; ++i) {
    h.put(i, sample_for(i));
    if ((i + 1) % block == 0 || i + 1 == to) h.publish(i + 1);
  }
}

}  // namespace gl::testing
