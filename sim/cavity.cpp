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

// {b, a} of {a, b}.
[[gnu::always_inline]] inline Lanes swap(Lanes v) noexcept {
  return __builtin_shufflevector(v, v, 1, 0);
}

// {cos th, sin th}: 8th-order Taylor for |th| <= 0.05 rad (truncation < 0.05^9/9! = 5.4e-18), libm
// beyond. The two series run in one Horner recursion, cos in lane 0 and sin / th in lane 1 (its
// leading 0 coefficient contributes an exact 0), so each lane is bit for bit the scalar series.
[[gnu::always_inline]] inline Lanes taylor8(double th) noexcept {
  const double t2 = th * th;
  const Lanes t = {t2, t2};
  Lanes h = Lanes{1.0 / 720, 1.0 / 5040} - t * Lanes{1.0 / 40320, 0.0};
  h = Lanes{1.0 / 24, 1.0 / 120} - t * h;
  h = Lanes{1.0 / 2, 1.0 / 6} - t * h;
  h = 1.0 - t * h;
  return h * Lanes{1.0, th};
}

// {cos th, sin th} to 4th order, for |th| <= kTaylor4Limit: the truncation errors th^6/720 and
// th^7/5040 are below 6e-18, a fortieth of an ulp of 1.
constexpr double kTaylor4Limit = 4e-3;
[[gnu::always_inline]] inline Lanes taylor4(double th) noexcept {
  const double t2 = th * th;
  const Lanes t = {t2, t2};
  Lanes h = Lanes{1.0 / 2, 1.0 / 6} - t * Lanes{1.0 / 24, 1.0 / 120};
  h = 1.0 - t * h;
  return h * Lanes{1.0, th};
}

// Rare: speeds above ~70 um/s at the defaults.
[[gnu::noinline, gnu::cold]] Lanes rotation_slow(double th) noexcept {
  if (std::fabs(th) <= kTaylor4Limit) return taylor4(th);
  if (std::fabs(th) <= 0.05) return taylor8(th);
  return Lanes{std::cos(th), std::sin(th)};
}

const CavityOptions& checked(const CavityOptions& o) {
  gl::ConfigErrors errors = validate(o);
  if (!errors.empty()) throw gl::ConfigException(gl::prefixed(std::move(errors), "sim."));
  return o;
}

// sqrt(e2 + s2) with e = sqrt(e2): when the shot-noise variance s2 is below 1 % of the
// electronic one (always at the defaults), the first-order expansion e (1 + s2 / (2 e2)),
// relative error < 1.3e-5, saves the square root.
[[gnu::always_inline]] inline double noise_sigma(double e2, double e, double half_inv_e,
                                                 double s2) noexcept {
  if (s2 < 0.01 * e2) [[likely]]
    return e + s2 * half_inv_e;
  return std::sqrt(e2 + s2);
}

}  // namespace

LightLevel light_level_of(const CavityOptions& o) noexcept {
  return {o.laser_power_W, o.trans_gain_V_per_W, o.pdh_gain_V_per_W, o.trans_offset_V,
          o.pdh_offset_V};
}

PreparedCavity::PreparedCavity(const CavityOptions& o)
    : options(checked(o)), constants(optics_constants(options)) {}

Cavity::Cavity(const CavityOptions& o, std::uint64_t seed) : Cavity(PreparedCavity(o), seed) {}

