// The simulated cavity; the model and its error bounds are documented in cavity.hpp.
#include "sim/cavity.hpp"

#include <algorithm>
#include <cmath>
#include <numbers>
#include <stdexcept>

#include "sim/converters.hpp"
#include "sim/state_space.hpp"

namespace gl::sim {

namespace {

constexpr double kTwoPi = 2.0 * std::numbers::pi;

// Two doubles (GCC/Clang vector extension; element-wise IEEE arithmetic, SSE2 on x86-64).
using Lanes = double __attribute__((vector_size(16)));

// {cos th, sin th}: 8th-order Taylor for |th| <= 0.05 rad (truncation < 0.05^9/9! = 5e-18), libm
// beyond. The two series run in one Horner recursion, cos in lane 0 and sin / th in lane 1 (its
// leading 0 coefficient contributes an exact 0), so each lane is bit for bit the scalar series.
[[gnu::always_inline]] inline Lanes rotation(double th) noexcept {
  if (std::fabs(th) <= 0.05) {
    const double t2 = th * th;
    const Lanes t = {t2, t2};
    Lanes h = Lanes{1.0 / 720, 1.0 / 5040} - t * Lanes{1.0 / 40320, 0.0};
    h = Lanes{1.0 / 24, 1.0 / 120} - t * h;
    h = Lanes{1.0 / 2, 1.0 / 6} - t * h;
    h = 1.0 - t * h;
    return h * Lanes{1.0, th};
  }
  return Lanes{std::cos(th), std::sin(th)};
}

const CavityOptions& checked(const CavityOptions& o) {
  const gl::ConfigErrors errors = validate(o);
  if (!errors.empty()) throw std::invalid_argument("sim: " + gl::join_errors(errors));
  return o;
}

// sqrt(e2 + s2) with e = sqrt(e2): when the shot-noise variance s2 is below 1 % of the
// electronic one (always at the defaults), the first-order expansion e (1 + s2 / (2 e2)),
// relative error < 1.3e-5, saves the square root.
inline double noise_sigma(double e2, double e, double s2) noexcept {
  if (s2 < 0.01 * e2) return e + 0.5 * s2 / e;
  return std::sqrt(e2 + s2);
}

}  // namespace

Cavity::Cavity(const CavityOptions& o, std::uint64_t seed)
    : o_(checked(o)),
      k_(optics_constants(o_)),
      seismic_(seismic_params(o_), o_.sample_rate_hz, seed),
      noise_rng_(seed, 0xde7ec7) {
  dt_ = 1.0 / o_.sample_rate_hz;
  k_phase_ = 2.0 * kTwoPi / o_.wavelength_m;
  half_wavelength_ = 0.5 * o_.wavelength_m;
  inv_half_wavelength_ = 1.0 / half_wavelength_;
  adc_V_per_code_ = o_.adc_range_V / 32768.0;
  adc_code_per_V_ = 1.0 / adc_V_per_code_;
  dac_V_per_code_ = o_.dac_range_V / 32768.0;
  a_per_V_ = o_.actuator_N_per_V / o_.mirror_mass_kg;

  const double wc = kTwoPi * o_.coil_driver_pole_hz;
  coil_beta_ = std::exp(-wc * dt_);
  coil_avg_ = (1.0 - coil_beta_) / (wc * dt_);

  const double w0 = kTwoPi * o_.pendulum_hz;
  pend_w0sq_ = w0 * w0;
  pend_damp_ = w0 / o_.pendulum_q;
  Eigen::MatrixXd a(2, 2);
  a << 0.0, 1.0, -pend_w0sq_, -pend_damp_;
  Eigen::MatrixXd b(2, 1);
  b << 0.0, 1.0;
  const Discrete d = discretise_zoh(a, b, dt_);
  pend_phi_[0] = d.phi(0, 0);
  pend_phi_[1] = d.phi(0, 1);
  pend_phi_[2] = d.phi(1, 0);
  pend_phi_[3] = d.phi(1, 1);
  pend_gamma_[0] = d.gamma(0, 0);
  pend_gamma_[1] = d.gamma(1, 0);

  r1_ = k_.mirrors.r1;
  inv_r1_ = 1.0 / r1_;
  r2_ = k_.mirrors.r2;
  g_ = k_.round_trip_gain;
  t1_ = k_.t1;
  t2sq_ = o_.end_mirror_transmission;
  g_sb_rot_ = g_ * std::polar(1.0, k_.theta_mod_rad);
  f_off_ = -r2_ / g_;
  f_res_ = r2_ / g_ - r1_;
  t1_over_r1_ = t1_ * inv_r1_;
  inv_round_trip_ = 1.0 / k_.round_trip_s;
  demod_rot_ = std::polar(1.0, -k_.demod_phase_rad);
  const double sign = k_.pdh_slope_V_per_rad >= 0.0 ? 1.0 : -1.0;
  pdh_scale_ = sign * o_.pdh_gain_V_per_W;
  pdh_gain_V_per_m_ = std::fabs(k_.pdh_slope_V_per_rad) * k_phase_;
  storage_time_s_ = -k_.round_trip_s / std::log(g_);

  alpha_t_ = 1.0 - std::exp(-kTwoPi * o_.trans_bandwidth_hz * dt_);
  alpha_p_ = 1.0 - std::exp(-kTwoPi * o_.pdh_bandwidth_hz * dt_);
  const double half_fs = 0.5 * o_.sample_rate_hz;
  sigma_t_e2_ = o_.trans_noise_V_rtHz * o_.trans_noise_V_rtHz * half_fs;
  sigma_p_e2_ = o_.pdh_noise_V_rtHz * o_.pdh_noise_V_rtHz * half_fs;
  sigma_t_e_ = std::sqrt(sigma_t_e2_);
  sigma_p_e_ = std::sqrt(sigma_p_e2_);
  // Shot noise: one-sided PSD 2 h nu P [W^2/Hz], i.e. h nu P fs per sample, times gain^2.
  const double h_nu = kPlanck_J_s * kSpeedOfLight_m_s / o_.wavelength_m;
  shot_t_ = o_.shot_noise ? o_.trans_gain_V_per_W * o_.trans_gain_V_per_W * h_nu * o_.sample_rate_hz
                          : 0.0;
  shot_p_ =
      o_.shot_noise ? o_.pdh_gain_V_per_W * o_.pdh_gain_V_per_W * h_nu * o_.sample_rate_hz : 0.0;

  // All detector noise off: the added noise would be 0 * n exactly, so no deviates are drawn.
  noisy_ = sigma_t_e2_ > 0.0 || sigma_p_e2_ > 0.0 || shot_t_ > 0.0 || shot_p_ > 0.0;

  ein_on_ = std::sqrt(k_.carrier_power_W);
  es_on_ = std::sqrt(k_.sideband_power_W);
  ein_ = ein_on_;
  es_ = es_on_;

  const auto& s = seismic_.state();
  const double xf = o_.seismic_enabled ? s.x_m : 0.0;
  x_prev_ = o_.length_offset_m + xf;
  p_ = std::polar(1.0, k_phase_ * x_prev_);
  truth_.x_total_m = x_prev_;
  truth_.x_m = x_prev_ - half_wavelength_ * round_nearest(x_prev_ / half_wavelength_);
  truth_.v_m_s = o_.seismic_enabled ? s.v_m_s : 0.0;
  truth_.a_own_m_s2 = o_.seismic_enabled ? s.a_m_s2 : 0.0;
  settle_optics();
}

[[gnu::always_inline]] inline void Cavity::compute_outputs(double& trans_V,
                                                           double& pdh_V) noexcept {
  const double pr = p_.real();
  const double pi = p_.imag();
  // Sideband denominators d+- = 1 - g u+- with u+- = p e^{+-i theta}: four products shared.
  const double gsr = g_sb_rot_.real();
  const double gsi = g_sb_rot_.imag();
  const double a = pr * gsr, b = pi * gsi, c = pr * gsi, d = pi * gsr;
  const double dpr = 1.0 - (a - b), dpi = -(c + d);
  const double dmr = 1.0 - (a + b), dmi = c - d;
  // One division for both: 1/a = b/(ab), 1/b = a/(ab).
  const double mag_p = dpr * dpr + dpi * dpi;
  const double mag_m = dmr * dmr + dmi * dmi;
  const double inv_pm = 1.0 / (mag_p * mag_m);
  const double inv_dp = mag_m * inv_pm;
  const double inv_dm = mag_p * inv_pm;
  // F(u) = (-r1 + r2 u) / (1 - g u) = f_off + f_res / (1 - g u), f_off = -r2/g,
  // f_res = r2/g - r1, so E+- = es F(u+-) = es f_off + kp conj(d+-), kp = es f_res / |d+-|^2.
  const double esr = es_ * f_res_;
  const double kp = esr * inv_dp, km = esr * inv_dm;
  const double e0 = es_ * f_off_;
  const double fpr = e0 + kp * dpr, fpi = -kp * dpi;
  const double fmr = e0 + km * dmr, fmi = -km * dmi;
  // Reflected carrier (t1 E - E_in) / r1.
  const double cr = t1_over_r1_ * e_sample_.real() - ein_ * inv_r1_;
  const double ci = t1_over_r1_ * e_sample_.imag();
  // X = Ec conj(E+) - conj(Ec) E-
  //   = cr (fpr - fmr) + ci (fpi - fmi) + i [ci (fpr + fmr) - cr (fpi + fmi)];
  // the differences without the common es f_off (no cancellation).
  const double dr = kp * dpr - km * dmr;
  const double di = km * dmi - kp * dpi;
  const double xr = cr * dr + ci * di;
  const double xi = ci * (fpr + fmr) - cr * (fpi + fmi);
  const double eps = 2.0 * (xr * demod_rot_.imag() + xi * demod_rot_.real());
  const double pt = t2sq_ * (std::norm(e_sample_) + es_ * es_ * t1_ * t1_ * (inv_dp + inv_dm));
  sig_.trans_power_W = pt;
  sig_.pdh_error_W = eps;
  refl_power_W_ = cr * cr + ci * ci + fpr * fpr + fpi * fpi + fmr * fmr + fmi * fmi;
  trans_V = o_.trans_gain_V_per_W * pt;
  pdh_V = pdh_scale_ * eps;
}

AdcFrame Cavity::step(std::int16_t dac_code) noexcept {
  // 1. DAC, one sample of latency.
  const double u = dac_volts(dac_latched_, dac_V_per_code_);
  dac_latched_ = dac_code;
  // 2. Coil driver: exact one-pole response to the held DAC output, averaged over the sample.
  const double dev = coil_V_ - u;
  const double a_act = a_per_V_ * (u + dev * coil_avg_);
  coil_V_ = u + dev * coil_beta_;
  // 3. Suspension response to the actuator, and the free motion.
  const double xp = pend_phi_[0] * xp_ + pend_phi_[1] * vp_ + pend_gamma_[0] * a_act;
  const double vp = pend_phi_[2] * xp_ + pend_phi_[3] * vp_ + pend_gamma_[1] * a_act;
  xp_ = xp;
  vp_ = vp;
  double xf = 0.0, vf = 0.0, af = 0.0;
  if (imposed_) {
    imposed_t_ += dt_;
    const double t = imposed_t_;
    const auto& m = imposed_motion_;
    xf = m.x0_m + t * (m.v_m_s + 0.5 * m.a_m_s2 * t);
    vf = m.v_m_s + m.a_m_s2 * t;
    af = m.a_m_s2;
  } else if (o_.seismic_enabled) {
    seismic_.next();
    const auto& s = seismic_.state();
    xf = s.x_m;
    vf = s.v_m_s;
    af = s.a_m_s2;
  }
  const double x = o_.length_offset_m + xf + xp_;

  // 4. Optics: round trips inside this sample, phase interpolated linearly in time.
  const double dphi = k_phase_ * (x - x_prev_);
  x_prev_ = x;
  const double rate = dphi * o_.sample_rate_hz;  // rad/s
  const Lanes rt = rotation(rate * k_.round_trip_s);
  const Lanes r0 = rotation(rate * t_event_);
  const double c_rt = rt[0], s_rt = rt[1];
  double qr = p_.real() * r0[0] - p_.imag() * r0[1];
  double qi = p_.real() * r0[1] + p_.imag() * r0[0];
  double er = e_.real(), ei = e_.imag();
  double er_prev = e_prev_.real(), ei_prev = e_prev_.imag();
  const double drive = t1_ * ein_;
  const double tau = k_.round_trip_s;
  const double dt = dt_;
  double te = t_event_;
  while (te < dt) {
    const double nr = drive + g_ * (qr * er - qi * ei);
    const double ni = g_ * (qr * ei + qi * er);
    er_prev = er;
    ei_prev = ei;
    er = nr;
    ei = ni;
    const double tq = qr * c_rt - qi * s_rt;
    qi = qr * s_rt + qi * c_rt;
    qr = tq;
    te += tau;
  }
  // The field at the sample instant t_s, one recursion step from the field a round trip
  // earlier, which lies between the last two round-trip events (linear interpolation, error
  // <= theta^2 / 8 of the stored field for a phase advance theta per round trip).
  const double w = (dt - (te - tau)) * inv_round_trip_;
  t_event_ = te - dt_;
  e_ = {er, ei};
  e_prev_ = {er_prev, ei_prev};
  {
    const Lanes r = rotation(dphi);
    const double pr = p_.real() * r[0] - p_.imag() * r[1];
    const double pi = p_.real() * r[1] + p_.imag() * r[0];
    const double renorm = 1.5 - 0.5 * (pr * pr + pi * pi);
    p_ = {pr * renorm, pi * renorm};
  }
  {
    const double br = er_prev + w * (er - er_prev);
    const double bi = ei_prev + w * (ei - ei_prev);
    e_sample_ = {drive + g_ * (p_.real() * br - p_.imag() * bi),
                 g_ * (p_.real() * bi + p_.imag() * br)};
  }

  // 5-6. Fields, detection noise, detector bandwidths.
  double trans_V, pdh_V;
  compute_outputs(trans_V, pdh_V);
  if (noisy_) {
    // Both deviates whenever any source is on, so the stream is that of the full model.
    const double nt = standard_normal(noise_rng_);
    const double np = standard_normal(noise_rng_);
    trans_V += noise_sigma(sigma_t_e2_, sigma_t_e_, shot_t_ * sig_.trans_power_W) * nt;
    pdh_V += noise_sigma(sigma_p_e2_, sigma_p_e_, shot_p_ * refl_power_W_) * np;
  }
  y_t_ += alpha_t_ * (trans_V - y_t_);
  y_p_ += alpha_p_ * (pdh_V - y_p_);
  sig_.trans_V = y_t_;
  sig_.pdh_V = y_p_;

  // Truth at the sample instant.
  truth_.t_s += dt_;
  truth_.x_total_m = x;
  truth_.x_m = x - half_wavelength_ * round_nearest(x * inv_half_wavelength_);
  truth_.v_m_s = vf + vp_;
  truth_.a_own_m_s2 = af - pend_damp_ * vp_ - pend_w0sq_ * xp_;
  truth_.a_act_m_s2 = a_act;

  // 7. ADC.
  return AdcFrame{adc_code(y_p_, adc_code_per_V_), adc_code(y_t_, adc_code_per_V_)};
}

void Cavity::set_input_enabled(bool on) noexcept {
  ein_ = on ? ein_on_ : 0.0;
  es_ = on ? es_on_ : 0.0;
}

void Cavity::set_imposed_motion(const ImposedMotion& m) noexcept {
  imposed_ = true;
  imposed_motion_ = m;
  imposed_t_ = 0.0;
  x_prev_ = o_.length_offset_m + m.x0_m + xp_;
  p_ = std::polar(1.0, k_phase_ * x_prev_);
  truth_.x_total_m = x_prev_;
  truth_.x_m = x_prev_ - half_wavelength_ * round_nearest(x_prev_ / half_wavelength_);
  truth_.v_m_s = m.v_m_s + vp_;
}

void Cavity::clear_imposed_motion() noexcept {
  imposed_ = false;
  const double xf = o_.seismic_enabled ? seismic_.state().x_m : 0.0;
  x_prev_ = o_.length_offset_m + xf + xp_;
  p_ = std::polar(1.0, k_phase_ * x_prev_);
}

void Cavity::settle_optics() noexcept {
  // E = t1 E_in / (1 - g p).
  const double dr = 1.0 - g_ * p_.real();
  const double di = -g_ * p_.imag();
  const double inv = t1_ * ein_ / (dr * dr + di * di);
  e_ = {dr * inv, -di * inv};
  e_prev_ = e_;
  e_sample_ = e_;
  double trans_V, pdh_V;
  compute_outputs(trans_V, pdh_V);
  y_t_ = trans_V;
  y_p_ = pdh_V;
  sig_.trans_V = y_t_;
  sig_.pdh_V = y_p_;
}

}  // namespace gl::sim
