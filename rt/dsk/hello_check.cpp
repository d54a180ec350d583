#include "rt/dsk/hello_check.hpp"

#include <fmt/format.h>

namespace gl::rt::dsk {

std::optional<ConfigError> check_hello(const Hello& h, const HelloExpectation& x) {
  const std::string_view dev = x.device;
  if (h.adc_channels != 2 || h.dac_channels != 1) {
    return ConfigError{
        "dsk",
        fmt::format("the bridge on {} has {} ADC and {} DAC channels; guidelock needs 2 ADC (PDH, "
                    "transmission) and 1 DAC",
                    dev, h.adc_channels, h.dac_channels)};
  }
  if (h.sample_rate_hz == 0 || !(h.adc_volts_per_code > 0.0F) || !(h.dac_volts_per_code > 0.0F)) {
    return ConfigError{
        "dsk",
        fmt::format("the bridge on {} reports sample rate {} Hz and converter scales {:g}/{:g} "
                    "V/code; all must be positive",
                    dev, h.sample_rate_hz, h.adc_volts_per_code, h.dac_volts_per_code)};
  }
  const Config& c = x.config;
  if (h.max_block_size < c.block_size) {
    return ConfigError{"loop.block_size",
                       fmt::format("{} is more than the bridge on {} can do ({} samples)",
                                   c.block_size, dev, h.max_block_size)};
  }
  if (const Hello* f = x.first; f != nullptr) {
    // A reconnection: the bridge must still be the one the loop was configured for.
    if (h.sample_rate_hz != f->sample_rate_hz || h.adc_volts_per_code != f->adc_volts_per_code ||
        h.dac_volts_per_code != f->dac_volts_per_code ||
        h.dac_latency_samples != f->dac_latency_samples ||
        (h.flags & kHelloHolds) != (f->flags & kHelloHolds)) {
      return ConfigError{
          "dsk",
          fmt::format(
              "the bridge on {} changed since start (sample rate {} -> {} Hz, DAC latency {} "
              "-> {} samples, converter scales, or whether it holds a servo's output over a "
              "gap); restart guidelockd",
              dev, f->sample_rate_hz, h.sample_rate_hz, f->dac_latency_samples,
              h.dac_latency_samples)};
    }
  }
  if (c.command == kConfigStart &&
      (h.block_size != c.block_size || h.dac_lead_samples != c.dac_lead_samples ||
       h.dac_timeout_samples != c.dac_timeout_samples)) {
    return ConfigError{
        "dsk",
        fmt::format(
            "the bridge on {} runs block size {}, DAC lead {}, DAC timeout {} samples; asked "
            "for {}, {}, {}",
            dev, h.block_size, h.dac_lead_samples, h.dac_timeout_samples, c.block_size,
            c.dac_lead_samples, c.dac_timeout_samples)};
  }
  return std::nullopt;
}

std::optional<ConfigError> config_refusal(const ErrorReport& e, std::string_view device,
                                          const Config& c) {
  if (e.code != ErrorCode::kUnsupportedConfig) return std::nullopt;
  static constexpr std::string_view kWhat[] = {"?", "block size", "DAC lead", "DAC timeout",
                                               "command"};
  return ConfigError{
      "dsk",
      fmt::format(
          "the bridge on {} refuses the {} (block size {}, DAC lead {} samples, DAC timeout {} "
          "samples)",
          device, kWhat[e.detail < 5 ? e.detail : 0], c.block_size, c.dac_lead_samples,
          c.dac_timeout_samples)};
}

}  // namespace gl::rt::dsk
