// Statistics campaigns of docs/method.md Section 6 on the simulated cavity, run with the real
// daemon code: the control core (lock::Controller) inside the real-time loop (rt::Loop, free
// run, run_blocks() on the calling thread) over the simulated backend (rt::SimBackend), with
// the controller configured the way guidelockd configures it (setup::derive_from_backend()).
//
// Every trial is independent: its own backend, loop and controller, its own seed derived from
// the campaign's seed and the trial's index (trial_seed()). Trials run on worker threads and the
// results are stored by index, so a campaign's result does not depend on the thread count.
//
// Why a fresh simulation per trial stands for "30 s of free motion between trials" and "release
// and rest 30 s after each lock" (Section 6): the rest exists so that consecutive trials of one
// long run start from the free-motion statistics, independent of the previous trial. The seismic
// filter starts in its stationary distribution (sim/seismic.hpp) and the actuated part of the
// suspension starts at rest, which is the state 30 s of rest tends to (the 1 Hz pendulum's
// ring-down time Q / (pi f0) is about 3 s at Q = 10). A trial with its own seed therefore starts
// exactly where a 30 s rest would leave it, in distribution, and independent of every other
// trial by construction; simulating the rest would cost 6e6 samples per trial and add nothing.
//
// Times are controller time (sample index / sample rate) from the start of the trial, the
// moment the controller is armed.
//
// Offline code: allocates, spawns threads; never in the daemon.
#pragma once

#include <array>
#include <atomic>
#include <chrono>
#include <cstdint>
#include <exception>
#include <functional>
#include <string>
#include <thread>
#include <vector>

#include "lock/controller.hpp"
#include "lock/servo.hpp"
#include "lock/types.hpp"
#include "rt/options.hpp"
#include "setup/options.hpp"
#include "setup/velocity_calibration.hpp"
#include "sim/cavity_options.hpp"
#include "sim/plant.hpp"
#include "snapshot/taker.hpp"

