// Spectral estimation for tests and studies: an in-place radix-2 FFT and Welch's averaged
// periodogram (Hann window, 50 % overlap, one-sided PSD). Setup/offline code (allocates).
#pragma once

#include <complex>
#include <span>
#include <vector>

namespace gl::sim {

// In-place forward FFT, X_k = sum_n x_n e^{-2 pi i k n / N}; N must be a power of two.
void fft(std::vector<std::complex<double>>& x);

struct Psd {
  std::vector<double> f_hz;
  std::vector<double> psd;  // one-sided [unit^2/Hz]
  int segments = 0;
};

// Welch estimate with segments of `segment_length` (power of two) samples, Hann window,
// 50 % overlap, mean removed per segment.
Psd welch(std::span<const double> x, double sample_rate_hz, int segment_length);

}  // namespace gl::sim
