// End to end through the real loop: the simulated cavity (seismic free motion, time-domain
// optics, converters) on the simulated backend, the loop in synchronous free run, the controller
// armed with guided2 at D = 0.1. The test expects a lock record within a bounded simulated time
// and then checks that the cavity really is held on resonance (ground truth, not the
// controller's belief). The controller is configured as the daemon configures itself on the
// sim backend (tests/unit/support/daemon_config.hpp).
#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <functional>
#include <memory>
#include <span>
#include <utility>
#include <vector>

#include "rt/loop.hpp"
#include "rt/sim/sim_backend.hpp"
#include "tests/unit/support/daemon_config.hpp"

namespace gl::rt {
namespace {

constexpr std::uint64_t kSeed = 12345;
constexpr double kMaxSimSeconds = 60.0;
constexpr double kRatio = 0.1;

TEST(Acquisition, Guided2LocksTheSimulatedCavityThroughTheRealLoop) {
  SimBackend backend(sim::CavityOptions{}, kSeed);
  LoopOptions lo;
  lo.pacing = Pacing::kFreeRun;
  lo.telemetry_decimation = 0;
  const lock::ControllerConfig config = testing::controller_as_daemon(backend, lo);
  const lock::ControllerOptions& co = config.options;
  auto loop = std::make_unique<Loop>(lo, config, backend);
  ASSERT_EQ(loop->controller().arm(lock::Strategy::kGuided2, kRatio, lock::Mode::kLock),
            lock::CommandStatus::kOk);

  std::vector<lock::AttemptRecord> records;
  const auto blocks = static_cast<std::int64_t>(kMaxSimSeconds * co.sample_rate_hz / lo.block_size);
  const bool locked = loop->run_until(
      [&](Loop& l) {
        lock::AttemptRecord r;
        bool got = false;
        while (l.rings().records.pop_outside_rt(r)) {
          records.push_back(r);
          got |= r.outcome == lock::Outcome::kLocked;
        }
        return got;
      },
      blocks);

  std::string history;
  for (const auto& r : records) {
    history += fmt::format("\n  attempt {}: {} ({}) v1={:.2f} um/s v2={:.2f} um/s a0={:.1f} um/s^2",
                           r.attempt, lock::to_string(r.outcome), lock::to_string(r.reason),
                           r.v1_m_s * 1e6, r.v2_m_s * 1e6, r.a0_m_s2 * 1e6);
  }
  ASSERT_TRUE(locked) << "no lock within " << kMaxSimSeconds << " s simulated (seed " << kSeed
                      << "), " << records.size() << " attempts:" << history;
  EXPECT_EQ(records.back().strategy, lock::Strategy::kGuided2);
  RecordProperty("attempts", static_cast<int>(records.size()));
  RecordProperty("lock_time_s", fmt::format("{:.3f}", loop->controller().time_s()));
  std::printf("locked at t = %.3f s (simulated) after %zu attempt(s):%s\n",
              loop->controller().time_s(), records.size(), history.c_str());

  // Held: 50 ms later the cavity is still within a small fraction of a line width (1.06 nm).
  loop->run_blocks(static_cast<std::int64_t>(0.05 * co.sample_rate_hz / lo.block_size));
  EXPECT_EQ(loop->controller().state(), lock::State::kLocked) << "seed " << kSeed;
  EXPECT_LT(std::fabs(backend.cavity().truth().x_m), 0.1e-9) << "seed " << kSeed;
}

// The simulated backend, with the gap policy of the latest block the loop wrote.
class GapRecorder final : public Backend {
 public:
  explicit GapRecorder(SimBackend& inner) : inner_(inner) {}
  void configure(int block_size) override { inner_.configure(block_size); }
  BackendInfo info() const noexcept override { return inner_.info(); }
  BackendStatus start() noexcept override { return inner_.start(); }
  BackendStatus read_block(std::span<AdcFrame> frames) noexcept override {
    return inner_.read_block(frames);
  }
  BackendStatus write_block(std::span<const std::int16_t> dac, GapPolicy gap) noexcept override {
    last = gap;
    if (on_write) on_write(gap);
    return inner_.write_block(dac, gap);
  }
  BackendStatus stop() noexcept override { return inner_.stop(); }
  BackendHealth health() const noexcept override { return inner_.health(); }

  GapPolicy last = GapPolicy::kZero;
  std::function<void(GapPolicy)> on_write;  // called for every block written, if set

