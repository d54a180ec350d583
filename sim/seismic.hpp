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
// that the rms velocity of one cavity is 3.7 um/s (5.2 um/s for the difference of two: The
// reference cavity). The one-sided displacement ASD is
// sqrt(2) G sqrt(|H_ms|^2 + g^2 |H_p|^2) (design_asd_m_rtHz()): flat below the 0.255 Hz
// microseismic peak, falling as 1/f^2 just above it and as 1/f^3 above ~0.5 Hz, with the
// suspension's 1 Hz resonance on top; the velocity power sits below 1 Hz.
//
// Why this shape: it is what the calibration targets (docs/cavity-model.md) require of the
// residual study (docs/method.md Section 8), and each feature maps to one target:
//   - velocity dominated by the 0.255 Hz microseism: its correlation sets R1 = 1 near 0.58 s;
//   - the 1 Hz pendulum mode decorrelates the acceleration within a few hundred ms, so R2
//     overtakes R1 near 0.45 s and crosses 1 near 0.52 s;
//   - the 1/f^3 fall above 0.5 Hz (acceleration ASD ~ 1/f, a Brownian-like acceleration) gives
//     R2 ~ dt^1.5 at short dt, and its level gives R2 = 0.1 at 0.13 s. A steeper fall (1/f^4, as a
//     pendulum on 1/f^2 ground motion would give) makes R2 ~ dt^2 and the acceleration too
//     predictable; keeping 1/f^2 up to 1 Hz (the spec's coarse description) gives
//     sigma_a / sigma_v ~ 5 /s and R1 = 1 near 0.3 s, missing the targets. The targets win.
//   - the level sets the passage speeds. The target (about 4.5 um/s) is the mean speed of the
//     first passage after a random moment, which is what the method's deceleration test met
//     (it armed at a random time): a passage is that one for every moment in the dwell before
//     it, and slow passages follow long dwells, so this mean is about 0.7 of the mean over all
//     passages (Rice: Rayleigh-distributed, mean sigma_v sqrt(pi/2)). With the reference cavity
//     in, sigma_v = sqrt(2) 3.7 um/s = 5.2 um/s: all passages 6.6 um/s on average, the first
//     after a random moment 4.5 um/s (8 seeds of 1000 s at 3.6 um/s gave 4.38 um/s, scaled
//     linearly), 95 % of those below ~10 um/s (guidelock-sim residual, docs/cavity-model.md).
//     The shape, and so every R target, does not depend on the level.
// The shape parameters were fitted with the closed-form R_k(dt) = sqrt(int S_v |H_k|^2 df /
// sigma_v^2), H_1 = 1 - e^{i w dt}, H_2 = 1 + i w dt - e^{i w dt}, then checked in the time
// domain with `guidelock-sim residual` (docs/cavity-model.md).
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
// ## The reference cavity
//
// The laser is stabilised to a second, identical suspended cavity, so its frequency follows that
// cavity's length: delta nu / nu = -delta L_ref / L. Relative to the laser, the acquired cavity's
// length then moves by delta L_eff = delta L - delta L_ref (equal lengths), and that difference
// is what the PDH readout sees. The reference's motion is a second, independent realisation of
// the same filters (its own noise stream), with amplitude `reference_level` times this cavity's
// (1 by default: identical cavities on the same ground; 0: a perfectly stable laser). The two
// are independent (no correlation is modelled: the two arms of the method's prototype stand 300 m
// apart, where the microseism above 0.1 Hz is largely incoherent), so the effective motion has
// the same spectral shape and sqrt(1 + level^2) times the amplitude; design_*() describe it.
// Only the acquired cavity's mirror is pushed by the actuator (the Cavity adds that on top).
//
// The per-sample cost does not grow with the reference: the two cavities share the hold blocks,
// so the block's Taylor polynomial is formed once for the difference, and next() evaluates one
// polynomial as before. At the block boundaries the reference costs a second pair of 3x3
// products and two more deviates.
//
// Cost: two normal deviates (drawn in blocks, NormalStream) and two 3x3 products per hold
// block and cavity, and per sample one Horner evaluation of x, v and a. Real-time safe after
// construction: next() is noexcept and allocation-free.
#pragma once

