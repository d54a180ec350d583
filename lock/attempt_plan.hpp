// The physics of one guided-lock attempt as pure functions of what the attempt has measured
// (docs/method.md, Sections 4-5 and 11-12): whether a passage is worth a sequence, the return's
// boost, the pulses after the second passage for each strategy, the recovery's braking pulse.
// Each returns a plan or the reason to abort; the controller (controller.hpp) only decides when
// to call them and puts what they return into its force schedule. No state, no clock, no I/O:
// tested with closed forms in tests/unit/lock_attempt_plan_test.cpp, without waveforms.
//
// Time is actuator time in samples (fractional): the sample at which a command acts on the
// mirror, output_latency_samples after it is given.
#pragma once

#include <cstdint>
#include <limits>
#include <optional>

#include "lock/actuated_model.hpp"
#include "lock/options.hpp"
#include "lock/passage_detector.hpp"
#include "lock/scale_tracker.hpp"
#include "lock/types.hpp"

namespace gl::lock {

inline constexpr double kForever = 1e300;  // end of an open-ended force segment [sample]

// A constant acceleration over an interval of actuator time. A hold segment (the model
// strategy's glide) adds to it what cancels the modelled pendulum's acceleration of the actuated
// part, so that with accel_m_s2 = -a_free the length moves at constant velocity.
struct Segment {
  double start = 0.0;
  double end = 0.0;
  double accel_m_s2 = 0.0;
  bool hold = false;
};

// The forces of an attempt, one named slot each. A command sums the slots in use over the
// interval it acts on, in slot order (the order is part of the arithmetic: it is kept so that a
// sum is the same bit for bit wherever two slots meet within one sample).
enum class ForceSlot : std::uint8_t {
  kBrake,        // a recovery's braking pulse (Section 12)
  kReturn,       // the tau1 force back towards the resonance, from the first crossing
  kReturnBoost,  // the model strategy's stronger return, until the predicted turning point
  kPulse1,       // tau2: towards the resonance just left, from the second crossing
  kPulse2,       // tau3: the opposite force, to the arrival
  kGlide,        // the model strategy's constant-velocity approach after tau3 (a hold segment)
  kPulse1Boost,  // the model strategy's stronger pulse 1, from the plan's first command on
  kCount,
};

class ForceSchedule {
 public:
  static constexpr int kSlots = static_cast<int>(ForceSlot::kCount);

  void set(ForceSlot s, const Segment& seg) noexcept {
    slots_[index(s)] = seg;
    used_ |= bit(s);
  }
  void drop(ForceSlot s) noexcept {
    slots_[index(s)] = Segment{};
    used_ &= static_cast<std::uint8_t>(~bit(s));
  }
  void clear() noexcept {
    for (auto& s : slots_) s = Segment{};
    used_ = 0;
  }
  // Ends a segment at actuator time t (if it would run longer).
  void end_at(ForceSlot s, double t) noexcept {
    if (used(s) && slots_[index(s)].end > t) slots_[index(s)].end = t;
  }
  bool empty() const noexcept { return used_ == 0; }
  bool used(ForceSlot s) const noexcept { return (used_ & bit(s)) != 0; }
  const Segment& operator[](ForceSlot s) const noexcept { return slots_[index(s)]; }

  // The mean acceleration over actuator time [t0, t0 + 1): a boundary inside it contributes its
  // fraction, so the impulse of every pulse is exact. A hold segment subtracts
  // `suspension_m_s2`, the modelled pendulum's acceleration of the actuated part at t0.
  double accel(double t0, double suspension_m_s2) const noexcept;
  // Whether a segment starts or ends within [t0, t0 + 1): a pulse edge (mark::kForceEdge).
  bool edge_in(double t0) const noexcept;

