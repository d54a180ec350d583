// The device backend: where ADC frames come from and DAC values go, behind one interface
// (the shape of ros2_control's SystemInterface: configure, start, read, write, stop, health).
//
// One folder per backend (rt/sim/, rt/dsk/), one factory that picks by name
// (rt/factory.hpp), no plugin machinery.
//
// Threading: configure() runs at setup on a normal thread and may throw. start(), read_block(),
// write_block() and stop() run on the real-time thread: noexcept, no allocation, no locks, and
// no system calls other than the device's own I/O. health() may be called from any thread.
#pragma once

#include <array>
#include <cstddef>
#include <cstdint>
#include <span>
#include <string>
#include <string_view>

namespace gl::sim {
class Cavity;
}  // namespace gl::sim

namespace gl::rt {

// One sample of the two ADC channels, in converter codes.
struct AdcFrame {
  std::int16_t pdh = 0;
  std::int16_t trans = 0;
};

enum class BackendStatus : std::uint8_t {
  kOk,
  kNotConfigured,  // read/write before configure() or after stop()
  kWrongSize,      // a block of another size than configured
  kDeviceError,    // the device reported an error (details in health())
  kTimeout,        // a self-pacing device delivered no block in time
};

std::string_view to_string(BackendStatus s) noexcept;

// What the loop needs to know about a configured backend.
struct BackendInfo {
  std::string_view name;            // factory name, e.g. "sim"
  double sample_rate_hz = 0.0;      // ADC/DAC sample rate [Hz]
  double adc_volts_per_code = 0.0;  // ADC scale, both channels [V/code]
  double dac_codes_per_volt = 0.0;  // DAC scale [code/V]
  // Delay from a block's write to the first sample it affects, beyond the one block the loop
  // itself adds (converter latency) [samples]. The controller's output latency must equal
  // block_size + converter_latency_samples.
  int converter_latency_samples = 0;
  // True when read_block() blocks until the device delivers a block (the device's clock paces
  // the loop; the loop must not sleep). False: the loop's own clock paces it.
  bool paces_loop = false;
};

// Cumulative device health; any thread may read it (fields are written by the RT thread only
// and read as a snapshot, so each value is individually consistent).
struct BackendHealth {
  std::uint64_t blocks_read = 0;
  std::uint64_t blocks_written = 0;
  std::uint64_t errors = 0;  // reads or writes that returned other than kOk
  // Errors the device reported of its own (the DSK bridge's ERROR frames), which the reads and
  // writes here did not see fail; -1: the backend has no such report (the simulator).
  std::int64_t device_errors = -1;
  BackendStatus last_error = BackendStatus::kOk;
  // Why the device last failed, for the log: a fixed sentence (a string literal; nullptr when
  // the backend does not say) and the errno that came with it (0: none).
  const char* last_cause = nullptr;
  int last_cause_errno = 0;
  bool link_up = true;  // false while a device backend has lost its device

  // The backend's own counters (CRC errors, sequence gaps, reconnects...), by name, for Status.
  struct Counter {
    std::string_view name;
    std::uint64_t value = 0;
  };
  static constexpr std::size_t kMaxCounters = 16;
  std::array<Counter, kMaxCounters> counters{};
  std::size_t counter_count = 0;
  void add(std::string_view name, std::uint64_t value) noexcept {
    if (counter_count < kMaxCounters) counters[counter_count++] = Counter{name, value};
  }
};

// The health in one line for Status (at most 63 characters): "N blocks read, E read/write
// errors", and ", D device errors" where the device reports its own.
std::string health_line(const BackendHealth& h);

// What a device that applies blocks on its own clock (the DSK bridge) does with the output over
// a gap after a block, when the next block is late or missing:
//   kZero  output zero: for guided-lock pulses and everything else, a held pulse would become a
//          kick, and a zero only shortens it;
//   kHold  hold the block's last value (the DSK bridge: at most 1000 samples, and never past
//          its DAC timeout or a sign the host wants zero): for a linear servo's drive,
//          which is the force already holding the cavity; zero would take it away and can cost
//          the lock.
// A device that cannot hold, or has no gaps (the simulated cavity), treats both alike.
enum class GapPolicy : std::uint8_t { kZero, kHold };

class Backend {
 public:
  virtual ~Backend() = default;

  // Setup: prepares for blocks of `block_size` samples. Throws std::invalid_argument naming the
  // setting and its valid range when the backend cannot run that way. Called again with the same
  // size it does nothing more: the daemon configures first to learn info() for its own
  // configuration, and the Loop configures the backend it is given.
  virtual void configure(int block_size) = 0;
  virtual BackendInfo info() const noexcept = 0;

  // RT thread. Real-time safe.
  virtual BackendStatus start() noexcept = 0;
  // Fills exactly block_size frames: the next block of samples.
  virtual BackendStatus read_block(std::span<AdcFrame> frames) noexcept = 0;
  // Exactly block_size DAC codes, applied from the next block on (plus the converter latency).
  virtual BackendStatus write_block(std::span<const std::int16_t> dac, GapPolicy gap) noexcept = 0;
  virtual BackendStatus stop() noexcept = 0;

  // Any thread.
  virtual BackendHealth health() const noexcept = 0;

  // The simulated cavity behind this backend, or nullptr for hardware. Only a simulation knows
  // its own calibration exactly (its analytic PDH slope, transmission and storage time), which
  // setup::derive_from_backend() takes instead of the measured values hardware needs.
  virtual const sim::Cavity* simulated_cavity() const noexcept { return nullptr; }
};

}  // namespace gl::rt
