// The free (seismic) motion of the cavity length: a zero-mean stationary Gaussian process
// generated in the time domain by a stable shaping filter driven by seeded white noise. Endless
// (no pre-generated buffer) and stationary from the first sample: the initial state is drawn
// from the filter's stationary distribution.
//
// ## The spectrum and why
//
// The length is the sum of two independent components, each white noise through a third-order
// filter (two-sided input PSD 1, gain G common to both):
//
//   x(s) = G [ H_ms(s) w1 + g H_p(s) w2 ],
//   H_ms(s) = 1 / ((s^2 + w_ms s / Q_ms + w_ms^2) (s + w_c1))      microseism, f_ms = 0.255 Hz, Q
//   10 H_p(s)  = 1 / ((s^2 + w_p s / Q_p + w_p^2) (s + w_c2))         pendulum,   f_p = 1 Hz,    Q
//   10
//
// with w_c1 = 2 pi 0.45 Hz, w_c2 = 2 pi 1 Hz, g = 1.25 (relative weight, amplitude), and G set so
// that the rms velocity is 3.6 um/s. The one-sided displacement ASD is
// sqrt(2) G sqrt(|H_ms|^2 + g^2 |H_p|^2) (design_asd_m_rtHz()): flat below the 0.255 Hz
// microseismic peak, falling as 1/f^2 just above it and as 1/f^3 above ~0.5 Hz, with the
// suspension's 1 Hz resonance on top; the velocity power sits below 1 Hz.
//
// Why this shape: it is what the calibration targets of docs (cavity-model.md) require of the
// residual study (guided-lock.md Section 8), and each feature maps to one target:
//   - velocity dominated by the 0.255 Hz microseism: its correlation sets R1 = 1 near 0.58 s;
//   - the 1 Hz pendulum mode decorrelates the acceleration within a few hundred ms, so R2
//     overtakes R1 near 0.45 s and crosses 1 near 0.52 s;
//   - the 1/f^3 fall above 0.5 Hz (acceleration ASD ~ 1/f, a Brownian-like acceleration) gives
//     R2 ~ dt^1.5 at short dt, and its level gives R2 = 0.1 at 0.13 s. A steeper fall (1/f^4, as a
//     pendulum on 1/f^2 ground motion would give) makes R2 ~ dt^2 and the acceleration too
//     predictable; keeping 1/f^2 up to 1 Hz (the spec's coarse description) gives
//     sigma_a / sigma_v ~ 5 /s and R1 = 1 near 0.3 s, missing the targets. The targets win.
//   - the 3.6 um/s rms velocity gives, for a Gaussian process, Rayleigh-distributed speeds at
//     resonance passages with mean sigma_v sqrt(pi/2) = 4.5 um/s, 1 % above 11 um/s and 86 %
//     above 2 um/s.
// The shape parameters were fitted with the closed-form R_k(dt) = sqrt(int S_v |H_k|^2 df /
// sigma_v^2), H_1 = 1 - e^{i w dt}, H_2 = 1 + i w dt - e^{i w dt}, then checked in the time
// domain with `guidelock-sim residual` (docs/cavity-model-notes.md).
//
//
// ## Discretisation
//
// Each component runs in controllable canonical form z = (y, y', y''), so x, v and a are states
// (relative degree 3: v and a are exact derivatives of x). The driving noise is held over
// `hold` samples (T = hold / sample_rate_hz, hold = sample_rate_hz / noise_rate_hz rounded and
// at least 1: 10 samples, T = 50 us, at the defaults) with variance 1/T, and each component is
// discretised exactly over T for that held input. The states at the block boundaries are then
// those of the continuous process driven by a held input: its PSD differs from the design by
// the factor sinc^2(f T), 1e-5 relative at 100 Hz and 1e-3 at 1 kHz, where the displacement
// ASD is already 1e-9 of its low-frequency level.
//
// Inside a block the input is constant and the motion analytic: x at the samples between block
// boundaries is the degree-4 Taylor polynomial of the exact solution about the block start
// (y''' and y'''' from the filter equation with the held input), and v and a are its exact
// derivatives. The truncation error is |x^(5)| t^5 / 120 at t < T; hold_error_bound() gives it
// for a 5-sigma input. At the defaults that is 1e-24 m (1e-17 rad of optical phase, below the
// rounding of x itself), 3e-14 of the rms velocity and 1.3e-9 of the rms acceleration. hold =
// 1 is the exact per-sample discretisation. A seed reproduces a run bit for bit.
//
// Cost: two normal deviates (drawn in blocks, NormalStream) and two 3x3 products per hold
// block, and per sample one Horner evaluation of x, v and a. Real-time safe after construction:
// next() is noexcept and allocation-free.
#pragma once

