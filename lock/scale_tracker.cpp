// See scale_tracker.hpp (and docs/method.md, Section 13).
#include "lock/scale_tracker.hpp"

#include <algorithm>
#include <cmath>
#include <limits>
#include <numbers>

namespace gl::lock {
namespace {

constexpr double kGateSigmas = 5.0;  // a measurement beyond this many sigmas is refused ...
constexpr int kStrikes = 3;          // ... unless this many in a row are, on one side
constexpr double kPi = std::numbers::pi;

double sq(double x) noexcept { return x * x; }

}  // namespace

std::string_view to_string(ScaleSource s) noexcept {
  switch (s) {
    case ScaleSource::kConfigured:
      return "configured";
    case ScaleSource::kRestored:
      return "restored";
    case ScaleSource::kPassages:
      return "passages";
    case ScaleSource::kLock:
      return "lock";
    case ScaleSource::kLine:
      return "line";
  }
  return "unknown";
}

void ScaleTracker::Estimate::predict(std::int64_t now, double q_per_sample) noexcept {
  if (now > n) {
    p += q_per_sample * static_cast<double>(now - n);
    n = now;
  }
}

bool ScaleTracker::Estimate::update(double z, double r) noexcept {
  if (!std::isfinite(z) || !(r > 0.0)) return false;
  const double nu = z - x;
  if (nu * nu > kGateSigmas * kGateSigmas * (p + r)) {
    const int side = nu > 0.0 ? 1 : -1;
    strikes = strikes * side > 0 ? strikes + side : side;
    if (strikes * side < kStrikes || z < lo || z > hi) return false;
    // Three in a row on one side: the level moved; start again from the measurements.
    p = std::max(p, nu * nu);
  }
  strikes = 0;
  const double k = p / (p + r);
  x += k * nu;
  p *= 1.0 - k;
  return true;
}

ScaleTracker::Estimate ScaleTracker::prior(double x, double sigma, std::int64_t n) noexcept {
  Estimate e;
  e.x = x;
  e.p = sq(sigma);
  e.n = n;
  e.lo = x - kPlausibleSigmas * sigma;
  e.hi = x + kPlausibleSigmas * sigma;
  return e;
}

void ScaleTracker::configure(const ControllerOptions& o, double line_hz, double line_plant_re,
                             double line_plant_im, bool keep) noexcept {
  const ControllerOptions old = o_;
  const bool was_tracking = track_;
  o_ = o;
  track_ = o.track_scale;
  rise_ = rise_curve(o);
  curve1_ = first_passage_curve(o);
  fs_ = o.sample_rate_hz;
  q_rel_ = sq(o.scale_walk) / fs_;
  line_plant_re_ = line_plant_re;
  line_plant_im_ = line_plant_im;
  line_samples_ = std::max<std::int64_t>(1, std::llround(o.line_average_s * fs_));
  pub_.line_hz = line_hz;
  const double w = 2.0 * kPi * line_hz / fs_;
  line_dc_ = std::cos(w);
  line_ds_ = std::sin(w);
  const double wn = 2.0 * kPi / static_cast<double>(line_samples_);
  win_dc_ = std::cos(wn);
  win_ds_ = std::sin(wn);
  line_settle_ = std::llround(kLineSettle_s * fs_);

  const bool restart = !keep || track_ != was_tracking;
  const std::int64_t n = pub_.sample;
  const double span0 = o.trans_max_V - o.trans_offset_V;
  if (restart || o.trans_max_V != old.trans_max_V || o.trans_offset_V != old.trans_offset_V ||
      o.trans_max_error != old.trans_max_error || o.offset_error_V != old.offset_error_V) {
    span_ = prior(std::log(span0), o.trans_max_error, n);
    t_off_ = prior(o.trans_offset_V, o.offset_error_V, n);
    pub_.trans_max_source = ScaleSource::kConfigured;
    pub_.offset_source = ScaleSource::kConfigured;
  }
  if (restart || o.pdh_offset_V != old.pdh_offset_V || o.offset_error_V != old.offset_error_V) {
    p_off_ = prior(o.pdh_offset_V, o.offset_error_V, n);
  }
  if (restart || o.pdh_gain_V_per_m != old.pdh_gain_V_per_m ||
      o.pdh_gain_error != old.pdh_gain_error) {
    gain_ = prior(std::log(std::fabs(o.pdh_gain_V_per_m)), o.pdh_gain_error, n);
    pub_.pdh_gain_source = ScaleSource::kConfigured;
  }
  if (restart || o.actuator_gain_m_s2_per_V != old.actuator_gain_m_s2_per_V) {
    act_ = prior(0.0, o.actuator_gain_error > 0.0 ? o.actuator_gain_error : 0.1, n);
    pub_.actuator_source = ScaleSource::kConfigured;
  }
  if (restart) {
    pub_.passages = pub_.lock_chunks = pub_.lines = pub_.darks = pub_.refused = 0;
    pub_.line_phase_deg = pub_.loop_gain_at_line = 0.0;
    line_first_ = true;
  }
  pub_.tracking = track_;
  not_locked();
  dark_n_ = dark_blocks_ = 0;
  publish(n);
}

void ScaleTracker::forget(std::int64_t n) noexcept {
  pub_.sample = n;
  configure(o_, pub_.line_hz, line_plant_re_, line_plant_im_, false);
}

void ScaleTracker::restore(const TrackedScale& s, std::int64_t n) noexcept {
  if (!track_) return;
  const auto ok = [](double sigma) { return std::isfinite(sigma) && sigma > 0.0; };
  const double span = s.trans_max_V - s.trans_offset_V;
  // The restored value replaces the estimate; the plausible range stays the configuration's.
  const auto take = [n](Estimate& e, double x, double sigma) {
    e.x = x;
    e.p = sq(sigma);
    e.n = n;
    e.strikes = 0;
  };
  if (ok(s.trans_max_sigma) && span > 0.0 && ok(s.trans_offset_sigma_V)) {
    take(span_, std::log(span), s.trans_max_sigma);
    take(t_off_, s.trans_offset_V, s.trans_offset_sigma_V);
    pub_.trans_max_source = ScaleSource::kRestored;
    pub_.offset_source = ScaleSource::kRestored;
  }
  if (ok(s.pdh_offset_sigma_V)) take(p_off_, s.pdh_offset_V, s.pdh_offset_sigma_V);
  if (ok(s.pdh_gain_sigma) && std::fabs(s.pdh_gain_V_per_m) > 0.0) {
    take(gain_, std::log(std::fabs(s.pdh_gain_V_per_m)), s.pdh_gain_sigma);
    pub_.pdh_gain_source = ScaleSource::kRestored;
  }
  if (ok(s.actuator_sigma) && s.actuator_ratio > 0.0) {
    take(act_, std::log(s.actuator_ratio), s.actuator_sigma);
    pub_.actuator_source = ScaleSource::kRestored;
  }
  publish(n);
}

void ScaleTracker::set_clip_level(double raw_V) noexcept {
  clip_raw_V_ = raw_V > 0.0 ? raw_V : 0.0;
  publish(pub_.sample);
}

void ScaleTracker::publish(std::int64_t n) noexcept {
  // An estimate still at its configured value is that value to the bit (exp(ln x) may be off by
  // one in the last place): with nothing measured, the controller runs as configured.
  const double span0 = o_.trans_max_V - o_.trans_offset_V;
  span_V_ = span_.x == std::log(span0) ? span0 : std::exp(span_.x);
  pub_.trans_offset_V = t_off_.x;
  pub_.trans_max_V =
      span_V_ == span0 && t_off_.x == o_.trans_offset_V ? o_.trans_max_V : t_off_.x + span_V_;
  pub_.pdh_offset_V = p_off_.x;
  const double h0 = std::fabs(o_.pdh_gain_V_per_m);
  const double h = gain_.x == std::log(h0) ? h0 : std::exp(gain_.x);
  pub_.pdh_gain_V_per_m = std::copysign(h, o_.pdh_gain_V_per_m);
  pub_.actuator_ratio = std::exp(act_.x);
  pub_.trans_max_sigma = std::sqrt(span_.p);
  pub_.pdh_gain_sigma = std::sqrt(gain_.p);
  pub_.actuator_sigma = std::sqrt(act_.p);
  pub_.trans_offset_sigma_V = std::sqrt(t_off_.p);
  pub_.pdh_offset_sigma_V = std::sqrt(p_off_.p);
  pub_.sample = n;
  pub_.clip_V = clip_raw_V_;
  // The servo was designed for the configured H and K_act; the loop has H K_act.
  servo_gain_ = track_ ? h0 / (h * pub_.actuator_ratio) : 1.0;
  std::uint8_t w = 0;
  const auto off = [&](double tracked, double configured) {
    return std::fabs(tracked / configured - 1.0) > o_.scale_warn;
  };
  if (track_ && (off(span_V_, span0) || off(h, h0) || off(pub_.actuator_ratio, 1.0))) {
    w |= scale_warning::kDrift;
  }
  if (clip_raw_V_ > 0.0 && pub_.trans_max_V >= clip_raw_V_) w |= scale_warning::kClipping;
  pub_.warnings = w;
}

// --- the offsets ------------------------------------------------------------------------------

void ScaleTracker::dark_sample(std::int64_t n, double pdh_V, double trans_V, bool dark) noexcept {
  if (!track_) return;
  (void)n;
  if (!dark) {
    dark_n_ = 0;  // a block is consecutive dark samples
    return;
  }
  dark_t_ = dark_n_ == 0 ? trans_V : dark_t_ + trans_V;
  dark_p_ = dark_n_ == 0 ? pdh_V : dark_p_ + pdh_V;
  if (++dark_n_ < kDarkBlock) return;
  const double t = dark_t_ / kDarkBlock, p = dark_p_ / kDarkBlock;
  dark_n_ = 0;
  if (dark_blocks_ == 0 || t < best_t_) {
    best_t_ = t;
    best_p_ = p;
  }
  ++dark_blocks_;
}

void ScaleTracker::carrier_passage(std::int64_t n, int direction) noexcept {
  // The darkest block since the last carrier passage, if the cavity went from one resonance to
  // the next.
  const bool through = direction == last_direction_ && dark_blocks_ >= kDarkMinBlocks;
  last_direction_ = direction;
  dark_blocks_ = 0;
  if (through) {
    // The block's mean is the offset to ~1e-5 of T_max (the line's far wing) and the noise's
    // share of 64 samples; the measurement is weighed at 2e-4 of the span, far above both. An
    // offset walks by scale_walk times its own prior error (offset_error_V) per square root of
    // a second: the electronics' offsets drift far more slowly than the light level.
    const double r = sq(2e-4 * span_V_);
    const double q = sq(o_.scale_walk * o_.offset_error_V) / fs_;
    t_off_.predict(n, q);
    p_off_.predict(n, q);
    const bool a = t_off_.update(best_t_, r);
    const bool b = p_off_.update(best_p_, r);
    if (a || b) {
      ++pub_.darks;
      pub_.offset_source = ScaleSource::kPassages;
    }
    if (!a || !b) ++pub_.refused;
    publish(n);
  }
}

// --- passages ---------------------------------------------------------------------------------

PassageCheck ScaleTracker::passage(std::int64_t n, const Passage& p, bool quiet) noexcept {
  if (!track_) return PassageCheck::kNotMeasured;
  // A sideband's resonance transmits a few per cent of the carrier's peak; every carrier passage
  // the controller handles (up to max_speed_m_s) a fifth or more.
  if (p.t_peak_V > kCarrierShare * span_V_) carrier_passage(n, p.direction);
  if (!quiet || p.clipped || !rise_.calibrated() || !std::isfinite(p.rise_samples) ||
      !(p.t_peak_V > 0.0) || p.slope_V_per_s == 0.0) {
    return PassageCheck::kNotMeasured;
  }
  const double rise_s = p.rise_samples / fs_;
  if (!rise_.in_range(rise_s)) return PassageCheck::kNotMeasured;
  // What the offsets' uncertainty does to this passage: the peak is read above the dark level
  // (an error of it is one of T_pk), and the crossing is where the PDH signal passes its offset
  // (an error of it moves the crossing, and so the rise, by the offset over the slope).
  const double offsets = sq(std::sqrt(t_off_.p) / p.t_peak_V) +
                         sq(std::sqrt(p_off_.p) / (std::fabs(p.slope_V_per_s) * rise_s));
  // The passage's own estimates: T_max from its peak, the speed from its rise, H from its slope
  // by the velocity curve's correction at that T_max.
  const double span = p.t_peak_V / rise_.peak_ratio(rise_s);
  const double v = rise_.speed_m_s(rise_s);
  pub_.passage_trans_max_V = t_off_.x + span;
  pub_.passage_speed_m_s = v;
  pub_.passage_pdh_gain_V_per_m =
      curve1_.calibrated() ? std::fabs(p.slope_V_per_s) * curve1_.correction(p.t_peak_V / span) / v
                           : std::numeric_limits<double>::quiet_NaN();
  span_.predict(n, q_rel_);
  if (!span_.update(std::log(span), sq(o_.rise_error) + offsets)) {
    // Its peak is not what a passage of its rise has at the tracked T_max: a sideband's
    // resonance, two passages in one, or a level that jumped (three in a row say which).
    ++pub_.refused;
    publish(n);
    return PassageCheck::kInconsistent;
  }
  ++pub_.passages;
  pub_.trans_max_source = ScaleSource::kPassages;
  publish(n);
  // H: the slope over the speed, by the velocity curve's correction at the tracked T_max. The
  // speed changes over the rise by about free_accel_m_s2 x rise, which weighs slow passages less.
  if (curve1_.calibrated()) {
    const double h = std::fabs(p.slope_V_per_s) * curve1_.correction(p.t_peak_V / span_V_) / v;
    const double r =
        sq(o_.rise_error) + sq(o_.velocity_error) + sq(o_.free_accel_m_s2 * rise_s / v) + offsets;
    gain_.predict(n, q_rel_);
    if (gain_.update(std::log(h), r)) {
      pub_.pdh_gain_source = ScaleSource::kPassages;
    } else {
      ++pub_.refused;
    }
    publish(n);
  }
  return PassageCheck::kMeasured;
}

// --- the lock and its line --------------------------------------------------------------------

void ScaleTracker::not_locked() noexcept {
  locked_since_ = -1;
  chunk_n_ = 0;
  line_on_ = false;
  line_n_ = 0;
}

double ScaleTracker::line_command(std::int64_t n) noexcept {
  // The line runs with tracking off too: it then measures the loop's gain without acting on it.
  if (!(o_.line_amplitude_V > 0.0) || locked_since_ < 0 ||
      static_cast<double>(n - locked_since_) < kLockSettle_s * fs_) {
    return 0.0;
  }
  if (!line_on_) {
    line_on_ = true;
    line_c_ = 1.0;
    line_s_ = 0.0;
    line_n_ = 0;
    line_age_ = 0;
  } else {
    const double c = line_c_ * line_dc_ - line_s_ * line_ds_;
    line_s_ = line_s_ * line_dc_ + line_c_ * line_ds_;
    line_c_ = c;
    if ((line_n_ & 1023) == 0) {  // keep |phasor| = 1 against round-off
      const double g = 1.5 - 0.5 * (line_c_ * line_c_ + line_s_ * line_s_);
      line_c_ *= g;
      line_s_ *= g;
    }
  }
  return o_.line_amplitude_V * line_s_;
}

void ScaleTracker::locked_sample(std::int64_t n, double pdh_V, double trans_V, bool clipped,
                                 double servo_V, double out_V) noexcept {
  if (locked_since_ < 0) locked_since_ = n;
  if (static_cast<double>(n - locked_since_) < kLockSettle_s * fs_) return;
  if (track_) lock_sample(n, pdh_V, trans_V, clipped);
  line_sample(n, pdh_V, servo_V, out_V);
}

void ScaleTracker::lock_sample(std::int64_t n, double pdh_V, double trans_V,
                               bool clipped) noexcept {
  // T against e^2: the intercept is the line's top (T = T_max (1 - (x / x_hw)^2) near it).
  const double x = pdh_V * pdh_V;
  if (chunk_n_ == 0) {
    sx_ = sy_ = sxx_ = sxy_ = 0.0;
    chunk_min_ = chunk_max_ = trans_V;
    chunk_clipped_ = false;
  }
  sx_ += x;
  sy_ += trans_V;
  sxx_ += x * x;
  sxy_ += x * trans_V;
  chunk_min_ = std::min(chunk_min_, trans_V);
  chunk_max_ = std::max(chunk_max_, trans_V);
  chunk_clipped_ = chunk_clipped_ || clipped;
  if (++chunk_n_ == kLockChunk) finish_lock_chunk(n);
}

void ScaleTracker::line_sample(std::int64_t n, double pdh_V, double servo_V,
                               double out_V) noexcept {
  // The line's first kLineSettle_s let the loop's response to its onset die away.
  if (line_on_ && ++line_age_ > line_settle_) {
    if (line_n_ == 0) {
      e_re_ = e_im_ = u_re_ = u_im_ = s_re_ = s_im_ = 0.0;
      win_c_ = 1.0;
      win_s_ = 0.0;
    }
    // A Hann window, w = (1 - cos(2 pi j / N)) / 2: the output's slow drive (the servo holding the
    // cavity against the free motion, volts at a fraction of a hertz) would leak into a plain
    // sum at the line as 1 / (pi f T); the window's leakage falls as its cube.
    const double w = 0.5 * (1.0 - win_c_);
    const double c = win_c_ * win_dc_ - win_s_ * win_ds_;
    win_s_ = win_s_ * win_dc_ + win_c_ * win_ds_;
    win_c_ = c;
    // Demodulated with the line's own phasor: the window times e^{-i phi}.
    e_re_ += w * pdh_V * line_c_;
    e_im_ -= w * pdh_V * line_s_;
    u_re_ += w * out_V * line_c_;
    u_im_ -= w * out_V * line_s_;
    s_re_ += w * servo_V * line_c_;
    s_im_ -= w * servo_V * line_s_;
    if (++line_n_ >= line_samples_) finish_line(n);
  }
}

void ScaleTracker::finish_lock_chunk(std::int64_t n) noexcept {
  chunk_n_ = 0;
  const double m = kLockChunk;
  // A steady lock only: no clipped sample, the transmission within 2 % of the chunk's top
  // (a lock being lost, or a kick, is not a measurement of T_max).
  if (chunk_clipped_ || !(chunk_max_ > 0.0) || chunk_max_ - chunk_min_ > 0.02 * chunk_max_) {
    ++pub_.refused;
    return;
  }
  const double mean_y = sy_ / m;
  double a = mean_y;
  const double den = m * sxx_ - sx_ * sx_;
  if (den > 0.0) {
    const double slope = (m * sxy_ - sx_ * sy_) / den;
    // The transmission falls away from the top; a rising fit is the noise's, not the line's.
    if (slope < 0.0) a = mean_y - slope * sx_ / m;
  }
  span_.predict(n, q_rel_);
  if (span_.update(std::log(a), sq(kLockRelativeError))) {
    ++pub_.lock_chunks;
    pub_.trans_max_source = ScaleSource::kLock;
  } else {
    ++pub_.refused;
  }
  publish(n);
}

void ScaleTracker::finish_line(std::int64_t n) noexcept {
  line_n_ = 0;
  // Z = E / U, against the model's plant P (configured H and K_act): rho = Z / P.
  const double u2 = u_re_ * u_re_ + u_im_ * u_im_;
  const double p2 = line_plant_re_ * line_plant_re_ + line_plant_im_ * line_plant_im_;
  if (!(u2 > 0.0) || !(p2 > 0.0)) return;
  const double z_re = (e_re_ * u_re_ + e_im_ * u_im_) / u2;
  const double z_im = (e_im_ * u_re_ - e_re_ * u_im_) / u2;
  const double r_re = (z_re * line_plant_re_ + z_im * line_plant_im_) / p2;
  const double r_im = (z_im * line_plant_re_ - z_re * line_plant_im_) / p2;
  const double rho = std::hypot(r_re, r_im);
  pub_.line_phase_deg = std::atan2(r_im, r_re) * 180.0 / kPi;
  // The open loop at the line: u_total = u_servo + line, u_servo = -G u_total.
  pub_.loop_gain_at_line = std::sqrt((s_re_ * s_re_ + s_im_ * s_im_) / u2);
  if (!track_) {
    publish(n);
    return;
  }
  if (std::fabs(pub_.line_phase_deg) > kLineMaxPhaseDeg || !(rho > 0.0)) {
    ++pub_.refused;
    publish(n);
    return;
  }
  // rho = H K_act / (H_cfg K_cfg); over the tracked H it is the actuator's ratio.
  const double k = rho * std::fabs(o_.pdh_gain_V_per_m) / std::exp(gain_.x);
  // What else moves the PDH signal at the line (the free motion's rest, the sensing noise) is
  // not white: one measurement's variance is taken from the differences of successive ones.
  const double z = std::log(k);
  if (line_first_) {
    line_var_ = sq(kLineFirstError);
    line_first_ = false;
  } else {
    line_var_ += 0.1 * (0.5 * sq(z - line_last_) - line_var_);
  }
  line_last_ = z;
  act_.predict(n, q_rel_);
  if (act_.update(z, std::max(line_var_, sq(kLineMinError)))) {
    ++pub_.lines;
    pub_.actuator_source = ScaleSource::kLine;
  } else {
    ++pub_.refused;
  }
  publish(n);
}

}  // namespace gl::lock
