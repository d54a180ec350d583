// The kinematic test cavity: exact constant-acceleration motion plus the actuator, seen through
// the steady-state Airy and PDH responses. It is the plant for the control core's tests and the
// foundation demo: simple enough that every guided-lock formula holds exactly on it, so a
// failure points at the controller, not the physics.
//
// Pure and real-time safe. The actuator command is applied `latency_samples` after it is given
// (a delay line), as the real loop applies outputs one block plus one sample late.
#pragma once

#include <array>
#include <cmath>
#include <cstdint>

#include "sim/airy.hpp"

namespace gl::sim {

struct KinematicCavityOptions {
  double sample_rate_hz = 200e3;
  double wavelength_m = 1064e-9;
  double finesse = 500.0;
  double trans_max_V = 8.0;                  // transmitted power signal on resonance [V]
  double pdh_gain_V_per_m = 1.0e10;          // PDH slope at resonance H [V/m]
  double actuator_gain_m_s2_per_V = 180e-6;  // length acceleration per DAC volt [m/s^2/V]
  double dac_limit_V = 10.0;                 // actuator saturation [V]
  int latency_samples = 21;                  // command-to-force delay [samples], < 64
  int sensing_delay_samples = 0;             // signals seen this late (a crude stand-in for the
                                             // cavity's build-up lag) [samples], < 64
  double x0_m = 0.0;                         // initial length deviation [m]
  double v0_m_s = 0.0;                       // initial velocity [m/s]
  double a0_m_s2 = 0.0;                      // own constant acceleration [m/s^2]
};

class KinematicCavity {
 public:
  struct Sample {
    double pdh_V;
    double trans_V;
  };

  explicit KinematicCavity(const KinematicCavityOptions& o)
      : o_(o),
        mirrors_(mirrors_for_finesse(o.finesse)),
        pdh_norm_(o.pdh_gain_V_per_m * o.wavelength_m / (4.0 * std::numbers::pi) /
                  pdh_shape_slope(mirrors_)),
        dt_(1.0 / o.sample_rate_hz),
        x_(o.x0_m),
        v_(o.v0_m_s) {}

  // The optical signals at the current state (before this sample's motion), or as they were
  // sensing_delay_samples ago.
  Sample observe() noexcept {
    const double phi = round_trip_phase(x_, o_.wavelength_m);
    const Sample now{pdh_norm_ * pdh_shape(phi, mirrors_),
                     o_.trans_max_V * airy_normalised(phi, mirrors_)};
    if (o_.sensing_delay_samples == 0) return now;
    if (!seen_filled_) {
      seen_.fill(now);
      seen_filled_ = true;
    }
    seen_[seen_head_] = now;
    seen_head_ = (seen_head_ + 1) % kDelay;
    return seen_[(seen_head_ + kDelay - 1 - o_.sensing_delay_samples) % kDelay];
  }

  // Gives the actuator command for this sample and advances the state by one sample, exactly
  // (constant acceleration over the sample).
  void advance(double dac_V) noexcept {
    delay_[head_] = std::fmax(-o_.dac_limit_V, std::fmin(o_.dac_limit_V, dac_V));
    head_ = (head_ + 1) % kDelay;
    const int tail = (head_ + kDelay - 1 - o_.latency_samples) % kDelay;
    const double applied = delay_[tail];
    const double a = o_.a0_m_s2 + o_.actuator_gain_m_s2_per_V * applied;
    x_ += v_ * dt_ + 0.5 * a * dt_ * dt_;
    v_ += a * dt_;
    last_applied_V_ = applied;
    t_s_ += dt_;
  }

  double x_m() const noexcept { return x_; }
  double v_m_s() const noexcept { return v_; }
  double t_s() const noexcept { return t_s_; }
  double last_applied_V() const noexcept { return last_applied_V_; }
  void set_own_acceleration(double a_m_s2) noexcept { o_.a0_m_s2 = a_m_s2; }
  const KinematicCavityOptions& options() const noexcept { return o_; }

 private:
  static constexpr int kDelay = 64;
  KinematicCavityOptions o_;
  Mirrors mirrors_;
  double pdh_norm_;
  double dt_;
  double x_;
  double v_;
  double t_s_ = 0.0;
  double last_applied_V_ = 0.0;
  std::array<double, kDelay> delay_{};
  int head_ = 0;
  std::array<Sample, kDelay> seen_{};
  int seen_head_ = 0;
  bool seen_filled_ = false;
};

}  // namespace gl::sim
