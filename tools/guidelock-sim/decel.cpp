// `guidelock-sim decel`: the deceleration test (docs/method.md Section 6, mode decel) on the
// simulated cavity with the real control core, loop and backend (studies::run_decel_trial):
// per trial one guided deceleration with no servo at the final passage, its terminal velocity
// as the daemon measured it and as the simulator knows it. Figure: terminal speed against the
// initial speed, with the requested D |v0|.
#include <cmath>
#include <iostream>
#include <memory>
#include <sstream>

#include <fmt/format.h>
#include <nlohmann/json.hpp>

#include "setup/options.hpp"
#include "studies/campaign.hpp"
#include "tools/guidelock-sim/commands.hpp"
#include "tools/guidelock-sim/common.hpp"
#include "tools/guidelock-sim/output.hpp"

namespace gl::tools {
namespace {

struct DecelArgs {
  CampaignArgs common;
  double ratio = 0.1;
  int trials = 100;
  // The daemon's default ([daemon] strategy), so that a bare run studies what guidelockd runs.
  std::string strategy{lock::to_string(setup::DaemonOptions{}.strategy)};
  double max_time_s = 60.0;
  studies::StudySnapshots snapshots;
};

using Campaign = StrategyCampaign<studies::DecelTrial>;

nlohmann::json summary_json(const studies::DecelSummary& s) {
  return {{"n", s.n},
          {"n_timeout", s.n_timeout},
          {"mean_abs_v0_m_s", num(s.mean_abs_v0_m_s)},
          {"mean_ratio", num(s.mean_ratio)},
          {"std_ratio", num(s.std_ratio)},
          {"median_abs_ratio", num(s.median_abs_ratio)},
          {"n_below_1um_s", s.n_below_1um_s},
          {"n_below_2um_s", s.n_below_2um_s},
          {"n_reversed", s.n_reversed},
          {"mean_ratio_true", num(s.mean_ratio_true)},
          {"std_ratio_true", num(s.std_ratio_true)},
          {"median_abs_ratio_true", num(s.median_abs_ratio_true)},
          {"attempts", s.attempts},
          {"aborted", aborts_json(s.aborts)},
          {"declined", aborts_json(s.declined)}};
}

nlohmann::json trial_json(const studies::DecelTrial& t) {
  const lock::AttemptRecord& r = t.record;
  nlohmann::json j = {{"index", t.index},           {"seed", t.seed},
                      {"measured", t.measured},     {"attempts", t.attempts},
                      {"sim_time_s", t.sim_time_s}, {"aborted", aborts_json(t.aborts)}};
  if (!t.measured) return j;
  j.update({{"v1_m_s", num(r.v1_m_s)},
            {"v1_true_m_s", num(t.v1_true_m_s)},
            {"v0_m_s", num(r.v2_m_s)},
            {"vd_m_s", num(r.vd_m_s)},
            {"ratio", num(t.ratio())},
            {"v0_true_m_s", num(t.v0_true_m_s)},
            {"vd_true_m_s", num(t.vd_true_m_s)},
            {"ratio_true", num(t.ratio_true())},
            {"a0_m_s2", num(r.a0_m_s2)},
            {"gain_ratio", num(r.gain_ratio)},
            {"a0_true_m_s2", num(t.a0_true_m_s2)},
            {"lag1_s", num(t.lag1_s)},
            {"lag2_s", num(t.lag2_s)},
            {"tau1_s", num(r.tau1_s)},
            {"tau2_s", num(r.tau2_s)},
            {"tau3_s", num(r.tau3_s)},
            {"t_peak_ratio2", num(r.t_peak_ratio2)},
            {"t_start_s", num(r.t_start_s)}});
  return j;
}

nlohmann::json campaign_json(const Campaign& c) {
  nlohmann::json trials = nlohmann::json::array();
  for (const auto& t : c.trials) trials.push_back(trial_json(t));
  return {{"strategy", lock::to_string(c.strategy)},
          {"wall_time_s", c.wall_time_s},
          {"summary", summary_json(c.summary)},
          {"trials", trials}};
}

std::string plot_script(const std::vector<Campaign>& cs, const DecelArgs& a,
                        const std::string& path) {
  std::ostringstream s;
  s << png_preamble(path)
    << "set xlabel 'initial speed |v_0| at the second passage [{/Symbol m}m/s]'\n"
    << "set ylabel 'terminal speed |v_d| at the final passage [{/Symbol m}m/s]'\n"
    << "set title \"Deceleration test, D = " << a.ratio << ", " << a.trials
    << " trials per strategy, seed " << a.common.seed << " (" << a.common.calibration
    << " calibration)\\nfilled: came back reversed as requested; open: same direction\"\n"
    << "set key top left box opaque\nset xrange [0:*]\nset yrange [0:*]\n"
    << "plot " << a.ratio << " * x with lines lw 2 lc 'black' title 'ideal |v_d| = D |v_0|', "
    << "2 with lines dt 2 lc 'gray' title '2 {/Symbol m}m/s'";
  const char* colors[] = {"#1f77b4", "#d62728", "#2ca02c"};
  for (std::size_t i = 0; i < cs.size(); ++i) {
    const std::string name(lock::to_string(cs[i].strategy));
    s << ", '-' using 1:2 with points pt 7 ps 0.8 lc '" << colors[i % 3] << "' title '" << name
      << " (daemon estimate)'"
      << ", '-' using 1:2 with points pt 6 ps 0.8 lc '" << colors[i % 3] << "' notitle"
      << ", '-' using 1:2 with points pt 1 ps 0.6 lc '" << colors[i % 3] << "' title '" << name
      << " (simulator truth)'";
  }
  s << "\n";
  for (const auto& c : cs) {
    // Reversed, not reversed (daemon), then the truth; '0 NaN' keeps an empty block valid.
    for (int block = 0; block < 3; ++block) {
      s << "NaN NaN\n";
      for (const auto& t : c.trials) {
        if (!t.measured) continue;
        const double v0 = std::fabs(t.record.v2_m_s) * 1e6;
        if (block < 2) {
          if ((t.ratio() < 0.0) != (block == 0)) continue;
          s << v0 << ' ' << std::fabs(t.record.vd_m_s) * 1e6 << '\n';
        } else if (std::isfinite(t.vd_true_m_s)) {
          s << std::fabs(t.v0_true_m_s) * 1e6 << ' ' << std::fabs(t.vd_true_m_s) * 1e6 << '\n';
        }
      }
      s << "e\n";
    }
  }
  return s.str();
}

void print_text(const Campaign& c) {
  const auto& s = c.summary;
  std::cout << fmt::format(
      "{}: n = {} ({} timeouts), mean |v0| = {:.2f} um/s, ratio v_d/v0 = {:.3f} +- {:.3f} "
      "(truth {:.3f} +- {:.3f}), median |ratio| = {:.3f}, |v_d| < 1 um/s: {}, < 2 um/s: {}, "
      "{:.1f} s\n",
      lock::to_string(c.strategy), s.n, s.n_timeout, s.mean_abs_v0_m_s * 1e6, s.mean_ratio,
      s.std_ratio, s.mean_ratio_true, s.std_ratio_true, s.median_abs_ratio, s.n_below_1um_s,
      s.n_below_2um_s, c.wall_time_s);
}

}  // namespace

Command add_decel_command(CLI::App& app, const CommonOptions& common) {
  auto args = std::make_shared<DecelArgs>();
  CLI::App* sub = app.add_subcommand(
      "decel", "deceleration test: guided deceleration, terminal velocity at the next passage");
  sub->add_option("--ratio", args->ratio, "requested terminal speed ratio D = |v_d| / |v0| [1]")
      ->check(CLI::Range(0.0, 1.0))
      ->capture_default_str();
  sub->add_option("--trials", args->trials, "trials per strategy")
      ->check(CLI::Range(1, 1000000))
      ->capture_default_str();
  sub->add_option(
         "--strategy", args->strategy,
         "guided1, guided2, model, or a comma-separated list (overlaid in the figure); the "
         "default is guidelockd's")
      ->capture_default_str();
  sub->add_option("--max-time", args->max_time_s,
                  "simulated time limit of one trial [s] (then counted as a timeout)")
      ->check(CLI::Range(1.0, 1e5))
      ->capture_default_str();
  add_campaign_options(sub, args->common);
  add_plant_option(sub, args->common);
  add_snapshot_options(sub, args->snapshots);

  auto run = [args, &common]() {
    const auto strategies = parse_strategies(args->strategy);
    const studies::StudySetup setup = campaign_setup(common.config_path, args->common);
    const std::vector<Campaign> campaigns = run_campaigns<studies::DecelTrial>(
        strategies, static_cast<std::size_t>(args->trials), args->common, "decel",
        [&](lock::Strategy st, std::uint64_t seed) {
          return studies::run_decel_trial(
              setup, studies::DecelOptions{st, args->ratio, args->max_time_s, args->snapshots},
              seed);
        });
    nlohmann::json j;
    j["study"] = "decel";
    j["seed"] = args->common.seed;
    j["ratio"] = args->ratio;
    j["trials_per_strategy"] = args->trials;
    j["max_time_s"] = args->max_time_s;
    j["threads"] =
        studies::worker_count(args->common.threads, static_cast<std::size_t>(args->trials));
    j["setup"] = setup_json(setup);
    if (!args->common.plant.empty()) j["plant"] = args->common.plant;
    report_campaigns(campaigns, std::move(j), args->common, campaign_json, print_text,
                     [&](const std::vector<Campaign>& cs) {
                       return plot_script(cs, *args, args->common.plot_path);
                     });
    return 0;
  };
  return Command{sub, run};
}

}  // namespace gl::tools
