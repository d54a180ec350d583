// `guidelock-sim montecarlo`: the kinematic Monte Carlo of estimation errors (docs/method.md
// Section 9, studies::monte_carlo), with the estimator's systematic velocity error at each v0
// taken from a velocity sweep of this cavity through the control core's own detector and
// estimator, calibrated as the campaigns are (--calibration). Figures: the distribution of
// |v_d / v0| split by the sign of the velocity error (one v0), or the median and 68 / 95 %
// bands of the terminal speed against v0 (--sweep).
#include <cmath>
#include <iostream>
#include <memory>
#include <sstream>

#include <fmt/format.h>
#include <nlohmann/json.hpp>

#include "setup/velocity_calibration.hpp"
#include "sim/residual_study.hpp"
#include "studies/campaign.hpp"
#include "studies/mc_study.hpp"
#include "tools/guidelock-sim/commands.hpp"
#include "tools/guidelock-sim/common.hpp"
#include "tools/guidelock-sim/output.hpp"

namespace gl::tools {
namespace {

struct McArgs {
  CampaignArgs common;
  double v0_um_s = 5.0;
  double ratio = 0.1;
  int samples = 100000;
  bool sweep = false;
  int sweep_points = 31;
  double v_min_um_s = 0.01, v_max_um_s = 10.0;
  double a0_sigma_um_s2 = 36.0;
  double v_error = 0.030;
  double a_error = 0.042;
  bool no_systematic = false;
  int systematic_points = 13;
  std::string errors = "closed-loop";  // or "paper"
  bool a0_sigma_given = false, v_error_given = false;
};

// The closed loop's own error sizes on this cavity (mc_study.hpp): the free motion's rms
// acceleration (the residual study's record, 200 s) and the velocity estimator's scatter from
// passage to passage (the sample standard deviation over four noise seeds of one sweep, pooled
// over its speeds).
double simulator_a0_sigma(const studies::StudySetup& setup, std::uint64_t seed) {
  sim::ResidualStudyOptions r;
  r.duration_s = 200.0;
  return sim::residual_study(setup.cavity, seed, r).a_rms_m_s2;
}

double estimator_scatter(const studies::StudySetup& setup, const std::vector<double>& speeds,
                         std::uint64_t seed) {
  constexpr int kSeeds = 4;
  std::vector<std::vector<double>> e(speeds.size());
  for (int k = 0; k < kSeeds; ++k) {
    const auto rows = setup::velocity_sweep(setup.cavity, setup.controller.options, speeds,
                                            studies::trial_seed(seed, 1000 + k), 1);
    for (std::size_t i = 0; i < rows.size(); ++i)
      e[i].push_back(rows[i].v_corrected_m_s / rows[i].v_true_m_s - 1.0);
  }
  double ss = 0.0;
  int dof = 0;
  for (const auto& v : e) {
    double m = 0.0;
    for (double x : v) m += x;
    m /= static_cast<double>(v.size());
    for (double x : v) ss += (x - m) * (x - m);
    dof += static_cast<int>(v.size()) - 1;
  }
  return dof > 0 ? std::sqrt(ss / dof) : 0.0;
}

nlohmann::json quantiles_json(const studies::McResult& r) {
  return {{"median_ratio", num(r.median)},
          {"p16", num(r.p16)},
          {"p84", num(r.p84)},
          {"p2_5", num(r.p2_5)},
          {"p97_5", num(r.p97_5)},
          {"fraction_below_ratio", num(r.fraction_below_ratio)},
          {"n_returned", r.n_returned},
          {"n_no_return", r.n_no_return},
          {"n_infeasible", r.n_infeasible}};
}

// The sweep behind the systematic errors, as the JSON reports it.
nlohmann::json rows_json(const std::vector<setup::VelocityRow>& rows) {
  nlohmann::json rj = nlohmann::json::array();
  for (const auto& r : rows) {
    rj.push_back({{"v_true_m_s", r.v_true_m_s},
                  {"v_corrected_m_s", r.v_corrected_m_s},
                  {"error", r.v_corrected_m_s / r.v_true_m_s - 1.0},
                  {"t_peak_ratio", r.t_peak_ratio}});
  }
  return rj;
}

// How the plan's acceleration error is made, for the figures' titles.
std::string error_model_text(const studies::McOptions& o) {
  if (o.errors == studies::McErrors::kClosedLoop)
    return "closed loop: a_0 error = first velocity error x (a_{act} + a_0)";
  return fmt::format("acceleration error {:.2g} % rms (Section 9)", o.a_error_sigma * 100);
}

std::string histogram_script(const studies::McResult& r, const McArgs& a, const std::string& path) {
  const auto& o = r.options;
  const double n = static_cast<double>(r.n_returned);
  const double w = r.bin_edges[1] - r.bin_edges[0];
  std::ostringstream s;
  s << png_preamble(path) << "set style fill solid 0.5 border -1\nset boxwidth " << w << "\n"
    << "set xlabel 'terminal ratio |v_d / v_0| [1]'\nset ylabel 'fraction of samples per bin [1]'\n"
    << "set title \"Kinematic Monte Carlo, |v_0| = " << o.v0_m_s * 1e6
    << " {/Symbol m}m/s, D = " << o.ratio << ", " << o.samples << " samples, seed " << a.common.seed
    << "\\n"
    << "a_0 ∼ N(0, (" << fmt::format("{:.3g}", o.a0_sigma_m_s2 * 1e6)
    << " {/Symbol m}m/s^2)^2), velocity error " << fmt::format("{:.2g}", o.v_error_sigma * 100)
    << " % rms " << fmt::format("{:+.2f}", o.v_systematic * 100) << " % systematic, "
    << error_model_text(o) << "\"\n"
    << "set key top right\nset xrange [0:" << o.hist_max << "]\nset yrange [0:*]\n"
    << "set arrow from " << o.ratio << ", graph 0 to " << o.ratio
    << ", graph 1 nohead dt 2 lc 'black'\n"
    << "set label 'D' at " << o.ratio << ", graph 0.95 offset 0.5,0\n"
    << "plot '-' using 1:2 with boxes lc '#1f77b4' title 'velocity underestimated ("
    << fmt::format("{:.0f} %", 100.0 * r.n_under / n) << ")', "
    << "'-' using 1:2 with boxes lc '#d62728' title 'velocity overestimated ("
    << fmt::format("{:.0f} %", 100.0 * r.n_over / n) << ")'\n";
  for (const auto* counts : {&r.counts_under, &r.counts_over}) {
    for (std::size_t i = 0; i < counts->size(); ++i) {
      s << 0.5 * (r.bin_edges[i] + r.bin_edges[i + 1]) << ' ' << (*counts)[i] / n << '\n';
    }
    s << "e\n";
  }
  return s.str();
}

std::string sweep_script(const std::vector<studies::McResult>& rs, const McArgs& a,
                         const std::string& path) {
  std::ostringstream s;
  const auto& o = rs.front().options;
  s << png_preamble(path) << "set logscale xy\nset format x '10^{%L}'\nset format y '10^{%L}'\n"
    << "set xlabel 'initial speed |v_0| [{/Symbol m}m/s]'\n"
    << "set ylabel 'terminal speed |v_d| [{/Symbol m}m/s]'\n"
    << "set title \"Kinematic Monte Carlo against |v_0|, D = " << o.ratio << ", " << o.samples
    << " samples per point, seed " << a.common.seed << "\\nvelocity error "
    << fmt::format("{:.2g}", o.v_error_sigma * 100) << " % rms + the estimator's systematic error ("
    << a.common.calibration << " calibration), " << error_model_text(o) << "\"\n"
    << "set key top left box opaque\n"
    << "plot '-' using 1:2:3 with filledcurves lc '#c6dbef' title '95 % interval', "
    << "'-' using 1:2:3 with filledcurves lc '#6baed6' title '68 % interval', "
    << "'-' using 1:2 with lines lw 2 lc '#08306b' title 'median', " << o.ratio
    << " * x with lines dt 2 lw 2 lc 'black' title 'ideal |v_d| = D |v_0|'\n";
  for (int block = 0; block < 3; ++block) {
    for (const auto& r : rs) {
      const double v = r.options.v0_m_s * 1e6;
      if (block == 0) s << v << ' ' << r.p2_5 * v << ' ' << r.p97_5 * v << '\n';
      if (block == 1) s << v << ' ' << r.p16 * v << ' ' << r.p84 * v << '\n';
      if (block == 2) s << v << ' ' << r.median * v << '\n';
    }
    s << "e\n";
  }
  return s.str();
}

}  // namespace

Command add_montecarlo_command(CLI::App& app, const CommonOptions& common) {
  auto args = std::make_shared<McArgs>();
  CLI::App* sub =
      app.add_subcommand("montecarlo", "kinematic Monte Carlo of the estimation errors");
  sub->add_option("--v0", args->v0_um_s, "true initial speed [um/s]")
      ->check(CLI::Range(1e-4, 100.0))
      ->capture_default_str();
  sub->add_option("--ratio", args->ratio, "requested terminal speed ratio D = |v_d| / |v0| [1]")
      ->check(CLI::Range(0.0, 1.0))
      ->capture_default_str();
  sub->add_option("--samples", args->samples, "samples per v0")
      ->check(CLI::Range(100, 100000000))
      ->capture_default_str();
  sub->add_flag("--sweep", args->sweep, "sweep v0 log-spaced over [--v-min, --v-max]");
  sub->add_option("--sweep-points", args->sweep_points, "v0 values of the sweep")
      ->check(CLI::Range(2, 1000))
      ->capture_default_str();
  sub->add_option("--v-min", args->v_min_um_s, "sweep start [um/s]")->capture_default_str();
  sub->add_option("--v-max", args->v_max_um_s, "sweep end [um/s]")->capture_default_str();
  sub->add_option("--errors", args->errors,
                  "error model: closed-loop (the errors guided2 makes: a0 from the return time "
                  "and the first velocity, the simulator's own spreads) or paper (Section 9's "
                  "independent draws)")
      ->check(CLI::IsMember({"closed-loop", "paper"}))
      ->capture_default_str();
  sub->add_option("--a0-sigma", args->a0_sigma_um_s2,
                  "own acceleration rms [um/s^2]; default: 36 (paper), the free motion's rms "
                  "acceleration (closed-loop)")
      ->check(CLI::Range(0.0, 1000.0));
  sub->add_option("--v-error", args->v_error,
                  "fractional velocity error rms [1]; default: 0.03 (paper), the estimator's "
                  "scatter on this cavity (closed-loop)")
      ->check(CLI::Range(0.0, 1.0));
  sub->add_option("--a-error", args->a_error,
                  "fractional acceleration error rms [1] (paper; the closed loop derives it)")
      ->check(CLI::Range(0.0, 1.0))
      ->capture_default_str();
  sub->add_flag("--no-systematic", args->no_systematic,
                "leave out the estimator's systematic velocity error");
  add_campaign_options(sub, args->common);

  auto run = [args, &common, sub]() {
    McArgs& a = *args;
    const bool closed = a.errors == "closed-loop";
    a.a0_sigma_given = sub->count("--a0-sigma") > 0;
    a.v_error_given = sub->count("--v-error") > 0;
    if (!(a.v_min_um_s > 0.0 && a.v_max_um_s > a.v_min_um_s)) {
      throw std::invalid_argument("--v-min, --v-max: need 0 < v-min < v-max");
    }
    const std::vector<double> v0s =
        a.sweep ? setup::log_space(a.v_min_um_s * 1e-6, a.v_max_um_s * 1e-6, a.sweep_points)
                : std::vector<double>{a.v0_um_s * 1e-6};
    // The estimator's systematic error over the v0 range, with the campaigns' calibration.
    nlohmann::json setup_j;
    std::vector<setup::VelocityRow> rows, rows2;
    double a0_sigma = a.a0_sigma_given ? a.a0_sigma_um_s2 * 1e-6 : 36e-6;
    double v_error = a.v_error_given ? a.v_error : 0.030;
    double a_act = 360e-6;
    if (!a.no_systematic || closed) {
      const studies::StudySetup setup = campaign_setup(common.config_path, a.common);
      setup_j = setup_json(setup);
      a_act = setup.controller.options.a_act_m_s2;
      const double lo = v0s.front(), hi = v0s.back();
      const auto speeds =
          lo == hi ? std::vector<double>{lo}
                   : setup::log_space(lo, hi, std::max(3, a.sweep ? a.systematic_points : 3));
      if (!a.no_systematic) {
        // The closed loop's passages happen under its forces: the tau1 force starts at the
        // first crossing and flips at the second (setup::PassageForce).
        const lock::ControllerOptions& o = setup.controller.options;
        rows = closed ? setup::velocity_sweep(setup.cavity, o, speeds, a.common.seed, 3, true,
                                              setup::first_passage_force(o))
                      : setup::velocity_sweep(setup.cavity, o, speeds, a.common.seed);
        if (closed)
          rows2 = setup::velocity_sweep(setup.cavity, o, speeds, a.common.seed, 3, true,
                                        setup::second_passage_force(o));
      }
      if (closed && !a.a0_sigma_given) a0_sigma = simulator_a0_sigma(setup, a.common.seed);
      if (closed && !a.v_error_given) v_error = estimator_scatter(setup, speeds, a.common.seed);
    }
    std::vector<studies::McResult> results;
    for (std::size_t i = 0; i < v0s.size(); ++i) {
      studies::McOptions o;
      o.v0_m_s = v0s[i];
      o.ratio = a.ratio;
      o.samples = a.samples;
      o.a_act_m_s2 = a_act;
      o.a0_sigma_m_s2 = a0_sigma;
      o.v_error_sigma = v_error;
      o.a_error_sigma = a.a_error;
      o.errors = closed ? studies::McErrors::kClosedLoop : studies::McErrors::kPaper;
      o.v_systematic = rows.empty() ? 0.0 : setup::systematic_error(rows, v0s[i]);
      o.v_systematic2 = rows2.empty() ? 0.0 : setup::systematic_error(rows2, v0s[i]);
      o.seed = studies::trial_seed(a.common.seed, i);
      results.push_back(studies::monte_carlo(o));
    }

    nlohmann::json j;
    j["study"] = a.sweep ? "montecarlo-sweep" : "montecarlo";
    j["seed"] = a.common.seed;
    j["ratio"] = a.ratio;
    j["samples"] = a.samples;
    j["errors"] = a.errors;
    j["a_act_m_s2"] = a_act;
    j["a0_sigma_m_s2"] = a0_sigma;
    j["v_error_sigma"] = v_error;
    if (!closed) j["a_error_sigma"] = a.a_error;
    j["systematic"] = !a.no_systematic;
    if (!a.no_systematic) {
      j["setup"] = setup_j;
      j["systematic_rows"] = rows_json(rows);
      if (closed) j["systematic_rows_second"] = rows_json(rows2);
    }
    if (a.sweep) {
      j["sweep"] = nlohmann::json::array();
      for (const auto& r : results) {
        nlohmann::json p = quantiles_json(r);
        p["v0_m_s"] = r.options.v0_m_s;
        p["v_systematic"] = r.options.v_systematic;
        if (closed) p["v_systematic_second"] = r.options.v_systematic2;
        p["median_speed_m_s"] = num(r.median * r.options.v0_m_s);
        j["sweep"].push_back(p);
      }
    } else {
      const auto& r = results.front();
      j["v0_m_s"] = r.options.v0_m_s;
      j["v_systematic"] = r.options.v_systematic;
      if (closed) j["v_systematic_second"] = r.options.v_systematic2;
      j.update(quantiles_json(r));
      j["histogram"] = {{"bin_edges", r.bin_edges},
                        {"under", r.counts_under},
                        {"over", r.counts_over},
                        {"overflow_under", r.overflow_under},
                        {"overflow_over", r.overflow_over},
                        {"n_under", r.n_under},
                        {"n_over", r.n_over}};
    }
    if (a.common.json) {
      std::cout << j.dump(2) << "\n";
    } else {
      for (const auto& r : results) {
        std::cout << fmt::format(
            "v0 = {:.3g} um/s (systematic {:+.2f} %): |v_d/v0| median {:.3f}, 68 % [{:.3f}, "
            "{:.3f}], 95 % [{:.3f}, {:.3f}]\n",
            r.options.v0_m_s * 1e6, r.options.v_systematic * 100, r.median, r.p16, r.p84, r.p2_5,
            r.p97_5);
      }
    }
    if (!a.common.plot_path.empty()) {
      run_gnuplot(a.sweep ? sweep_script(results, a, a.common.plot_path)
                          : histogram_script(results.front(), a, a.common.plot_path));
    }
    return 0;
  };
  return Command{sub, run};
}

}  // namespace gl::tools
