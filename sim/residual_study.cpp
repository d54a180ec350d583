// See residual_study.hpp.
#include "sim/residual_study.hpp"

#include <algorithm>
#include <cmath>
#include <limits>
#include <stdexcept>

#include "sim/seismic.hpp"

namespace gl::sim {

namespace {

constexpr double kNaN = std::numeric_limits<double>::quiet_NaN();

// First dt where y crosses `level` upwards, interpolated in log-log; NaN if never.
double crossing(const std::vector<double>& dt, const std::vector<double>& y, double level) {
  for (std::size_t i = 1; i < dt.size(); ++i) {
    if (y[i - 1] < level && y[i] >= level) {
      const double f =
          (std::log(level) - std::log(y[i - 1])) / (std::log(y[i]) - std::log(y[i - 1]));
      return std::exp(std::log(dt[i - 1]) + f * (std::log(dt[i]) - std::log(dt[i - 1])));
    }
  }
  return kNaN;
}

// Speed statistics with weights w (summing to 1): the weighted mean, the fraction of weight
// below 2 um/s and the weighted quantiles (the smallest speed whose cumulative weight reaches q).
PassageSpeeds weighted_speeds(const std::vector<double>& speed, const std::vector<double>& w) {
  PassageSpeeds r;
  std::vector<std::size_t> order(speed.size());
  for (std::size_t i = 0; i < order.size(); ++i) order[i] = i;
  std::sort(order.begin(), order.end(),
            [&speed](std::size_t a, std::size_t b) { return speed[a] < speed[b]; });
  double mean = 0, below = 0, cum = 0;
  r.p95_m_s = r.p99_m_s = kNaN;
  for (const std::size_t i : order) {
    mean += w[i] * speed[i];
    if (speed[i] < 2e-6) below += w[i];
    cum += w[i];
    if (std::isnan(r.p95_m_s) && cum >= 0.95 - 1e-12) r.p95_m_s = speed[i];
    if (std::isnan(r.p99_m_s) && cum >= 0.99 - 1e-12) r.p99_m_s = speed[i];
  }
  r.mean_m_s = mean;
  r.fraction_below_2um_s = below;
  return r;
}

}  // namespace

PassageStatistics passage_statistics(const std::vector<double>& t_s,
                                     const std::vector<double>& speed_m_s) {
  if (t_s.size() != speed_m_s.size())
    throw std::invalid_argument("passage_statistics: as many times as speeds");
  PassageStatistics r;
  r.count = static_cast<int>(t_s.size());
  if (t_s.size() < 2) {
    r.all = r.first_after_random_moment = {kNaN, kNaN, kNaN, kNaN};
    return r;
  }
  // Every passage once; or each passage after the first weighted by the gap before it (the
  // first has no gap inside the record).
  const std::size_t n = t_s.size();
  std::vector<double> all(n, 1.0 / static_cast<double>(n));
  r.all = weighted_speeds(speed_m_s, all);
  const double span = t_s.back() - t_s.front();
  std::vector<double> gap(n, 0.0);
  for (std::size_t k = 1; k < n; ++k) gap[k] = (t_s[k] - t_s[k - 1]) / span;
  r.first_after_random_moment = weighted_speeds(speed_m_s, gap);
  return r;
}

Passages find_passages(const std::vector<double>& x_m, const std::vector<double>& v_m_s,
                       double dt_s, double half_wavelength_m) {
  Passages p;
  for (std::size_t i = 1; i < x_m.size(); ++i) {
    const double k0 = std::floor(x_m[i - 1] / half_wavelength_m);
    const double k1 = std::floor(x_m[i] / half_wavelength_m);
    if (k0 == k1) continue;
    const double line = half_wavelength_m * std::max(k0, k1);
    const double f = (line - x_m[i - 1]) / (x_m[i] - x_m[i - 1]);
    p.t_s.push_back((static_cast<double>(i - 1) + f) * dt_s);
    p.speed_m_s.push_back(0.5 * std::fabs(v_m_s[i - 1] + v_m_s[i]));
  }
  return p;
}

ResidualStudyResult residual_study(const CavityOptions& o, std::uint64_t seed,
                                   const ResidualStudyOptions& s) {
  const int decimation = static_cast<int>(std::lround(o.sample_rate_hz / s.decimated_rate_hz));
  if (decimation < 1)
    throw std::invalid_argument("residual_study: decimated rate above model rate");
  const double dt_rec = decimation / o.sample_rate_hz;
  const auto n = static_cast<std::size_t>(s.duration_s / dt_rec);
  const auto max_lag = static_cast<std::size_t>(std::lround(s.dt_max_s / dt_rec));
  if (n < 4 * max_lag) throw std::invalid_argument("residual_study: record too short for dt_max");

  SeismicModel model(seismic_params(o), o.sample_rate_hz, seed);
  std::vector<double> x(n), v(n), a(n);
  for (std::size_t i = 0; i < n; ++i) {
    for (int k = 0; k < decimation; ++k) model.next();
    const auto& st = model.state();
    x[i] = st.x_m + o.length_offset_m;
    v[i] = st.v_m_s;
    a[i] = st.a_m_s2;
  }

  ResidualStudyResult r;
  double sx = 0, sv = 0, sa = 0;
  for (std::size_t i = 0; i < n; ++i) {
    sx += x[i] * x[i];
    sv += v[i] * v[i];
    sa += a[i] * a[i];
  }
  r.x_rms_m = std::sqrt(sx / static_cast<double>(n));
  r.v_rms_m_s = std::sqrt(sv / static_cast<double>(n));
  r.a_rms_m_s2 = std::sqrt(sa / static_cast<double>(n));

  std::vector<std::size_t> lags;
  for (int j = 0; j < s.dt_candidates; ++j) {
    const double dt = s.dt_min_s * std::pow(s.dt_max_s / s.dt_min_s,
                                            static_cast<double>(j) / (s.dt_candidates - 1));
    const auto lag = std::max<std::size_t>(1, static_cast<std::size_t>(std::lround(dt / dt_rec)));
    if (lags.empty() || lag != lags.back()) lags.push_back(lag);
  }
  for (const std::size_t lag : lags) {
    const double dt = static_cast<double>(lag) * dt_rec;
    double e1 = 0, e2 = 0;
    const std::size_t m = n - lag;
    for (std::size_t i = 0; i < m; ++i) {
      const double d1 = v[i] - v[i + lag];
      const double d2 = d1 + a[i] * dt;
      e1 += d1 * d1;
      e2 += d2 * d2;
    }
    const double norm = static_cast<double>(m) * r.v_rms_m_s * r.v_rms_m_s;
    r.dt_s.push_back(dt);
    r.r1.push_back(std::sqrt(e1 / norm));
    r.r2.push_back(std::sqrt(e2 / norm));
  }

  r.dt_r2_eq_0p1_s = crossing(r.dt_s, r.r2, 0.1);
  r.dt_r1_eq_1_s = crossing(r.dt_s, r.r1, 1.0);
  r.dt_r2_eq_1_s = crossing(r.dt_s, r.r2, 1.0);
  r.dt_r2_eq_r1_s = kNaN;
  for (std::size_t i = 0; i < r.dt_s.size(); ++i) {
    if (r.r2[i] >= r.r1[i]) {
      r.dt_r2_eq_r1_s = r.dt_s[i];
      break;
    }
  }
  // Least-squares slope of log R2 over log dt in [2 ms, 20 ms].
  double sl = 0, sy = 0, sll = 0, sly = 0;
  int cnt = 0;
  for (std::size_t i = 0; i < r.dt_s.size(); ++i) {
    if (r.dt_s[i] < 2e-3 - 1e-12 || r.dt_s[i] > 20e-3 + 1e-12) continue;
    const double lx = std::log(r.dt_s[i]), ly = std::log(r.r2[i]);
    sl += lx;
    sy += ly;
    sll += lx * lx;
    sly += lx * ly;
    ++cnt;
  }
  r.r2_short_slope = cnt >= 2 ? (cnt * sly - sl * sy) / (cnt * sll - sl * sl) : kNaN;

  const Passages p = find_passages(x, v, dt_rec, 0.5 * o.wavelength_m);
  r.passages = passage_statistics(p.t_s, p.speed_m_s);
  return r;
}

}  // namespace gl::sim
