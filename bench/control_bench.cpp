// Per-sample cost of the control core in each busy state (BM_ControlStep*).
//
// A real acquisition on the kinematic test cavity is run to the state of interest; there the
// controller is snapshotted and the next kBatch input samples recorded. Each benchmark batch
// restores the snapshot (untimed) and replays the recorded inputs through update() (timed),
// so every timed sample is genuinely processed in that state. Goal: median <= 100 ns per
// sample, i.e. <= 2 % of the 5 us budget of a 200 kHz DSP.
#include <benchmark/benchmark.h>

#include <cmath>
#include <memory>
#include <vector>

#include "lock/controller.hpp"
#include "sim/kinematic_cavity.hpp"

namespace {

using namespace gl;
using lock::State;

constexpr int kBatch = 2000;

struct Scenario {
  std::unique_ptr<lock::Controller> snapshot;
  std::vector<double> pdh, trans;
};

sim::KinematicCavityOptions cavity_options(double v, double a0) {
  sim::KinematicCavityOptions c;
  const double t = 2e-3;
  c.v0_m_s = v - a0 * t;
  c.x0_m = -(c.v0_m_s * t + 0.5 * a0 * t * t);
  c.a0_m_s2 = a0;
  return c;
}

// Runs the acquisition until `target` and `after` samples more, then snapshots and records kBatch
// inputs.
Scenario record(State target, lock::Strategy strategy, double v, int after = 0) {
  const auto c = cavity_options(v, 30e-6);
  lock::ControllerOptions o;
  // The tracking of the detectors' scale measures every passage as it would on the simulated
  // cavity: rise curves of the kinematic cavity's steady-state line (its peak is T_max, its rise
  // the half width lambda / 4F over the speed) and a flat velocity curve.
  lock::RiseCurve rise;
  rise.speed[0] = std::log(c.wavelength_m / (4.0 * c.finesse) / 1e-3);
  rise.speed[1] = -1.0;
  rise.u_lo = -12.0;
  rise.u_hi = 4.0;
  lock::set_rise_curve(o, rise);
  lock::VelocityCurve flat;
  flat.t_lo = -30.0;
  flat.t_hi = 5.0;
  lock::set_first_passage_curve(o, flat);
  o.pdh_gain_V_per_m = c.pdh_gain_V_per_m;
  o.trans_max_V = c.trans_max_V;
  // A short slope span: the steady-state optics of the kinematic cavity would otherwise bias
  // the estimate at 5 um/s enough that the cavity never comes back (see controller_test).
  o.slope_span_samples = 2;
  o.cavity_pole_hz = 0.0;  // steady-state optics

  o.peak_window_s = 50e-6;
  sim::KinematicCavity cav(c);
  lock::Controller ctl(lock::prepare(o, lock::ServoOptions{}));
  ctl.arm(strategy, 0.1, lock::Mode::kLock);
  Scenario s;
  for (int i = 0; i < 2'000'000 && ctl.state() != target; ++i) {
    const auto obs = cav.observe();
    cav.advance(ctl.update(obs.pdh_V, obs.trans_V));
  }
  for (int i = 0; i < after && ctl.state() == target; ++i) {
    const auto obs = cav.observe();
    cav.advance(ctl.update(obs.pdh_V, obs.trans_V));
  }
  if (ctl.state() != target) return s;
  s.snapshot = std::make_unique<lock::Controller>(ctl);
  for (int i = 0; i < kBatch; ++i) {
    const auto obs = cav.observe();
    s.pdh.push_back(obs.pdh_V);
    s.trans.push_back(obs.trans_V);
    cav.advance(ctl.update(obs.pdh_V, obs.trans_V));
  }
  return s;
}

void run(benchmark::State& st, State target, lock::Strategy strategy, double v, int after = 0) {
  const Scenario s = record(target, strategy, v, after);
  if (!s.snapshot) {
    st.SkipWithError("the acquisition did not reach the state");
    return;
  }
  lock::Controller ctl = *s.snapshot;
  for (auto _ : st) {
    st.PauseTiming();
    ctl = *s.snapshot;
    st.ResumeTiming();
    double sum = 0.0;
    for (int i = 0; i < kBatch; ++i) sum += ctl.update(s.pdh[i], s.trans[i]);
    benchmark::DoNotOptimize(sum);
  }
  st.SetItemsProcessed(st.iterations() * kBatch);
  // Seconds per sample (printed with an SI prefix, e.g. 40n).
  st.counters["per_sample"] =
      benchmark::Counter(static_cast<double>(st.iterations() * kBatch),
                         benchmark::Counter::kIsRate | benchmark::Counter::kInvert);
}

void BM_ControlStepArmed(benchmark::State& st) {
  run(st, State::kArmed, lock::Strategy::kGuided2, 5e-6);
}
void BM_ControlStepReturning(benchmark::State& st) {
  run(st, State::kReturning, lock::Strategy::kGuided2, 5e-6);
}
void BM_ControlStepPulse1(benchmark::State& st) {
  run(st, State::kPulse1, lock::Strategy::kGuided2, 5e-6);
}
void BM_ControlStepPulse2(benchmark::State& st) {
  run(st, State::kPulse2, lock::Strategy::kGuided2, 5e-6);
}
void BM_ControlStepCatching(benchmark::State& st) {
  run(st, State::kCatching, lock::Strategy::kGuided2, 5e-6);
}
void BM_ControlStepLocked(benchmark::State& st) {
  run(st, State::kLocked, lock::Strategy::kGuided2, 5e-6);
}
// 0.2 s into the lock: the calibration line runs and is demodulated, the lock's transmission is
// regressed on the PDH signal (docs/method.md, Section 13).
void BM_ControlStepLockedLine(benchmark::State& st) {
  run(st, State::kLocked, lock::Strategy::kGuided2, 5e-6, 40000);
}
// The model strategy: pulse 1 (its batch holds the Newton plan on the suspension model, made at
// the second passage's measurement) and the glide (the hold command from the model's state).
void BM_ControlStepModelPulse1(benchmark::State& st) {
  run(st, State::kPulse1, lock::Strategy::kModel, 5e-6);
}
void BM_ControlStepModelGlide(benchmark::State& st) {
  run(st, State::kCoasting, lock::Strategy::kModel, 5e-6);
}

BENCHMARK(BM_ControlStepArmed)->Repetitions(5)->ReportAggregatesOnly(true);
BENCHMARK(BM_ControlStepReturning)->Repetitions(5)->ReportAggregatesOnly(true);
BENCHMARK(BM_ControlStepPulse1)->Repetitions(5)->ReportAggregatesOnly(true);
BENCHMARK(BM_ControlStepPulse2)->Repetitions(5)->ReportAggregatesOnly(true);
BENCHMARK(BM_ControlStepCatching)->Repetitions(5)->ReportAggregatesOnly(true);
BENCHMARK(BM_ControlStepLocked)->Repetitions(5)->ReportAggregatesOnly(true);
BENCHMARK(BM_ControlStepLockedLine)->Repetitions(5)->ReportAggregatesOnly(true);
BENCHMARK(BM_ControlStepModelPulse1)->Repetitions(5)->ReportAggregatesOnly(true);
BENCHMARK(BM_ControlStepModelGlide)->Repetitions(5)->ReportAggregatesOnly(true);

}  // namespace
