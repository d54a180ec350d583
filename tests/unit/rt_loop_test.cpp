// The real-time loop (rt/loop.hpp) on fake backends: configuration consistency with the
// controller (latency = block + converter, sample rate), the block cycle (heartbeat, status
// snapshot, telemetry decimation), commands applied between blocks and acknowledged with their
// correlation id, the safe state (forced, on overrun, cleared by reset), the stop that leaves
// zero on the DAC, and real-time pacing on the absolute grid through the RT thread without
// privileges.
#include "rt/loop.hpp"

#include <gtest/gtest.h>

#include <chrono>
#include <memory>
#include <stdexcept>
#include <string>
#include <thread>
#include <vector>

#include "rt/rt_thread.hpp"
#include "tests/unit/support/rt_test_backends.hpp"

namespace gl::rt {
namespace {

using testing::ScriptedBackend;

lock::ControllerConfig default_config(int latency = 21) {
  lock::ControllerOptions o;
  o.output_latency_samples = latency;
  return lock::prepare(o, lock::ServoOptions{});
}

LoopOptions unprivileged() {
  LoopOptions o;
  o.rt_priority = 0;
  o.lock_memory = false;
  o.hold_dma_latency = false;
  o.prefault_heap_kib = 0;
  return o;
}

TEST(Loop, RejectsAControllerLatencyOtherThanBlockPlusConverter) {
  ScriptedBackend backend;
  LoopOptions o = unprivileged();
  o.block_size = 40;
  try {
    Loop loop(o, default_config(21), backend);
    FAIL() << "expected a configuration error";
  } catch (const std::invalid_argument& e) {
    const std::string what = e.what();
    EXPECT_NE(what.find("lock.output_latency_samples"), std::string::npos) << what;
    EXPECT_NE(what.find("must be 41"), std::string::npos) << what;
  }
  o.block_size = 20;
  EXPECT_NO_THROW(Loop(o, default_config(21), backend));
}

TEST(Loop, RejectsAControllerSampleRateOtherThanTheBackends) {
  ScriptedBackend backend;
  lock::ControllerOptions c;
  c.sample_rate_hz = 100e3;
  EXPECT_THROW(Loop(unprivileged(), lock::prepare(c, lock::ServoOptions{}), backend),
               std::invalid_argument);
}

TEST(Loop, AdvancesTheHeartbeatAndTheSnapshotOncePerBlock) {
  ScriptedBackend backend;
  auto loop = std::make_unique<Loop>(unprivileged(), default_config(), backend);
  EXPECT_EQ(loop->run_blocks(7), 7);
  EXPECT_EQ(loop->heartbeat(), 7U);
  const LoopStatus s = loop->status();
  EXPECT_EQ(s.cycles, 7U);
  EXPECT_EQ(s.sample, 7 * 20);
  EXPECT_EQ(backend.written.size(), 7U);
  EXPECT_EQ(backend.written.back().size(), 20U);
}

TEST(Loop, PublishesOneTelemetryFrameEveryDecimationSamplesInVolts) {
  ScriptedBackend backend;
  backend.frame = {1000, 3277};
  LoopOptions o = unprivileged();
  o.telemetry_decimation = 5;
  auto loop = std::make_unique<Loop>(o, default_config(), backend);
  loop->run_blocks(3);
  EXPECT_EQ(loop->rings().telemetry.size(), 12U);
  TelemetryFrame f;
  ASSERT_TRUE(loop->rings().telemetry.pop_outside_rt(f));
  EXPECT_NEAR(f.pdh_V, 1000 * testing::kVoltsPerCode, 1e-12);
  EXPECT_NEAR(f.trans_V, 3277 * testing::kVoltsPerCode, 1e-12);
  EXPECT_EQ(f.state, lock::State::kIdle);
}

// A 20 us pulse (4 samples) inside one frame's window: keeping every 20th sample would miss it;
// the frame's mean holds a fifth of it and its maximum all of it. Frames end their windows.
TEST(Loop, ATwentyMicrosecondPulseShowsInItsFramesExtremes) {
  ScriptedBackend backend;
  backend.sequence.assign(400, AdcFrame{-50, 100});
  for (int k = 205; k < 209; ++k) backend.sequence[k] = AdcFrame{3000, 20000};
  LoopOptions o = unprivileged();
  o.telemetry_decimation = 20;
  auto loop = std::make_unique<Loop>(o, default_config(), backend);
  loop->run_blocks(20);  // 400 samples, 20 frames
  const double v = testing::kVoltsPerCode;
  std::vector<TelemetryFrame> frames;
  TelemetryFrame f;
  while (loop->rings().telemetry.pop_outside_rt(f)) frames.push_back(f);
  ASSERT_EQ(frames.size(), 20U);
  for (std::size_t i = 0; i < frames.size(); ++i) {
    const TelemetryFrame& x = frames[i];
    EXPECT_EQ(x.sample, static_cast<std::int64_t>(20 * i + 19)) << "the window's last sample";
    if (i == 10) {  // samples 200..219
      EXPECT_NEAR(x.trans_max_V, 20000 * v, 1e-12);
      EXPECT_NEAR(x.trans_min_V, 100 * v, 1e-12);
      EXPECT_NEAR(x.trans_V, (16 * 100 + 4 * 20000) / 20.0 * v, 1e-12);
      EXPECT_NEAR(x.pdh_max_V, 3000 * v, 1e-12);
      EXPECT_NEAR(x.pdh_min_V, -50 * v, 1e-12);
    } else {
      EXPECT_NEAR(x.trans_max_V, 100 * v, 1e-12) << i;
      EXPECT_NEAR(x.trans_min_V, 100 * v, 1e-12) << i;
      EXPECT_NEAR(x.trans_V, 100 * v, 1e-12) << i;
    }
    EXPECT_EQ(x.out_min_V, 0.0);
    EXPECT_EQ(x.out_max_V, 0.0);
  }
}

TEST(Loop, AppliesCommandsBetweenBlocksAndAcknowledgesThemWithTheirId) {
  ScriptedBackend backend;
  auto loop = std::make_unique<Loop>(unprivileged(), default_config(), backend);
  Command arm;
  arm.id = 42;
  arm.kind = CommandKind::kArm;
  arm.strategy = lock::Strategy::kGuided2;
  arm.ratio = 0.1;
  ASSERT_TRUE(loop->rings().commands.push_to_rt(arm));
  loop->run_blocks(1);
  CommandResult r;
  ASSERT_TRUE(loop->rings().results.pop_outside_rt(r));
  EXPECT_EQ(r.id, 42U);
  EXPECT_EQ(r.kind, CommandKind::kArm);
  EXPECT_EQ(r.status, lock::CommandStatus::kOk);
  EXPECT_EQ(r.sample, 0);  // applied before the block's first sample
  EXPECT_TRUE(loop->controller().armed());
  EXPECT_TRUE(loop->status().armed);
}

// More commands than the results ring holds, with nobody draining the results for a while:
// every command executed is answered, none is executed without its result.
TEST(Loop, ExecutesNoCommandWhoseResultHasNoRoom) {
  ScriptedBackend backend;
  auto loop = std::make_unique<Loop>(unprivileged(), default_config(), backend);
  constexpr std::size_t kResults = decltype(LoopRings::results)::kCapacity;
  constexpr std::size_t kCommands = decltype(LoopRings::commands)::kCapacity;
  Command c;
  c.kind = CommandKind::kDisarm;
  std::uint32_t id = 0;
  for (int round = 0; round < 2; ++round) {
    while (loop->rings().commands.size() < kCommands) {
      c.id = ++id;
      ASSERT_TRUE(loop->rings().commands.push_to_rt(c));
    }
    loop->run_blocks(1);
  }
  EXPECT_EQ(loop->rings().results.size(), kResults);
  EXPECT_EQ(loop->rings().results.dropped(), 0U);
  // Draining lets the rest run, in order, each answered once.
  std::uint32_t next = 1;
  CommandResult r;
  for (int block = 0; block < 4 && next <= id; ++block) {
    while (loop->rings().results.pop_outside_rt(r)) EXPECT_EQ(r.id, next++);
    loop->run_blocks(1);
  }
  while (loop->rings().results.pop_outside_rt(r)) EXPECT_EQ(r.id, next++);
  EXPECT_EQ(next, id + 1);
  EXPECT_EQ(loop->rings().results.dropped(), 0U);
}

// The status reports the latest block's backend result: bad for the block that failed, good
// again once the backend works, while the error count keeps the history.
TEST(Loop, StatusReportsTheLatestBackendResultNotItsHistory) {
  ScriptedBackend backend;
  backend.fail_block = 1;
  auto loop = std::make_unique<Loop>(unprivileged(), default_config(), backend);
  loop->run_blocks(1);
  EXPECT_EQ(loop->status().backend_status, BackendStatus::kOk);
  loop->run_blocks(1);
  EXPECT_EQ(loop->status().backend_status, BackendStatus::kDeviceError);
  EXPECT_TRUE(loop->status().safe_state);
  loop->run_blocks(1);
  EXPECT_EQ(loop->status().backend_status, BackendStatus::kOk);
  EXPECT_EQ(loop->status().backend_errors, 1U);
  EXPECT_TRUE(loop->status().safe_state) << "the fault stays until reset";
}

// A fault is counted when it latches: a backend failing block after block in the safe state is
// one fault (Status.faults, guidelock_faults_total), its errors counted apart; a reset and a new
// failure are a second.
TEST(Loop, AFaultThatGoesOnIsCountedOnce) {
  ScriptedBackend backend;
  backend.fail_block = 1;
  backend.fail_blocks = 10;
  auto loop = std::make_unique<Loop>(unprivileged(), default_config(), backend);
  loop->run_blocks(20);
  EXPECT_TRUE(loop->status().safe_state);
  EXPECT_EQ(loop->status().backend_errors, 10U);
  EXPECT_EQ(loop->status().counters.faults, 1U);
  EXPECT_EQ(loop->status().fault, lock::FaultCode::kBackend);
  Command reset;
  reset.id = 7;
  reset.kind = CommandKind::kResetFault;
  ASSERT_TRUE(loop->rings().commands.push_to_rt(reset));
  backend.fail_block = 30;
  backend.fail_blocks = 3;
  loop->run_blocks(20);
  EXPECT_EQ(loop->status().counters.faults, 2U);
}

// A DAC of 1 V full scale cannot give the default 10 V authority: refused, naming the limit,
// rather than every guided-lock pulse clipped silently.
TEST(Loop, RejectsAnOutputLimitBeyondTheDacFullScale) {
  ScriptedBackend backend;
  backend.codes_per_volt = 32768.0;  // 1 V full scale
  try {
    Loop loop(unprivileged(), default_config(), backend);
    FAIL() << "expected the output limit to be refused";
  } catch (const std::invalid_argument& e) {
    EXPECT_NE(std::string(e.what()).find("lock.dac_limit_V: 10 V is beyond the scripted "
                                         "backend's DAC full scale; at most 1 V"),
              std::string::npos)
        << e.what();
  }
}

// Converter scales from a device report that make no sense (infinite, or a unit mix-up of a
// factor 1000) are refused, naming the plausible window.
TEST(Loop, RejectsImplausibleConverterScales) {
  for (const auto& [vpc, cpv] :
       {std::pair{static_cast<double>(INFINITY), gl::rt::testing::kCodesPerVolt},
        std::pair{gl::rt::testing::kVoltsPerCode, gl::rt::testing::kCodesPerVolt * 1e6}}) {
    ScriptedBackend backend;
    backend.volts_per_code = vpc;
    backend.codes_per_volt = cpv;
    try {
      Loop loop(unprivileged(), default_config(), backend);
      FAIL() << "expected the scales to be refused";
    } catch (const std::invalid_argument& e) {
      EXPECT_NE(std::string(e.what()).find("within [0.01, 1000] V"), std::string::npos) << e.what();
    }
  }
}

TEST(Loop, RejectsAParameterSetWhoseLatencyDoesNotFitTheLoop) {
  ScriptedBackend backend;
  auto loop = std::make_unique<Loop>(unprivileged(), default_config(), backend);
  Command apply;
  apply.id = 7;
  apply.kind = CommandKind::kApplyConfig;
  apply.config = default_config(24);
  apply.config.revision = 5;
  loop->rings().commands.push_to_rt(apply);
  apply.id = 8;
  apply.config = default_config(21);
  apply.config.revision = 6;
  loop->rings().commands.push_to_rt(apply);
  loop->run_blocks(1);
  CommandResult r;
  ASSERT_TRUE(loop->rings().results.pop_outside_rt(r));
  EXPECT_EQ(r.status, lock::CommandStatus::kInvalidArgument);
  ASSERT_TRUE(loop->rings().results.pop_outside_rt(r));
  EXPECT_EQ(r.status, lock::CommandStatus::kOk);
  EXPECT_EQ(r.config_revision, 6U);
}

TEST(Loop, ForcedFaultHoldsZeroOutputUntilReset) {
  ScriptedBackend backend;
  auto loop = std::make_unique<Loop>(unprivileged(), default_config(), backend);
  Command c;
  c.kind = CommandKind::kFault;
  loop->rings().commands.push_to_rt(c);
  loop->run_blocks(2);
  EXPECT_TRUE(loop->status().safe_state);
  EXPECT_EQ(loop->status().state, lock::State::kFault);
  for (auto code : backend.written.back()) EXPECT_EQ(code, 0);

  c.kind = CommandKind::kArm;
  loop->rings().commands.push_to_rt(c);
  c.kind = CommandKind::kResetFault;
  loop->rings().commands.push_to_rt(c);
  loop->run_blocks(1);
  CommandResult r;
  ASSERT_TRUE(loop->rings().results.pop_outside_rt(r));  // the fault command itself
  ASSERT_TRUE(loop->rings().results.pop_outside_rt(r));
  EXPECT_EQ(r.status, lock::CommandStatus::kRejectedInFault);
  ASSERT_TRUE(loop->rings().results.pop_outside_rt(r));
  EXPECT_EQ(r.status, lock::CommandStatus::kOk);
  EXPECT_FALSE(loop->status().safe_state);
  EXPECT_EQ(loop->status().state, lock::State::kIdle);
}

TEST(Loop, StopLeavesZeroOnTheDacAndTheControllerDisarmed) {
  ScriptedBackend backend;
  auto loop = std::make_unique<Loop>(unprivileged(), default_config(), backend);
  loop->controller().arm(lock::Strategy::kGuided2, 0.1, lock::Mode::kLock);
  loop->run_blocks(3);
  loop->ramp_down_and_stop();
  EXPECT_FALSE(backend.started);
  EXPECT_FALSE(loop->controller().armed());
  for (auto code : backend.written.back()) EXPECT_EQ(code, 0);
}

// Runs the loop on its RT thread for `d`, then stops it; returns the thread's id.
pid_t run_on_rt_thread(Loop& loop, std::chrono::milliseconds d) {
  RtThread thread(loop);
  thread.start();
  std::this_thread::sleep_for(d);
  thread.request_stop();
  thread.join();
  return thread.tid();
}

TEST(RtThread, PacesBlocksOnTheAbsoluteGridWithoutPrivileges) {
  ScriptedBackend backend;
  backend.record_writes = false;
  auto loop = std::make_unique<Loop>(unprivileged(), default_config(), backend);
  const pid_t tid = run_on_rt_thread(*loop, std::chrono::milliseconds(100));
  const LoopStatus s = loop->status();
  // 100 ms at 100 us per block is 1000 blocks; allow for a loaded, shared machine.
  EXPECT_GT(s.cycles + s.missed_blocks, 700U);
  EXPECT_LT(s.cycles, 1300U);
  EXPECT_GT(loop->wake_latency().count(), 0U);
  EXPECT_NE(tid, 0);
}

// Stalls the loop's 20th block by 5 ms (50 blocks, beyond a limit of 10) after `commands`.
LoopStatus stall_after(ScriptedBackend& backend, std::vector<Command> commands, bool& saw_held) {
  backend.record_writes = false;
  backend.stall_block = 20;
  backend.stall_ns = 5'000'000;  // 5 ms: 50 blocks
  LoopOptions o = unprivileged();
  o.missed_block_limit = 10;
  auto loop = std::make_unique<Loop>(o, default_config(), backend);
  for (const Command& c : commands) EXPECT_TRUE(loop->rings().commands.push_to_rt(c));
  run_on_rt_thread(*loop, std::chrono::milliseconds(30));
  saw_held = false;
  bool saw_missed = false;
  LogEvent e;
  while (loop->rings().log.pop_outside_rt(e)) {
    saw_held |= e.code == LogCode::kIdleStall && e.a >= 40;
    saw_missed |= e.code == LogCode::kMissedBlocks;
  }
  EXPECT_TRUE(saw_missed);
  return loop->status();
}

Command arm_command(lock::Strategy strategy) {
  Command arm;
  arm.id = 1;
  arm.kind = CommandKind::kArm;
  arm.strategy = strategy;
  arm.ratio = 0.1;
  return arm;
}

TEST(RtThread, AStallBeyondTheMissedBlockLimitWhileDrivingEntersTheSafeState) {
  // Plain acquisition (strategy none) engages the servo on a lit cavity: the servo drives the
  // mirror from the first block, so the stall falls on a loop that was driving it.
  ScriptedBackend backend;
  backend.frame.trans = static_cast<std::int16_t>(5.0 * testing::kCodesPerVolt);
  backend.frame.pdh = static_cast<std::int16_t>(0.5 * testing::kCodesPerVolt);
  bool held = false;
  const LoopStatus s = stall_after(backend, {arm_command(lock::Strategy::kNone)}, held);
  EXPECT_TRUE(s.safe_state);
  EXPECT_EQ(s.fault, lock::FaultCode::kOverrun);
  EXPECT_GE(s.missed_blocks, 40U);
  EXPECT_FALSE(held);
}

TEST(RtThread, AStallWhileArmedAndWaitingWithZeroOutputLatchesNoFault) {
  // Armed on a dark cavity: the output is zero and held until a passage; the stall cost no
  // force and no plan, so the daemon must not need a reset afterwards.
  ScriptedBackend backend;
  bool held = false;
  const LoopStatus s = stall_after(backend, {arm_command(lock::Strategy::kGuided2)}, held);
  EXPECT_FALSE(s.safe_state);
  EXPECT_EQ(s.fault, lock::FaultCode::kNone);
  EXPECT_GE(s.missed_blocks, 40U);
  EXPECT_TRUE(held);  // (the stop that ends the run disarms: the state is idle by now)
}

TEST(RtThread, AStallWhileIdleWithZeroOutputIsCountedButLatchesNoFault) {
  // Nothing armed, nothing driven: the stall cost no measurement and no force, so it must not
  // leave the daemon in fault until an operator resets it.
  ScriptedBackend backend;
  backend.record_writes = false;
  backend.stall_block = 20;
  backend.stall_ns = 5'000'000;  // 5 ms: 50 blocks
  LoopOptions o = unprivileged();
  o.missed_block_limit = 10;
  auto loop = std::make_unique<Loop>(o, default_config(), backend);
  run_on_rt_thread(*loop, std::chrono::milliseconds(30));
  const LoopStatus s = loop->status();
  EXPECT_FALSE(s.safe_state);
  EXPECT_EQ(s.fault, lock::FaultCode::kNone);
  EXPECT_EQ(s.state, lock::State::kIdle);
  EXPECT_GE(s.missed_blocks, 40U);
  EXPECT_GE(s.overruns, 1U);
  bool saw_idle_stall = false;
  LogEvent e;
  while (loop->rings().log.pop_outside_rt(e)) {
    saw_idle_stall |= e.code == LogCode::kIdleStall && e.a >= 40;
  }
  EXPECT_TRUE(saw_idle_stall);
}

TEST(RtThread, ExecTimeOnADevicePacedLoopLeavesOutTheWaitForTheDevice) {
  // The dsk backend's read_block() waits for the bridge's next ADC block: that wait is the
  // device's pace. Counted as work, a loop that keeps up would show an exec time above its
  // period (on the dsk link Status read p99 380 us for a 100 us block).
  ScriptedBackend backend;
  backend.record_writes = false;
  backend.paces_loop = true;
  backend.read_wait_ns = 2'000'000;  // 2 ms per block: the device's pace, far above any work
  LoopOptions o = unprivileged();
  o.ramp_down_s = 0.0;  // the stop ramp would take a block per sample step at this pace
  auto loop = std::make_unique<Loop>(o, default_config(), backend);
  run_on_rt_thread(*loop, std::chrono::milliseconds(60));
  const Percentiles x = loop->exec_time().percentiles();
  ASSERT_GE(x.count, 10U);
  EXPECT_LT(x.p50_us, 1000.0) << "the 2 ms read wait counted as work";
  EXPECT_EQ(loop->wake_latency().count(), 0U) << "a device-paced loop does not sleep";
}

}  // namespace
}  // namespace gl::rt
