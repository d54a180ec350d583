#include "studies/campaign.hpp"

#include <unistd.h>

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <optional>
#include <stdexcept>
#include <utility>

#include <fmt/format.h>

#include "config/version.hpp"
#include "rt/loop.hpp"
#include "rt/sim/sim_backend.hpp"
#include "setup/config.hpp"
#include "setup/pipeline.hpp"
#include "sim/rng.hpp"
#include "studies/statistics.hpp"

namespace gl::studies {
namespace {

constexpr std::int64_t kChunkBlocks = 50;  // blocks run between record checks (5 ms at defaults)

// The simulator's true resonance crossings, recorded by the backend's step observer.
//
// Timing: SimBackend::read_block() steps the cavity once per frame and the frame it returns
// samples the cavity at the instant of that step's truth (sim::Cavity::step: the ADC has no
// delay, the DAC one sample). The loop hands frame k of the run to the controller as its sample
// k, so truth step k (0-based) is controller sample k, and a crossing between truth steps k-1
// and k at fraction f is at controller time (k - 1 + f) / fs, the clock of AttemptRecord.
class TruthCrossings {
 public:
  struct Crossing {
    double t_sample = 0.0;     // controller sample index, fractional
    double v_m_s = 0.0;        // length velocity at the crossing (linear interpolation)
    double own_impulse = 0.0;  // integral of the own acceleration since the start [m/s]
  };

  explicit TruthCrossings(double wrap_guard_m, double dt_s) : guard_(wrap_guard_m), dt_(dt_s) {}

  void observe(const sim::Truth& t) {
    const double own = impulse_ + t.a_own_m_s2 * dt_;
    if (k_ > 0 && (x_prev_ < 0.0) != (t.x_m < 0.0) && std::fabs(t.x_m - x_prev_) < guard_) {
      // A sign change of x_m away from its wrap at +-lambda/4: a resonance crossing.
      const double f = x_prev_ / (x_prev_ - t.x_m);
      crossings_.push_back({static_cast<double>(k_ - 1) + f, v_prev_ + f * (t.v_m_s - v_prev_),
                            impulse_ + f * (own - impulse_)});
    }
    x_prev_ = t.x_m;
    v_prev_ = t.v_m_s;
    impulse_ = own;
    ++k_;
  }

  // The crossing in direction `dir` (+1/-1) nearest to `t_sample`, within `max_dist` samples.
  const Crossing* nearest(double t_sample, int dir, double max_dist) const {
    const Crossing* best = nullptr;
    for (const auto& c : crossings_) {
      if ((c.v_m_s > 0.0 ? 1 : -1) != dir) continue;
      const double d = std::fabs(c.t_sample - t_sample);
      if (d <= max_dist && (best == nullptr || d < std::fabs(best->t_sample - t_sample))) best = &c;
    }
    return best;
  }

  // The last crossing in direction `dir` at or before `t_sample`.
  const Crossing* last_before(double t_sample, int dir) const {
    for (auto it = crossings_.rbegin(); it != crossings_.rend(); ++it) {
      if (it->t_sample <= t_sample && (it->v_m_s > 0.0 ? 1 : -1) == dir) return &*it;
    }
    return nullptr;
  }

