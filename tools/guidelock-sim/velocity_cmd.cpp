// `guidelock-sim velocity-sweep` and `guidelock-sim calibrate-velocity`: the velocity
// estimator of docs/method.md Section 3 on constant-speed passages through the simulated cavity.
#include <algorithm>
#include <cmath>
#include <ctime>
#include <fstream>
#include <iostream>
#include <memory>
#include <sstream>
#include <utility>

#include <fmt/format.h>
#include <nlohmann/json.hpp>

#include "setup/velocity_calibration.hpp"
#include "tools/guidelock-sim/commands.hpp"
#include "tools/guidelock-sim/common.hpp"
#include "tools/guidelock-sim/output.hpp"

namespace gl::tools {
namespace {

nlohmann::json rows_json(const std::vector<setup::VelocityRow>& rows) {
  nlohmann::json out = nlohmann::json::array();
  for (const auto& r : rows) {
    out.push_back({{"v_true_m_s", r.v_true_m_s},
                   {"v_slope_m_s", r.v_slope_m_s},
                   {"v_corrected_m_s", r.v_corrected_m_s},
                   {"t_peak_ratio", r.t_peak_ratio},
                   {"lag_s", r.lag_s}});
  }
  return out;
}

void print_table(const std::vector<setup::VelocityRow>& rows, std::ostream& os) {
  os << "  v_true [um/s]  slope/H [um/s]  corrected [um/s]  T_pk/T_max  error of corrected  "
        "crossing lag [us]\n";
  for (const auto& r : rows) {
    os << fmt::format("  {:13.3f}  {:14.3f}  {:16.3f}  {:10.3f}  {:+17.2f} %  {:17.1f}\n",
                      r.v_true_m_s * 1e6, r.v_slope_m_s * 1e6, r.v_corrected_m_s * 1e6,
                      r.t_peak_ratio, 100.0 * (r.v_corrected_m_s / r.v_true_m_s - 1.0),
                      r.lag_s * 1e6);
  }
}

std::string sweep_plot(const std::vector<setup::VelocityRow>& rows, const std::string& path,
                       double gamma, double scale) {
  std::ostringstream s;
  s << "set terminal pngcairo size 900,600 enhanced\n"
    << "set output '" << path << "'\n"
    << "set grid\nset key top left\n"
    << "set xlabel 'true passage speed |v| [{/Symbol m}m/s]'\n"
    << "set ylabel 'estimated speed [{/Symbol m}m/s]'\n"
    << "set title 'Velocity estimate on constant-speed passages (simulated cavity; {/Symbol g} = "
    << fmt::format("{:.3f}", gamma) << ", scale " << fmt::format("{:.3f}", scale) << ")'\n"
    << "plot x with lines dt 2 lc 'black' title 'ideal', "
       "'-' using 1:2 with linespoints pt 7 title 'raw slope / H', "
       "'-' using 1:2 with linespoints pt 5 title 'corrected (T_{pk}/T_{max})^{-{/Symbol g}}'\n";
  for (const auto& r : rows) s << r.v_true_m_s * 1e6 << ' ' << r.v_slope_m_s * 1e6 << '\n';
  s << "e\n";
  for (const auto& r : rows) s << r.v_true_m_s * 1e6 << ' ' << r.v_corrected_m_s * 1e6 << '\n';
  s << "e\n";
  return s.str();
}

// Speeds on the command line are in um/s, as everywhere in guidelock-sim (montecarlo's too).
struct SweepArgs {
  double v_min_um_s = 0.2, v_max_um_s = 12.0;
  int speeds = 20;
  std::uint64_t seed = 1;
  bool json = false;
  std::string plot_path;
};

struct CalibrateArgs {
  double v_min_um_s = 0.5, v_max_um_s = 10.0;
  int speeds = 16;
  std::uint64_t seed = 1;
  bool json = false;
  std::string output;
};

}  // namespace

Command add_velocity_sweep_command(CLI::App& app, const CommonOptions& common) {
  auto a = std::make_shared<SweepArgs>();
  CLI::App* sub = app.add_subcommand(
      "velocity-sweep", "raw and corrected velocity estimates of constant-speed passages");
  sub->add_option("--v-min", a->v_min_um_s, "slowest speed [um/s]")
      ->check(CLI::PositiveNumber)
      ->capture_default_str();
  sub->add_option("--v-max", a->v_max_um_s, "fastest speed [um/s]")
      ->check(CLI::PositiveNumber)
      ->capture_default_str();
  sub->add_option("--speeds", a->speeds, "number of speeds (log-spaced)")
      ->check(CLI::Range(2, 200))
      ->capture_default_str();
  sub->add_option("--seed", a->seed, "random seed (sensing noise)")->capture_default_str();
  sub->add_flag("--json", a->json, "JSON output");
  sub->add_option("--plot", a->plot_path, "write a PNG plot (gnuplot)")->check(writable_file());
  auto run = [a, &common]() {
    const setup::Config config = load_config(common.config_path);
    const auto& cavity = config.sim;
    const auto& lock = config.lock;
    if (!(a->v_min_um_s < a->v_max_um_s)) {
      std::cerr << fmt::format(
          "guidelock-sim velocity-sweep: --v-min {:g} um/s must be below --v-max {:g} um/s\n",
          a->v_min_um_s, a->v_max_um_s);
      return 2;
    }
    const auto rows = setup::velocity_sweep(
        cavity, lock, setup::log_space(a->v_min_um_s * 1e-6, a->v_max_um_s * 1e-6, a->speeds),
        a->seed);
    if (a->json) {
      std::cout << nlohmann::json{{"seed", a->seed},
                                  {"gamma", lock.gamma},
                                  {"velocity_scale", lock.velocity_scale},
                                  {"rows", rows_json(rows)}}
                       .dump(2)
                << "\n";
    } else {
      std::cout << fmt::format("velocity sweep, gamma = {:g}, scale = {:g}, seed {}\n", lock.gamma,
                               lock.velocity_scale, a->seed);
      print_table(rows, std::cout);
    }
    if (!a->plot_path.empty()) {
      run_gnuplot(sweep_plot(rows, a->plot_path, lock.gamma, lock.velocity_scale));
    }
    return 0;
  };
  return Command{sub, run};
}

Command add_calibrate_velocity_command(CLI::App& app, const CommonOptions& common) {
  auto a = std::make_shared<CalibrateArgs>();
  CLI::App* sub = app.add_subcommand(
      "calibrate-velocity",
      "fit gamma and the scale of the velocity estimator over a speed range; write a [lock] "
      "snippet");
  sub->add_option("--v-min", a->v_min_um_s, "slowest speed of the fit [um/s]")
      ->check(CLI::PositiveNumber)
      ->capture_default_str();
  sub->add_option("--v-max", a->v_max_um_s, "fastest speed of the fit [um/s]")
      ->check(CLI::PositiveNumber)
      ->capture_default_str();
  sub->add_option("--speeds", a->speeds, "number of speeds (log-spaced)")
      ->check(CLI::Range(3, 200))
      ->capture_default_str();
  sub->add_option("--seed", a->seed, "random seed (sensing noise)")->capture_default_str();
  sub->add_flag("--json", a->json, "JSON output instead of the table");
  sub->add_option("--output", a->output,
                  "write the [lock] configuration snippet to this file (default: stdout)");
  auto run = [a, &common]() {
    const setup::Config config = load_config(common.config_path);
    const auto& cavity = config.sim;
    const auto& lock = config.lock;
    if (!(a->v_min_um_s < a->v_max_um_s)) {
      std::cerr << fmt::format(
          "guidelock-sim calibrate-velocity: --v-min {:g} um/s must be below --v-max {:g} um/s\n",
          a->v_min_um_s, a->v_max_um_s);
      return 2;
    }
    const auto fit = setup::calibrate_velocity(cavity, lock, a->v_min_um_s * 1e-6,
                                               a->v_max_um_s * 1e-6, a->speeds, a->seed);
    // The model strategy's curves, for first passages and for second ones, under the forces
    // the controller applies there: through the actuator and the loop's latency as guidelockd
    // derives them for this configuration.
    const lock::ControllerOptions derived =
        campaign_setup(config, CampaignArgs{}).controller.options;
    const auto curve1 = setup::calibrate_velocity_curve(
        cavity, derived, setup::kCurveMin_m_s, setup::kCurveMax_m_s, setup::kCurveSpeeds, a->seed,
        setup::first_passage_force(derived));
    const auto curve2 = setup::calibrate_velocity_curve(
        cavity, derived, setup::kCurveMin_m_s, setup::kCurveMax_m_s, setup::kCurveSpeeds, a->seed,
        setup::second_passage_force(derived));
    const auto curve_keys = [](const char* name, const setup::VelocityCurveFit& f) {
      std::string keys;
      for (int k = 0; k < lock::VelocityCurve::kTerms; ++k)
        keys += fmt::format("{}_c{} = {:.9g}\n", name, k, f.curve.c[k]);
      return keys + fmt::format("{0}_t_lo = {1:.9g}\n{0}_t_hi = {2:.9g}\n", name, f.curve.t_lo,
                                f.curve.t_hi);
    };
    // The rise curves the tracking of the detectors' scale measures passages with.
    const auto rise = setup::calibrate_rise_curve(
        cavity, derived, setup::kCurveMin_m_s, setup::kCurveMax_m_s, setup::kCurveSpeeds, a->seed);
    const double rise_error = std::clamp(rise.max_abs_error(), 1e-4, 0.2);
    std::string rise_keys;
    for (const auto& [kind, c] :
         {std::pair{"ratio", rise.curve.ratio}, std::pair{"speed", rise.curve.speed}}) {
      for (int k = 0; k < lock::RiseCurve::kTerms; ++k)
        rise_keys += fmt::format("rise_{}_c{} = {:.9g}\n", kind, k, c[k]);
    }
    rise_keys += fmt::format("rise_u_lo = {:.9g}\nrise_u_hi = {:.9g}\nrise_error = {:.3g}\n",
                             rise.curve.u_lo, rise.curve.u_hi, rise_error);
    // What the actuator's gain measurement weighs one velocity estimate with (as guidelockd
    // derives it on the sim backend): the curves' largest residual.
    const double velocity_error =
        std::clamp(std::max(curve1.max_abs_error, curve2.max_abs_error), 1e-4, 0.2);
    const std::string snippet = fmt::format(
        "# Velocity estimator calibration (guidelock-sim calibrate-velocity --v-min {:g} "
        "--v-max {:g} --speeds {} --seed {})\n# rms error {:.2f} %, largest {:.2f} % over the "
        "fitted range\n[lock]\ngamma = {:.4f}\nvelocity_scale = {:.4f}\ncrossing_lag_s = "
        "{:.4g}\ncrossing_lag_slope_s = {:.4g}\n"
        "# The model strategy's velocity curves over {:g}-{:g} um/s: rms error {:.3f} % (first "
        "passages), {:.3f} % (second, a_act = {:g} m/s^2 on); largest {:.3f} %\n{}{}"
        "velocity_error = {:.3g}\n"
        "# The rise curves (docs/method.md, Section 13): a passage's T_pk/T_max and speed from its "
        "rise, largest residual {:.3f} %\n{}",
        a->v_min_um_s, a->v_max_um_s, a->speeds, a->seed, 100 * fit.rms_error,
        100 * fit.max_abs_error, fit.gamma, fit.scale, fit.crossing_lag_s, fit.crossing_lag_slope_s,
        setup::kCurveMin_m_s * 1e6, setup::kCurveMax_m_s * 1e6, 100 * curve1.rms_error,
        100 * curve2.rms_error, derived.a_act_m_s2, 100 * velocity_error,
        curve_keys("curve1", curve1), curve_keys("curve2", curve2), velocity_error,
        100 * rise.max_abs_error(), rise_keys);
    if (a->json) {
      std::cout << nlohmann::json{{"gamma", fit.gamma},
                                  {"velocity_scale", fit.scale},
                                  {"rms_error", fit.rms_error},
                                  {"max_abs_error", fit.max_abs_error},
                                  {"crossing_lag_s", fit.crossing_lag_s},
                                  {"crossing_lag_slope_s", fit.crossing_lag_slope_s},
                                  {"curve1",
                                   {{"c", curve1.curve.c},
                                    {"t_range", {curve1.curve.t_lo, curve1.curve.t_hi}},
                                    {"rms_error", curve1.rms_error},
                                    {"max_abs_error", curve1.max_abs_error},
                                    {"degree", curve1.degree}}},
                                  {"curve2",
                                   {{"c", curve2.curve.c},
                                    {"t_range", {curve2.curve.t_lo, curve2.curve.t_hi}},
                                    {"rms_error", curve2.rms_error},
                                    {"max_abs_error", curve2.max_abs_error},
                                    {"degree", curve2.degree}}},
                                  {"rise",
                                   {{"ratio", rise.curve.ratio},
                                    {"speed", rise.curve.speed},
                                    {"u_range", {rise.curve.u_lo, rise.curve.u_hi}},
                                    {"ratio_max_abs_error", rise.ratio_max_abs_error},
                                    {"speed_max_abs_error", rise.speed_max_abs_error},
                                    {"degree", rise.degree}}},
                                  {"rows", rows_json(fit.rows)}}
                       .dump(2)
                << "\n";
    } else {
      std::cout << fmt::format("fitted gamma = {:.4f}, scale = {:.4f}; residual error per speed:\n",
                               fit.gamma, fit.scale);
      print_table(fit.rows, std::cout);
    }
    if (a->output.empty()) {
      if (!a->json) std::cout << "\n" << snippet;
    } else {
      std::ofstream out(a->output);
      out << snippet;
      if (!out) throw std::runtime_error("cannot write " + a->output);
      std::cerr << "wrote " << a->output << "\n";
    }
    return 0;
  };
  return Command{sub, run};
}

}  // namespace gl::tools
