#include "setup/velocity_calibration.hpp"

#include <algorithm>
#include <array>
#include <cmath>
#include <stdexcept>

#include <fmt/format.h>
#include <Eigen/Dense>

#include "lock/controller.hpp"
#include "lock/passage_detector.hpp"
#include "lock/planner.hpp"
#include "sim/cavity.hpp"

namespace gl::setup {
namespace {

struct Measured {
  double slope_V_per_s = 0.0;
  double t_peak_V = 0.0;
  double lag_s = 0.0;  // detected crossing - true crossing
  double rise_s = 0.0;
  bool ok = false;
};

// One passage through the resonance at x = 0 at speed v > 0 under `force` (PassageForce): the
// force before the crossing is imposed as the free motion's constant acceleration, the change
// at the crossing goes through the DAC, coil driver and suspension. It starts 30 line widths
// before the resonance, or at the turning point when that is closer (a slow passage under
// force).
Measured one_passage(const sim::PreparedCavity& pc, const lock::ControllerOptions& cal, double v,
                     std::uint64_t seed, const PassageForce& force) {
  const sim::CavityOptions& co = pc.options;
  sim::Cavity cav(pc, seed);
  const double a = force.before_m_s2;
  const double linewidth = co.wavelength_m / (2.0 * co.finesse);
  const double d = 30.0 * linewidth;
  // Start time ts < 0 relative to the crossing: x(ts) = v ts + a ts^2 / 2 = -d, or -v / a.
  double ts = -d / v;
  if (a > 0.0) ts = v * v > 2.0 * a * d ? (-v + std::sqrt(v * v - 2.0 * a * d)) / a : -v / a;
  cav.set_imposed_motion({v * ts + 0.5 * a * ts * ts, v + a * ts, a});
  cav.settle_optics();
  lock::PassageDetector det(lock::detector_options(cal));
  // The code that makes the step of the force at the crossing (the motion is positive).
  const double step_m_s2 = force.after_m_s2 - force.before_m_s2;
  std::int16_t step_code = 0;
  if (step_m_s2 != 0.0) {
    const double code =
        std::round(step_m_s2 / cal.actuator_gain_m_s2_per_V * cav.dac_codes_per_volt());
    step_code = static_cast<std::int16_t>(std::clamp(code, -32768.0, 32767.0));
  }
  const double fs = co.sample_rate_hz;
  const double t_cross = -ts;
  const auto n_max = static_cast<std::int64_t>((2.0 * t_cross + 0.01) * fs);
  const double volts = cav.adc_volts_per_code();
  double x_prev = cav.truth().x_total_m;
  double t_true = -1.0;  // true crossing [frame index, fractional]
  // The step's code is given from this step on. The loop gives the command of frame n to the
  // step of frame n + L - 1 (rt::SimBackend: one block later), and a step's code acts from the
  // next sample: from sample n + L, where the controller's segments start.
  std::int64_t force_from = INT64_MAX;
  std::int16_t code = 0;
  for (std::int64_t n = 0; n < n_max; ++n) {
    if (n >= force_from) code = step_code;
    const sim::AdcFrame f = cav.step(code);
    // Frame n shows the cavity as it is after step n (truth() at the same moment).
    const double x = cav.truth().x_total_m;
    if (t_true < 0.0 && x_prev < 0.0 && x >= 0.0) {
      t_true = static_cast<double>(n - 1) + x_prev / (x_prev - x);
    }
    x_prev = x;
    const auto e = det.update(n, f.pdh * volts, f.trans * volts);
    if (e == lock::PassageDetector::Event::kCrossing) {
      force_from = n + cal.output_latency_samples - 1;
    } else if (e == lock::PassageDetector::Event::kMeasured && t_true >= 0.0) {
      const lock::Passage& p = det.passage();
      return {p.slope_V_per_s, p.t_peak_V, (p.t_cross - t_true) / fs, p.rise_samples / fs, true};
    }
  }
  return {};
}

}  // namespace

std::vector<double> log_space(double a, double b, int n) {
  std::vector<double> out;
  for (int i = 0; i < n; ++i) {
    const double f = n == 1 ? 0.0 : static_cast<double>(i) / (n - 1);
    out.push_back(a * std::pow(b / a, f));
  }
  return out;
}

std::vector<VelocityRow> velocity_sweep(const sim::CavityOptions& cavity,
                                        const lock::ControllerOptions& calibration,
                                        const std::vector<double>& speeds_m_s, std::uint64_t seed,
                                        int repeats, bool use_analytic, PassageForce force) {
  lock::ControllerOptions cal = calibration;
  if (use_analytic) {
    const sim::Cavity probe(cavity, seed);
    cal.pdh_gain_V_per_m = probe.analytic_pdh_gain_V_per_m();
    cal.trans_max_V = probe.analytic_trans_max_V();
  }
  const lock::VelocityCalibration raw{cal.pdh_gain_V_per_m, cal.trans_max_V, 0.0, 1.0};
  const lock::VelocityCalibration corrected{cal.pdh_gain_V_per_m, cal.trans_max_V, cal.gamma,
                                            cal.velocity_scale};
  const sim::PreparedCavity prepared(cavity);
  std::vector<VelocityRow> rows;
  for (std::size_t i = 0; i < speeds_m_s.size(); ++i) {
    const double v = speeds_m_s[i];
    VelocityRow row;
    row.v_true_m_s = v;
    int good = 0;
    for (int k = 0; k < repeats; ++k) {
      const Measured m =
          one_passage(prepared, cal, v, seed + 1000 * i + static_cast<unsigned>(k), force);
      if (!m.ok) continue;
      row.v_slope_m_s += raw.estimate(m.slope_V_per_s, m.t_peak_V);
      row.v_corrected_m_s += corrected.estimate(m.slope_V_per_s, m.t_peak_V);
      row.t_peak_ratio += m.t_peak_V / cal.trans_max_V;
      row.lag_s += m.lag_s;
      row.rise_s += m.rise_s;  // NaN when a passage has no rise (one that starts on the line)
      ++good;
    }
    if (good == 0) {
      throw std::runtime_error("velocity sweep: no passage measured at " + std::to_string(v * 1e6) +
                               " um/s");
    }
    row.v_slope_m_s /= good;
    row.v_corrected_m_s /= good;
    row.t_peak_ratio /= good;
    row.lag_s /= good;
    row.rise_s /= good;
    rows.push_back(row);
  }
  return rows;
}

std::pair<double, double> fit_gamma_scale(const std::vector<VelocityRow>& raw) {
  // log(v_true / v_slope) = log(scale) - gamma log(r): ordinary least squares in (c, gamma).
  double sx = 0, sy = 0, sxx = 0, sxy = 0;
  for (const auto& r : raw) {
    const double x = std::log(r.t_peak_ratio);
    const double y = std::log(r.v_true_m_s / r.v_slope_m_s);
    sx += x;
    sy += y;
    sxx += x * x;
    sxy += x * y;
  }
  const double n = static_cast<double>(raw.size());
  const double det = n * sxx - sx * sx;
  // No spread in T_pk/T_max (all passages slow): only the scale is determined.
  if (std::fabs(det) < 1e-12 * n * n) return {0.0, std::exp(sy / n)};
  const double slope = (n * sxy - sx * sy) / det;
  return {-slope, std::exp((sy - slope * sx) / n)};
}

VelocityFit calibrate_velocity(const sim::CavityOptions& cavity,
                               const lock::ControllerOptions& base, double v_min_m_s,
                               double v_max_m_s, int n_speeds, std::uint64_t seed) {
  if (!(v_min_m_s > 0.0 && v_max_m_s > v_min_m_s && n_speeds >= 3)) {
    throw std::invalid_argument("calibrate-velocity: need 0 < v_min < v_max and >= 3 speeds");
  }
  const auto speeds = log_space(v_min_m_s, v_max_m_s, n_speeds);
  const auto raw = velocity_sweep(cavity, base, speeds, seed);
  VelocityFit fit;
  const auto [gamma, scale] = fit_gamma_scale(raw);
  fit.gamma = gamma;
  fit.scale = scale;
  lock::ControllerOptions fitted = base;
  fitted.gamma = fit.gamma;
  fitted.velocity_scale = fit.scale;
  fit.rows = velocity_sweep(cavity, fitted, speeds, seed);
  // lag = l0 + l1 log10(v / 1 um/s): ordinary least squares.
  double lx = 0, ly = 0, lxx = 0, lxy = 0;
  for (const auto& r : fit.rows) {
    const double x = std::log10(r.v_true_m_s / 1e-6);
    lx += x;
    ly += r.lag_s;
    lxx += x * x;
    lxy += x * r.lag_s;
  }
  const double m = static_cast<double>(fit.rows.size());
  const double ldet = m * lxx - lx * lx;
  fit.crossing_lag_slope_s = std::fabs(ldet) > 1e-12 ? (m * lxy - lx * ly) / ldet : 0.0;
  fit.crossing_lag_s = (ly - fit.crossing_lag_slope_s * lx) / m;
  double ss = 0;
  for (const auto& r : fit.rows) {
    const double e = r.v_corrected_m_s / r.v_true_m_s - 1.0;
    ss += e * e;
    fit.max_abs_error = std::max(fit.max_abs_error, std::fabs(e));
  }
  fit.rms_error = std::sqrt(ss / static_cast<double>(fit.rows.size()));
  return fit;
}

namespace {

// Least squares of y = sum_k c_k x^k, k < degree + 1, by a QR decomposition of the
// Vandermonde matrix (the normal equations would square its condition number).
lock::VelocityCurve poly_fit(const std::vector<double>& x, const std::vector<double>& y,
                             int degree) {
  const int m = degree + 1;
  const auto n = static_cast<Eigen::Index>(x.size());
  Eigen::MatrixXd a(n, m);
  Eigen::VectorXd b(n);
  for (Eigen::Index i = 0; i < n; ++i) {
    double pi = 1.0;
    for (int k = 0; k < m; ++k, pi *= x[static_cast<std::size_t>(i)]) a(i, k) = pi;
    b(i) = y[static_cast<std::size_t>(i)];
  }
  const Eigen::VectorXd c = a.colPivHouseholderQr().solve(b);
  lock::VelocityCurve out;
  for (int k = 0; k < lock::VelocityCurve::kTerms; ++k) out.c[k] = k < m ? c(k) : 0.0;
  return out;
}

// True if the estimate grows with the speed along the sweep, between its rows too: there the
// measured ln v_slope and ln(T_pk/T_max) are interpolated linearly (a polynomial of high degree
// can wiggle between the points it was fitted to).
bool monotone(const lock::VelocityCurve& curve, const std::vector<VelocityRow>& raw) {
  constexpr int kSubsteps = 16;
  double prev = -INFINITY;
  for (std::size_t i = 0; i < raw.size(); ++i) {
    const int steps = i == 0 ? 1 : kSubsteps;
    for (int j = 1; j <= steps; ++j) {
      const double f = static_cast<double>(j) / steps;
      const VelocityRow& b = raw[i];
      const VelocityRow& a = i == 0 ? b : raw[i - 1];
      const double ls = std::log(a.v_slope_m_s) + f * (std::log(b.v_slope_m_s / a.v_slope_m_s));
      const double lr = std::log(a.t_peak_ratio) + f * std::log(b.t_peak_ratio / a.t_peak_ratio);
      const double v = std::exp(ls) * curve.correction(std::exp(lr));
      if (!(v > prev)) return false;
      prev = v;
    }
  }
  return true;
}

}  // namespace

VelocityCurveFit calibrate_velocity_curve(const sim::CavityOptions& cavity,
                                          const lock::ControllerOptions& base, double v_min_m_s,
                                          double v_max_m_s, int n_speeds, std::uint64_t seed,
                                          PassageForce force) {
  if (!(v_min_m_s > 0.0 && v_max_m_s > v_min_m_s && n_speeds >= 5)) {
    throw std::invalid_argument("velocity curve: need 0 < v_min < v_max and >= 5 speeds");
  }
  const auto speeds = log_space(v_min_m_s, v_max_m_s, n_speeds);
  lock::ControllerOptions raw_cal = base;
  raw_cal.gamma = 0.0;
  raw_cal.velocity_scale = 1.0;
  const auto raw = velocity_sweep(cavity, raw_cal, speeds, seed, kCurveRepeats, true, force);
  std::vector<double> x, y;
  for (const auto& r : raw) {
    x.push_back(lock::VelocityCurve::variable(r.t_peak_ratio));
    y.push_back(std::log(r.v_true_m_s / r.v_slope_m_s));
  }
  const auto [lo_it, hi_it] = std::minmax_element(x.begin(), x.end());
  // A cavity whose T_pk/T_max never changes over the sweep (a low finesse) gets a range of
  // nearly no width rather than an empty one, which would mean "no curve".
  const double t_lo = *lo_it, t_hi = std::max(*hi_it, *lo_it + 1e-6);
  VelocityCurveFit fit;
  // Degree 7, or the highest degree below it whose curve is monotone over the sweep (the
  // estimate must grow with the speed) and whose coefficients are in their valid range (a
  // cavity whose passages barely change T_pk, e.g. a low finesse, leaves the higher terms
  // undetermined); degree 0 is a scale alone.
  for (int degree = lock::VelocityCurve::kTerms - 1; degree >= 0; --degree) {
    if (static_cast<std::size_t>(degree) + 2 > raw.size()) continue;  // keep one spare point
    lock::VelocityCurve curve = poly_fit(x, y, degree);
    curve.t_lo = t_lo;
    curve.t_hi = t_hi;
    bool in_range = true;
    for (const double ck : curve.c) in_range = in_range && std::fabs(ck) <= kCurveCoefficientLimit;
    if (!in_range || !monotone(curve, raw)) continue;
    fit.curve = curve;
    fit.degree = degree;
    fit.rows.clear();
    double ss = 0.0, worst = 0.0;
    for (const auto& r : raw) {
      VelocityRow row = r;
      row.v_corrected_m_s = r.v_slope_m_s * curve.correction(r.t_peak_ratio);
      const double e = row.v_corrected_m_s / row.v_true_m_s - 1.0;
      ss += e * e;
      worst = std::max(worst, std::fabs(e));
      fit.rows.push_back(row);
    }
    fit.rms_error = std::sqrt(ss / static_cast<double>(raw.size()));
    fit.max_abs_error = worst;
    return fit;
  }
  throw std::runtime_error(
      "velocity curve: no monotone fit over the sweep (is the range "
      "beyond what the passage detector measures?)");
}

namespace {

// Least squares of y = sum_k c_k u^k for k <= degree (QR of the Vandermonde matrix), into c.
void rise_poly_fit(const std::vector<double>& u, const std::vector<double>& y, int degree,
                   double* c) {
  const auto n = static_cast<Eigen::Index>(u.size());
  Eigen::MatrixXd a(n, degree + 1);
  Eigen::VectorXd b(n);
  for (Eigen::Index i = 0; i < n; ++i) {
    double pi = 1.0;
    for (int k = 0; k <= degree; ++k, pi *= u[static_cast<std::size_t>(i)]) a(i, k) = pi;
    b(i) = y[static_cast<std::size_t>(i)];
  }
  const Eigen::VectorXd sol = a.colPivHouseholderQr().solve(b);
  for (int k = 0; k < lock::RiseCurve::kTerms; ++k) c[k] = k <= degree ? sol(k) : 0.0;
}

// Both curves move one way with the rise over the sweep's range, between its points too: the
// peak's ratio rises towards 1 as the passage slows (a longer rise), the speed falls.
bool rise_monotone(const lock::RiseCurve& c) {
  constexpr int kSteps = 512;
  double prev_ratio = -INFINITY, prev_speed = INFINITY;
  for (int i = 0; i <= kSteps; ++i) {
    const double u = c.u_lo + (c.u_hi - c.u_lo) * i / kSteps;
    const double r = lock::RiseCurve::horner(c.ratio, u);
    const double v = lock::RiseCurve::horner(c.speed, u);
    if (!(r >= prev_ratio) || !(v < prev_speed)) return false;
    prev_ratio = r;
    prev_speed = v;
  }
  return true;
}

}  // namespace

RiseCurveFit calibrate_rise_curve(const sim::CavityOptions& cavity,
                                  const lock::ControllerOptions& base, double v_min_m_s,
                                  double v_max_m_s, int n_speeds, std::uint64_t seed) {
  if (!(v_min_m_s > 0.0 && v_max_m_s > v_min_m_s && n_speeds >= 5)) {
    throw std::invalid_argument("rise curve: need 0 < v_min < v_max and >= 5 speeds");
  }
  const auto speeds = log_space(v_min_m_s, v_max_m_s, n_speeds);
  const auto raw = velocity_sweep(cavity, base, speeds, seed, kCurveRepeats, true);
  std::vector<double> u, ratio, speed;
  std::vector<VelocityRow> rows;  // the passages whose rise the detector's history holds
  for (const auto& r : raw) {
    if (std::isfinite(r.rise_s)) rows.push_back(r);
  }
  if (rows.size() < 5) {
    throw std::runtime_error(fmt::format(
        "rise curve: only {} of the {} passages from {:g} to {:g} um/s have a rise through half "
        "their peak within the detector's transmission history (the slowest rise too long for a "
        "cavity this wide); a sweep of faster passages is needed",
        rows.size(), raw.size(), v_min_m_s * 1e6, v_max_m_s * 1e6));
  }
  for (const auto& r : rows) {
    u.push_back(lock::RiseCurve::variable(r.rise_s));
    ratio.push_back(std::log(r.t_peak_ratio));
    speed.push_back(std::log(r.v_true_m_s));
  }
  const auto [lo_it, hi_it] = std::minmax_element(u.begin(), u.end());
  RiseCurveFit fit;
  for (int degree = lock::RiseCurve::kTerms - 1; degree >= 1; --degree) {
    if (static_cast<std::size_t>(degree) + 2 > rows.size()) continue;
    lock::RiseCurve c;
    rise_poly_fit(u, ratio, degree, c.ratio);
    rise_poly_fit(u, speed, degree, c.speed);
    c.u_lo = *lo_it;
    c.u_hi = std::max(*hi_it, *lo_it + 1e-6);
    bool in_range = true;
    for (int k = 0; k < lock::RiseCurve::kTerms; ++k) {
      in_range = in_range && std::fabs(c.ratio[k]) <= kCurveCoefficientLimit &&
                 std::fabs(c.speed[k]) <= kCurveCoefficientLimit;
    }
    if (!in_range || !rise_monotone(c)) continue;
    fit.curve = c;
    fit.degree = degree;
    for (const auto& r : rows) {
      fit.ratio_max_abs_error = std::max(fit.ratio_max_abs_error,
                                         std::fabs(c.peak_ratio(r.rise_s) / r.t_peak_ratio - 1.0));
      fit.speed_max_abs_error =
          std::max(fit.speed_max_abs_error, std::fabs(c.speed_m_s(r.rise_s) / r.v_true_m_s - 1.0));
    }
    return fit;
  }
  throw std::runtime_error(
      "rise curve: no monotone fit over the sweep (is the range beyond what the passage "
      "detector measures?)");
}

double systematic_error(const std::vector<VelocityRow>& rows, double speed_m_s) {
  if (rows.empty()) return 0.0;
  const auto err = [](const VelocityRow& r) { return r.v_corrected_m_s / r.v_true_m_s - 1.0; };
  if (speed_m_s <= rows.front().v_true_m_s) return err(rows.front());
  if (speed_m_s >= rows.back().v_true_m_s) return err(rows.back());
  for (std::size_t i = 1; i < rows.size(); ++i) {
    if (speed_m_s <= rows[i].v_true_m_s) {
      const double a = std::log(rows[i - 1].v_true_m_s), b = std::log(rows[i].v_true_m_s);
      const double f = (std::log(speed_m_s) - a) / (b - a);
      return err(rows[i - 1]) + f * (err(rows[i]) - err(rows[i - 1]));
    }
  }
  return err(rows.back());
}

}  // namespace gl::setup
