// Cost of the simulated cavity per 200 kHz ADC sample. Goal: <= 50 ns per sample (>= 100x
// faster than real time on one core) for the full model.
#include <array>
#include <cstdint>

#include <benchmark/benchmark.h>

#include "sim/cavity.hpp"
#include "sim/seismic.hpp"

namespace {

// Full model: seismic motion, suspension and coil driver, time-domain optics with sidebands,
// detector noise and bandwidths, converters. Items = ADC samples.
void BM_SimulatorStepFull(benchmark::State& state) {
  gl::sim::Cavity cav(gl::sim::CavityOptions{}, 1);
  std::int16_t code = 0;
  for (auto _ : state) {
    const gl::sim::AdcFrame f = cav.step(code);
    code = static_cast<std::int16_t>(f.pdh >> 4);  // a data dependency, as a servo would add
    benchmark::DoNotOptimize(f);
  }
  state.SetItemsProcessed(state.iterations());
}
BENCHMARK(BM_SimulatorStepFull);

// Full model driven as the sim backend drives it: blocks of 20 samples, each block's DAC codes
// computed from the previous block's ADC codes (no dependency from one sample to the next).
void BM_SimulatorStepFullBlock20(benchmark::State& state) {
  gl::sim::Cavity cav(gl::sim::CavityOptions{}, 1);
  std::array<std::int16_t, 20> dac{}, adc{};
  for (auto _ : state) {
    for (std::size_t k = 0; k < dac.size(); ++k) adc[k] = cav.step(dac[k]).pdh;
    for (std::size_t k = 0; k < dac.size(); ++k) dac[k] = static_cast<std::int16_t>(adc[k] >> 4);
    benchmark::DoNotOptimize(dac);
  }
  state.SetItemsProcessed(state.iterations() * static_cast<std::int64_t>(dac.size()));
}
BENCHMARK(BM_SimulatorStepFullBlock20);

// Optics and detection alone: seismic off, detector noise off (no normal deviates).
void BM_SimulatorStepOptics(benchmark::State& state) {
  gl::sim::CavityOptions o;
  o.seismic_enabled = false;
  o.shot_noise = false;
  o.trans_noise_V_rtHz = 0.0;
  o.pdh_noise_V_rtHz = 0.0;
  gl::sim::Cavity cav(o, 1);
  cav.set_imposed_motion(gl::sim::ImposedMotion{0.0, 5e-6, 0.0});
  for (auto _ : state) {
    benchmark::DoNotOptimize(cav.step(0));
  }
  state.SetItemsProcessed(state.iterations());
}
BENCHMARK(BM_SimulatorStepOptics);

// Full model with the DAC at zero 0.3 s after 0.1 s of drive, as in an idle daemon: the states
// that decay freely (coil driver, suspension) must not be left in subnormal arithmetic.
void BM_SimulatorStepDacIdle(benchmark::State& state) {
  gl::sim::Cavity cav(gl::sim::CavityOptions{}, 1);
  for (int i = 0; i < 20000; ++i) cav.step(1000);
  for (int i = 0; i < 60000; ++i) cav.step(0);
  for (auto _ : state) {
    benchmark::DoNotOptimize(cav.step(0));
  }
  state.SetItemsProcessed(state.iterations());
}
BENCHMARK(BM_SimulatorStepDacIdle);

// The seismic shaping filter alone.
void BM_SimulatorStepSeismic(benchmark::State& state) {
  gl::sim::SeismicModel m(gl::sim::SeismicParams{}, 200e3, 1);
  for (auto _ : state) {
    benchmark::DoNotOptimize(m.next());
  }
  state.SetItemsProcessed(state.iterations());
}
BENCHMARK(BM_SimulatorStepSeismic);

}  // namespace