namespace gl::studies {

// How the controller's velocity estimator (gamma, overall scale) is calibrated for a campaign.
enum class Calibration : std::uint8_t {
  kFit,      // as guidelockd does on the sim backend when [lock] gives neither: fitted with
             // calibrate_velocity() on this cavity (setup::derive_from_backend)
  kNominal,  // the method's published gamma = 1.4, scale 1 (ControllerOptions defaults)
};

struct SetupOptions {
  Calibration calibration = Calibration::kFit;
  // The sweep that reports the estimator's errors with the resulting constants (StudySetup::fit),
  // over the daemon's calibration range.
  double fit_v_min_m_s = 0.5e-6;
  double fit_v_max_m_s = 10e-6;
  int fit_speeds = 16;
  std::uint64_t fit_seed = 1;  // sensing noise of that sweep
};

// Everything a trial runs with. Built once per campaign, shared read-only by the workers.
struct StudySetup {
  sim::CavityOptions cavity;          // the plant every trial starts on
  sim::PlantDrift drift;              // its light level over each trial (none: constant)
  rt::LoopOptions loop;               // free run, no telemetry ring
  lock::ControllerConfig controller;  // as guidelockd derives it, with the calibration below
  Calibration calibration = Calibration::kFit;
  setup::VelocityFit fit;  // the constants the controller runs with and their errors (a sweep)
};

// The daemon's derivation (setup::derive_from_backend: sample rate, output latency, H, T_max,
// actuator gain, and gamma and scale unless kNominal), validated as guidelockd validates it.
// Throws std::invalid_argument if the resulting configuration is invalid.
// `base` is a whole daemon configuration (a guidelockd TOML file); its [lock], [servo] and
// [loop] settings are kept where given, except the pacing and telemetry of free run.
StudySetup make_setup(const setup::Config& base, const SetupOptions& options);
StudySetup make_setup(const sim::CavityOptions& cavity, const SetupOptions& options);

// Seed of trial `index` of a campaign seeded with `base` (splitmix64 of both: distinct,
// well-mixed streams for neighbouring indices and bases).
std::uint64_t trial_seed(std::uint64_t base, std::uint64_t index) noexcept;

using AbortCounts = std::array<std::uint64_t, lock::kAbortReasonCount>;

// Full-rate snapshots of a study's attempts, as guidelockd writes them (snapshot/): one HDF5
// file per attempt the filter picks, named STRATEGY-seedSEED-attempt-aN.h5 (the trial's seed,
// as the JSON lists it), the window the daemon's defaults take around the attempt's end. The
// trial's results do not depend on them.
struct StudySnapshots {
  std::string dir;  // empty: none
  snapshot::AttemptFilter which = snapshot::AttemptFilter::kAll;
};

// --- the deceleration test (Section 6, mode decel) ------------------------------------------

struct DecelOptions {
  lock::Strategy strategy = lock::Strategy::kGuided2;  // guided1 or guided2
  double ratio = 0.1;                                  // D
  double max_time_s = 60.0;  // simulated time limit of one trial: no measurement -> timeout
  StudySnapshots snapshots;
};

struct DecelTrial {
  std::size_t index = 0;
  std::uint64_t seed = 0;
  bool measured = false;       // false: no terminal velocity within max_time_s
  lock::AttemptRecord record;  // the measured attempt (v2_m_s is the plan's v0)
  // The simulator's truth at the passages of the measured attempt, in the same sign convention
  // as the record (signed velocities; a0 in the plan's frame, positive along the departure
  // from the second passage, as lock::plan_pulses uses it).
  double v1_true_m_s = lock::AttemptRecord::kNaN;   // velocity at the first passage
  double v0_true_m_s = lock::AttemptRecord::kNaN;   // velocity at the second passage
  double vd_true_m_s = lock::AttemptRecord::kNaN;   // velocity at the terminal passage
  double a0_true_m_s2 = lock::AttemptRecord::kNaN;  // own acceleration, mean over tau1
  // Detected minus true crossing time at the first and second passages [s]: the lag of the
  // passage detector (optical build-up, detector bandwidth) that no part of the plan sees.
  double lag1_s = lock::AttemptRecord::kNaN;
  double lag2_s = lock::AttemptRecord::kNaN;
  std::uint32_t attempts =
      0;                   // attempts in the trial (sequences started), the measured one included
  AbortCounts aborts{};    // aborted attempts by reason
  AbortCounts declined{};  // declined passages by reason (no sequence started)
  double sim_time_s = 0.0;

