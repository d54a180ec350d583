// The detectors' scale, tracked as the cavity runs (docs/method.md, Section 13).
//
// What the controller assumes of its detectors drifts in a lab: the laser's power, the input
// alignment and mode matching and a photodiode's gain move T_max (the transmission on
// resonance) and H (the PDH slope) by 5-20 % in a day, and the electronics' offsets move the
// levels both are read from. Every velocity estimate reads T_pk / T_max through a curve that is
// not linear in it, and every threshold is a fraction of T_max, so the controller measures them
// from what its detectors see instead of trusting the configuration:
//
// - the offsets, from the stretch between two carrier passages in the same direction (the cavity
// went
//   from one resonance to the next, so it passed half a free spectral range from both, where it
//   transmits 1e-5 of T_max and the PDH signal is zero to a part in 1e5 of its peak): the mean
//   of its 64-sample block with the least transmission. A stretch between passages of opposite
//   directions may have turned round near a resonance, in its wings: it is not used;
// - T_max, from every passage whose rise no force disturbed: its peak over RiseCurve's ratio
//   for its rise (planner.hpp), which does not depend on the light level; and once locked, from
//   the locked transmission, the intercept of its regression on the square of the PDH signal (the
//   line's top, corrected for the residual motion: T = T_max (1 - (x / x_hw)^2) near it);
// - H, from the same passages (their PDH slope, by the velocity curve's correction, over the
//   speed RiseCurve gives for the rise), weighed by how much the free motion's acceleration
//   (free_accel_m_s2) changes their speed over the rise;
// - the loop's gain H K_act once locked, from a calibration line: a sine of line_amplitude_V at
//   the servo's unity gain frequency (line_hz) added to the servo's output, the PDH signal's
//   response over the output's against the loop model's plant there (as LIGO's calibration lines
//   track the optical gain). Over H it gives the actuator's gain relative to the configured one,
//   and the servo's input is scaled so that the loop's gain stays the designed one: measured at
//   the unity gain frequency itself, the scale also takes up an error of the model's poles
//   there. The same sums give the loop's open-loop gain at the line, the servo's own output over
//   the total (loop_gain_at_line, 1 when the loop runs at its design).
//
// Each quantity is a scalar Kalman filter on a random walk (the logarithm of T_max - offset, of
// |H| and of the actuator ratio; the offsets in volts): a prior at the configured value with the
// configured relative error (trans_max_error, pdh_gain_error), a walk of scale_walk per square
// root of a second, and each measurement weighed by its own variance. A measurement beyond five
// standard deviations is refused, unless three in a row are beyond it on the same side: then
// the level has moved, and the filter starts again from the measurements, provided the new
// level lies within three prior standard deviations of the configured one (kPlausibleSigmas).
// Beyond that nothing is taken: a level 40 times too low is a sideband's resonance seen as a
// passage (its peak is ~2.5 % of the carrier's, its rise the same), not a drift.
//
// Real-time safe: every member function but the constructor is noexcept, allocates nothing and
// takes no locks; pure (no clock: time is the sample index).
#pragma once

#include <cstdint>
#include <limits>
#include <string_view>

#include "lock/options.hpp"
#include "lock/passage_detector.hpp"
#include "lock/planner.hpp"