 private:
  SimBackend& inner_;
};

// The loop of the rigs below, as the daemon configures it over `cavity` (reached through
// `device`, which may wrap it), in synchronous free run with a 20 ms stop ramp, armed with
// guided2; and the bound on its acquisition in blocks.
struct ArmedLoop {
  std::unique_ptr<Loop> loop;
  std::int64_t max_blocks = 0;
};
ArmedLoop arm_guided2(const SimBackend& cavity, Backend& device, LoopOptions& lo) {
  lo.pacing = Pacing::kFreeRun;
  lo.telemetry_decimation = 0;
  lo.ramp_down_s = 0.02;
  const lock::ControllerConfig config = testing::controller_as_daemon(cavity, lo);
  const lock::ControllerOptions& co = config.options;
  auto loop = std::make_unique<Loop>(lo, config, device);
  loop->controller().arm(lock::Strategy::kGuided2, kRatio, lock::Mode::kLock);
  return {std::move(loop),
          static_cast<std::int64_t>(kMaxSimSeconds * co.sample_rate_hz / lo.block_size)};
}

// A loop over the simulated cavity behind a GapRecorder, run through a guided2 acquisition to
// 10 ms into the lock, checking every block's gap policy against the state it ends in.
struct GapRig {
  SimBackend cavity{sim::CavityOptions{}, kSeed};
  GapRecorder backend{cavity};
  LoopOptions lo;
  std::unique_ptr<Loop> loop;
  std::int64_t held = 0, pulses = 0, wrong = 0, locked_blocks = 0;

  GapRig() {
    ArmedLoop a = arm_guided2(cavity, backend, lo);
    loop = std::move(a.loop);
    loop->run_until(
        [&](Loop& l) {
          const lock::State s = l.controller().state();
          const bool servo = s == lock::State::kCatching || s == lock::State::kLocked;
          const bool pulse = s == lock::State::kPulse1 || s == lock::State::kPulse2;
          if ((backend.last == GapPolicy::kHold) != servo) ++wrong;
          held += backend.last == GapPolicy::kHold ? 1 : 0;
          pulses += pulse ? 1 : 0;
          locked_blocks += s == lock::State::kLocked ? 1 : 0;
          return locked_blocks >= 100;  // 10 ms into the lock
        },
        a.max_blocks);
  }
};

// A device may hold a block's last value over a gap after it (a late block on the DSK link)
// only while the linear servo drives: catching and locked. Pulses, the coasting and armed
// zeros, and everything after a fault are zero over a gap.
TEST(Acquisition, OnlyTheServosDriveMayBeHeldOverALinkGap) {
  GapRig r;
  ASSERT_GE(r.locked_blocks, 100) << "no lock within " << kMaxSimSeconds << " s (seed " << kSeed
                                  << ")";
  EXPECT_EQ(r.wrong, 0) << "blocks whose gap policy does not follow the state";
  EXPECT_GE(r.held, 100);
  EXPECT_GT(r.pulses, 0);

  Command fault;
  fault.kind = CommandKind::kFault;
  ASSERT_TRUE(r.loop->rings().commands.push_to_rt(fault));
  for (int i = 0; i < 100; ++i) {
    r.loop->run_blocks(1);
    ASSERT_EQ(r.backend.last, GapPolicy::kZero) << "held after a fault, block " << i;
  }
}

// The stop ramp from a live lock is not held over a gap either: the controller is still locked
// while its command is scaled down, so only the ramp tells.
TEST(Acquisition, TheStopRampFromALockIsNeverHeld) {
  GapRig r;
  ASSERT_GE(r.locked_blocks, 100) << "no lock within " << kMaxSimSeconds << " s (seed " << kSeed
                                  << ")";
  std::int64_t ramp_blocks = 0, held = 0;
  r.backend.on_write = [&](GapPolicy g) {
    ++ramp_blocks;
    held += g == GapPolicy::kHold ? 1 : 0;
  };
  r.loop->ramp_down_and_stop();
  EXPECT_GE(ramp_blocks, 40) << "the 20 ms ramp is 40 blocks";
  EXPECT_EQ(held, 0) << "ramp blocks sent as held";
}

// A loop over the simulated cavity, locked (guided2), with every sample's command recorded.
struct LockedRig {
  SimBackend backend{sim::CavityOptions{}, kSeed};
  LoopOptions lo;
  std::unique_ptr<Loop> loop;
  std::vector<double> out_V;  // the command of every sample since the hook was set
  bool locked = false;

  LockedRig() {
    ArmedLoop a = arm_guided2(backend, backend, lo);
    loop = std::move(a.loop);
    locked = loop->run_until([](Loop& l) { return l.controller().state() == lock::State::kLocked; },
                             a.max_blocks);
    // 20 ms into the lock: the servo holds the cavity with a live command.
    loop->run_blocks(
        static_cast<std::int64_t>(0.02 * backend.info().sample_rate_hz / lo.block_size));
    loop->set_sample_hook([this](const TelemetryFrame& f) { out_V.push_back(f.out_V); });
  }

