// See spectrum.hpp.
#include "sim/spectrum.hpp"

#include <cmath>
#include <numbers>
#include <stdexcept>
#include <utility>

namespace gl::sim {

void fft(std::vector<std::complex<double>>& x) {
  const std::size_t n = x.size();
  if (n == 0 || (n & (n - 1)) != 0) throw std::invalid_argument("fft: size must be a power of 2");
  for (std::size_t i = 1, j = 0; i < n; ++i) {
    std::size_t bit = n >> 1;
    for (; j & bit; bit >>= 1) j ^= bit;
    j ^= bit;
    if (i < j) std::swap(x[i], x[j]);
  }
  for (std::size_t len = 2; len <= n; len <<= 1) {
    const double ang = -2.0 * std::numbers::pi / static_cast<double>(len);
    for (std::size_t k = 0; k < len / 2; ++k) {
      // Twiddles from polar(), one per k and stage: exact to rounding, no recurrence drift.
      const std::complex<double> w = std::polar(1.0, ang * static_cast<double>(k));
      for (std::size_t i = 0; i < n; i += len) {
        const std::complex<double> a = x[i + k];
        const std::complex<double> b = x[i + k + len / 2] * w;
        x[i + k] = a + b;
        x[i + k + len / 2] = a - b;
      }
    }
  }
}

Psd welch(std::span<const double> x, double sample_rate_hz, int segment_length) {
  const auto m = static_cast<std::size_t>(segment_length);
  if (m < 8 || x.size() < m) throw std::invalid_argument("welch: record shorter than a segment");
  std::vector<double> w(m);
  double wsum2 = 0.0;
  for (std::size_t i = 0; i < m; ++i) {
    w[i] = 0.5 -
           0.5 * std::cos(2.0 * std::numbers::pi * static_cast<double>(i) / static_cast<double>(m));
    wsum2 += w[i] * w[i];
  }
  Psd out;
  out.psd.assign(m / 2 + 1, 0.0);
  out.f_hz.resize(m / 2 + 1);
  for (std::size_t k = 0; k <= m / 2; ++k) {
    out.f_hz[k] = sample_rate_hz * static_cast<double>(k) / static_cast<double>(m);
  }
  std::vector<std::complex<double>> buf(m);
  for (std::size_t start = 0; start + m <= x.size(); start += m / 2) {
    double mean = 0.0;
    for (std::size_t i = 0; i < m; ++i) mean += x[start + i];
    mean /= static_cast<double>(m);
    for (std::size_t i = 0; i < m; ++i) buf[i] = (x[start + i] - mean) * w[i];
    fft(buf);
    for (std::size_t k = 0; k <= m / 2; ++k) out.psd[k] += std::norm(buf[k]);
    ++out.segments;
  }
  const double scale = 1.0 / (sample_rate_hz * wsum2 * out.segments);
  for (std::size_t k = 0; k <= m / 2; ++k) {
    const double one_sided = (k == 0 || k == m / 2) ? 1.0 : 2.0;
    out.psd[k] *= scale * one_sided;
  }
  return out;
}

}  // namespace gl::sim
