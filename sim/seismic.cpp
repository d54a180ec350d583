// See seismic.hpp for the model and its calibration.
#include "sim/seismic.hpp"

#include <algorithm>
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
    : p_(p), own_(seed, 0x5e15), ref_(seed, 0x7ef5) {
  if (!(sample_rate_hz > 0.0) || !(p.microseism_hz > 0.0) || !(p.microseism_q > 0.0) ||
      !(p.microseism_pole_hz > 0.0) || !(p.pendulum_hz > 0.0) || !(p.pendulum_q > 0.0) ||
      !(p.pendulum_pole_hz > 0.0) || !(p.pendulum_weight >= 0.0) || !(p.velocity_rms_m_s >= 0.0) ||
      !(p.noise_rate_hz > 0.0) || !(p.reference_level >= 0.0)) {
    throw std::invalid_argument(
        "SeismicModel: frequencies, Q, noise rate and sample rate must be positive, the "
        "reference level not negative");
  }
  const double samples_per_noise = sample_rate_hz / p.noise_rate_hz;
  if (!(samples_per_noise <= 1e6)) {
    throw std::invalid_argument("SeismicModel: noise rate below 1e-6 of the sample rate");
  }
  hold_ = std::max(1, static_cast<int>(std::lround(samples_per_noise)));
  dt_ = 1.0 / sample_rate_hz;
  const double t_hold = hold_ / sample_rate_hz;
  u_scale_ = 1.0 / std::sqrt(t_hold);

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
  ref_on_ = p.reference_level > 0.0;
  ref_gain_ = gain_ * p.reference_level;
  // The effective motion is the difference of two independent processes of the same shape.
  const double level = std::sqrt(1.0 + p.reference_level * p.reference_level);
  for (int i = 0; i < 3; ++i) {
    rms_[i] = level * g * std::sqrt(cov[0](i, i) + weight2 * cov[1](i, i));
  }

  for (int k = 0; k < 2; ++k) {
    const Discrete d = discretise_zoh(a[k], b, t_hold);
    for (int i = 0; i < 3; ++i) {
      for (int j = 0; j < 3; ++j) f_[3 * i + j][k] = d.phi(i, j);
      gamma_[i][k] = d.gamma(i, 0);
      c_[i][k] = -a[k](2, i);
    }
  }
  // Each cavity starts in the stationary distribution: z = L n with L L^T = P.
  const auto start = [&cov](Filters& c) {
    for (int k = 0; k < 2; ++k) {
      const Eigen::MatrixXd l = Eigen::LLT<Eigen::MatrixXd>(cov[k]).matrixL();
      Eigen::Vector3d n;
      for (int i = 0; i < 3; ++i) n(i) = c.rng.next();
      const Eigen::Vector3d z = l * n;
      for (int i = 0; i < 3; ++i) c.z[i][k] = z(i);
    }
  };
  start(own_);
  if (ref_on_) start(ref_);

  // Truncation bound (Discretisation), of the effective motion: |x^(5)| t^5 / 120, |v^(4)| t^4 / 24
  // and |a^(3)| t^3 / 6 at the last polynomial sample of a block, with x^(5) = sum_k gain_k y5_k,
  // y5 = -(c0 y2 + c1 y3 + c2 y4) and y3, y4 from the filter equation (yi the i-th derivative), for
  // |u| and every state at 5 sigma, grown by exp(||A|| T) for the drift of the derivatives over the
  // block.
  double x5 = 0.0;
  for (int k = 0; k < 2; ++k) {
    const double c0 = c_[0][k], c1 = c_[1][k], c2 = c_[2][k];
    const double y0 = 5.0 * std::sqrt(cov[k](0, 0)), y1 = 5.0 * std::sqrt(cov[k](1, 1));
    const double y2 = 5.0 * std::sqrt(cov[k](2, 2));
    const double y3 = 5.0 * u_scale_ + c0 * y0 + c1 * y1 + c2 * y2;
    const double y4 = c0 * y1 + c1 * y2 + c2 * y3;
    const double y5 = c0 * y2 + c1 * y3 + c2 * y4;
    const double growth = std::exp(std::max(1.0, c0 + c1 + c2) * t_hold);
    x5 += (gain_[k] + ref_gain_[k]) * y5 * growth;  // both cavities at 5 sigma
  }
  const double t_last = (hold_ - 1) * dt_;
  bound_.x_m = x5 * std::pow(t_last, 5) / 120.0;
  bound_.v_m_s = x5 * std::pow(t_last, 4) / 24.0;
  bound_.a_m_s2 = x5 * std::pow(t_last, 3) / 6.0;

  own_.u = own_.rng.next2() * u_scale_;
  if (ref_on_) ref_.u = ref_.rng.next2() * u_scale_;
  start_block();
}