namespace gl::lock {

// Where a tracked value last came from.
enum class ScaleSource : std::uint8_t {
  kConfigured,  // the configuration (nothing measured yet, or tracking off)
  kRestored,    // the values persisted by an earlier run
  kPassages,    // passages through resonance
  kLock,        // the locked transmission
  kLine,        // the calibration line while locked
};
std::string_view to_string(ScaleSource s) noexcept;

// What the tracked values ask of an operator (bits of TrackedScale::warnings).
namespace scale_warning {
// A tracked value is more than scale_warn from its configured one: beyond the range the velocity
// curves, the thresholds and the servo were checked over. Configure the new value, or find out
// what moved (alignment, a detector).
inline constexpr std::uint8_t kDrift = 1 << 0;
// The locked transmission reaches the ADC's full scale: the lock, and the slowest passages the
// velocity curves were fitted for, are clipped (T_max is then measured from faster passages
// only, and a clipped passage is declined). Lower the transmission detector's gain.
inline constexpr std::uint8_t kClipping = 1 << 1;
}  // namespace scale_warning

// The tracked values, their uncertainties and their sources. Trivially copyable: published in
// the loop's status, persisted by the daemon, restored from it.
struct TrackedScale {
  double trans_max_V = 0.0;       // T_max: the transmission on resonance as the ADC reads it [V]
  double trans_offset_V = 0.0;    // the transmission's dark level [V]
  double pdh_offset_V = 0.0;      // the PDH signal far from any resonance [V]
  double pdh_gain_V_per_m = 0.0;  // H, signed [V/m]
  double actuator_ratio = 1.0;    // the loop's H K_act over H x the configured K_act [1]
  // One standard deviation: relative for T_max (of T_max - offset), H and the actuator ratio,
  // absolute for the offsets [V].
  double trans_max_sigma = 0.0;
  double pdh_gain_sigma = 0.0;
  double actuator_sigma = 0.0;
  double trans_offset_sigma_V = 0.0;
  double pdh_offset_sigma_V = 0.0;
  ScaleSource trans_max_source = ScaleSource::kConfigured;
  ScaleSource pdh_gain_source = ScaleSource::kConfigured;
  ScaleSource actuator_source = ScaleSource::kConfigured;
  ScaleSource offset_source = ScaleSource::kConfigured;
  std::uint64_t passages = 0;     // passage measurements taken
  std::uint64_t lock_chunks = 0;  // 10 ms stretches of locked transmission taken
  std::uint64_t lines = 0;        // calibration-line measurements taken
  std::uint64_t darks = 0;        // dark stretches taken
  std::uint64_t refused = 0;      // measurements refused (beyond five sigma, or implausible)
  // The last passage's own estimates, taken or not (NaN before one): T_max [V], |H| [V/m] and the
  // speed its rise gives [m/s] (for the studies of the estimators, docs/method.md, Section 13).
  double passage_trans_max_V = std::numeric_limits<double>::quiet_NaN();
  double passage_pdh_gain_V_per_m = std::numeric_limits<double>::quiet_NaN();
  double passage_speed_m_s = std::numeric_limits<double>::quiet_NaN();
  double line_phase_deg = 0.0;  // the last line measurement's phase against the loop model
  double line_hz = 0.0;         // the line's frequency (the servo's unity gain frequency) [Hz]
  // |G| at the line from the last measurement: the servo's output over the output it sums to
  // there (1 at the design's unity gain frequency); 0 before any [1].
  double loop_gain_at_line = 0.0;
  std::int64_t sample = 0;    // controller sample of the last change
  double clip_V = 0.0;        // the ADC's clip level of the raw transmission (0: unknown)
  std::uint8_t warnings = 0;  // scale_warning bits
  bool tracking = false;      // track_scale was on
};

// What a passage told the tracker.
enum class PassageCheck : std::uint8_t {
  kNotMeasured,   // nothing to take (force on its rise, clipped, no rise, tracking off)
  kMeasured,      // T_max (and H) measured
  kInconsistent,  // its peak disagrees with the tracked T_max for its rise: refused
};

class ScaleTracker {
 public:
  static constexpr int kDarkBlock = 64;               // samples per dark block
  static constexpr int kDarkMinBlocks = 8;            // a dark stretch shorter than this is skipped
  static constexpr int kLockChunk = 2000;             // samples of locked transmission per estimate
  static constexpr double kLockSettle_s = 0.05;       // after the lock, before anything is taken
  static constexpr double kLockRelativeError = 1e-4;  // one lock chunk's T_max [1]
  static constexpr double kLineMinError = 1e-3;       // one line measurement's floor [1]
  static constexpr double kLineFirstError = 1e-2;     // the first, before successive ones tell
  static constexpr double kLineSettle_s = 0.1;        // the line runs this long before it measures
  static constexpr double kLineMaxPhaseDeg = 45.0;    // beyond: refused (model or sign wrong)
  static constexpr double kPlausibleSigmas = 3.0;     // a new level this close to the configured
  // A passage whose peak is above this share of the tracked T_max is the carrier's (a sideband's
  // resonance gives ~2.5 % on the default cavity, the fastest passage handled ~35 %).
  static constexpr double kCarrierShare = 0.1;

  ScaleTracker() = default;

  // The configured values, their prior errors, the curves, the line. `keep`: a value tracked so
  // far is kept unless its configured value (or its tracking) changed; else all restart from the
  // configuration. The line runs at line_hz, where the loop model's plant is line_plant
  // (ControllerConfig).
  void configure(const ControllerOptions& o, double line_hz, double line_plant_re,
                 double line_plant_im, bool keep) noexcept;
  // Back to the configured values (an operator's `forget`).
  void forget(std::int64_t n) noexcept;
  // Values persisted by an earlier run, as the prior (the caller widens their sigmas by the time
  // since they were written). Ignored while tracking is off, and for a quantity whose sigma is
  // not finite and positive.
  void restore(const TrackedScale& s, std::int64_t n) noexcept;
  // The ADC's clip level for the raw transmission [V] (0: not known).
  void set_clip_level(double raw_V) noexcept;

  // --- what the controller uses -------------------------------------------------------------
  double trans_offset_V() const noexcept { return pub_.trans_offset_V; }
  double pdh_offset_V() const noexcept { return pub_.pdh_offset_V; }
  double trans_span_V() const noexcept { return span_V_; }  // T_max - the offset [V]
  double pdh_gain_V_per_m() const noexcept { return pub_.pdh_gain_V_per_m; }
  // Multiplies the servo's input: the configured loop gain over the tracked one.
  double servo_gain() const noexcept { return servo_gain_; }
  // The transmission's clip level with the offset removed [V] (0: not known).
  double clip_V() const noexcept {
    return clip_raw_V_ > 0.0 ? clip_raw_V_ - trans_offset_V() : 0.0;
  }
  const TrackedScale& state() const noexcept { return pub_; }

