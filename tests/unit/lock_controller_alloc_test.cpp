// The control core's real-time contract: no heap allocation in update() and the commands.
//
// A counting global operator new counts every allocation made while `counting` is set; the
// controller runs 10^6 samples against the kinematic cavity, through full attempts (passages,
// pulses, servo hand-over, lock, release, re-arm), and must count zero. Eigen's own check is
// armed too, in case any of its code on the path would allocate.
#define EIGEN_RUNTIME_NO_MALLOC
#include <gtest/gtest.h>

#include <Eigen/Core>
#include <atomic>
#include <cstdlib>
#include <new>

#include "support/kinematic_loop.hpp"

namespace {
std::atomic<bool> counting{false};
std::atomic<long> allocations{0};
}  // namespace

// The replacements pair malloc with free on purpose; GCC cannot see that they match.
#pragma GCC diagnostic ignored "-Wmismatched-new-delete"

void* operator new(std::size_t n) {
  if (counting.load(std::memory_order_relaxed)) allocations.fetch_add(1);
  if (void* p = std::malloc(n ? n : 1)) return p;
  throw std::bad_alloc();
}
void* operator new[](std::size_t n) { return operator new(n); }
void operator delete(void* p) noexcept { std::free(p); }
void operator delete[](void* p) noexcept { std::free(p); }
void operator delete(void* p, std::size_t) noexcept { std::free(p); }
void operator delete[](void* p, std::size_t) noexcept { std::free(p); }

namespace gl::lock {
namespace {

TEST(ControllerRealTime, AllocatesNothingOverAMillionSamplesOfAttempts) {
  // A slow passage locks; every 0.1 s the lock is released and the cavity given an own
  // acceleration of alternating sign, so it drifts off, swings back through the resonance and
  // the controller rests, re-arms and tries again, over and over within the run.
  // Both plans: the method's and the model strategy's (Newton on the suspension model).
  for (const Strategy strategy : {Strategy::kGuided2, Strategy::kModel}) {
    auto c = gl::testing::passing_cavity(0.3e-6, 0.0);
    ControllerOptions o = gl::testing::options_for(c);
    o.rest_s = 0.05;
    gl::testing::KinematicLoop loop(c, o);
    AttemptRecord r;
    std::uint64_t locks_seen = 0;

    allocations = 0;
    counting = true;
    Eigen::internal::set_is_malloc_allowed(false);
    loop.controller.arm(strategy, 0.1, Mode::kLock);
    for (int i = 0; i < 1'000'000; ++i) {
      loop.step();
      if (loop.controller.state() == State::kLocked && (i % 20000) == 0) {
        loop.controller.release();
        // Give the cavity a fresh swing through the resonance for the next attempt.
        loop.cavity.set_own_acceleration((i / 20000) % 2 ? 40e-6 : -40e-6);
      }
      while (loop.controller.pop_record(r)) ++locks_seen;
    }
    Eigen::internal::set_is_malloc_allowed(true);
    counting = false;

    EXPECT_EQ(allocations.load(), 0) << to_string(strategy);
    EXPECT_GT(loop.controller.counters().attempts, 1u) << "the run must exercise attempts";
    EXPECT_GT(locks_seen, 0u);
  }
}

// The recovery's braking pulses (Section 12): plain acquisition fails its catches on a cavity
// kept swinging fast through the resonances, and each failure is followed by damping.
TEST(ControllerRealTime, AllocatesNothingWhileRecovering) {
  auto c = gl::testing::passing_cavity(6e-6, 0.0);
  ControllerOptions o = gl::testing::options_for(c);
  o.recover_speed_m_s = 1e-6;
  o.recover_timeout_s = 0.05;
  gl::testing::KinematicLoop loop(c, o);
  AttemptRecord r;
  std::uint64_t damping_samples = 0, braking_samples = 0;

  allocations = 0;
  counting = true;
  Eigen::internal::set_is_malloc_allowed(false);
  loop.controller.arm(Strategy::kNone, 0.1, Mode::kLock);
  for (int i = 0; i < 400'000; ++i) {
    loop.step();
    if (i % 40000 == 0) loop.cavity.set_own_acceleration((i / 40000) % 2 ? 300e-6 : -300e-6);
    if (loop.controller.state() == State::kDamping) {
      ++damping_samples;
      if (loop.controller.last_output_V() != 0.0) ++braking_samples;
    }
    while (loop.controller.pop_record(r)) {
    }
  }
  Eigen::internal::set_is_malloc_allowed(true);
  counting = false;

  EXPECT_EQ(allocations.load(), 0);
  EXPECT_GT(damping_samples, 0u) << "the run must recover";
  EXPECT_GT(braking_samples, 0u) << "the run must brake";
}

}  // namespace
}  // namespace gl::lock
