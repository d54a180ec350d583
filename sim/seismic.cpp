// See seismic.hpp for the model and its calibration.
#include "sim/seismic.hpp"

#include <cmath>
#include <complex>
#include <numbers>
#include <stdexcept>

#include "sim/state_space.hpp"

namespace gl::sim {

namespace {

constexpr double kTwoPi = 2.0 * std::numbers::pi;

// Denominator (s^2 + w s / q + w^2)(s + wc) = s^3 + c2 s^2 + c1 s + c0, companion form.
Eigen::MatrixXd companion(double f_hz, double q, double pole_hz) {
  const double w = kTwoPi * f_hz;
  const double wc = kTwoPi * pole_hz;
  const double c2 = wc + w / q;
  const double c1 = w * w + wc * w / q;
  const double c0 = w * w * wc;
  Eigen::MatrixXd a(3, 3);
  a << 0, 1, 0, 0, 0, 1, -c0, -c1, -c2;
  return a;
}

std::complex<double> response(double f_eval_hz, double f_hz, double q, double pole_hz) {
  const std::complex<double> s(0.0, kTwoPi * f_eval_hz);
  const double w = kTwoPi * f_hz;
  const double wc = kTwoPi * pole_hz;
  return 1.0 / ((s * s + w / q * s + w * w) * (s + wc));
}

}  // namespace

SeismicModel::SeismicModel(const SeismicParams& p, double sample_rate_hz, std::uint64_t seed)
    : p_(p), rng_(seed, 0x5e15) {
  if (!(sample_rate_hz > 0.0) || !(p.microseism_hz > 0.0) || !(p.microseism_q > 0.0) ||
      !(p.microseism_pole_hz > 0.0) || !(p.pendulum_hz > 0.0) || !(p.pendulum_q > 0.0) ||
      !(p.pendulum_pole_hz > 0.0) || !(p.pendulum_weight >= 0.0) || !(p.velocity_rms_m_s >= 0.0)) {
    throw std::invalid_argument("SeismicModel: frequencies, Q and sample rate must be positive");
  }
  const double dt = 1.0 / sample_rate_hz;
  const std::array<Eigen::MatrixXd, 2> a = {
      companion(p.microseism_hz, p.microseism_q, p.microseism_pole_hz),
      companion(p.pendulum_hz, p.pendulum_q, p.pendulum_pole_hz)};
  Eigen::MatrixXd b = Eigen::MatrixXd::Zero(3, 1);
  b(2, 0) = 1.0;

  std::array<Eigen::MatrixXd, 2> cov;
  for (int k = 0; k < 2; ++k) cov[k] = stationary_covariance(a[k], b);
  const double weight2 = p.pendulum_weight * p.pendulum_weight;
  const double var_v_unit = cov[0](1, 1) + weight2 * cov[1](1, 1);
  const double g = p.velocity_rms_m_s / std::sqrt(var_v_unit);
  gain_ = Lanes{g, g * p.pendulum_weight};
  for (int i = 0; i < 3; ++i) {
    rms_[i] = g * std::sqrt(cov[0](i, i) + weight2 * cov[1](i, i));
  }

  for (int k = 0; k < 2; ++k) {
    const Discrete d = discretise_zoh(a[k], b, dt);
    for (int i = 0; i < 3; ++i) {
      for (int j = 0; j < 3; ++j) f_[3 * i + j][k] = d.phi(i, j);
      gamma_[i][k] = d.gamma(i, 0) / std::sqrt(dt);
    }
    // Start in the stationary distribution: z = L n with L L^T = P.
    const Eigen::MatrixXd l = Eigen::LLT<Eigen::MatrixXd>(cov[k]).matrixL();
    Eigen::Vector3d n;
    for (int i = 0; i < 3; ++i) n(i) = rng_.next();
    const Eigen::Vector3d z = l * n;
    for (int i = 0; i < 3; ++i) z_[i][k] = z(i);
  }
  update_state();
}

double SeismicModel::design_asd_m_rtHz(double f_hz) const {
  const double h1 =
      std::norm(response(f_hz, p_.microseism_hz, p_.microseism_q, p_.microseism_pole_hz));
  const double h2 = std::norm(response(f_hz, p_.pendulum_hz, p_.pendulum_q, p_.pendulum_pole_hz));
  // One-sided PSD = 2 x two-sided.
  return std::sqrt(2.0 * (gain_[0] * gain_[0] * h1 + gain_[1] * gain_[1] * h2));
}

}  // namespace gl::sim
