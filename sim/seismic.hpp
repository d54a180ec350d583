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
// ## Discretisation
//
// Each component runs in controllable canonical form z = (y, y', y''), so x, v and a are states
// (relative degree 3: v and a are exact derivatives of x). The noise is held over each sample
// (zero-order hold, variance 1/dt) and the filter discretised exactly for that input, so the
// generated sequence is the continuous process driven by a held input: its PSD differs from the
// design by the factor sinc^2(f dt), below 1e-6 relative under 100 Hz at 200 kHz.
//
// Real-time safe after construction: next() is noexcept, allocation-free, two normal deviates
// (drawn in blocks, NormalStream) and two 3x3 products per sample.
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
};

class SeismicModel {
 public:
  struct State {
    double x_m = 0.0;
    double v_m_s = 0.0;
    double a_m_s2 = 0.0;
  };

  // Throws std::invalid_argument for non-positive frequencies, Q or sample rate.
  SeismicModel(const SeismicParams& p, double sample_rate_hz, std::uint64_t seed);

  // Advances one sample and returns the new displacement [m]. Real-time safe.
  double next() noexcept {
    // Both components at once, one per lane: the same products and sums in the same order as
    // the scalar form, so the result is bit for bit that of two scalar 3x3 products.
    const Lanes w = rng_.next2();
    const Lanes z0 = f_[0] * z_[0] + f_[1] * z_[1] + f_[2] * z_[2] + gamma_[0] * w;
    const Lanes z1 = f_[3] * z_[0] + f_[4] * z_[1] + f_[5] * z_[2] + gamma_[1] * w;
    const Lanes z2 = f_[6] * z_[0] + f_[7] * z_[1] + f_[8] * z_[2] + gamma_[2] * w;
    z_[0] = z0;
    z_[1] = z1;
    z_[2] = z2;
    update_state();
    return s_.x_m;
  }

  const State& state() const noexcept { return s_; }

  // One-sided displacement amplitude spectral density of the design [m/sqrt(Hz)].
  double design_asd_m_rtHz(double f_hz) const;
  // Stationary rms of displacement [m], velocity [m/s] and acceleration [m/s^2] of the design.
  double design_rms_x_m() const noexcept { return rms_[0]; }
  double design_rms_v_m_s() const noexcept { return rms_[1]; }
  double design_rms_a_m_s2() const noexcept { return rms_[2]; }
  const SeismicParams& params() const noexcept { return p_; }

 private:
  // Two doubles, lane k for component k (GCC/Clang vector extension; element-wise IEEE
  // arithmetic, compiled to SSE2 on x86-64 and to NEON on AArch64).
  using Lanes = double __attribute__((vector_size(16)));

  void update_state() noexcept {
    const Lanes x = gain_ * z_[0];
    const Lanes v = gain_ * z_[1];
    const Lanes a = gain_ * z_[2];
    s_.x_m = x[0] + x[1];
    s_.v_m_s = v[0] + v[1];
    s_.a_m_s2 = a[0] + a[1];
  }

  SeismicParams p_;
  NormalStream rng_;
  // Per component (lane): the discrete transition matrix, row-major 3x3; the input column,
  // already scaled by 1/sqrt(dt); the state z = (y, y', y'').
  Lanes f_[9]{};
  Lanes gamma_[3]{};
  Lanes z_[3]{};
  Lanes gain_{};  // G and G g
  std::array<double, 3> rms_{};
  State s_{};
};

}  // namespace gl::sim
