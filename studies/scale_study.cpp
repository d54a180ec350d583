// See scale_study.hpp.
#include "studies/scale_study.hpp"

#include <cmath>
#include <limits>

#include "rt/loop.hpp"
#include "rt/sim/sim_backend.hpp"

namespace gl::studies {
namespace {

constexpr double kNaN = std::numeric_limits<double>::quiet_NaN();

// The time from `from_s` after which |error(point)| stays within `limit`; NaN if it never does.
template <class Error>
double settle_time(const std::vector<ScaleTrackPoint>& track, double from_s, double limit,
                   Error error) {
  if (from_s < 0.0 || track.empty()) return kNaN;
  double last_out = from_s;
  bool any = false;
  for (const auto& p : track) {
    if (p.t_s < from_s) continue;
    any = true;
    if (!(std::fabs(error(p)) <= limit)) last_out = p.t_s;
  }
  if (!any || last_out >= track.back().t_s) return kNaN;
  return last_out - from_s;
}

}  // namespace

ScaleStudyResult scale_study(const StudySetup& setup, const ScaleStudyOptions& options,
                             std::uint64_t seed) {
  rt::SimBackend backend(sim::Plant{setup.cavity, setup.drift}, seed);
  rt::Loop loop(setup.loop, setup.controller, backend);
  const double fs = setup.controller.options.sample_rate_hz;
  const auto per_point = static_cast<std::int64_t>(std::llround(0.01 * fs / setup.loop.block_size));
  const auto points = static_cast<std::int64_t>(std::ceil(options.duration_s / 0.01));
  ScaleStudyResult out;
  std::uint64_t passages = 0;
  for (std::int64_t i = 0; i < points; ++i) {
    // Block by block, so that every passage the tracking takes is seen with the truth of its
    // moment (passages are 1.5 ms apart at least; a block is 0.1 ms).
    for (std::int64_t b = 0; b < per_point; ++b) {
      if (loop.run_blocks(1) != 1) return out;
      const lock::TrackedScale& t = loop.controller().tracked();
      if (t.passages + t.refused > passages + out.refused) {
        const sim::Cavity& c = backend.cavity();
        ScalePassage p;
        p.t_s = loop.controller().time_s();
        p.speed_m_s = t.passage_speed_m_s;
        p.trans_max_error = t.passage_trans_max_V / c.analytic_trans_max_V() - 1.0;
        p.pdh_gain_error = t.passage_pdh_gain_V_per_m / c.analytic_pdh_gain_V_per_m() - 1.0;
        // (a refused lock chunk or line also counts; only passages carry a speed)
        if (t.passages > passages) out.passages.push_back(p);
      }
      passages = t.passages;
      out.refused = t.refused;
    }
    const lock::TrackedScale& t = loop.controller().tracked();
    const sim::Cavity& c = backend.cavity();
    ScaleTrackPoint p;
    p.t_s = loop.controller().time_s();
    p.trans_max_truth_V = c.analytic_trans_max_V();
    p.trans_max_V = t.trans_max_V;
    p.pdh_gain_truth_V_per_m = c.analytic_pdh_gain_V_per_m();
    p.pdh_gain_V_per_m = std::fabs(t.pdh_gain_V_per_m);
    p.trans_offset_truth_V = c.light_level().trans_offset_V;
    p.trans_offset_V = t.trans_offset_V;
    p.pdh_offset_truth_V = c.light_level().pdh_offset_V;
    p.pdh_offset_V = t.pdh_offset_V;
    out.track.push_back(p);
  }
  const auto t_err = [](const ScaleTrackPoint& p) {
    return p.trans_max_V / p.trans_max_truth_V - 1.0;
  };
  const auto h_err = [](const ScaleTrackPoint& p) {
    return p.pdh_gain_V_per_m / p.pdh_gain_truth_V_per_m - 1.0;
  };
  out.trans_max_settle_1pc_s = settle_time(out.track, options.change_at_s, 0.01, t_err);
  out.trans_max_settle_01pc_s = settle_time(out.track, options.change_at_s, 0.001, t_err);
  out.pdh_gain_settle_1pc_s = settle_time(out.track, options.change_at_s, 0.01, h_err);
  out.pdh_gain_settle_03pc_s = settle_time(out.track, options.change_at_s, 0.003, h_err);
  return out;
}

LoopGainResult loop_gain_study(const StudySetup& setup, double locked_s, std::uint64_t seed) {
  rt::SimBackend backend(sim::Plant{setup.cavity, setup.drift}, seed);
  rt::Loop loop(setup.loop, setup.controller, backend);
  LoopGainResult out;
  const lock::ServoDesign& d = setup.controller.servo;
  out.design_ugf_hz = d.ugf_hz;
  const double fs = setup.controller.options.sample_rate_hz;
  const auto per_s = static_cast<std::int64_t>(std::llround(fs / setup.loop.block_size));
  if (loop.controller().arm(lock::Strategy::kModel, setup.controller.options.ratio,
                            lock::Mode::kLock) != lock::CommandStatus::kOk) {
    return out;
  }
  out.locked = loop.run_until(
      [](rt::Loop& l) { return l.controller().state() == lock::State::kLocked; }, 300 * per_s);
  if (!out.locked) return out;
  loop.run_blocks(static_cast<std::int64_t>(std::ceil(locked_s * static_cast<double>(per_s))));
  out.locked = loop.controller().state() == lock::State::kLocked;
  const lock::TrackedScale& t = loop.controller().tracked();
  out.line_hz = t.line_hz;
  out.loop_gain_at_line = t.loop_gain_at_line;
  out.lines = t.lines;
  out.actuator_ratio = t.actuator_ratio;
  out.pdh_gain_tracked_V_per_m = std::fabs(t.pdh_gain_V_per_m);
  out.pdh_gain_truth_V_per_m = backend.cavity().analytic_pdh_gain_V_per_m();
  // g |G_design(f)| = 1: |G_design| falls through 1 at the design's unity gain frequency, so the
  // crossing lies between a tenth and ten times it (bisection in log f).
  const double g = out.loop_gain_at_line / std::abs(lock::open_loop_gain(d, out.line_hz, true));
  if (!(g > 0.0)) return out;
  double lo = std::log(0.1 * d.ugf_hz), hi = std::log(10.0 * d.ugf_hz);
  for (int i = 0; i < 80; ++i) {
    const double mid = 0.5 * (lo + hi);
    (g * std::abs(lock::open_loop_gain(d, std::exp(mid), true)) > 1.0 ? lo : hi) = mid;
  }
  out.ugf_hz = std::exp(0.5 * (lo + hi));
  return out;
}

}  // namespace gl::studies