 private:
  double guard_;
  double dt_;
  std::int64_t k_ = 0;
  double x_prev_ = 0.0, v_prev_ = 0.0, impulse_ = 0.0;
  std::vector<Crossing> crossings_;
};

int sign_of(double v) { return v > 0.0 ? 1 : -1; }

void mean_std(const std::vector<double>& v, double& mean, double& sd) {
  mean = sd = std::nan("");
  if (v.empty()) return;
  double s = 0.0;
  for (double x : v) s += x;
  mean = s / static_cast<double>(v.size());
  if (v.size() < 2) return;
  double ss = 0.0;
  for (double x : v) ss += (x - mean) * (x - mean);
  sd = std::sqrt(ss / static_cast<double>(v.size() - 1));
}

// Arms the controller of a fresh loop; throws if the controller refuses.
void arm(rt::Loop& loop, lock::Strategy strategy, double ratio, lock::Mode mode) {
  const lock::CommandStatus s = loop.controller().arm(strategy, ratio, mode);
  if (s != lock::CommandStatus::kOk) {
    throw std::invalid_argument(fmt::format("arm {} {} D={:g}: {}", lock::to_string(strategy),
                                            lock::to_string(mode), ratio, lock::to_string(s)));
  }
}

std::int64_t max_blocks(const StudySetup& s, double max_time_s) {
  return static_cast<std::int64_t>(
      std::ceil(max_time_s * s.controller.options.sample_rate_hz / s.loop.block_size));
}

// A trial's snapshots (StudySnapshots): the loop's history, a taker fed with the trial's
// records, and the blocks run after the trial's end until the last window is complete.
class TrialSnapshots {
 public:
  // The loop options the trial's loop must be built with (history on when snapshots are).
  static rt::LoopOptions loop_options(const StudySetup& s, const StudySnapshots& o) {
    rt::LoopOptions lo = s.loop;
    if (!o.dir.empty()) {
      lo.history_samples =
          snapshot::history_samples(taker_options(o, ""), s.controller.options.sample_rate_hz);
    }
    return lo;
  }

  TrialSnapshots(const StudySetup& s, const StudySnapshots& o, rt::Loop& loop,
                 lock::Strategy strategy, std::uint64_t seed)
      : loop_(loop) {
    if (o.dir.empty()) return;
    taker_.emplace(loop.history(), s.controller.options.sample_rate_hz,
                   taker_options(o, fmt::format("{}-seed{}", lock::to_string(strategy), seed)));
    context_.cavity = "sim";
    context_.backend = "sim";
    context_.version = version_line("guidelock-sim");
    context_.source = "guidelock-sim";
    context_.param_revision = s.controller.revision;
    for (const auto& p : lock::controller_params())
      context_.parameters.push_back({fmt::format("lock.{}", p.key),
                                     get_param(s.controller.options, p), std::string(p.unit),
                                     "study"});
    for (const auto& p : lock::servo_params())
      context_.parameters.push_back({fmt::format("servo.{}", p.key),
                                     get_param(s.controller.servo.options, p), std::string(p.unit),
                                     "study"});
  }

  void on_record(const lock::AttemptRecord& r) {
    if (!taker_) return;
    if (auto e = taker_->event_for(r)) {
      e->context = context_;
      taker_->add(std::move(*e));
    }
  }
  void poll() {
    if (taker_) check(taker_->poll());
  }
  // After the trial: the blocks that complete the last windows (the results are taken already).
  void finish() {
    if (!taker_) return;
    for (int i = 0; i < 100000 && taker_->pending() > 0; ++i) {
      if (loop_.run_blocks(kChunkBlocks) == 0) break;
      poll();
    }
  }

 private:
  static snapshot::TakerOptions taker_options(const StudySnapshots& o, std::string prefix) {
    snapshot::TakerOptions t;
    t.attempts = o.which;
    t.lock_loss = false;
    t.fault = false;
    t.store.dir = o.dir;
    t.store.max_files = 1000000;
    t.store.max_bytes = std::int64_t{1} << 40;
    t.store.remove_parts = false;  // the other trials write there at the same time
    t.id_prefix = std::move(prefix);
    return t;
  }
  static void check(const std::vector<snapshot::Done>& done) {
    for (const auto& d : done) {
      if (!d.ok) throw std::runtime_error("snapshot " + d.id + ": " + d.error);
    }
  }