Cavity::Cavity(const PreparedCavity& p, std::uint64_t seed)
    : o_(p.options),
      k_(p.constants),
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
  const std::complex<double> g_sb = g_ * std::polar(1.0, k_.theta_mod_rad);
  sb_gr_ = Lanes{g_sb.real(), g_sb.real()};
  sb_gi_ = Lanes{g_sb.imag(), -g_sb.imag()};
  f_off_ = -r2_ / g_;
  f_res_ = r2_ / g_ - r1_;
  t1_over_r1_ = t1_ * inv_r1_;
  demod2_ = Lanes{-2.0 * std::sin(k_.demod_phase_rad), 2.0 * std::cos(k_.demod_phase_rad)};
  const double sign = k_.pdh_slope_V_per_rad >= 0.0 ? 1.0 : -1.0;
  pdh_scale_ = sign * o_.pdh_gain_V_per_W;
  pdh_gain_V_per_m_ = std::fabs(k_.pdh_slope_V_per_rad) * k_phase_;
  trans_max_V_ = k_.trans_max_V;
  light_ = light_level_of(o_);
  storage_time_s_ = -k_.round_trip_s / std::log(g_);

  alpha_t_ = 1.0 - std::exp(-kTwoPi * o_.trans_bandwidth_hz * dt_);
  alpha_p_ = 1.0 - std::exp(-kTwoPi * o_.pdh_bandwidth_hz * dt_);
  const double half_fs = 0.5 * o_.sample_rate_hz;
  sigma_t_e2_ = o_.trans_noise_V_rtHz * o_.trans_noise_V_rtHz * half_fs;
  sigma_p_e2_ = o_.pdh_noise_V_rtHz * o_.pdh_noise_V_rtHz * half_fs;
  sigma_t_e_ = std::sqrt(sigma_t_e2_);
  sigma_p_e_ = std::sqrt(sigma_p_e2_);
  half_inv_t_e_ = sigma_t_e_ > 0.0 ? 0.5 / sigma_t_e_ : 0.0;
  half_inv_p_e_ = sigma_p_e_ > 0.0 ? 0.5 / sigma_p_e_ : 0.0;
  // Shot noise: one-sided PSD 2 h nu P [W^2/Hz], i.e. h nu P fs per sample, times gain^2.
  const double h_nu = kPlanck_J_s * kSpeedOfLight_m_s / o_.wavelength_m;
  h_nu_ = h_nu;
  shot_t_ = o_.shot_noise ? o_.trans_gain_V_per_W * o_.trans_gain_V_per_W * h_nu * o_.sample_rate_hz
                          : 0.0;
  shot_p_ =
      o_.shot_noise ? o_.pdh_gain_V_per_W * o_.pdh_gain_V_per_W * h_nu * o_.sample_rate_hz : 0.0;

  // All detector noise off: the added noise would be 0 * n exactly, so no deviates are drawn.
  noisy_ = sigma_t_e2_ > 0.0 || sigma_p_e2_ > 0.0 || shot_t_ > 0.0 || shot_p_ > 0.0;

  ein_on_ = std::sqrt(k_.carrier_power_W);
  es_on_ = std::sqrt(k_.sideband_power_W);
  set_input_fields(true);
  rt_samples_ = k_.round_trip_s * o_.sample_rate_hz;
  inv_rt_samples_ = 1.0 / rt_samples_;
  taylor4_dphi_limit_ = kTaylor4Limit / std::max(rt_samples_, 1.0);

  const auto& s = seismic_.state();
  const double xf = o_.seismic_enabled ? s.x_m : 0.0;
  x_prev_ = o_.length_offset_m + xf;
  p_ = std::polar(1.0, k_phase_ * x_prev_);
  truth_x_ = x_prev_;
  truth_xf_ = xf;
  truth_vf_ = o_.seismic_enabled ? s.v_m_s : 0.0;
  truth_af_ = o_.seismic_enabled ? s.a_m_s2 : 0.0;
  seismic_x_m_ = xf;
  seismic_v_m_s_ = truth_vf_;
  seismic_a_m_s2_ = truth_af_;
  settle_optics();
  advance_mechanics(0);
  prepare_next();
}

