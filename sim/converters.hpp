// The 16-bit converters: volts <-> codes. Pure, real-time safe.
#pragma once

#include <algorithm>
#include <cstdint>

namespace gl::sim {

// Round to nearest integer (ties to even) without libm: valid for |y| < 2^51.
inline double round_nearest(double y) noexcept {
  constexpr double kMagic = 6755399441055744.0;  // 1.5 * 2^52
  return (y + kMagic) - kMagic;
}

// ADC: nearest code of `volts`, clipped to the int16 range (+-full scale).
inline std::int16_t adc_code(double volts, double codes_per_volt) noexcept {
  const double c = std::clamp(volts * codes_per_volt, -32768.0, 32767.0);
  return static_cast<std::int16_t>(round_nearest(c));
}

// DAC: volts of a code (the int16 range is the saturation at full scale).
inline double dac_volts(std::int16_t code, double volts_per_code) noexcept {
  return code * volts_per_code;
}

}  // namespace gl::sim