  // Runs 10 more blocks and returns the largest |command| of every sample recorded so far:
  // what a fault or a stop must take away.
  double live_command() {
    loop->run_blocks(10);
    double m = 0.0;
    for (double v : out_V) m = std::max(m, std::fabs(v));
    return m;
  }
};

// The output is never left driven by a fault: from the sample the fault is taken on, every
// command is exactly zero (here while the servo was holding a lock with a live command).
TEST(Acquisition, AFaultWhileLockedZeroesTheOutputAtOnce) {
  LockedRig r;
  ASSERT_TRUE(r.locked) << "no lock within " << kMaxSimSeconds << " s (seed " << kSeed << ")";
  ASSERT_GT(r.live_command(), 1e-4)
      << "the locked servo's command was already zero: nothing to test";
  Command fault;
  fault.kind = CommandKind::kFault;
  ASSERT_TRUE(r.loop->rings().commands.push_to_rt(fault));
  r.out_V.clear();
  r.loop->run_blocks(500);  // 50 ms
  ASSERT_EQ(r.out_V.size(), 500U * static_cast<std::size_t>(r.lo.block_size));
  for (std::size_t i = 0; i < r.out_V.size(); ++i) ASSERT_EQ(r.out_V[i], 0.0) << "sample " << i;
  EXPECT_TRUE(r.loop->status().safe_state);
}

// Stopping while locked ramps the live command down over ramp_down_s, then holds zero.
TEST(Acquisition, StopWhileLockedRampsTheCommandToZero) {
  LockedRig r;
  ASSERT_TRUE(r.locked) << "no lock within " << kMaxSimSeconds << " s (seed " << kSeed << ")";
  ASSERT_GT(r.live_command(), 1e-4)
      << "the locked servo's command was already zero: nothing to test";
  r.out_V.clear();
  r.loop->ramp_down_and_stop();
  const double ramp_samples = r.lo.ramp_down_s * r.backend.info().sample_rate_hz;
  ASSERT_GE(static_cast<double>(r.out_V.size()), ramp_samples);
  // The command is the controller's scaled by a factor falling linearly to zero over the ramp:
  // whatever the servo asks as the cavity is let go, sample i is within (1 - (i+1)/N) of the
  // output limit, and the ramp ends at exactly zero.
  const double limit = r.loop->controller().config().options.output_limit_V;
  for (std::size_t i = 0; i < r.out_V.size(); ++i) {
    const double envelope = std::max(0.0, 1.0 - static_cast<double>(i + 1) / ramp_samples);
    ASSERT_LE(std::fabs(r.out_V[i]), envelope * limit + 1e-9) << "sample " << i;
  }
  EXPECT_EQ(r.out_V.back(), 0.0);
  EXPECT_FALSE(r.loop->controller().armed());
}

// A plant whose light level and detectors the controller does not know (the transmission
// detector x0.75, the PDH detector x0.7, both with offsets), configured for the nominal one: two
// seconds of passages before the arm (a daemon's first seconds) give the tracked scale (docs/
// method.md, Section 13) to a per cent, the offsets to a millivolt; once a lock has been held,
// T_max is the plant's truth to a part in 10^3, and the loop's gain at the calibration line is
// the design's.
TEST(Acquisition, TheTrackedScaleIsThePlantsWhateverItsLightLevel) {
  LoopOptions lo;
  lo.pacing = Pacing::kFreeRun;
  lo.telemetry_decimation = 0;
  SimBackend nominal(sim::CavityOptions{}, kSeed);
  const lock::ControllerConfig config = testing::controller_as_daemon(nominal, lo);
  const sim::Plant plant =
      sim::make_plant(sim::CavityOptions{}, {sim::parse_plant_change("trans_gain_V_per_W*=0.75"),
                                             sim::parse_plant_change("pdh_gain_V_per_W*=0.7"),
                                             sim::parse_plant_change("trans_offset_V=0.05"),
                                             sim::parse_plant_change("pdh_offset_V=0.01")});
  SimBackend backend(plant, kSeed);
  auto loop = std::make_unique<Loop>(lo, config, backend);
  loop->run_blocks(
      static_cast<std::int64_t>(2.0 * backend.info().sample_rate_hz / lo.block_size));  // idle, 2 s
  {
    const lock::TrackedScale& t = loop->controller().tracked();
    const sim::Cavity& truth = backend.cavity();
    EXPECT_GT(t.darks, 0U);
    EXPECT_NEAR(t.trans_offset_V, 0.05, 1e-3);
    EXPECT_NEAR(t.pdh_offset_V, 0.01, 1e-3);
    EXPECT_NEAR(t.trans_max_V / truth.analytic_trans_max_V(), 1.0, 2e-3);
    EXPECT_NEAR(std::fabs(t.pdh_gain_V_per_m) / truth.analytic_pdh_gain_V_per_m(), 1.0, 1e-2);
    EXPECT_EQ(t.trans_max_source, lock::ScaleSource::kPassages);
  }
  ASSERT_EQ(loop->controller().arm(lock::Strategy::kModel, kRatio, lock::Mode::kLock),
            lock::CommandStatus::kOk);
  const auto blocks =
      static_cast<std::int64_t>(kMaxSimSeconds * backend.info().sample_rate_hz / lo.block_size);
  ASSERT_TRUE(loop->run_until(
      [](Loop& l) { return l.controller().state() == lock::State::kLocked; }, blocks))
      << "no lock within " << kMaxSimSeconds << " s (seed " << kSeed << ")";
  loop->run_blocks(static_cast<std::int64_t>(2.0 * backend.info().sample_rate_hz /
                                             lo.block_size));  // 2 s locked
  ASSERT_EQ(loop->controller().state(), lock::State::kLocked);
  const lock::TrackedScale& t = loop->controller().tracked();
  const sim::Cavity& truth = backend.cavity();
  EXPECT_NEAR(t.trans_max_V / truth.analytic_trans_max_V(), 1.0, 1e-3);
  EXPECT_EQ(t.trans_max_source, lock::ScaleSource::kLock);
  EXPECT_GE(t.lines, 1U);
  EXPECT_NEAR(t.loop_gain_at_line, 1.0, 0.05) << "the loop runs at its design's gain";
  EXPECT_EQ(t.warnings, lock::scale_warning::kDrift) << "T_max and H are 25-30 % off";
}

// The light level drifting while the cavity runs (the laser x1 -> x0.6 in 60 s, ten times faster
// than a lab's fastest): the tracked T_max follows the truth while locked, from the lock, and
// after the release from the passages, as closely as their spacing allows (a few tenths of a
// second after a release, when the light moves 0.2 % meanwhile).
TEST(Acquisition, TheTrackedScaleFollowsALightLevelThatDrifts) {
  LoopOptions lo;
  lo.pacing = Pacing::kFreeRun;
  lo.telemetry_decimation = 0;
  SimBackend nominal(sim::CavityOptions{}, kSeed);
  const lock::ControllerConfig config = testing::controller_as_daemon(nominal, lo);
  const sim::Plant plant =
      sim::make_plant(sim::CavityOptions{}, {sim::parse_plant_change("laser_power_W*=0.6@60")});
  SimBackend backend(plant, kSeed);
  auto loop = std::make_unique<Loop>(lo, config, backend);
  ASSERT_EQ(loop->controller().arm(lock::Strategy::kModel, kRatio, lock::Mode::kLock),
            lock::CommandStatus::kOk);
  const std::int64_t per_s =
      static_cast<std::int64_t>(backend.info().sample_rate_hz / lo.block_size);
  ASSERT_TRUE(loop->run_until(
      [](Loop& l) { return l.controller().state() == lock::State::kLocked; }, 10 * per_s));
  double worst_locked = 0.0;
  for (int i = 0; i < 50 && loop->controller().state() == lock::State::kLocked; ++i) {
    loop->run_blocks(per_s / 10);  // 5 s locked, the light falling 0.7 % a second
    const double e =
        loop->controller().tracked().trans_max_V / backend.cavity().analytic_trans_max_V();
    if (i > 2) worst_locked = std::max(worst_locked, std::fabs(e - 1.0));
  }
  ASSERT_EQ(loop->controller().state(), lock::State::kLocked);
  EXPECT_LT(worst_locked, 1e-3);
  ASSERT_EQ(loop->controller().release(), lock::CommandStatus::kOk);  // rests 30 s, unlocked
  double worst_free = 0.0;
  for (int i = 0; i < 50; ++i) {
    loop->run_blocks(per_s / 10);
    const double e =
        loop->controller().tracked().trans_max_V / backend.cavity().analytic_trans_max_V();
    if (i > 10) worst_free = std::max(worst_free, std::fabs(e - 1.0));  // a second of passages
  }
  EXPECT_EQ(loop->controller().tracked().trans_max_source, lock::ScaleSource::kPassages);
  EXPECT_LT(worst_free, 5e-3);
}

}  // namespace
}  // namespace gl::rt
