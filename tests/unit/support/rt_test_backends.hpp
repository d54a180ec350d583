// Backend fakes for the rt/ tests: a scripted device (constant ADC frames, every DAC block
// recorded, an optional stall on one block) and the kinematic cavity of sim/ behind the backend
// interface, run in lockstep like the simulated backend.
#pragma once

#include <time.h>

#include <cstdint>
#include <span>
#include <vector>

#include "rt/backend.hpp"
#include "sim/kinematic_cavity.hpp"

namespace gl::rt::testing {

inline constexpr double kVoltsPerCode = 10.0 / 32768.0;
inline constexpr double kCodesPerVolt = 32768.0 / 10.0;

class ScriptedBackend final : public Backend {
 public:
  AdcFrame frame{};                       // returned for every sample...
  std::vector<AdcFrame> sequence;         // ...unless this is given: sample k gets [k % size]
  double volts_per_code = kVoltsPerCode;  // the converter scales info() reports
  double codes_per_volt = kCodesPerVolt;
  std::int64_t stall_block = -1;  // read_block() of this block sleeps stall_ns
  std::int64_t stall_ns = 0;
  std::int64_t fail_block = -1;   // read_block() of this block reports kDeviceError ...
  std::int64_t fail_blocks = 1;   // ... and of this many from it
  bool paces_loop = false;        // as a device whose read_block() waits for the next block
  std::int64_t read_wait_ns = 0;  // every read_block() sleeps this long
  std::vector<std::vector<std::int16_t>> written;
  std::vector<GapPolicy> gaps;  // of each block written
  bool record_writes = true;
  bool started = false;

  void configure(int block_size) override { block_size_ = block_size; }
  BackendInfo info() const noexcept override {
    return {"scripted", 200e3, volts_per_code, codes_per_volt, 1, paces_loop};
  }
  BackendStatus start() noexcept override {
    started = true;
    return BackendStatus::kOk;
  }
  BackendStatus read_block(std::span<AdcFrame> frames) noexcept override {
    if (blocks_read_++ == stall_block) {
      timespec ts{0, static_cast<long>(stall_ns)};
      nanosleep(&ts, nullptr);
    }
    if (read_wait_ns > 0) {
      timespec ts{0, static_cast<long>(read_wait_ns)};
      nanosleep(&ts, nullptr);
    }
    for (auto& f : frames) {
      f = sequence.empty() ? frame
                           : sequence[static_cast<std::size_t>(samples_read_ % sequence.size())];
      ++samples_read_;
    }
    const std::int64_t b = blocks_read_ - 1;
    const bool failed = fail_block >= 0 && b >= fail_block && b < fail_block + fail_blocks;
    return failed ? BackendStatus::kDeviceError : BackendStatus::kOk;
  }
  BackendStatus write_block(std::span<const std::int16_t> dac, GapPolicy gap) noexcept override {
    if (record_writes) {
      written.emplace_back(dac.begin(), dac.end());
      gaps.push_back(gap);
    }
    return BackendStatus::kOk;
  }
  BackendStatus stop() noexcept override {
    started = false;
    return BackendStatus::kOk;
  }
  BackendHealth health() const noexcept override { return {}; }

 private:
  int block_size_ = 0;
  std::int64_t blocks_read_ = 0;
  std::int64_t samples_read_ = 0;
};

// The kinematic cavity in lockstep: the block written at cycle k drives the cavity during the
// read of cycle k + 1, one sample per frame; the cavity's own delay is the one converter sample.
class KinematicBackend final : public Backend {
 public:
  explicit KinematicBackend(sim::KinematicCavityOptions o) : cavity_((o.latency_samples = 1, o)) {}

  void configure(int block_size) override { pending_.assign(block_size, 0); }
  BackendInfo info() const noexcept override {
    return {"kinematic", cavity_.options().sample_rate_hz, kVoltsPerCode, kCodesPerVolt, 1, false};
  }
  BackendStatus start() noexcept override { return BackendStatus::kOk; }
  BackendStatus read_block(std::span<AdcFrame> frames) noexcept override {
    for (std::size_t i = 0; i < frames.size(); ++i) {
      const auto s = cavity_.observe();
      frames[i] = {to_code(s.pdh_V), to_code(s.trans_V)};
      cavity_.advance(pending_[i] * kVoltsPerCode * 1.0);
    }
    return BackendStatus::kOk;
  }
  BackendStatus write_block(std::span<const std::int16_t> dac, GapPolicy) noexcept override {
    std::copy(dac.begin(), dac.end(), pending_.begin());
    return BackendStatus::kOk;
  }
  BackendStatus stop() noexcept override { return BackendStatus::kOk; }
  BackendHealth health() const noexcept override { return {}; }

  const sim::KinematicCavity& cavity() const noexcept { return cavity_; }

 private:
  static std::int16_t to_code(double v) noexcept {
    const double c = v * kCodesPerVolt;
    if (c > 32767.0) return 32767;
    if (c < -32768.0) return -32768;
    return static_cast<std::int16_t>(c);
  }
  sim::KinematicCavity cavity_;
  std::vector<std::int16_t> pending_;
};

}  // namespace gl::rt::testing
