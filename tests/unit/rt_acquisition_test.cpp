// End to end through the real loop: the simulated cavity (seismic free motion, time-domain
// optics, converters) on the simulated backend, the loop in synchronous free run, the controller
// armed with guided2 at D = 0.1. The test expects a lock record within a bounded simulated time
// and then checks that the cavity really is held on resonance (ground truth, not the
// controller's belief). Calibration is the simulated cavity's analytic one, as the daemon
// derives it.
#include <gtest/gtest.h>

#include <cmath>
#include <cstdio>
#include <memory>
#include <vector>

#include "rt/loop.hpp"
#include "rt/sim/sim_backend.hpp"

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
  lock::ControllerOptions co;
  co.sample_rate_hz = backend.info().sample_rate_hz;
  co.output_latency_samples = lo.block_size + backend.info().converter_latency_samples;
  co.pdh_gain_V_per_m = backend.cavity().analytic_pdh_gain_V_per_m();
  co.trans_max_V = backend.cavity().analytic_trans_max_V();
  co.actuator_gain_m_s2_per_V =
      backend.cavity_options().actuator_N_per_V / backend.cavity_options().mirror_mass_kg;
  auto loop = std::make_unique<Loop>(lo, lock::prepare(co, lock::ServoOptions{}), backend);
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

}  // namespace
}  // namespace gl::rt
