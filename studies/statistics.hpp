// The one quantile of the offline code (studies, benchmarks): linear interpolation between order
// statistics, the p-quantile at position p (n - 1) of the sorted sample (Hyndman and Fan's
// definition 7, numpy's default). p = 0 is the minimum, p = 1 the maximum, p = 0.5 the median
// (the mean of the two middle values for an even n). NaN for an empty sample.
//
// Offline code: copies and sorts. Not for the real-time thread (rt/histogram.hpp gives the loop's
// percentiles from its bins).
#pragma once

#include <algorithm>
#include <cmath>
#include <cstddef>
#include <vector>

namespace gl::studies {

inline double quantile(std::vector<double> v, double p) {
  if (v.empty()) return std::nan("");
  std::sort(v.begin(), v.end());
  const double pos = std::clamp(p, 0.0, 1.0) * static_cast<double>(v.size() - 1);
  const auto i = static_cast<std::size_t>(pos);
  if (i + 1 >= v.size()) return v.back();
  return v[i] + (pos - static_cast<double>(i)) * (v[i + 1] - v[i]);
}

inline double median(std::vector<double> v) { return quantile(std::move(v), 0.5); }

}  // namespace gl::studies