  // --- measurements (per sample, from Controller::update) -----------------------------------
  // The raw readings of a sample; `dark`: no passage window is open and the transmission is below
  // its exit level. Blocks of kDarkBlock consecutive dark samples make the stretch.
  void dark_sample(std::int64_t n, double pdh_V, double trans_V, bool dark) noexcept;
  // A measured passage (offsets removed); `quiet`: no force reached the mirror during its rise.
  // kMeasured: T_max moved (the caller moves its thresholds).
  PassageCheck passage(std::int64_t n, const Passage& p, bool quiet) noexcept;
  // Locked: the sample's PDH and transmission with the offsets removed, whether the raw
  // transmission clipped, the servo's output and the output written (the line included).
  void locked_sample(std::int64_t n, double pdh_V, double trans_V, bool clipped, double servo_V,
                     double out_V) noexcept;
  // Not locked: the sums of a lock and of the line are dropped, the line stops.
  void not_locked() noexcept;
  // The calibration line's part of the output for this sample while locked [V] (0 otherwise).
  double line_command(std::int64_t n) noexcept;

 private:
  // A scalar Kalman filter on a random walk.
  struct Estimate {
    double x = 0.0;      // the estimate
    double p = 0.0;      // its variance
    std::int64_t n = 0;  // the sample it is for
    int strikes = 0;     // consecutive refusals, signed by the side they were on
    // The plausible range of a new level after three strikes (the configured value +- three prior
    // standard deviations).
    double lo = -1e300, hi = 1e300;
    void predict(std::int64_t now, double q_per_sample) noexcept;
    bool update(double z, double r) noexcept;  // false: refused
  };
  static Estimate prior(double x, double sigma, std::int64_t n) noexcept;

  void publish(std::int64_t n) noexcept;
  void lock_sample(std::int64_t n, double pdh_V, double trans_V, bool clipped) noexcept;
  void line_sample(std::int64_t n, double pdh_V, double servo_V, double out_V) noexcept;
  void finish_lock_chunk(std::int64_t n) noexcept;
  // A carrier passage in `direction` (+1/-1): the dark stretch before it is taken if the carrier
  // passage before it went the same way.
  void carrier_passage(std::int64_t n, int direction) noexcept;
  void finish_line(std::int64_t n) noexcept;

  ControllerOptions o_{};
  bool track_ = false;
  RiseCurve rise_{};
  VelocityCurve curve1_{};
  double fs_ = 200e3;
  double q_rel_ = 0.0;  // relative variance per sample of the walk
  double line_plant_re_ = 0.0, line_plant_im_ = 0.0;
  double clip_raw_V_ = 0.0;

  Estimate span_;   // ln(T_max - offset)
  Estimate gain_;   // ln |H|
  Estimate act_;    // ln actuator ratio
  Estimate t_off_;  // [V]
  Estimate p_off_;  // [V]
  double span_V_ = 0.0;
  double servo_gain_ = 1.0;
  TrackedScale pub_{};

  // Dark stretch.
  int dark_n_ = 0;
  double dark_t_ = 0.0, dark_p_ = 0.0;
  int dark_blocks_ = 0;
  double best_t_ = 0.0, best_p_ = 0.0;
  int last_direction_ = 0;

  // Lock.
  std::int64_t locked_since_ = -1;
  int chunk_n_ = 0;
  double sx_ = 0.0, sy_ = 0.0, sxx_ = 0.0, sxy_ = 0.0;
  double chunk_min_ = 0.0, chunk_max_ = 0.0;
  bool chunk_clipped_ = false;

  // Line.
  bool line_on_ = false;
  double line_c_ = 1.0, line_s_ = 0.0;    // the line's phasor at this sample
  double line_dc_ = 1.0, line_ds_ = 0.0;  // its rotation per sample
  std::int64_t line_n_ = 0;               // samples summed
  std::int64_t line_samples_ = 0;         // per measurement
  std::int64_t line_age_ = 0;             // samples since the line started
  std::int64_t line_settle_ = 0;          // kLineSettle_s in samples
  double win_c_ = 1.0, win_s_ = 0.0;      // the window's phasor 2 pi j / N
  double win_dc_ = 1.0, win_ds_ = 0.0;    // its rotation per sample
  double e_re_ = 0.0, e_im_ = 0.0, u_re_ = 0.0, u_im_ = 0.0;
  double s_re_ = 0.0, s_im_ = 0.0;  // the servo's own output
  double line_var_ = 0.0;           // variance of one measurement, from successive ones [1]
  double line_last_ = 0.0;          // the last measurement's ln k
  bool line_first_ = true;
};

}  // namespace gl::lock
