// The linear servo's design (setup time: allocates, throws): the options' table and checks, the
// design on the discrete loop model, its margin scans and the closed loop's radius. The
// per-sample loop, the only part on the real-time thread, is servo.cpp.
#include "lock/servo.hpp"

#include <algorithm>
#include <cmath>
#include <limits>
#include <numbers>
#include <stdexcept>
#include <string>
#include <vector>

#include <fmt/format.h>
#include <Eigen/Dense>

namespace gl::lock {
namespace {

constexpr double kPi = std::numbers::pi;
constexpr double kDegPerRad = 180.0 / kPi;

// A lead stage beyond ~75 deg needs a zero/pole ratio above 60: the high-frequency gain (and
// the sensing noise on the DAC) grows as that ratio while the margins barely improve. Two stages
// are the most a delay-limited loop can use before the gain margin collapses; a target needing
// more is infeasible at that unity gain frequency.
constexpr double kMaxLeadStageDeg = 75.0;
constexpr int kMaxLeadStages = 2;

// Log-spaced grid for locating the crossings: fine enough that the delay's phase (the fastest
// term, L + 1/2 samples) moves far less than pi between neighbours at Nyquist for L <= 256.
constexpr int kScanPoints = 20000;

constexpr std::array<gl::Param<ServoOptions>, 11> kParams{{
    {"ugf_hz", "Hz", "target unity gain frequency of the servo loop", &ServoOptions::ugf_hz, 10.0,
     5000.0},
    {"phase_margin_deg", "deg", "target phase margin at the unity gain frequency",
     &ServoOptions::phase_margin_deg, 10.0, 80.0},
    {"boost_corner_hz", "Hz", "integrator boost corner (0: no boost), at most ugf_hz / 4",
     &ServoOptions::boost_corner_hz, 0.0, 2000.0},
    {"rolloff_hz", "Hz", "second-order roll-off corner (0: none), at least 4 ugf_hz",
     &ServoOptions::rolloff_hz, 0.0, 90e3},
    {"rolloff_q", "1", "quality factor of the roll-off", &ServoOptions::rolloff_q, 0.3, 2.0},
    {"min_gain_margin_db", "dB", "smallest gain margin a design may have",
     &ServoOptions::min_gain_margin_db, 0.0, 20.0},
    {"output_limit_V", "V", "symmetric clamp of the servo output", &ServoOptions::output_limit_V,
     0.01, 10.0},
    {"engage_ramp_s", "s", "gain ramp from 0 to 1 after engage (0: full gain at once)",
     &ServoOptions::engage_ramp_s, 0.0, 1.0},
    {"boost_delay_s", "s", "time after engage at which the boost starts integrating",
     &ServoOptions::boost_delay_s, 0.0, 10.0},
    {"anti_windup", "", "hold the boost integrator while the output is clamped",
     &ServoOptions::anti_windup, 0.0, 1.0},
    {"cavity_pole_zero_hz", "Hz",
     "pole of the cavity-pole compensation (0: none); the plant's cavity pole is its zero",
     &ServoOptions::cavity_pole_zero_hz, 0.0, 40e3},
}};

// The design's refusals: [servo] options keyed "servo.KEY" as the configuration file keys them,
// the plant's (ServoPlant, made from the controller's calibration) "plant.FIELD".
[[noreturn]] void throw_config(const ConfigErrors& errors, std::string_view prefix) {
  throw ConfigException(prefixed(errors, prefix));
}

[[noreturn]] void throw_field(std::string_view key, const std::string& message) {
  throw ConfigException("servo." + std::string(key), message);
}

ConfigErrors validate_plant(const ServoPlant& p) {
  ConfigErrors errors;
  if (!std::isfinite(p.sample_rate_hz) || p.sample_rate_hz <= 0.0) {
    errors.push_back(
        {"sample_rate_hz", fmt::format("{:g} Hz must be finite and > 0", p.sample_rate_hz)});
  }
  if (!std::isfinite(p.pdh_gain_V_per_m) || p.pdh_gain_V_per_m == 0.0) {
    errors.push_back({"pdh_gain_V_per_m",
                      fmt::format("{:g} V/m must be finite and non-zero", p.pdh_gain_V_per_m)});
  }
  if (!std::isfinite(p.actuator_gain_m_s2_per_V) || p.actuator_gain_m_s2_per_V == 0.0) {
    errors.push_back(
        {"actuator_gain_m_s2_per_V",
         fmt::format("{:g} m/s^2/V must be finite and non-zero", p.actuator_gain_m_s2_per_V)});
  }
  for (const auto& [key, f] : {std::pair<const char*, double>{"cavity_pole_hz", p.cavity_pole_hz},
                               {"actuator_pole_hz", p.actuator_pole_hz}}) {
    if (!std::isfinite(f) || f < 0.0 || f >= 0.45 * p.sample_rate_hz) {
      errors.push_back({key, fmt::format("{:g} Hz must be 0 (absent) or in (0, 0.45 "
                                         "sample_rate_hz)",
                                         f)});
    }
  }
  if (p.latency_samples < 0 || p.latency_samples > ServoPlant::kMaxLatencySamples) {
    errors.push_back(
        {"latency_samples", fmt::format("{} is out of range; valid range [0, {}]",
                                        p.latency_samples, ServoPlant::kMaxLatencySamples)});
  }
  return errors;
}

// The plant's own first-order low-passes as discrete sections (bilinear, prewarped at their
// corner), in the order the loop meets them; returns how many (0..2).
int plant_sections(const ServoPlant& p, std::array<BiquadCoeffs, 2>& out) {
  int n = 0;
  for (double f : {p.cavity_pole_hz, p.actuator_pole_hz}) {
    if (f > 0.0) {
      const double w = 2.0 * kPi * f;
      out[static_cast<std::size_t>(n++)] =
          tustin_first_order(0.0, 1.0, 1.0 / w, 1.0, f, p.sample_rate_hz);
    }
  }
  return n;
}

std::complex<double> plant_extra_response(const ServoPlant& p, double f_hz) {
  std::array<BiquadCoeffs, 2> extra{};
  const int n = plant_sections(p, extra);
  std::complex<double> h = 1.0;
  for (int i = 0; i < n; ++i) {
    h *= frequency_response(extra[static_cast<std::size_t>(i)], f_hz, p.sample_rate_hz);
  }
  return h;
}

// The sections' product at f_hz, the boost left out when it is off.
std::complex<double> sections_response(const ServoDesign& d, double f_hz, bool boost_on) {
  std::complex<double> h = 1.0;
  for (int i = 0; i < d.n_sections; ++i) {
    if (i == d.boost_section && !boost_on) continue;
    h *= frequency_response(d.sections[i], f_hz, d.plant.sample_rate_hz);
  }
  return h;
}

// The plant from servo output to x divided by K_act, P0 = z^-L T^2/2 (z+1)/(z-1)^2, as magnitude
// and continuous phase: (z+1)/(z-1)^2 = -cos(wT/2) / (2 sin^2(wT/2)) e^{-j wT/2} on the unit
// circle, so arg P0 = -pi - wT (L + 1/2) for 0 < f < fs/2.
// The plant's own low-passes multiply in; each first-order lag lies in (-90, 0) deg, so the
// principal argument of their product is the continuous one.
double plant_magnitude(const ServoPlant& p, double f_hz) {
  const double T = 1.0 / p.sample_rate_hz;
  const double half = kPi * f_hz * T;
  return T * T * std::cos(half) / (4.0 * std::sin(half) * std::sin(half)) *
         std::abs(plant_extra_response(p, f_hz));
}
double plant_phase_rad(const ServoPlant& p, double f_hz) {
  return -kPi - 2.0 * kPi * f_hz / p.sample_rate_hz * (p.latency_samples + 0.5) +
         std::arg(plant_extra_response(p, f_hz));
}

// |G| and a continuous arg G at f_hz; `reference_rad` picks the branch of the sections' phase.
struct LoopPoint {
  double f_hz;
  double magnitude;
  double phase_rad;
};
LoopPoint loop_point(const ServoDesign& d, double f_hz, bool boost_on, double reference_rad) {
  const std::complex<double> s = sections_response(d, f_hz, boost_on);
  const double loop_scale =
      std::abs(d.gain * d.plant.pdh_gain_V_per_m * d.plant.actuator_gain_m_s2_per_V);
  double phase = plant_phase_rad(d.plant, f_hz) + std::arg(s);
  phase += 2.0 * kPi * std::round((reference_rad - phase) / (2.0 * kPi));
  return {f_hz, loop_scale * std::abs(s) * plant_magnitude(d.plant, f_hz), phase};
}

// Bisection in log f for the root of value(point) between two grid points that bracket it.
template <class Value>
LoopPoint refine(const ServoDesign& d, bool boost_on, LoopPoint lo, LoopPoint hi, Value value) {
  const double v_lo = value(lo);
  for (int i = 0; i < 60; ++i) {
    const LoopPoint mid = loop_point(d, std::sqrt(lo.f_hz * hi.f_hz), boost_on, lo.phase_rad);
    if ((value(mid) > 0.0) == (v_lo > 0.0)) {
      lo = mid;
    } else {
      hi = mid;
    }
  }
  return lo;
}

struct Margins {
  double ugf_hz = 0.0;
  double phase_margin_deg = std::numeric_limits<double>::infinity();
  double gain_margin_db = std::numeric_limits<double>::infinity();
  double lower_gain_margin_db = std::numeric_limits<double>::infinity();
};

// Scans the loop model from well below the boost to Nyquist: every unity-gain crossing (the
// stated UGF is the highest, the stated phase margin the smallest over all of them) and every
// crossing of -180 deg (mod 360) for the gain margins above and below.
Margins scan_margins(const ServoDesign& d, bool boost_on) {
  const double f_lo = 1e-3 * d.options.ugf_hz;
  const double f_hi = 0.4999 * d.plant.sample_rate_hz;
  std::vector<LoopPoint> grid;
  grid.reserve(kScanPoints);
  double reference = -kPi;
  for (int i = 0; i < kScanPoints; ++i) {
    const double f = f_lo * std::pow(f_hi / f_lo, static_cast<double>(i) / (kScanPoints - 1));
    grid.push_back(loop_point(d, f, boost_on, reference));
    reference = grid.back().phase_rad;
  }
  std::vector<LoopPoint> unity;
  std::vector<LoopPoint> phase_crossings;
  for (size_t i = 1; i < grid.size(); ++i) {
    const LoopPoint& a = grid[i - 1];
    const LoopPoint& b = grid[i];
    if ((a.magnitude - 1.0) * (b.magnitude - 1.0) <= 0.0 && a.magnitude != b.magnitude) {
      unity.push_back(
          refine(d, boost_on, a, b, [](const LoopPoint& p) { return p.magnitude - 1.0; }));
    }
    // -180 deg (mod 360) crossings: the branch index k of (phase + pi) / 2 pi changes.
    const double ka = std::floor((a.phase_rad + kPi) / (2.0 * kPi));
    const double kb = std::floor((b.phase_rad + kPi) / (2.0 * kPi));
    if (ka != kb) {
      const double level = -kPi + 2.0 * kPi * std::max(ka, kb);
      phase_crossings.push_back(
          refine(d, boost_on, a, b, [level](const LoopPoint& p) { return p.phase_rad - level; }));
    }
  }
  Margins m;
  if (unity.empty()) return m;  // ugf 0: the caller rejects it
  m.ugf_hz = unity.back().f_hz;
  for (const auto& u : unity) {
    const double pm = std::remainder(u.phase_rad + kPi, 2.0 * kPi) * kDegPerRad;
    m.phase_margin_deg = std::min(m.phase_margin_deg, pm);
  }
  for (const auto& p : phase_crossings) {
    const double db = 20.0 * std::log10(p.magnitude);
    if (p.f_hz > m.ugf_hz) {
      m.gain_margin_db = std::min(m.gain_margin_db, -db);
    } else if (p.f_hz < unity.front().f_hz) {
      m.lower_gain_margin_db = std::min(m.lower_gain_margin_db, db);
    } else {
      // A -180 crossing between two unity crossings: a conditionally stable band. Count it
      // against both margins so the design is rejected unless it is clear of it.
      m.gain_margin_db = std::min(m.gain_margin_db, -std::abs(db));
    }
  }
  return m;
}

}  // namespace

std::span<const gl::Param<ServoOptions>> servo_params() { return kParams; }

gl::ConfigErrors validate(const ServoOptions& o) {
  ConfigErrors errors;
  check_ranges(o, servo_params(), errors);
  if (o.boost_corner_hz > 0.25 * o.ugf_hz) {
    errors.push_back({"boost_corner_hz",
                      fmt::format("{:g} Hz must be at most ugf_hz / 4 = {:g} Hz, so the boost "
                                  "costs little phase at the unity gain frequency",
                                  o.boost_corner_hz, 0.25 * o.ugf_hz)});
  }
  if (o.rolloff_hz != 0.0 && o.rolloff_hz < 4.0 * o.ugf_hz) {
    errors.push_back(
        {"rolloff_hz", fmt::format("{:g} Hz must be 0 (no roll-off) or at least 4 ugf_hz = {:g} Hz",
                                   o.rolloff_hz, 4.0 * o.ugf_hz)});
  }
  return errors;
}

ServoDesign design_servo(const ServoOptions& o, const ServoPlant& plant) {
  if (auto errors = validate(o); !errors.empty()) throw_config(errors, "servo.");
  if (auto errors = validate_plant(plant); !errors.empty()) throw_config(errors, "plant.");
  const double fs = plant.sample_rate_hz;
  if (o.ugf_hz > 0.05 * fs) {
    throw_field("ugf_hz", fmt::format("{:g} Hz must be below sample_rate_hz / 20 = {:g} Hz",
                                      o.ugf_hz, 0.05 * fs));
  }
  if (o.rolloff_hz >= 0.45 * fs) {
    throw_field("rolloff_hz", fmt::format("{:g} Hz must be below 0.45 sample_rate_hz = {:g} Hz",
                                          o.rolloff_hz, 0.45 * fs));
  }

  ServoDesign d;
  d.options = o;
  d.plant = plant;
  const auto add = [&d](const BiquadCoeffs& c) { d.sections[d.n_sections++] = c; };
  if (o.boost_corner_hz > 0.0) {
    d.boost_section = d.n_sections;
    add(boost_section(o.boost_corner_hz, fs));
  }
  if (plant.cavity_pole_hz > 0.0 && o.cavity_pole_zero_hz > 0.0) {
    if (o.cavity_pole_zero_hz <= o.ugf_hz || o.cavity_pole_zero_hz > 0.2 * fs) {
      throw_field("cavity_pole_zero_hz",
                  fmt::format("{:g} Hz must be above ugf_hz = {:g} Hz and at most 0.2 "
                              "sample_rate_hz = {:g} Hz",
                              o.cavity_pole_zero_hz, o.ugf_hz, 0.2 * fs));
    }
    // (1 + s/w_cav) / (1 + s/w_comp): the cavity pole's lag is given back below w_comp.
    const double wc = 2.0 * kPi * plant.cavity_pole_hz;
    const double wp = 2.0 * kPi * o.cavity_pole_zero_hz;
    add(tustin_first_order(1.0 / wc, 1.0, 1.0 / wp, 1.0, o.ugf_hz, fs));
  }
  std::complex<double> others = 1.0;  // everything but the leads, at the UGF
  if (o.rolloff_hz > 0.0) {
    others *= frequency_response(lowpass_section(o.rolloff_hz, o.rolloff_q, fs), o.ugf_hz, fs);
  }
  for (int i = 0; i < d.n_sections; ++i) {
    others *= frequency_response(d.sections[i], o.ugf_hz, fs);  // boost, compensation
  }

  // Phase lead the target needs: PM = 180 deg + arg G(ugf). The boost's and the roll-off's phases
  // lie in (-90, 0) and (-180, 0) deg, so their principal arguments are the continuous ones.
  const double lag_deg = -(plant_phase_rad(plant, o.ugf_hz) + std::arg(others)) * kDegPerRad;
  const double lead_needed_deg = o.phase_margin_deg + lag_deg - 180.0;
  if (lead_needed_deg > kMaxLeadStages * kMaxLeadStageDeg) {
    throw_field("phase_margin_deg",
                fmt::format("{:g} deg at ugf_hz = {:g} Hz needs {:.1f} deg of phase lead with "
                            "latency_samples = {}, more than the {:g} deg that {} lead stages "
                            "give; lower ugf_hz or phase_margin_deg",
                            o.phase_margin_deg, o.ugf_hz, lead_needed_deg, plant.latency_samples,
                            kMaxLeadStages * kMaxLeadStageDeg, kMaxLeadStages));
  }
  if (lead_needed_deg > 0.0) {
    d.n_lead_sections = static_cast<int>(std::ceil(lead_needed_deg / kMaxLeadStageDeg));
    d.lead_deg_per_stage = lead_needed_deg / d.n_lead_sections;
    for (int i = 0; i < d.n_lead_sections; ++i)
      add(lead_section(o.ugf_hz, d.lead_deg_per_stage, fs));
  }
  if (o.rolloff_hz > 0.0) add(lowpass_section(o.rolloff_hz, o.rolloff_q, fs));

  // Unity loop gain at the target; negative feedback whatever the calibration signs.
  const double hk = plant.pdh_gain_V_per_m * plant.actuator_gain_m_s2_per_V;
  const double unit_loop = std::abs(hk) * std::abs(sections_response(d, o.ugf_hz, true)) *
                           plant_magnitude(plant, o.ugf_hz);
  d.gain = -std::copysign(1.0, hk) / unit_loop;

  // State the margins from the model, not from the construction above.
  const Margins m = scan_margins(d, true);
  d.ugf_hz = m.ugf_hz;
  d.phase_margin_deg = m.phase_margin_deg;
  d.gain_margin_db = m.gain_margin_db;
  d.lower_gain_margin_db = m.lower_gain_margin_db;
  const std::string where = fmt::format(
      "ugf_hz = {:g} Hz, phase_margin_deg = {:g} deg, "
      "latency_samples = {}",
      o.ugf_hz, o.phase_margin_deg, plant.latency_samples);
  if (d.gain_margin_db < o.min_gain_margin_db) {
    throw_field("min_gain_margin_db",
                fmt::format("the design reaches only {:.1f} dB of gain margin, below {:g} dB ({}); "
                            "lower ugf_hz or phase_margin_deg",
                            d.gain_margin_db, o.min_gain_margin_db, where));
  }
  if (d.lower_gain_margin_db < o.min_gain_margin_db) {
    throw_field("boost_corner_hz",
                fmt::format("the boost leaves only {:.1f} dB of lower gain margin, below "
                            "min_gain_margin_db = {:g} dB ({}); lower boost_corner_hz",
                            d.lower_gain_margin_db, o.min_gain_margin_db, where));
  }
  d.closed_loop_radius = closed_loop_radius(d, plant, true);
  const double radius_boost_off = closed_loop_radius(d, plant, false);
  if (d.closed_loop_radius >= 1.0 || radius_boost_off >= 1.0) {
    throw_field("ugf_hz", fmt::format("the closed loop is unstable (largest |eigenvalue| {:.6f} "
                                      "with boost, {:.6f} without; {})",
                                      d.closed_loop_radius, radius_boost_off, where));
  }
  d.engage_ramp_samples = static_cast<int>(std::lround(o.engage_ramp_s * fs));
  d.boost_delay_samples = static_cast<int>(std::lround(o.boost_delay_s * fs));
  return d;
}

std::complex<double> plant_response(const ServoPlant& p, double f_hz) {
  const std::complex<double> z = std::polar(1.0, 2.0 * kPi * f_hz / p.sample_rate_hz);
  const double T = 1.0 / p.sample_rate_hz;
  const std::complex<double> plant0 =
      0.5 * T * T * (z + 1.0) / ((z - 1.0) * (z - 1.0)) * std::pow(z, -p.latency_samples);
  return p.pdh_gain_V_per_m * p.actuator_gain_m_s2_per_V * plant0 * plant_extra_response(p, f_hz);
}

std::complex<double> open_loop_gain(const ServoDesign& d, double f_hz, bool boost_on) {
  return -d.gain * sections_response(d, f_hz, boost_on) * plant_response(d.plant, f_hz);
}

double closed_loop_radius(const ServoDesign& d, const ServoPlant& plant, bool boost_on) {
  // State: [H x, H T v, the L delayed outputs (newest first), two DF2T states per section]. Each
  // signal is a row over the state, so the cascade is written as it runs. Position and velocity
  // are carried as the PDH volts they produce: in metres the matrix would mix entries of 1e10
  // and 1e-15 and the (unbalanced) eigenvalue solver would lose all accuracy.
  // The plant's own low-passes are linear and in the same loop, so for the closed loop's
  // eigenvalues they can run first in the cascade, before the servo's sections.
  std::array<BiquadCoeffs, 2> extra{};
  const int n_extra = plant_sections(plant, extra);
  std::vector<const BiquadCoeffs*> chain;
  for (int i = 0; i < n_extra; ++i) chain.push_back(&extra[static_cast<std::size_t>(i)]);
  for (int i = 0; i < d.n_sections; ++i) {
    if (i == d.boost_section && !boost_on) continue;  // bypassed
    chain.push_back(&d.sections[static_cast<std::size_t>(i)]);
  }
  const int L = plant.latency_samples;
  const int n_chain = static_cast<int>(chain.size());
  const int n = 2 + L + 2 * n_chain;
  const double T = 1.0 / plant.sample_rate_hz;
  const double hkt2 = plant.pdh_gain_V_per_m * plant.actuator_gain_m_s2_per_V * T * T;
  Eigen::MatrixXd A = Eigen::MatrixXd::Zero(n, n);
  Eigen::RowVectorXd signal = Eigen::RowVectorXd::Zero(n);
  signal(0) = d.gain;  // the section input: gain H x
  for (int i = 0; i < n_chain; ++i) {
    const BiquadCoeffs& c = *chain[static_cast<std::size_t>(i)];
    const int s1 = 2 + L + 2 * i;
    Eigen::RowVectorXd y = c.b0 * signal;
    y(s1) += 1.0;
    A.row(s1) = c.b1 * signal - c.a1 * y;
    A(s1, s1 + 1) += 1.0;
    A.row(s1 + 1) = c.b2 * signal - c.a2 * y;
    signal = y;
  }
  Eigen::RowVectorXd applied = signal;  // what the actuator sees this sample
  if (L > 0) {
    A.row(2) = signal;
    for (int k = 1; k < L; ++k) A(2 + k, 2 + k - 1) = 1.0;
    applied = Eigen::RowVectorXd::Zero(n);
    applied(2 + L - 1) = 1.0;
  }
  A.row(0) = 0.5 * hkt2 * applied;
  A(0, 0) += 1.0;
  A(0, 1) += 1.0;
  A.row(1) = hkt2 * applied;
  A(1, 1) += 1.0;
  const Eigen::VectorXcd eig = Eigen::EigenSolver<Eigen::MatrixXd>(A, false).eigenvalues();
  return eig.cwiseAbs().maxCoeff();
}

}  // namespace gl::lock
