// The simulated backend: the full simulated cavity (sim::Cavity) run in closed loop, in
// lockstep with the real-time loop. It is the hardware fake of every test and the default of
// guidelockd.
//
// read_block() advances the cavity by one block, one sample per frame, driving it with the DAC
// codes of the block written one cycle earlier; write_block() stores the codes for the next
// read. So an output computed for sample n reaches the cavity's DAC at sample n + block_size,
// and the cavity's own converter sample adds one more: the block + 1 latency the control core
// compensates (ControllerOptions::output_latency_samples).
//
// The cavity is exposed for ground truth (offline studies, tests): read it between blocks, on
// the thread that runs the loop.
#pragma once

#include <atomic>
#include <cstdint>
#include <functional>
#include <string_view>
#include <vector>

#include "rt/backend.hpp"
#include "sim/cavity.hpp"
#include "sim/plant.hpp"

namespace gl::rt {

class SimBackend final : public Backend {
 public:
  static constexpr std::string_view kName = "sim";

  // Builds the cavity; throws std::invalid_argument listing every error of `options`.
  SimBackend(const sim::CavityOptions& options, std::uint64_t seed);
  // A plant whose light level drifts while it runs (sim::Plant, `--plant KEY*=FACTOR@SECONDS`):
  // the drift is applied before every block, at the time of the block's first sample.
  SimBackend(const sim::Plant& plant, std::uint64_t seed);

  void configure(int block_size) override;
  BackendInfo info() const noexcept override;
  BackendStatus start() noexcept override;
  BackendStatus read_block(std::span<AdcFrame> frames) noexcept override;
  BackendStatus write_block(std::span<const std::int16_t> dac, GapPolicy gap) noexcept override;
  BackendStatus stop() noexcept override;
  BackendHealth health() const noexcept override;

  // Ground truth, between blocks, on the loop's thread.
  const sim::Cavity& cavity() const noexcept { return cavity_; }
  const sim::Cavity* simulated_cavity() const noexcept override { return &cavity_; }
  sim::Cavity& cavity() noexcept { return cavity_; }
  const sim::CavityOptions& cavity_options() const noexcept { return options_; }

  // Offline studies only (never in the daemon): called after every simulated sample with the
  // cavity's truth, the frame it produced and the DAC code it was driven with. Not real-time
  // safe in general (whatever the observer does).
  using StepObserver =
      std::function<void(const sim::Truth& truth, const AdcFrame& frame, std::int16_t dac)>;
  void set_step_observer(StepObserver observer) { observer_ = std::move(observer); }

 private:
  void publish_truth() noexcept;

  sim::CavityOptions options_;
  sim::Cavity cavity_;
  sim::PlantDrift drift_;
  std::uint64_t steps_ = 0;            // samples simulated
  std::vector<std::int16_t> pending_;  // the last written block, driven during the next read
  int block_size_ = 0;
  bool running_ = false;
  StepObserver observer_;
  std::atomic<std::uint64_t> blocks_read_{0};
  std::atomic<std::uint64_t> blocks_written_{0};
  std::atomic<std::uint64_t> errors_{0};
  std::atomic<BackendStatus> last_error_{BackendStatus::kOk};
  // The plant's truth for health() (any thread): T_max [uV] and H [mV/nm] at the latest block.
  std::atomic<std::uint64_t> trans_max_uV_{0};
  std::atomic<std::uint64_t> pdh_gain_mV_per_nm_{0};
};

}  // namespace gl::rt