#include <array>
#include <cstdint>

#include "sim/rng.hpp"

namespace gl::sim {

struct SeismicParams {
  double velocity_rms_m_s = 3.7e-6;  // rms of dx/dt of this cavity alone [m/s]
  double microseism_hz = 0.255;      // microseismic peak [Hz]
  double microseism_q = 10.0;        // its quality factor [1]
  double microseism_pole_hz = 0.45;  // extra pole of the microseismic component [Hz]
  double pendulum_hz = 1.0;          // suspension resonance [Hz]
  double pendulum_q = 10.0;          // its quality factor [1]
  double pendulum_weight = 1.25;  // amplitude of the pendulum component relative to the other [1]
  double pendulum_pole_hz = 1.0;  // extra pole of the pendulum component [Hz]
  double noise_rate_hz = 20e3;    // rate of the held driving noise [Hz] (see Discretisation)
  // Amplitude of the reference cavity's free motion relative to this cavity's, subtracted from
  // it (The reference cavity); 0 = the laser is perfectly stable [1].
  double reference_level = 1.0;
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

  // The effective motion: this cavity's own minus the reference cavity's.
  const State& state() const noexcept { return s_; }
  // The reference cavity's motion at the same instant (computed on demand; zero when its level
  // is 0). state() + reference_state() is this cavity's own motion.
  State reference_state() const noexcept;

  // Samples per held noise value, and the truncation bound of the samples inside a block.
  int hold() const noexcept { return hold_; }
  const HoldErrorBound& hold_error_bound() const noexcept { return bound_; }

  // One-sided displacement amplitude spectral density of the design [m/sqrt(Hz)], of the
  // effective motion; reference_asd_m_rtHz() is the reference cavity's alone.
  double design_asd_m_rtHz(double f_hz) const;
  double reference_asd_m_rtHz(double f_hz) const;
  // Stationary rms of displacement [m], velocity [m/s] and acceleration [m/s^2] of the design
  // (the effective motion).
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

  // One cavity's filters: the two components side by side (lanes), their state z = (y, y',
  // y'') at the block start, the held input u (variance 1/T) and its noise stream.
  struct Filters {
    Filters(std::uint64_t seed, std::uint64_t stream) noexcept : rng(seed, stream) {}
    NormalStream rng;
    Lanes z[3]{};
    Lanes u{};
  };
  // x, v, a, jerk and snap at the block start of one cavity's filters, with the gains `gain`.
  struct Derivatives {
    double x, v, a, j, s;
  };
  Derivatives derivatives(const Filters& c, Lanes gain) const noexcept;
  // The exact state of one cavity's filters at the block boundary, and its next held input.
  void advance(Filters& c) noexcept;
  // The exact states at the block boundary, then the next held inputs and start_block().
  void next_block() noexcept;
  // s_ and the block's polynomials from the filters' z and u.
  void start_block() noexcept;

  SeismicParams p_;
  int hold_ = 1;
  int k_ = 0;        // sample index inside the block
  double dt_ = 0.0;  // sample period [s]
  // Per component (lane): the transition matrix over a block, row-major 3x3, and its input
  // column; the companion coefficients (c0, c1, c2) of y''' = u - c0 y - c1 y' - c2 y''.
  Lanes f_[9]{};
  Lanes gamma_[3]{};
  Lanes c_[3]{};
  double u_scale_ = 0.0;  // 1 / sqrt(T)
  Lanes gain_{};          // G and G g
  bool ref_on_ = false;
  Lanes ref_gain_{};         // the reference's gains: gain_ times its level
  Derivatives ref_start_{};  // the reference's motion at the block start
  // The block's Taylor coefficients in t: x in lane 0 (degree 4), v in lane 1 (degree 3); a.
  Lanes poly_xv_[5]{};
  double poly_a_[3]{};
  std::array<double, 3> rms_{};
  HoldErrorBound bound_{};
  State s_{};
  // Last: the noise buffers are large and cold (read once per block).
  Filters own_;  // this cavity
  Filters ref_;  // the reference cavity (unused when its level is 0)
};

}  // namespace gl::sim
