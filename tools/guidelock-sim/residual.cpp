// `guidelock-sim residual`: the extrapolation-accuracy study (docs/method.md Section 8) of the
// configured free motion, as JSON on stdout and optionally a log-log plot of R1 and R2.
#include <cmath>
#include <iostream>
#include <memory>
#include <sstream>

#include <fmt/format.h>
#include <nlohmann/json.hpp>

#include "sim/residual_study.hpp"
#include "tools/guidelock-sim/commands.hpp"
#include "tools/guidelock-sim/common.hpp"
#include "tools/guidelock-sim/output.hpp"

namespace gl::tools {

namespace {

struct ResidualArgs {
  double duration_s = 1000.0;
  std::uint64_t seed = 1;
  bool json = false;
  std::string plot_path;
};

// NaN is not JSON: features not reached become null.
nlohmann::json number_or_null(double v) {
  return std::isfinite(v) ? nlohmann::json(v) : nlohmann::json(nullptr);
}

std::string plot_script(const gl::sim::ResidualStudyResult& r, const std::string& path,
                        double duration_s, std::uint64_t seed) {
  std::ostringstream s;
  s << "set terminal pngcairo size 900,600 enhanced\n"
    << "set output '" << path << "'\n"
    << "set logscale xy\nset grid\nset format y '10^{%L}'\nset format x '10^{%L}'\n"
    << "set xlabel 'extrapolation interval {/Symbol D}t [s]'\n"
    << "set ylabel 'normalised velocity residual R_k [1]'\n"
    << "set title 'Extrapolation residuals of the free motion (" << duration_s << " s, seed "
    << seed << ")'\n"
    << "set key top left\nset yrange [1e-5:10]\n"
    << "plot '-' using 1:2 with lines lw 2 title 'R_1 (constant velocity)', "
       "'-' using 1:2 with lines lw 2 title 'R_2 (constant acceleration)', "
       "1 with lines dt 2 lc 'black' title 'R = 1', 0.1 with lines dt 4 lw 2 lc '#d62728' title 'R "
       "= "
       "0.1'\n";
  for (std::size_t i = 0; i < r.dt_s.size(); ++i) s << r.dt_s[i] << ' ' << r.r1[i] << '\n';
  s << "e\n";
  for (std::size_t i = 0; i < r.dt_s.size(); ++i) s << r.dt_s[i] << ' ' << r.r2[i] << '\n';
  s << "e\n";
  return s.str();
}

}  // namespace

Command add_residual_command(CLI::App& app, const CommonOptions& common) {
  auto args = std::make_shared<ResidualArgs>();
  CLI::App* sub =
      app.add_subcommand("residual", "R1/R2 extrapolation residuals of the free motion");
  sub->add_option("--duration", args->duration_s, "free-motion record [s]")
      ->check(CLI::Range(10.0, 1e6))
      ->capture_default_str();
  sub->add_option("--seed", args->seed, "random seed")->capture_default_str();
  sub->add_flag("--json", args->json, "print the full result as JSON (else a short summary)");
  sub->add_option("--plot", args->plot_path, "also write a PNG plot of R1 and R2 (gnuplot)")
      ->check(writable_file());

  auto run = [args, &common]() {
    const gl::sim::CavityOptions o = load_config(common.config_path).sim;
    gl::sim::ResidualStudyOptions s;
    s.duration_s = args->duration_s;
    const gl::sim::ResidualStudyResult r = gl::sim::residual_study(o, args->seed, s);
    nlohmann::json j;
    j["duration_s"] = args->duration_s;
    j["seed"] = args->seed;
    j["dt_s"] = r.dt_s;
    j["r1"] = r.r1;
    j["r2"] = r.r2;
    j["x_rms_m"] = r.x_rms_m;
    j["v_rms_m_s"] = r.v_rms_m_s;
    j["a_rms_m_s2"] = r.a_rms_m_s2;
    j["features"] = {{"dt_r2_eq_0p1_s", number_or_null(r.dt_r2_eq_0p1_s)},
                     {"dt_r2_eq_r1_s", number_or_null(r.dt_r2_eq_r1_s)},
                     {"dt_r1_eq_1_s", number_or_null(r.dt_r1_eq_1_s)},
                     {"dt_r2_eq_1_s", number_or_null(r.dt_r2_eq_1_s)},
                     {"r2_slope_2_to_20_ms", number_or_null(r.r2_short_slope)}};
    const auto speeds = [](const gl::sim::PassageSpeeds& p) {
      return nlohmann::json{{"mean_speed_m_s", number_or_null(p.mean_m_s)},
                            {"p95_speed_m_s", number_or_null(p.p95_m_s)},
                            {"p99_speed_m_s", number_or_null(p.p99_m_s)},
                            {"fraction_below_2um_s", number_or_null(p.fraction_below_2um_s)}};
    };
    // Two statistics of the same passages: every passage once, and the first passage after a
    // random moment (what a trial armed at a random time meets; the calibration target).
    j["passages"] = {{"count", r.passages.count},
                     {"all", speeds(r.passages.all)},
                     {"first_after_random_moment", speeds(r.passages.first_after_random_moment)}};
    j["reference_cavity_level"] = o.reference_cavity_level;
    j["own_velocity_rms_m_s"] = o.seismic_velocity_rms_m_s;
    if (args->json) {
      std::cout << j.dump(2) << "\n";
    } else {
      // The summary: the features the method's extrapolation horizon is read from, and the
      // passages' speeds ('-' where a feature is not reached within the record).
      const auto ms = [](double t_s) {
        return std::isfinite(t_s) ? fmt::format("{:.1f} ms", 1e3 * t_s) : std::string("-");
      };
      const auto um = [](double v) {
        return std::isfinite(v) ? fmt::format("{:.2f} um/s", 1e6 * v) : std::string("-");
      };
      std::cout << fmt::format(
          "residual: {:g} s of free motion (seed {}), x rms {:.3g} m, v rms {}, a rms {:.3g} "
          "m/s^2\n"
          "  R2 = 0.1 at {}, R2 = R1 at {}, R1 = 1 at {}, R2 = 1 at {}\n"
          "  {} passages: mean speed {}, p95 {}, {:.0f} % below 2 um/s; first after a random "
          "moment: mean {}\n",
          args->duration_s, args->seed, r.x_rms_m, um(r.v_rms_m_s), r.a_rms_m_s2,
          ms(r.dt_r2_eq_0p1_s), ms(r.dt_r2_eq_r1_s), ms(r.dt_r1_eq_1_s), ms(r.dt_r2_eq_1_s),
          r.passages.count, um(r.passages.all.mean_m_s), um(r.passages.all.p95_m_s),
          100.0 * r.passages.all.fraction_below_2um_s,
          um(r.passages.first_after_random_moment.mean_m_s));
    }
    if (!args->plot_path.empty()) {
      run_gnuplot(plot_script(r, args->plot_path, args->duration_s, args->seed));
    }
    return 0;
  };
  return Command{sub, run};
}

}  // namespace gl::tools