[[gnu::always_inline]] inline Cavity::SidebandTerms Cavity::sideband_terms(
    double pr, double pi) const noexcept {
  // The two sidebands side by side, lane 0 for +f_mod, lane 1 for -f_mod. Their denominators
  // d = 1 - g u with u = p e^{+-i theta}: g u = p G, G = (gsr, +-gsi).
  const Lanes vr = {pr, pr};
  const Lanes vi = {pi, pi};
  const Lanes re_pg = vr * sb_gr_ - vi * sb_gi_;
  const Lanes im_pg = vr * sb_gi_ + vi * sb_gr_;
  const Lanes d_re = 1.0 - re_pg;  // and Im d = -im_pg
  const Lanes mag = d_re * d_re + im_pg * im_pg;
  const Lanes inv_d = 1.0 / mag;
  // F(u) = (-r1 + r2 u) / (1 - g u) = f_off + f_res / (1 - g u), f_off = -r2/g,
  // f_res = r2/g - r1, so E+- = es F(u) = es f_off + k conj(d), k = es f_res / |d|^2.
  const Lanes k = es_res_ * inv_d;
  const Lanes kd_re = k * d_re;
  const Lanes f_re = es_off_ + kd_re;
  const Lanes f_im = k * im_pg;
  // With the reflected carrier c = (t1 E - E_in) / r1,
  //   X = c conj(E+) - conj(c) E- = cr dr + ci di + i (ci sr - cr si),
  // dr, di, sr, si the differences and sums of the sideband fields (the differences without the
  // common es f_off: no cancellation), and eps = 2 Im{X e^{-i psi}} = cr ka + ci kb with
  // (ka, kb) = ds (dr, di) + dc (-si, sr), (ds, dc) = 2 (Im, Re) e^{-i psi}.
  const Lanes lo = __builtin_shufflevector(kd_re, f_im, 0, 2);  // (kd+, fi+)
  const Lanes hi = __builtin_shufflevector(kd_re, f_im, 1, 3);  // (kd-, fi-)
  const Lanes dri = lo - hi;                                    // (dr, di)
  const Lanes ssum = (lo + hi) + Lanes{2.0 * es_off_, 0.0};     // (sr, si)
  const Lanes kab = demod2_[0] * dri + Lanes{-demod2_[1], demod2_[1]} * swap(ssum);
  // Transmitted and reflected sideband powers: sums over the two lanes.
  const Lanes sq = f_re * f_re + f_im * f_im;
  const Lanes psum = __builtin_shufflevector(inv_d, sq, 0, 2) +
                     __builtin_shufflevector(inv_d, sq, 1, 3);  // (sum 1/|d|^2, sum |E|^2)
  SidebandTerms t;
  // cr = (t1/r1) Re E - E_in/r1, ci = (t1/r1) Im E.
  const Lanes eps_ri = t1_over_r1_ * kab;
  t.eps_re = eps_ri[0];
  t.eps_im = eps_ri[1];
  t.eps_0 = -refl_offset_ * kab[0];
  t.trans_W = sb_trans_t2_ * psum[0];
  t.refl_W = psum[1];
  return t;
}

[[gnu::always_inline]] inline void Cavity::compute_outputs(double er, double ei,
                                                           const SidebandTerms& sb, double& trans_V,
                                                           double& pdh_V) noexcept {
  // The carrier field E = er + i ei arrives last: the sideband work is folded into sb.
  const double eps = sb.eps_re * er + sb.eps_im * ei + sb.eps_0;
  const double pt = t2sq_ * (er * er + ei * ei) + sb.trans_W;
  const double cr = t1_over_r1_ * er - refl_offset_;
  const double ci = t1_over_r1_ * ei;
  sig_.trans_power_W = pt;
  sig_.pdh_error_W = eps;
  refl_power_W_ = (cr * cr + ci * ci) + sb.refl_W;
  trans_V = light_.trans_gain_V_per_W * pt + light_.trans_offset_V;
  pdh_V = pdh_scale_ * eps + light_.pdh_offset_V;
}

[[gnu::always_inline]] inline void Cavity::advance_mechanics(std::int16_t dac_code) noexcept {
  // 1. DAC: the code given now acts from the next sample on (one sample of latency).
  const double u = dac_volts(dac_code, dac_V_per_code_);
  // 2. Coil driver: exact one-pole response to the held DAC output, averaged over the sample.
  const double dev = coil_V_ - u;
  next_.a_act = a_per_V_ * (u + dev * coil_avg_);
  coil_V_ = u + dev * coil_beta_;
  // 3. Suspension response to the actuator over the next sample.
  next_.xp = pend_phi_[0] * xp_ + pend_phi_[1] * vp_ + pend_gamma_[0] * next_.a_act;
  next_.vp = pend_phi_[2] * xp_ + pend_phi_[3] * vp_ + pend_gamma_[1] * next_.a_act;
}