  rt::Loop& loop_;
  std::optional<snapshot::Taker> taker_;
  snapshot::Context context_;
};

}  // namespace

StudySetup make_setup(const sim::CavityOptions& cavity, const SetupOptions& options) {
  setup::Config c;
  c.sim = cavity;
  return make_setup(c, options);
}

StudySetup make_setup(const setup::Config& base, const SetupOptions& options) {
  setup::Config c = base;
  const sim::CavityOptions& cavity = c.sim;
  c.loop.pacing = rt::Pacing::kFreeRun;
  c.loop.telemetry_decimation = 0;  // nobody reads the telemetry ring offline
  if (options.calibration == Calibration::kNominal) {
    // As a [lock] section giving both would: the daemon then keeps them instead of fitting.
    c.lock.gamma = lock::ControllerOptions{}.gamma;
    c.lock.velocity_scale = lock::ControllerOptions{}.velocity_scale;
    c.lock_keys_given.push_back("gamma");
    c.lock_keys_given.push_back("velocity_scale");
  }
  // The daemon's pipeline on its sim backend (kFit: the daemon's own calibrate_velocity() fit):
  // a study runs the simulated cavity whatever backend the file names.
  c.daemon.backend = std::string(rt::SimBackend::kName);
  setup::BuildOptions bo;
  bo.backend_seed = options.fit_seed;
  setup::Built built = setup::build(c, bo);  // ConfigException: an invalid_argument listing all
  c = built.config;

  StudySetup s;
  s.cavity = cavity;
  s.calibration = options.calibration;
  s.loop = c.loop;
  s.controller = built.controller;
  // The estimator's errors with the constants the controller runs with.
  s.fit.gamma = c.lock.gamma;
  s.fit.scale = c.lock.velocity_scale;
  s.fit.rows = setup::velocity_sweep(
      cavity, c.lock,
      setup::log_space(options.fit_v_min_m_s, options.fit_v_max_m_s, options.fit_speeds),
      options.fit_seed);
  double ss = 0.0;
  for (const auto& r : s.fit.rows) {
    const double e = r.v_corrected_m_s / r.v_true_m_s - 1.0;
    ss += e * e;
    s.fit.max_abs_error = std::max(s.fit.max_abs_error, std::fabs(e));
  }
  s.fit.rms_error = std::sqrt(ss / static_cast<double>(s.fit.rows.size()));
  return s;
}

std::uint64_t trial_seed(std::uint64_t base, std::uint64_t index) noexcept {
  std::uint64_t s = base;
  const std::uint64_t a = sim::splitmix64(s);
  std::uint64_t t = a ^ (index * 0xD1B54A32D192ED03ULL);
  return sim::splitmix64(t);
}

// --- decel -----------------------------------------------------------------------------------

DecelTrial run_decel_trial(const StudySetup& setup, const DecelOptions& options,
                           std::uint64_t seed) {
  if (options.strategy == lock::Strategy::kNone) {
    throw std::invalid_argument("decel: strategy none has no deceleration; use guided1 or guided2");
  }
  DecelTrial out;
  out.seed = seed;
  rt::SimBackend backend(sim::Plant{setup.cavity, setup.drift}, seed);
  const double fs = setup.controller.options.sample_rate_hz;
  TruthCrossings truth(setup.cavity.wavelength_m / 8.0, 1.0 / fs);
  backend.set_step_observer(
      [&truth](const sim::Truth& t, const rt::AdcFrame&, std::int16_t) { truth.observe(t); });
  rt::Loop loop(TrialSnapshots::loop_options(setup, options.snapshots), setup.controller, backend);
  TrialSnapshots snapshots(setup, options.snapshots, loop, options.strategy, seed);
  arm(loop, options.strategy, options.ratio, lock::Mode::kDecel);

  const std::int64_t limit = max_blocks(setup, options.max_time_s);
  std::int64_t blocks = 0;
  lock::AttemptRecord r;
  while (!out.measured && blocks < limit) {
    blocks += loop.run_blocks(std::min(kChunkBlocks, limit - blocks));
    snapshots.poll();
    while (!out.measured && loop.rings().records.pop_outside_rt(r)) {
      snapshots.on_record(r);
      if (r.outcome == lock::Outcome::kDeclined) {
        ++out.declined[static_cast<std::size_t>(r.reason)];
        continue;
      }
      ++out.attempts;
      if (r.outcome == lock::Outcome::kDecelMeasured) {
        out.measured = true;
        out.record = r;
      } else {
        ++out.aborts[static_cast<std::size_t>(r.reason)];
      }
    }
  }
  out.sim_time_s = static_cast<double>(blocks * setup.loop.block_size) / fs;
  if (!out.measured) {
    snapshots.finish();
    return out;
  }

  // Truth at the measured attempt's passages (see TruthCrossings for the clock).
  const lock::AttemptRecord& m = out.record;
  const int dir1 = sign_of(m.v1_m_s);
  const int dir2 = sign_of(m.v2_m_s);
  const double window = setup.controller.options.crossing_holdoff_s * fs;
  const auto* c1 = truth.nearest(m.t_start_s * fs, dir1, window);
  const auto* c2 = truth.nearest(m.t_second_s * fs, dir2, window);
  const auto* cd = truth.last_before(m.t_end_s * fs, -dir2);
  if (c1 != nullptr) {
    out.v1_true_m_s = c1->v_m_s;
    out.lag1_s = (m.t_start_s * fs - c1->t_sample) / fs;
  }
  if (c2 != nullptr) {
    out.v0_true_m_s = c2->v_m_s;
    out.lag2_s = (m.t_second_s * fs - c2->t_sample) / fs;
  }
  if (cd != nullptr && cd->t_sample > m.t_second_s * fs) out.vd_true_m_s = cd->v_m_s;
  if (c1 != nullptr && c2 != nullptr && c2->t_sample > c1->t_sample) {
    const double mean_own =
        (c2->own_impulse - c1->own_impulse) * fs / (c2->t_sample - c1->t_sample);
    out.a0_true_m_s2 = mean_own * dir2;  // positive along the departure from the 2nd passage
  }
  snapshots.finish();  // after the truth: its crossings are the trial's, not these blocks'
  return out;
}

DecelSummary summarize(const std::vector<DecelTrial>& trials) {
  DecelSummary s;
  std::vector<double> ratio, ratio_true, abs_ratio, abs_ratio_true;
  double sum_v0 = 0.0;
  for (const auto& t : trials) {
    s.attempts += t.attempts;
    for (std::size_t i = 0; i < s.aborts.size(); ++i) s.aborts[i] += t.aborts[i];
    for (std::size_t i = 0; i < s.declined.size(); ++i) s.declined[i] += t.declined[i];
    if (!t.measured) {
      ++s.n_timeout;
      continue;
    }
    ++s.n;
    sum_v0 += std::fabs(t.record.v2_m_s);
    ratio.push_back(t.ratio());
    abs_ratio.push_back(std::fabs(t.ratio()));
    if (t.ratio() < 0.0) ++s.n_reversed;
    if (std::fabs(t.record.vd_m_s) < 1e-6) ++s.n_below_1um_s;
    if (std::fabs(t.record.vd_m_s) < 2e-6) ++s.n_below_2um_s;
    if (std::isfinite(t.ratio_true())) {
      ratio_true.push_back(t.ratio_true());
      abs_ratio_true.push_back(std::fabs(t.ratio_true()));
    }
  }
  s.mean_abs_v0_m_s = s.n > 0 ? sum_v0 / static_cast<double>(s.n) : std::nan("");
  mean_std(ratio, s.mean_ratio, s.std_ratio);
  mean_std(ratio_true, s.mean_ratio_true, s.std_ratio_true);
  s.median_abs_ratio = median(abs_ratio);
  s.median_abs_ratio_true = median(abs_ratio_true);
  return s;
}

// --- lock ------------------------------------------------------------------------------------

LockTrial run_lock_trial(const StudySetup& setup, const LockOptions& options, std::uint64_t seed) {
  LockTrial out;
  out.seed = seed;
  rt::SimBackend backend(sim::Plant{setup.cavity, setup.drift}, seed);
  rt::Loop loop(TrialSnapshots::loop_options(setup, options.snapshots), setup.controller, backend);
  TrialSnapshots snapshots(setup, options.snapshots, loop, options.strategy, seed);
  arm(loop, options.strategy, options.ratio, lock::Mode::kLock);
  const double fs = setup.controller.options.sample_rate_hz;
  const std::int64_t limit = max_blocks(setup, options.max_time_s);
  std::int64_t blocks = 0;
  lock::AttemptRecord r;
  while (!out.locked && blocks < limit) {
    blocks += loop.run_blocks(std::min(kChunkBlocks, limit - blocks));
    snapshots.poll();
    while (!out.locked && loop.rings().records.pop_outside_rt(r)) {
      snapshots.on_record(r);
      if (r.outcome == lock::Outcome::kDeclined) {
        ++out.declined[static_cast<std::size_t>(r.reason)];
        continue;
      }
      ++out.attempts;
      if (r.outcome == lock::Outcome::kLocked) {
        out.locked = true;
        out.record = r;
        out.time_to_lock_s = r.t_end_s;
        // Locked at the end of the chunk: no passage since the success.
        out.passages = loop.status().counters.passages;
      } else {
        ++out.aborts[static_cast<std::size_t>(r.reason)];
      }
    }
  }
  out.sim_time_s = static_cast<double>(blocks * setup.loop.block_size) / fs;
  snapshots.finish();
  return out;
}

LockSummary summarize(const std::vector<LockTrial>& trials) {
  LockSummary s;
  std::vector<double> times, attempts;
  double sum_attempts = 0.0, sum_passages = 0.0;
  std::size_t first = 0;
  for (const auto& t : trials) {
    s.attempts += t.attempts;
    for (std::size_t i = 0; i < s.aborts.size(); ++i) s.aborts[i] += t.aborts[i];
    for (std::size_t i = 0; i < s.declined.size(); ++i) s.declined[i] += t.declined[i];
    if (!t.locked) {
      ++s.n_timeout;
      continue;
    }
    ++s.locks;
    sum_attempts += t.attempts;
    sum_passages += static_cast<double>(t.passages);
    if (t.attempts == 1) ++first;
    times.push_back(t.time_to_lock_s);
    attempts.push_back(t.attempts);
  }
  const double n = static_cast<double>(s.locks);
  s.mean_attempts = s.locks > 0 ? sum_attempts / n : std::nan("");
  s.first_attempt_fraction = s.locks > 0 ? static_cast<double>(first) / n : std::nan("");
  s.mean_passages = s.locks > 0 ? sum_passages / n : std::nan("");
  s.median_time_to_lock_s = median(times);
  s.p95_time_to_lock_s = quantile(times, 0.95);
  s.median_attempts = median(attempts);
  return s;
}

// --- running ---------------------------------------------------------------------------------

bool stderr_is_terminal() noexcept { return isatty(STDERR_FILENO) == 1; }

int worker_count(int requested, std::size_t trials) noexcept {
  int w = requested > 0 ? requested : static_cast<int>(std::thread::hardware_concurrency());
  w = std::max(w, 1);
  return static_cast<int>(
      std::min<std::size_t>(static_cast<std::size_t>(w), std::max<std::size_t>(trials, 1)));
}

void show_progress(const std::string& label, std::size_t done, std::size_t total, bool final) {
  constexpr int kWidth = 40;
  const double f = total > 0 ? static_cast<double>(done) / static_cast<double>(total) : 1.0;
  const int fill = static_cast<int>(f * kWidth);
  std::string bar(static_cast<std::size_t>(fill), '#');
  bar.resize(kWidth, '.');
  std::fprintf(stderr, "\r%s [%s] %zu/%zu", label.c_str(), bar.c_str(), done, total);
  if (final) std::fputc('\n', stderr);
  std::fflush(stderr);
}

}  // namespace gl::studies
