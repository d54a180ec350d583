// The 16-bit converters: volts <-> codes. Pure, real-time safe.
#pragma once

#include <algorithm>
#include <cstdint>
#if defined(__SSE2__)
#include <emmintrin.h>
#endif

namespace gl::sim {

// Round to nearest integer (ties to even) without libm: valid for |y| < 2^51.
inline double round_nearest(double y) noexcept {
  constexpr double kMagic = 6755399441055744.0;  // 1.5 * 2^52
  return (y + kMagic) - kMagic;
}

// ADC: nearest code of `volts` (ties to even), clipped to the int16 range (+-full scale).
inline std::int16_t adc_code(double volts, double codes_per_volt) noexcept {
#if defined(__SSE2__)
  // Branch-free: maxsd/minsd clip as std::clamp does, and cvtsd2si rounds in the current mode,
  // to nearest even by default, as round_nearest() does.
  __m128d c = _mm_set_sd(volts * codes_per_volt);
  c = _mm_min_sd(_mm_max_sd(c, _mm_set_sd(-32768.0)), _mm_set_sd(32767.0));
  return static_cast<std::int16_t>(_mm_cvtsd_si32(c));
#else
  const double c = std::clamp(volts * codes_per_volt, -32768.0, 32767.0);
  return static_cast<std::int16_t>(round_nearest(c));
#endif
}

// DAC: volts of a code (the int16 range is the saturation at full scale).
inline double dac_volts(std::int16_t code, double volts_per_code) noexcept {
  return code * volts_per_code;
}

}  // namespace gl::sim
