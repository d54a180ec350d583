// JSON and plotting helpers shared by the campaign subcommands (decel, lock, montecarlo).
#pragma once

#include <chrono>
#include <iostream>
#include <string>
#include <string_view>
#include <vector>

#include <fmt/format.h>
#include <CLI/CLI.hpp>
#include <nlohmann/json.hpp>

#include "lock/types.hpp"
#include "studies/campaign.hpp"
#include "tools/guidelock-sim/common.hpp"

namespace gl::tools {

// Options the campaign subcommands share.
struct CampaignArgs {
  std::uint64_t seed = 1;
  bool json = false;
  std::string plot_path;
  int threads = 0;
  std::string calibration = "fit";
  bool no_progress = false;
  // [sim] changes of the plant the trials run on, the controller configured for the plant
  // without them (decel and lock --plant; robustness has its grid).
  std::vector<std::string> plant;
};

// --plant KEY=VALUE|KEY*=FACTOR[@SECONDS] (repeatable) into args.plant (sim/plant.hpp).
void add_plant_option(CLI::App* sub, CampaignArgs& args);

// The help of every --plant option.
inline constexpr const char* kPlantHelp =
    "run on a plant set apart from the controller's model: [sim] KEY=VALUE or KEY*=FACTOR, "
    "or KEY*=FACTOR@SECONDS for a light level that drifts there over that long from the start "
    "of each trial (repeatable; repeated ramps of one key follow each other); the controller "
    "stays configured for the plant without them";

// CLI11 check of a --plot path: its file (or else its directory) is writable.
const CLI::Validator& writable_file();

// --snapshots DIR [--which all|failed]: full-rate snapshots of the trials' attempts (decel, lock).
void add_snapshot_options(CLI::App* sub, studies::StudySnapshots& out);

// --seed, --json, --plot, --threads, --calibration, --no-progress on `sub`.
// --plot only where the study draws a figure (`draws`): robustness, scale and loop-gain
// give tables.
void add_campaign_options(CLI::App* sub, CampaignArgs& args, bool draws = true);

// The setup for `args` from a guidelockd configuration (all sections), see
// studies::make_setup; with args.plant, the plant changed after the controller was configured
// for it. The second form reads the file `config_path` first (read_config_file; empty: the
// defaults).
studies::StudySetup campaign_setup(const setup::Config& config, const CampaignArgs& args);
studies::StudySetup campaign_setup(const std::string& config_path, const CampaignArgs& args);

// NaN and infinity are not JSON: null instead.
nlohmann::json num(double v);

// The setup a campaign ran with: the calibration and the controller and plant settings that
// decide its statistics.
nlohmann::json setup_json(const studies::StudySetup& s);

// Aborted attempts by reason, only the reasons that occurred.
nlohmann::json aborts_json(const studies::AbortCounts& a);

// Comma-separated strategies ("none,guided2") -> list; throws std::invalid_argument.
std::vector<lock::Strategy> parse_strategies(const std::string& list);

studies::Calibration parse_calibration(const std::string& name);

// gnuplot's PNG preamble (pngcairo, enhanced text) for `path`.
std::string png_preamble(const std::string& path, int width = 900, int height = 600);

// The seconds elapsed since `t0` (steady clock).
double seconds_since(std::chrono::steady_clock::time_point t0);

// One campaign of a subcommand for one strategy: its trials, their summary, its wall time.
template <class Trial>
struct StrategyCampaign {
  lock::Strategy strategy = lock::Strategy::kGuided2;
  std::vector<Trial> trials;
  decltype(studies::summarize(std::vector<Trial>{})) summary{};
  double wall_time_s = 0.0;
};

// One campaign per strategy of `n` trials each, trial i seeded with
// studies::trial_seed(args.seed, i) and run on args.threads workers; `run_trial(strategy, seed)`
// runs one. `name` labels the progress line ("decel guided2").
template <class Trial, class RunTrial>
std::vector<StrategyCampaign<Trial>> run_campaigns(const std::vector<lock::Strategy>& strategies,
                                                   std::size_t n, const CampaignArgs& args,
                                                   std::string_view name, RunTrial run_trial) {
  std::vector<StrategyCampaign<Trial>> campaigns;
  for (const lock::Strategy st : strategies) {
    StrategyCampaign<Trial> c;
    c.strategy = st;
    const auto t0 = std::chrono::steady_clock::now();
    c.trials = studies::run_trials<Trial>(
        n,
        [&](std::size_t i) {
          Trial t = run_trial(st, studies::trial_seed(args.seed, i));
          t.index = i;
          return t;
        },
        {args.threads, !args.no_progress, fmt::format("{} {}", name, lock::to_string(st))});
    c.wall_time_s = seconds_since(t0);
    c.summary = studies::summarize(c.trials);
    campaigns.push_back(std::move(c));
  }
  return campaigns;
}

// The output of a campaign subcommand: with --json one object, `header` plus "campaigns": [...],
// one per strategy (one shape however many were asked for); otherwise one text line per
// campaign. With --plot, the gnuplot script from `plot` is rendered too.
template <class Campaign, class ToJson, class ToText, class Plot>
void report_campaigns(const std::vector<Campaign>& campaigns, nlohmann::json header,
                      const CampaignArgs& args, ToJson to_json, ToText to_text, Plot plot) {
  if (args.json) {
    header["campaigns"] = nlohmann::json::array();
    for (const auto& c : campaigns) header["campaigns"].push_back(to_json(c));
    std::cout << header.dump(2) << "\n";
  } else {
    for (const auto& c : campaigns) to_text(c);
  }
  if (!args.plot_path.empty()) run_gnuplot(plot(campaigns));
}

}  // namespace gl::tools