  double ratio() const noexcept { return record.vd_m_s / record.v2_m_s; }  // signed, -D ideal
  double ratio_true() const noexcept { return vd_true_m_s / v0_true_m_s; }
};

// One trial: arm in decel mode, run until the terminal velocity of one attempt is measured.
DecelTrial run_decel_trial(const StudySetup& setup, const DecelOptions& options,
                           std::uint64_t seed);

struct DecelSummary {
  std::size_t n = 0;  // measured trials
  std::size_t n_timeout = 0;
  double mean_abs_v0_m_s = 0.0;
  double mean_ratio = 0.0;  // of the signed ratio v_d / v0 (measured by the daemon)
  double std_ratio = 0.0;   // sample standard deviation
  double median_abs_ratio = 0.0;
  std::size_t n_below_1um_s = 0;  // |v_d| < 1 um/s
  std::size_t n_below_2um_s = 0;  // |v_d| < 2 um/s
  double mean_ratio_true = 0.0;   // the same from the simulator's truth
  double std_ratio_true = 0.0;
  double median_abs_ratio_true = 0.0;
  std::size_t n_reversed = 0;  // ratio < 0: came back through the resonance as requested
  std::uint64_t attempts = 0;
  AbortCounts aborts{};
  AbortCounts declined{};
};

DecelSummary summarize(const std::vector<DecelTrial>& trials);

// --- the acquisition campaign (Section 6, mode lock) -----------------------------------------

struct LockOptions {
  lock::Strategy strategy = lock::Strategy::kGuided2;
  double ratio = 0.1;
  double max_time_s = 300.0;  // simulated time limit of one lock: not locked -> timeout
  StudySnapshots snapshots;
};

// The method's count: an attempt is a guided-lock sequence started (past the first passage's
// measurement), or for strategy none a servo engagement; a passage declined before its sequence
// starts (too fast, unmeasurable, a sequence that cannot fit max_sequence_s) is no attempt.
struct LockTrial {
  std::size_t index = 0;
  std::uint64_t seed = 0;
  bool locked = false;
  std::uint32_t attempts = 0;                         // attempts until the success, inclusive
  std::uint64_t passages = 0;                         // resonance passages seen until the lock
  double time_to_lock_s = lock::AttemptRecord::kNaN;  // arm to success criterion met
  lock::AttemptRecord record;                         // the successful attempt
  AbortCounts aborts{};
  AbortCounts declined{};
  double sim_time_s = 0.0;
};

// One lock: arm in lock mode, run (the controller re-arms after every failure) until the
// success criterion is met.
LockTrial run_lock_trial(const StudySetup& setup, const LockOptions& options, std::uint64_t seed);

struct LockSummary {
  std::size_t locks = 0;  // locks achieved
  std::size_t n_timeout = 0;
  double mean_attempts = 0.0;
  double median_attempts = 0.0;
  double first_attempt_fraction = 0.0;  // of the locks achieved
  double mean_passages = 0.0;           // passages seen until the lock, mean over the locks
  double median_time_to_lock_s = 0.0;
  double p95_time_to_lock_s = 0.0;
  std::uint64_t attempts = 0;
  AbortCounts aborts{};
  AbortCounts declined{};
};

LockSummary summarize(const std::vector<LockTrial>& trials);

// --- running trials ------------------------------------------------------------------------

struct RunOptions {
  int threads = 0;       // 0: std::thread::hardware_concurrency()
  bool progress = true;  // a progress bar on stderr, only when it is a terminal
  std::string label;     // shown in the progress bar
};

// Progress bar on stderr (when it is a terminal): `done` of `total`, redrawn by the caller's
// thread while the workers run.
void show_progress(const std::string& label, std::size_t done, std::size_t total, bool final);
bool stderr_is_terminal() noexcept;
int worker_count(int requested, std::size_t trials) noexcept;

// Runs trial(i) for i in [0, n) on worker threads; results in index order. `trial` must be
// thread-safe (each call builds its own simulation). Exceptions in a trial are rethrown here.
template <class R>
std::vector<R> run_trials(std::size_t n, const std::function<R(std::size_t)>& trial,
                          const RunOptions& options) {
  std::vector<R> results(n);
  std::atomic<std::size_t> next{0};
  std::atomic<std::size_t> done{0};
  std::exception_ptr error;
  std::atomic<bool> failed{false};
  const int workers = worker_count(options.threads, n);
  auto work = [&]() {
    for (;;) {
      const std::size_t i = next.fetch_add(1);
      if (i >= n || failed.load()) return;
      try {
        results[i] = trial(i);
      } catch (...) {
        if (!failed.exchange(true)) error = std::current_exception();
        return;
      }
      done.fetch_add(1);
    }
  };
  std::vector<std::thread> pool;
  for (int w = 0; w < workers; ++w) pool.emplace_back(work);
  const bool bar = options.progress && stderr_is_terminal();
  if (bar) {
    while (done.load() < n && !failed.load()) {
      show_progress(options.label, done.load(), n, false);
      std::this_thread::sleep_for(std::chrono::milliseconds(200));
    }
  }
  for (auto& t : pool) t.join();
  if (bar) show_progress(options.label, done.load(), n, true);
  if (error) std::rethrow_exception(error);
  return results;
}

}  // namespace gl::studies
