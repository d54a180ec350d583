#include "studies/mc_study.hpp"

#include <algorithm>
#include <cmath>
#include <limits>

#include "lock/planner.hpp"
#include "sim/rng.hpp"
#include "studies/statistics.hpp"

namespace gl::studies {
namespace {

constexpr double kInf = std::numeric_limits<double>::infinity();

// First time t in (0, t_max] at which x + v t + a t^2 / 2 = 0 with the motion heading to
// negative x (the return through the resonance); kInf if none.
double first_return(double x, double v, double a, double t_max) noexcept {
  // x >= 0 throughout the sequence until the return; a root with x' < 0 is the return.
  if (a == 0.0) {
    if (v >= 0.0) return kInf;
    const double t = -x / v;
    return t <= t_max ? t : kInf;
  }
  const double disc = v * v - 2.0 * a * x;
  if (disc < 0.0) return kInf;
  const double sq = std::sqrt(disc);
  // Roots (-v -+ sq) / a; the return is where the velocity v + a t = -+sq is negative: -sq.
  // Coming in (v < 0) the same root is 2x / (sq - v), free of the cancellation of -v - sq when
  // the cavity is a hair short of the resonance.
  const double t = v < 0.0 ? 2.0 * x / (sq - v) : (-v - sq) / a;
  if (!(t > 0.0) || t > t_max) return kInf;
  return t;
}

}  // namespace

Terminal decelerate(double v0, double a0, double v0_est, double a0_est, double a_act,
                    double ratio) noexcept {
  Terminal out;
  const lock::PulsePlan plan = lock::plan_pulses(v0_est, a0_est, a_act, ratio);
  if (!plan.feasible) {
    out.feasible = false;
    return out;
  }
  // Pulse 1.
  const double a1 = -(a_act - a0);
  double t = first_return(0.0, v0, a1, plan.tau2_s);
  // The departure itself is at x = 0 moving out: first_return excludes t = 0 (v0 > 0).
  if (t < kInf) {
    out.returned = true;
    out.ratio = (v0 + a1 * t) / v0;
    return out;
  }
  const double x1 = v0 * plan.tau2_s + 0.5 * a1 * plan.tau2_s * plan.tau2_s;
  const double v1 = v0 + a1 * plan.tau2_s;
  // Pulse 2.
  const double a2 = a_act + a0;
  t = first_return(x1, v1, a2, plan.tau3_s);
  if (t < kInf) {
    out.returned = true;
    out.ratio = (v1 + a2 * t) / v0;
    return out;
  }
  const double x2 = x1 + v1 * plan.tau3_s + 0.5 * a2 * plan.tau3_s * plan.tau3_s;
  const double v2 = v1 + a2 * plan.tau3_s;
  // An exact plan reaches x = 0 as tau3 ends; rounding may put that root a hair past tau3.
  if (x2 <= 0.0 && v2 < 0.0) {
    out.returned = true;
    out.ratio = v2 / v0;
    return out;
  }
  // Coasting under the own acceleration.
  t = first_return(x2, v2, a0, kInf);
  if (t < kInf) {
    out.returned = true;
    out.ratio = (v2 + a0 * t) / v0;
  }
  return out;
}

double section7_exact(double ratio, double delta) noexcept {
  const double d = ratio;
  if (delta < 0.0) return d + delta * (1.0 + d);
  const double m = std::sqrt(0.5 * (1.0 + d * d));
  return std::sqrt(d * d + 4.0 * m * (m + 1.0) * delta +
                   2.0 * (m + 1.0) * (m + 1.0) * delta * delta);
}

double section7_first_order(double ratio, double delta) noexcept {
  const double d = ratio;
  return d + delta * (1.0 / d + d + std::sqrt(2.0 + 2.0 / (d * d)));
}

McResult monte_carlo(const McOptions& o) {
  McResult r;
  r.options = o;
  sim::Xoshiro256ss g(o.seed, 0x3c);
  std::vector<double> abs_ratio;
  abs_ratio.reserve(static_cast<std::size_t>(o.samples));
  r.bin_edges.resize(static_cast<std::size_t>(o.hist_bins) + 1);
  for (int i = 0; i <= o.hist_bins; ++i) r.bin_edges[i] = o.hist_max * i / o.hist_bins;
  r.counts_under.assign(static_cast<std::size_t>(o.hist_bins), 0);
  r.counts_over.assign(static_cast<std::size_t>(o.hist_bins), 0);
  int below = 0;
  for (int i = 0; i < o.samples; ++i) {
    // Always three draws per sample, so sample i does not depend on the outcomes before it.
    const double a0 = o.a0_sigma_m_s2 * sim::standard_normal(g);
    const double n1 = sim::standard_normal(g);
    const double n2 = sim::standard_normal(g);
    double ev = 0.0, a0_est = 0.0;
    if (o.errors == McErrors::kClosedLoop) {
      const double e1 = o.v_error_sigma * n1 + o.v_systematic;
      ev = o.v_error_sigma * n2 + o.v_systematic2;
      a0_est = a0 + e1 * (o.a_act_m_s2 + a0);
    } else {
      ev = o.v_error_sigma * n1 + o.v_systematic;
      a0_est = a0 * (1.0 + o.a_error_sigma * n2);
    }
    const Terminal t =
        decelerate(o.v0_m_s, a0, o.v0_m_s * (1.0 + ev), a0_est, o.a_act_m_s2, o.ratio);
    if (!t.feasible) {
      ++r.n_infeasible;
      continue;
    }
    if (!t.returned) {
      ++r.n_no_return;
      continue;
    }
    const double a = std::fabs(t.ratio);
    abs_ratio.push_back(a);
    if (a <= o.ratio) ++below;
    const bool over = ev >= 0.0;
    (over ? r.n_over : r.n_under)++;
    const int bin = static_cast<int>(a / o.hist_max * o.hist_bins);
    if (bin >= o.hist_bins) {
      (over ? r.overflow_over : r.overflow_under)++;
    } else {
      (over ? r.counts_over : r.counts_under)[static_cast<std::size_t>(bin)]++;
    }
  }
  r.n_returned = static_cast<int>(abs_ratio.size());
  r.median = quantile(abs_ratio, 0.5);
  r.p16 = quantile(abs_ratio, 0.16);
  r.p84 = quantile(abs_ratio, 0.84);
  r.p2_5 = quantile(abs_ratio, 0.025);
  r.p97_5 = quantile(abs_ratio, 0.975);
  r.fraction_below_ratio =
      r.n_returned > 0 ? static_cast<double>(below) / static_cast<double>(r.n_returned) : 0.0;
  return r;
}

}  // namespace gl::studies
