#include "rt/sim/sim_backend.hpp"

#include <algorithm>
#include <cmath>
#include <stdexcept>

#include <fmt/format.h>

namespace gl::rt {
namespace {

// Relaxed single-writer increment: a load and a store, no locked instruction.
void bump(std::atomic<std::uint64_t>& c) noexcept {
  c.store(c.load(std::memory_order_relaxed) + 1, std::memory_order_relaxed);
}

}  // namespace

SimBackend::SimBackend(const sim::CavityOptions& options, std::uint64_t seed)
    : options_(options), cavity_(options_, seed) {  // the Cavity refuses invalid [sim]
  publish_truth();
}

SimBackend::SimBackend(const sim::Plant& plant, std::uint64_t seed)
    : SimBackend(plant.options, seed) {
  drift_ = plant.drift;
}

void SimBackend::publish_truth() noexcept {
  const auto to_u64 = [](double v) {
    return v > 0.0 && v < 1.8e19 ? static_cast<std::uint64_t>(std::llround(v)) : 0;
  };
  trans_max_uV_.store(to_u64(cavity_.analytic_trans_max_V() * 1e6), std::memory_order_relaxed);
  pdh_gain_mV_per_nm_.store(to_u64(cavity_.analytic_pdh_gain_V_per_m() * 1e-6),
                            std::memory_order_relaxed);
}

void SimBackend::configure(int block_size) {
  if (block_size < 1 || block_size > 65536) {
    throw ConfigException(
        "loop.block_size",
        fmt::format("{} is out of range for the sim backend; valid range [1, 65536]", block_size));
  }
  block_size_ = block_size;
  pending_.assign(static_cast<std::size_t>(block_size), 0);
}

BackendInfo SimBackend::info() const noexcept {
  BackendInfo i;
  i.name = kName;
  i.sample_rate_hz = options_.sample_rate_hz;
  i.adc_volts_per_code = cavity_.adc_volts_per_code();
  i.dac_codes_per_volt = cavity_.dac_codes_per_volt();
  i.converter_latency_samples = 1;  // the cavity's DAC sample (docs/cavity-model.md, detection)
  i.paces_loop = false;
  return i;
}

BackendStatus SimBackend::start() noexcept {
  if (block_size_ == 0) return BackendStatus::kNotConfigured;
  running_ = true;
  return BackendStatus::kOk;
}

BackendStatus SimBackend::read_block(std::span<AdcFrame> frames) noexcept {
  BackendStatus s = BackendStatus::kOk;
  if (!running_)
    s = BackendStatus::kNotConfigured;
  else if (frames.size() != pending_.size())
    s = BackendStatus::kWrongSize;
  if (s != BackendStatus::kOk) {
    bump(errors_);
    last_error_.store(s, std::memory_order_relaxed);
    return s;
  }
  if (!drift_.empty()) {
    cavity_.set_light_level(drift_.at(static_cast<double>(steps_) / options_.sample_rate_hz));
    publish_truth();
  }
  steps_ += frames.size();
  for (std::size_t i = 0; i < frames.size(); ++i) {
    const sim::AdcFrame f = cavity_.step(pending_[i]);
    frames[i] = AdcFrame{f.pdh, f.trans};
    if (observer_) observer_(cavity_.truth(), frames[i], pending_[i]);
  }
  bump(blocks_read_);
  return s;
}

BackendStatus SimBackend::write_block(std::span<const std::int16_t> dac,
                                      GapPolicy /*gap: the simulated loop has no gaps*/) noexcept {
  BackendStatus s = BackendStatus::kOk;
  if (!running_)
    s = BackendStatus::kNotConfigured;
  else if (dac.size() != pending_.size())
    s = BackendStatus::kWrongSize;
  if (s != BackendStatus::kOk) {
    bump(errors_);
    last_error_.store(s, std::memory_order_relaxed);
    return s;
  }
  std::copy(dac.begin(), dac.end(), pending_.begin());
  bump(blocks_written_);
  return s;
}

BackendStatus SimBackend::stop() noexcept {
  running_ = false;
  std::fill(pending_.begin(), pending_.end(), std::int16_t{0});
  return BackendStatus::kOk;
}

BackendHealth SimBackend::health() const noexcept {
  BackendHealth h;
  h.blocks_read = blocks_read_.load(std::memory_order_relaxed);
  h.blocks_written = blocks_written_.load(std::memory_order_relaxed);
  h.errors = errors_.load(std::memory_order_relaxed);
  h.last_error = last_error_.load(std::memory_order_relaxed);
  // The simulated plant's truth, which the controller tracks (its light level may drift).
  h.add("plant_trans_max_uV", trans_max_uV_.load(std::memory_order_relaxed));
  h.add("plant_pdh_gain_mV_per_nm", pdh_gain_mV_per_nm_.load(std::memory_order_relaxed));
  return h;
}

}  // namespace gl::rt