#include <array>
#include <cstdint>

#include "sim/rng.hpp"

namespace gl::sim {

struct SeismicParams {
  double velocity_rms_m_s = 3.6e-6;  // rms of dx/dt [m/s]
  double microseism_hz = 0.255;      // microseismic peak [Hz]
  double microseism_q = 10.0;        // its quality factor [1]
  double microseism_pole_hz = 0.45;  // extra pole of the microseismic component [Hz]
  double pendulum_hz = 1.0;          // suspension resonance [Hz]
  double pendulum_q = 10.0;          // its quality factor [1]
  double pendulum_weight = 1.25;  // amplitude of the pendulum component relative to the other [1]
  double pendulum_pole_hz = 1.0;  // extra pole of the pendulum component [Hz]
  double noise_rate_hz = 20e3;    // rate of the held driving noise [Hz] (see Discretisation)
};

class SeismicModel {
 public:
  struct State {
    double x_m = 0.0;
    double v_m_s = 0.0;
    double a_m_s2 = 0.0;
  };

  // Bounds of the in-block truncation error (Discretisation) for a held input of 5 sigma in
  // both components at once.
  struct HoldErrorBound {
    double x_m = 0.0;
    double v_m_s = 0.0;
    double a_m_s2 = 0.0;
  };

  // Throws std::invalid_argument for non-positive frequencies, Q, noise rate or sample rate.
  SeismicModel(const SeismicParams& p, double sample_rate_hz, std::uint64_t seed);

  // Advances one sample and returns the new displacement [m]. Real-time safe.
  double next() noexcept {
    if (++k_ < hold_) [[likely]] {
      evaluate(static_cast<double>(k_) * dt_);
    } else {
      next_block();
    }
    return s_.x_m;
  }

  const State& state() const noexcept { return s_; }

  // Samples per held noise value, and the truncation bound of the samples inside a block.
  int hold() const noexcept { return hold_; }
  const HoldErrorBound& hold_error_bound() const noexcept { return bound_; }

  // One-sided displacement amplitude spectral density of the design [m/sqrt(Hz)].
  double design_asd_m_rtHz(double f_hz) const;
  // Stationary rms of displacement [m], velocity [m/s] and acceleration [m/s^2] of the design.
  double design_rms_x_m() const noexcept { return rms_[0]; }
  double design_rms_v_m_s() const noexcept { return rms_[1]; }
  double design_rms_a_m_s2() const noexcept { return rms_[2]; }
  const SeismicParams& params() const noexcept { return p_; }

 private:
  // x, v and a at time t into the block: one Horner recursion for (x, v) side by side (v's
  // degree-4 coefficient is 0, which leaves its lane bit for bit the scalar cubic), one for a.
  [[gnu::always_inline]] void evaluate(double t) noexcept {
    const Lanes tt = {t, t};
    Lanes xv = poly_xv_[3] + tt * poly_xv_[4];
    double a = poly_a_[1] + t * poly_a_[2];
    xv = poly_xv_[2] + tt * xv;
    a = poly_a_[0] + t * a;
    xv = poly_xv_[1] + tt * xv;
    xv = poly_xv_[0] + tt * xv;
    s_.x_m = xv[0];
    s_.v_m_s = xv[1];
    s_.a_m_s2 = a;
  }

  // The exact state at the block boundary, then the next held input and start_block().
  void next_block() noexcept;
  // s_ and the block's polynomials from z_ and u_.
  void start_block() noexcept;

  SeismicParams p_;
  NormalStream rng_;
  int hold_ = 1;
  int k_ = 0;        // sample index inside the block
  double dt_ = 0.0;  // sample period [s]
  // Per component (lane): the transition matrix over a block, row-major 3x3, and its input
  // column; the state z = (y, y', y'') at the block start; the held input u (variance 1/T); the
  // companion coefficients (c0, c1, c2) of y''' = u - c0 y - c1 y' - c2 y''.
  Lanes f_[9]{};
  Lanes gamma_[3]{};
  Lanes z_[3]{};
  Lanes u_{};
  Lanes c_[3]{};
  double u_scale_ = 0.0;  // 1 / sqrt(T)
  Lanes gain_{};          // G and G g
  // The block's Taylor coefficients in t: x in lane 0 (degree 4), v in lane 1 (degree 3); a.
  Lanes poly_xv_[5]{};
  double poly_a_[3]{};
  std::array<double, 3> rms_{};
  HoldErrorBound bound_{};
  State s_{};
};

}  // namespace gl::sim