void SeismicModel::advance(Filters& c) noexcept {
  // Both components at once, one per lane: the same products and sums in the same order as
  // the scalar form, so the result is bit for bit that of two scalar 3x3 products.
  const Lanes z0 = f_[0] * c.z[0] + f_[1] * c.z[1] + f_[2] * c.z[2] + gamma_[0] * c.u;
  const Lanes z1 = f_[3] * c.z[0] + f_[4] * c.z[1] + f_[5] * c.z[2] + gamma_[1] * c.u;
  const Lanes z2 = f_[6] * c.z[0] + f_[7] * c.z[1] + f_[8] * c.z[2] + gamma_[2] * c.u;
  c.z[0] = z0;
  c.z[1] = z1;
  c.z[2] = z2;
  c.u = c.rng.next2() * u_scale_;
}

void SeismicModel::next_block() noexcept {
  advance(own_);
  if (ref_on_) advance(ref_);
  k_ = 0;
  start_block();
}

SeismicModel::Derivatives SeismicModel::derivatives(const Filters& c, Lanes gain) const noexcept {
  // y3 and y4 from the filter equation with the held input.
  const Lanes y3 = c.u - c_[0] * c.z[0] - c_[1] * c.z[1] - c_[2] * c.z[2];
  const Lanes y4 = -(c_[0] * c.z[1] + c_[1] * c.z[2] + c_[2] * y3);
  const Lanes gx = gain * c.z[0], gv = gain * c.z[1], ga = gain * c.z[2];
  const Lanes gj = gain * y3, gs = gain * y4;
  return {gx[0] + gx[1], gv[0] + gv[1], ga[0] + ga[1], gj[0] + gj[1], gs[0] + gs[1]};
}

SeismicModel::State SeismicModel::reference_state() const noexcept {
  const double t = static_cast<double>(k_) * dt_;
  const Derivatives& d = ref_start_;
  State r;
  r.x_m = d.x + t * (d.v + t * (d.a / 2.0 + t * (d.j / 6.0 + t * d.s / 24.0)));
  r.v_m_s = d.v + t * (d.a + t * (d.j / 2.0 + t * d.s / 6.0));
  r.a_m_s2 = d.a + t * (d.j + t * d.s / 2.0);
  return r;
}

void SeismicModel::start_block() noexcept {
  // The derivatives at the block start, of the difference of the two cavities' motions.
  const Derivatives own = derivatives(own_, gain_);
  double x = own.x, v = own.v, a = own.a, j = own.j, s = own.s;
  if (ref_on_) {
    ref_start_ = derivatives(ref_, ref_gain_);
    x -= ref_start_.x;
    v -= ref_start_.v;
    a -= ref_start_.a;
    j -= ref_start_.j;
    s -= ref_start_.s;
  }
  // x(t) = x + v t + a t^2/2 + j t^3/6 + s t^4/24, and its first and second derivatives.
  poly_xv_[0] = Lanes{x, v};
  poly_xv_[1] = Lanes{v, a};
  poly_xv_[2] = Lanes{a / 2.0, j / 2.0};
  poly_xv_[3] = Lanes{j / 6.0, s / 6.0};
  poly_xv_[4] = Lanes{s / 24.0, 0.0};
  poly_a_[0] = a;
  poly_a_[1] = j;
  poly_a_[2] = s / 2.0;
  s_.x_m = x;
  s_.v_m_s = v;
  s_.a_m_s2 = a;
}

double SeismicModel::design_asd_m_rtHz(double f_hz) const {
  const double h1 =
      std::norm(response(f_hz, p_.microseism_hz, p_.microseism_q, p_.microseism_pole_hz));
  const double h2 = std::norm(response(f_hz, p_.pendulum_hz, p_.pendulum_q, p_.pendulum_pole_hz));
  // One-sided PSD = 2 x two-sided; the reference adds its independent power.
  const double level2 = 1.0 + p_.reference_level * p_.reference_level;
  return std::sqrt(2.0 * level2 * (gain_[0] * gain_[0] * h1 + gain_[1] * gain_[1] * h2));
}

double SeismicModel::reference_asd_m_rtHz(double f_hz) const {
  return p_.reference_level * design_asd_m_rtHz(f_hz) /
         std::sqrt(1.0 + p_.reference_level * p_.reference_level);
}

}  // namespace gl::sim