[[gnu::always_inline]] inline void Cavity::prepare_next() noexcept {
  Prepared& n = next_;
  // The free motion at the next sample.
  n.uses_seismic = false;
  if (imposed_) {
    n.imposed_t = imposed_t_ + dt_;
    const double t = n.imposed_t;
    const auto& m = imposed_motion_;
    n.xf = m.x0_m + t * (m.v_m_s + 0.5 * m.a_m_s2 * t);
    n.vf = m.v_m_s + m.a_m_s2 * t;
    n.af = m.a_m_s2;
  } else if (o_.seismic_enabled) {
    // One seismic sample is drawn per sample that uses it: a drawn one stays pending (across
    // imposed motion) until a step consumes it.
    if (!seismic_pending_) {
      seismic_.next();
      seismic_pending_ = true;
    }
    const auto& s = seismic_.state();
    n.xf = s.x_m;
    n.vf = s.v_m_s;
    n.af = s.a_m_s2;
    n.uses_seismic = true;
  } else {
    n.xf = n.vf = n.af = 0.0;
  }
  n.x = o_.length_offset_m + n.xf + n.xp;

  // 4. Optics, the phase side: dphi over the sample and the rotations over one round trip, to
  // the first round trip of the sample and over the sample (dphi times the round trip, the
  // event offset and 1, in samples). One test covers all three (the offset is below a round
  // trip).
  const double dphi = k_phase_ * (n.x - x_prev_);
  Lanes r0, r;
  if (std::fabs(dphi) <= taylor4_dphi_limit_) [[likely]] {
    n.rt = taylor4(dphi * rt_samples_);
    r0 = taylor4(dphi * s_event_);
    r = taylor4(dphi);
  } else {
    n.rt = rotation_slow(dphi * rt_samples_);
    r0 = rotation_slow(dphi * s_event_);
    r = rotation_slow(dphi);
  }
  // q = g e^{i phi} at the first round trip: the round-trip gain rides on the phasor.
  const double gpr = g_ * p_.real(), gpi = g_ * p_.imag();
  n.q0 = Lanes{gpr * r0[0] - gpi * r0[1], gpr * r0[1] + gpi * r0[0]};
  // The phasor at the sample instant; the outputs use it as it is (|p| = 1 to a few ulp), the
  // stored one is renormalised (first-order Newton step) so that round-off cannot accumulate.
  const double pr = p_.real() * r[0] - p_.imag() * r[1];
  const double pi = p_.real() * r[1] + p_.imag() * r[0];
  const double renorm = 1.5 - 0.5 * (pr * pr + pi * pi);
  n.p = {pr * renorm, pi * renorm};
  n.gp = Lanes{g_ * pr, g_ * pi};
  n.sb = sideband_terms(pr, pi);
}

