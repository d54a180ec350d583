#include "sim/velocity_study.hpp"

#include <algorithm>
#include <array>
#include <cmath>
#include <stdexcept>

#include <Eigen/Dense>

#include "lock/controller.hpp"
#include "lock/passage_detector.hpp"
#include "lock/planner.hpp"
#include "sim/cavity.hpp"

namespace gl::sim {
namespace {

struct Measured {
  double slope_V_per_s = 0.0;
  double t_peak_V = 0.0;
  double lag_s = 0.0;  // detected crossing - true crossing
  bool ok = false;
};

// One passage through the resonance at x = 0 at speed v > 0, under a constant acceleration
// a >= 0 along the motion (0: constant speed). It starts 30 line widths before the resonance,
// or at the turning point when that is closer (a slow passage under force).
Measured one_passage(const PreparedCavity& pc, const lock::ControllerOptions& cal, double v,
                     std::uint64_t seed, double a = 0.0) {
  const CavityOptions& co = pc.options;
  Cavity cav(pc, seed);
  const double linewidth = co.wavelength_m / (2.0 * co.finesse);
  const double d = 30.0 * linewidth;
  // Start time ts < 0 relative to the crossing: x(ts) = v ts + a ts^2 / 2 = -d, or -v / a.
  double ts = -d / v;
  if (a > 0.0) ts = v * v > 2.0 * a * d ? (-v + std::sqrt(v * v - 2.0 * a * d)) / a : -v / a;
  cav.set_imposed_motion({v * ts + 0.5 * a * ts * ts, v + a * ts, a});
  cav.settle_optics();
  lock::PassageDetector det(lock::detector_options(cal));
  const double fs = co.sample_rate_hz;
  const double t_cross = -ts;
  const auto n_max = static_cast<std::int64_t>((2.0 * t_cross + 0.01) * fs);
  const double volts = cav.adc_volts_per_code();
  double x_prev = cav.truth().x_total_m;
  double t_true = -1.0;  // true crossing [frame index, fractional]
  for (std::int64_t n = 0; n < n_max; ++n) {
    const AdcFrame f = cav.step(0);
    // Frame n shows the cavity as it is after step n (truth() at the same moment).
    const double x = cav.truth().x_total_m;
    if (t_true < 0.0 && x_prev < 0.0 && x >= 0.0) {
      t_true = static_cast<double>(n - 1) + x_prev / (x_prev - x);
    }
    x_prev = x;
    const auto e = det.update(n, f.pdh * volts, f.trans * volts);
    if (e == lock::PassageDetector::Event::kMeasured && t_true >= 0.0) {
      return {det.passage().slope_V_per_s, det.passage().t_peak_V,
              (det.passage().t_cross - t_true) / fs, true};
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

std::vector<VelocityRow> velocity_sweep(const CavityOptions& cavity,
                                        const lock::ControllerOptions& calibration,
                                        const std::vector<double>& speeds_m_s, std::uint64_t seed,
                                        int repeats, bool use_analytic, double accel_m_s2) {
  lock::ControllerOptions cal = calibration;
  if (use_analytic) {
    const Cavity probe(cavity, seed);
    cal.pdh_gain_V_per_m = probe.analytic_pdh_gain_V_per_m();
    cal.trans_max_V = probe.analytic_trans_max_V();
  }
  const lock::VelocityCalibration raw{cal.pdh_gain_V_per_m, cal.trans_max_V, 0.0, 1.0};
  const lock::VelocityCalibration corrected{cal.pdh_gain_V_per_m, cal.trans_max_V, cal.gamma,
                                            cal.velocity_scale};
  const PreparedCavity prepared(cavity);
  std::vector<VelocityRow> rows;
  for (std::size_t i = 0; i < speeds_m_s.size(); ++i) {
    const double v = speeds_m_s[i];
    VelocityRow row;
    row.v_true_m_s = v;
    int good = 0;
    for (int k = 0; k < repeats; ++k) {
      const Measured m =
          one_passage(prepared, cal, v, seed + 1000 * i + static_cast<unsigned>(k), accel_m_s2);
      if (!m.ok) continue;
      row.v_slope_m_s += raw.estimate(m.slope_V_per_s, m.t_peak_V);
      row.v_corrected_m_s += corrected.estimate(m.slope_V_per_s, m.t_peak_V);
      row.t_peak_ratio += m.t_peak_V / cal.trans_max_V;
      row.lag_s += m.lag_s;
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

VelocityFit calibrate_velocity(const CavityOptions& cavity, const lock::ControllerOptions& base,
                               double v_min_m_s, double v_max_m_s, int n_speeds,
                               std::uint64_t seed) {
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

// Least squares of y = sum_k c_k x^k, k < degree + 1, by the normal equations.
std::array<double, 4> poly_fit(const std::vector<double>& x, const std::vector<double>& y,
                               int degree) {
  const int m = degree + 1;
  Eigen::MatrixXd a = Eigen::MatrixXd::Zero(m, m);
  Eigen::VectorXd b = Eigen::VectorXd::Zero(m);
  for (std::size_t i = 0; i < x.size(); ++i) {
    double pi = 1.0;
    Eigen::VectorXd p(m);
    for (int k = 0; k < m; ++k, pi *= x[i]) p(k) = pi;
    a += p * p.transpose();
    b += y[i] * p;
  }
  const Eigen::VectorXd c = a.ldlt().solve(b);
  std::array<double, 4> out{};
  for (int k = 0; k < m; ++k) out[static_cast<std::size_t>(k)] = c(k);
  return out;
}

}  // namespace

VelocityCurveFit calibrate_velocity_curve(const CavityOptions& cavity,
                                          const lock::ControllerOptions& base, double v_min_m_s,
                                          double v_max_m_s, int n_speeds, std::uint64_t seed,
                                          double accel_m_s2) {
  if (!(v_min_m_s > 0.0 && v_max_m_s > v_min_m_s && n_speeds >= 5)) {
    throw std::invalid_argument("velocity curve: need 0 < v_min < v_max and >= 5 speeds");
  }
  const auto speeds = log_space(v_min_m_s, v_max_m_s, n_speeds);
  lock::ControllerOptions raw_cal = base;
  raw_cal.gamma = 0.0;
  raw_cal.velocity_scale = 1.0;
  const auto raw = velocity_sweep(cavity, raw_cal, speeds, seed, kCurveRepeats, true, accel_m_s2);
  std::vector<double> x, y;
  for (const auto& r : raw) {
    x.push_back(std::log(r.t_peak_ratio));
    y.push_back(std::log(r.v_true_m_s / r.v_slope_m_s));
  }
  VelocityCurveFit fit;
  // The cubic, or the highest degree below it whose curve is monotone over the sweep (the
  // estimate must grow with the speed) and whose coefficients are in their valid range (a
  // cavity whose passages barely change T_pk, e.g. a low finesse, leaves the higher terms
  // undetermined); degree 1 is the method's gamma law, degree 0 a scale alone.
  for (int degree = 3; degree >= 0; --degree) {
    const auto c = poly_fit(x, y, degree);
    bool in_range = true;
    for (const double ck : c) in_range = in_range && std::fabs(ck) <= kCurveCoefficientLimit;
    if (!in_range) continue;
    lock::VelocityCurve curve;
    for (int k = 0; k < 4; ++k) curve.c[k] = c[static_cast<std::size_t>(k)];
    fit.curve = curve;
    fit.degree = degree;
    fit.rows.clear();
    bool monotone = true;
    double ss = 0.0, worst = 0.0;
    for (const auto& r : raw) {
      VelocityRow row = r;
      row.v_corrected_m_s = r.v_slope_m_s * curve.correction(r.t_peak_ratio);
      if (!fit.rows.empty() && !(row.v_corrected_m_s > fit.rows.back().v_corrected_m_s))
        monotone = false;
      const double e = row.v_corrected_m_s / row.v_true_m_s - 1.0;
      ss += e * e;
      worst = std::max(worst, std::fabs(e));
      fit.rows.push_back(row);
    }
    fit.rms_error = std::sqrt(ss / static_cast<double>(raw.size()));
    fit.max_abs_error = worst;
    if (monotone) return fit;
  }
  throw std::runtime_error(
      "velocity curve: no monotone fit over the sweep (is the range "
      "beyond what the passage detector measures?)");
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

}  // namespace gl::sim