 private:
  static constexpr int index(ForceSlot s) noexcept { return static_cast<int>(s); }
  static constexpr std::uint8_t bit(ForceSlot s) noexcept {
    return static_cast<std::uint8_t>(1u << index(s));
  }
  Segment slots_[kSlots] = {};
  std::uint8_t used_ = 0;
};
static_assert(ForceSchedule::kSlots <= 8, "the used-slot mask is 8 bits");

// A condition that must hold over consecutive samples before it counts (the success and the
// lock-loss criteria): the first sample of the current run, -1 while it does not hold.
struct Persistence {
  std::int64_t since = -1;
  // Sample n: true once the condition has held from `since` through n for at least
  // `samples_needed` samples.
  bool hold(bool condition, std::int64_t n, double samples_needed) noexcept {
    if (!condition) {
      since = -1;
      return false;
    }
    if (since < 0) since = n;
    return static_cast<double>(n - since + 1) >= samples_needed;
  }
  void reset() noexcept { since = -1; }
};

// Whole samples covering `seconds` (rounded up).
std::int64_t samples_in(double seconds, double rate_hz) noexcept;

// How long the passage detector takes from a crossing to the end of its measurement, with two
// samples of slack: the deadline of a state waiting for one [samples].
std::int64_t measurement_samples(const ControllerOptions& o) noexcept;

// The true crossing came earlier than the PDH zero shows it: the intracavity field lags the
// length (by the cavity's storage time for slow passages, less for fast ones) [samples].
double crossing_lag_samples(const ControllerOptions& o, double v_m_s) noexcept;

// The model strategy's pulse magnitude: pulse_accel_m_s2, or the actuator's range [m/s^2].
double model_pulse_accel(const ControllerOptions& o) noexcept;

// A passage's velocity estimate [m/s]: the model strategy's curves (the second passage's for
// the second passage, which happens under the tau1 force), the method's gamma law otherwise or
// where a curve is not calibrated. H and T_max are the tracked ones.
double estimate_velocity(const ControllerOptions& o, Strategy strategy, bool second_passage,
                         const Passage& p, double pdh_gain_V_per_m, double trans_max_V) noexcept;

// tau1 + tau2 + tau3 of the free-mass plan with a0 = 0 for a passage at `speed`: the length of
// the sequence the passage would start [s] (Section 11 for the model strategy's boosted return).
double predicted_sequence_s(const ControllerOptions& o, Strategy strategy, double ratio,
                            double speed_m_s) noexcept;

// The first passage's verdict: kNone when a sequence starts on velocity `v` (NaN: unmeasured),
// otherwise why the passage is declined.
AbortReason judge_first_passage(const ControllerOptions& o, Strategy strategy, double ratio,
                                double v_m_s, PassageCheck check) noexcept;
// The second passage's: kNone when the pulses can be planned on `v`.
AbortReason judge_second_passage(const ControllerOptions& o, double v_m_s) noexcept;

// The model strategy's return (Section 11): once the first passage is measured at actuator time
// `now`, the tau1 force (started at `force_start`, pointing -sign1) is raised to the pulse
// magnitude until the predicted turning point. Returns the extra force, or nothing when the
// pulses are not stronger than a_act or the turning point has passed.
std::optional<Segment> return_boost(const ControllerOptions& o, double v1_m_s, double sign1,
                                    double force_start, double now) noexcept;

// A recovery's braking pulse (Section 12) for a passage measured at velocity v whose crossing
// acts at `cross`: a_act against v for |v| / a_act from the crossing, as far as `now` leaves.
// Nothing when it would already be over.
std::optional<Segment> brake(const ControllerOptions& o, double v_m_s, double cross,
                             double now) noexcept;

// What the attempt has measured when its second passage is measured.
struct AttemptKinematics {
  double v1_m_s = 0.0;         // first passage velocity (signed)
  double v2_m_s = 0.0;         // second passage velocity (signed)
  double t1 = 0.0;             // first crossing, moved back by its lag [sample]
  double t2 = 0.0;             // second crossing, moved back by its lag [sample]
  double force_start1 = 0.0;   // actuator time the tau1 force began [sample]
  double flip = 0.0;           // actuator time pulse 1 began [sample]
  double now = 0.0;            // actuator time of this sample's command [sample]
  int dir2 = 0;                // departure direction after the second passage (+1/-1)
  double u_return_m_s2 = 0.0;  // the tau1 force's commanded acceleration
  double u_pulse1_m_s2 = 0.0;  // pulse 1's commanded acceleration (at a_act)
  // The modelled actuated state (the model strategy's) at t1 and at t2.
  ActuatedState act1{};
  ActuatedState act2{};
};

// The actuator's gain relative to the configured one, from the return (Section 11): the free
// motion's displacement over tau1 under two force levels, against the modelled actuated one,
// combined with the prior (1 +- actuator_gain_error) and clamped to 1 +- 3 actuator_gain_error.
double actuator_gain_ratio(const ControllerOptions& o, const AttemptKinematics& k) noexcept;

// The plan after the second passage: the pulses and, for the model strategy, its glide and its
// stronger pulse 1; or why there is none. The record's quantities (a0, the gain ratio, tau2,
// tau3) are filled as far as the plan got, NaN beyond.
struct SequencePlan {
  static constexpr double kNaN = std::numeric_limits<double>::quiet_NaN();
  AbortReason abort = AbortReason::kNone;
  double a0_m_s2 = kNaN;
  double gain_ratio = kNaN;
  double tau2_s = kNaN;
  double tau3_s = kNaN;
  double end1 = 0.0;                    // end of pulse 1, start of pulse 2 [sample]
  Segment pulse2{};                     // tau3
  std::optional<Segment> glide;         // model strategy, when its margin leaves a glide
  std::optional<Segment> pulse1_boost;  // model strategy, when its pulses exceed a_act
  bool ok() const noexcept { return abort == AbortReason::kNone; }
};
SequencePlan plan_sequence(const ControllerOptions& o, const ActuatedModel& model,
                           Strategy strategy, double ratio, const AttemptKinematics& k) noexcept;

// A requested terminal speed ratio D is in [0, 1].
constexpr bool valid_ratio(double ratio) noexcept { return ratio >= 0.0 && ratio <= 1.0; }

// The arm command's arguments: nullptr when valid, else what is wrong (a literal).
const char* arm_error(Strategy strategy, double ratio, Mode mode) noexcept;

}  // namespace gl::lock