AdcFrame Cavity::step(std::int16_t dac_code) noexcept {
  // Everything that depends only on the motion (mechanics, free motion, phase, sidebands) was
  // prepared at the end of the previous call, so this sample's work starts at the field
  // recursion: the prepared quantities do not wait for the previous sample's outputs.
  const Prepared& n = next_;
  xp_ = n.xp;
  vp_ = n.vp;
  if (n.uses_seismic) {
    seismic_pending_ = false;
    seismic_x_m_ = n.xf;
    seismic_v_m_s_ = n.vf;
    seismic_a_m_s2_ = n.af;
  }
  if (imposed_) imposed_t_ = n.imposed_t;
  const double x = n.x;
  x_prev_ = x;
  p_ = n.p;

  // 4. Optics: the round trips inside this sample, E <- t1 E_in + q E, q <- q e^{i dphi_rt}.
  const double c_rt = n.rt[0], s_rt = n.rt[1];
  double qr = n.q0[0], qi = n.q0[1];
  double er = e_.real(), ei = e_.imag();
  double er_prev = e_prev_.real(), ei_prev = e_prev_.imag();
  const double drive = drive_;
  const double tau = rt_samples_;
  double te = s_event_;
  // (q is advanced only between round trips: the last one of the sample needs no successor.)
  while (te < 1.0) {
    const double nr = drive + (qr * er - qi * ei);
    const double ni = qr * ei + qi * er;
    er_prev = er;
    ei_prev = ei;
    er = nr;
    ei = ni;
    te += tau;
    if (!(te < 1.0)) break;
    const double tq = qr * c_rt - qi * s_rt;
    qi = qr * s_rt + qi * c_rt;
    qr = tq;
  }
  // The field at the sample instant t_s, one recursion step from the field a round trip
  // earlier, which lies between the last two round-trip events (linear interpolation, error
  // <= theta^2 / 8 of the stored field for a phase advance theta per round trip).
  const double w = (1.0 - (te - tau)) * inv_rt_samples_;
  const double wm = 1.0 - w;
  s_event_ = te - 1.0;
  e_ = {er, ei};
  e_prev_ = {er_prev, ei_prev};
  const double br = wm * er_prev + w * er;
  const double bi = wm * ei_prev + w * ei;
  const double esr = drive + (n.gp[0] * br - n.gp[1] * bi);
  const double esi = n.gp[0] * bi + n.gp[1] * br;

  // 5-6. Fields, detection noise, detector bandwidths.
  double trans_V, pdh_V;
  compute_outputs(esr, esi, n.sb, trans_V, pdh_V);
  if (noisy_) {
    // Both deviates whenever any source is on, so the stream is that of the full model.
    const Lanes n2 = noise_rng_.next2();
    const double nt = n2[0], np = n2[1];
    trans_V +=
        noise_sigma(sigma_t_e2_, sigma_t_e_, half_inv_t_e_, shot_t_ * sig_.trans_power_W) * nt;
    pdh_V += noise_sigma(sigma_p_e2_, sigma_p_e_, half_inv_p_e_, shot_p_ * refl_power_W_) * np;
  }
  y_t_ += alpha_t_ * (trans_V - y_t_);
  y_p_ += alpha_p_ * (pdh_V - y_p_);
  sig_.trans_V = y_t_;
  sig_.pdh_V = y_p_;

  // What truth() needs of this sample (next_ is overwritten below).
  ++steps_;
  truth_x_ = x;
  truth_xf_ = n.xf;
  truth_vf_ = n.vf;
  truth_af_ = n.af;
  truth_a_act_ = n.a_act;

  // 7. ADC.
  const AdcFrame out{adc_code(y_p_, adc_code_per_V_), adc_code(y_t_, adc_code_per_V_)};

  if (++flush_count_ == kFlushPeriod) [[unlikely]] {
    flush_count_ = 0;
    flush_tiny_states();
  }
  // The next sample's motion and phase.
  advance_mechanics(dac_code);
  prepare_next();
  return out;
}

void Cavity::flush_tiny_states() noexcept {
  const auto flush = [](double& v) {
    if (std::fabs(v) < kTinyState) v = 0.0;
  };
  flush(coil_V_);
  flush(xp_);
  flush(vp_);
  flush(y_t_);
  flush(y_p_);
  // The powers are squares of the field: its limit is the square root.
  constexpr double kTinyField = 1e-100;
  if (std::fabs(e_.real()) < kTinyField && std::fabs(e_.imag()) < kTinyField &&
      std::fabs(e_prev_.real()) < kTinyField && std::fabs(e_prev_.imag()) < kTinyField) {
    e_ = e_prev_ = {0.0, 0.0};
  }
}

Truth Cavity::truth() const noexcept {
  Truth t;
  t.t_s = static_cast<double>(steps_) * dt_;
  t.x_total_m = truth_x_;
  t.x_free_m = truth_xf_;
  t.x_actuated_m = xp_;
  t.x_m = truth_x_ - half_wavelength_ * round_nearest(truth_x_ * inv_half_wavelength_);
  t.v_m_s = truth_vf_ + vp_;
  t.a_own_m_s2 = truth_af_ - pend_damp_ * vp_ - pend_w0sq_ * xp_;
  t.a_act_m_s2 = truth_a_act_;
  return t;
}

void Cavity::set_input_fields(bool on) noexcept {
  const double ein = on ? ein_on_ : 0.0;
  const double es = on ? es_on_ : 0.0;
  drive_ = t1_ * ein;
  refl_offset_ = ein * inv_r1_;
  es_res_ = es * f_res_;
  es_off_ = es * f_off_;
  sb_trans_t2_ = t2sq_ * es * es * t1_ * t1_;
}

void Cavity::set_input_enabled(bool on) noexcept {
  input_on_ = on;
  set_input_fields(on);
  prepare_next();
}

void Cavity::set_light_level(const LightLevel& l) noexcept {
  light_ = l;
  // Every power scales with the laser's; the detectors' outputs with their gains.
  // (Written as at construction, so that the options' own level gives the same bits.)
  const double power = std::fmax(l.laser_power_W, 0.0);
  const double ratio = power / o_.laser_power_W;
  ein_on_ = std::sqrt(k_.carrier_power_W * ratio);
  es_on_ = std::sqrt(k_.sideband_power_W * ratio);
  set_input_fields(input_on_);
  const double slope = k_.pdh_slope_per_W_gain * power * l.pdh_gain_V_per_W;
  pdh_scale_ = (k_.pdh_slope_V_per_rad >= 0.0 ? 1.0 : -1.0) * l.pdh_gain_V_per_W;
  pdh_gain_V_per_m_ = std::fabs(slope) * k_phase_;
  trans_max_V_ = k_.trans_max_per_W_gain * power * l.trans_gain_V_per_W;
  const double g_t = l.trans_gain_V_per_W, g_p = l.pdh_gain_V_per_W;
  shot_t_ = o_.shot_noise ? g_t * g_t * h_nu_ * o_.sample_rate_hz : 0.0;
  shot_p_ = o_.shot_noise ? g_p * g_p * h_nu_ * o_.sample_rate_hz : 0.0;
  noisy_ = sigma_t_e2_ > 0.0 || sigma_p_e2_ > 0.0 || shot_t_ > 0.0 || shot_p_ > 0.0;
  // The sideband terms of the next sample were prepared with the old input fields.
  prepare_next();
}

void Cavity::set_imposed_motion(const ImposedMotion& m) noexcept {
  imposed_ = true;
  imposed_motion_ = m;
  imposed_t_ = 0.0;
  x_prev_ = o_.length_offset_m + m.x0_m + xp_;
  p_ = std::polar(1.0, k_phase_ * x_prev_);
  // truth() now reads the trajectory's start.
  truth_x_ = x_prev_;
  truth_xf_ = m.x0_m;
  truth_vf_ = m.v_m_s;
  truth_af_ = m.a_m_s2;
  prepare_next();
}

void Cavity::clear_imposed_motion() noexcept {
  imposed_ = false;
  // The seismic filter resumes from its last consumed state.
  x_prev_ = o_.length_offset_m + seismic_x_m_ + xp_;
  p_ = std::polar(1.0, k_phase_ * x_prev_);
  truth_x_ = x_prev_;
  truth_xf_ = seismic_x_m_;
  truth_vf_ = seismic_v_m_s_;
  truth_af_ = seismic_a_m_s2_;
  prepare_next();
}

void Cavity::settle_optics() noexcept {
  // E = t1 E_in / (1 - g p).
  const double dr = 1.0 - g_ * p_.real();
  const double di = -g_ * p_.imag();
  const double inv = drive_ / (dr * dr + di * di);
  e_ = {dr * inv, -di * inv};
  e_prev_ = e_;
  double trans_V, pdh_V;
  compute_outputs(e_.real(), e_.imag(), sideband_terms(p_.real(), p_.imag()), trans_V, pdh_V);
  y_t_ = trans_V;
  y_p_ = pdh_V;
  sig_.trans_V = y_t_;
  sig_.pdh_V = y_p_;
}

}  // namespace gl::sim
