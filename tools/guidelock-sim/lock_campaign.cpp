// `guidelock-sim lock`: the acquisition campaign (docs/method.md Section 6, mode lock) with the
// real control core, loop and simulated backend (studies::run_lock_trial): each lock is tried at
// every passage until the success criterion (T > 20 % of T_max for 100 ms) is met. Figure: the
// histogram of attempts per lock, the strategies overlaid.
#include <algorithm>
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

struct LockArgs {
  CampaignArgs common;
  double ratio = 0.1;
  int locks = 100;
  // The daemon's default ([daemon] strategy), so that a bare run studies what guidelockd runs.
  std::string strategy{lock::to_string(setup::DaemonOptions{}.strategy)};
  double max_time_s = 300.0;
  studies::StudySnapshots snapshots;
};

using Campaign = StrategyCampaign<studies::LockTrial>;

nlohmann::json campaign_json(const Campaign& c) {
  const auto& s = c.summary;
  nlohmann::json locks = nlohmann::json::array();
  for (const auto& t : c.trials) {
    nlohmann::json j = {{"index", t.index},
                        {"seed", t.seed},
                        {"locked", t.locked},
                        {"attempts", t.attempts},
                        {"passages", t.passages},
                        {"time_to_lock_s", num(t.time_to_lock_s)},
                        {"sim_time_s", t.sim_time_s},
                        {"aborted", aborts_json(t.aborts)},
                        {"declined", aborts_json(t.declined)}};
    if (t.locked && c.strategy != lock::Strategy::kNone) {
      j["v0_m_s"] = num(t.record.v2_m_s);
      j["vd_m_s"] = num(t.record.vd_m_s);
    }
    locks.push_back(j);
  }
  double sim_time = 0.0;
  for (const auto& t : c.trials) sim_time += t.sim_time_s;
  return {{"strategy", lock::to_string(c.strategy)},
          {"wall_time_s", c.wall_time_s},
          {"sim_time_s", sim_time},
          {"summary",
           {{"locks", s.locks},
            {"n_timeout", s.n_timeout},
            {"mean_attempts", num(s.mean_attempts)},
            {"median_attempts", num(s.median_attempts)},
            {"first_attempt_fraction", num(s.first_attempt_fraction)},
            {"mean_passages", num(s.mean_passages)},
            {"median_time_to_lock_s", num(s.median_time_to_lock_s)},
            {"p95_time_to_lock_s", num(s.p95_time_to_lock_s)},
            {"attempts", s.attempts},
            {"aborted", aborts_json(s.aborts)},
            {"declined", aborts_json(s.declined)}}},
          {"locks", locks}};
}

std::string plot_script(const std::vector<Campaign>& cs, const LockArgs& a,
                        const std::string& path) {
  std::uint32_t most = 1;
  for (const auto& c : cs) {
    for (const auto& t : c.trials) most = std::max(most, t.attempts);
  }
  // Attempts 1 .. last-1 one bin each; the last bin collects the rest (and the timeouts).
  const int last = static_cast<int>(std::clamp<std::uint32_t>(most, 5, 30));
  const double width = 0.8 / static_cast<double>(cs.size());
  std::ostringstream s;
  s << png_preamble(path) << "set style fill solid 0.6 border -1\nset boxwidth " << width << "\n"
    << "set xlabel 'attempts per lock [1]'\nset ylabel 'locks [1]'\n"
    << "set title \"Lock acquisition, " << a.locks << " locks per strategy, D = " << a.ratio
    << ", seed " << a.common.seed << " (" << a.common.calibration << " calibration)\\n"
    << "success: T > 20 % T_{max} for 100 ms; last bin: " << last << " or more, or timeout\"\n"
    << "set xrange [0.4:" << last + 0.6 << "]\nset yrange [0:*]\nset key top right\n"
    << "set xtics (" <<
      [last] {
        std::string t;
        for (int k = 1; k < last; ++k) t += fmt::format("'{}' {}, ", k, k);
        return t + fmt::format("'≥{}' {}", last, last);
      }()
    << ")\n"
    << "set grid noxtics\nplot ";
  const char* colors[] = {"#7f7f7f", "#d62728", "#1f77b4", "#2ca02c"};  // by strategy
  for (std::size_t i = 0; i < cs.size(); ++i) {
    const auto& sm = cs[i].summary;
    s << (i ? ", " : "") << "'-' using 1:2 with boxes lc '"
      << colors[static_cast<int>(cs[i].strategy) % 4] << "' title '"
      << lock::to_string(cs[i].strategy)
      << fmt::format(" (median {:g}, mean {:.2f}, first attempt {:.0f} %)'", sm.median_attempts,
                     sm.mean_attempts, 100.0 * sm.first_attempt_fraction);
  }
  s << "\n";
  for (std::size_t i = 0; i < cs.size(); ++i) {
    std::vector<int> counts(static_cast<std::size_t>(last) + 1, 0);
    for (const auto& t : cs[i].trials) {
      const int k = t.locked ? std::min<int>(static_cast<int>(t.attempts), last) : last;
      ++counts[static_cast<std::size_t>(k)];
    }
    const double offset =
        (static_cast<double>(i) - 0.5 * static_cast<double>(cs.size() - 1)) * width;
    for (int k = 1; k <= last; ++k) s << k + offset << ' ' << counts[k] << '\n';
    s << "e\n";
  }
  return s.str();
}

void print_text(const Campaign& c) {
  const auto& s = c.summary;
  std::cout << fmt::format(
      "{}: {} locks ({} timeouts), mean attempts {:.2f}, first attempt {:.0f} %, median time to "
      "lock {:.2f} s, {:.1f} s wall\n",
      lock::to_string(c.strategy), s.locks, s.n_timeout, s.mean_attempts,
      100.0 * s.first_attempt_fraction, s.median_time_to_lock_s, c.wall_time_s);
}

}  // namespace

Command add_lock_command(CLI::App& app, const CommonOptions& common) {
  auto args = std::make_shared<LockArgs>();
  CLI::App* sub = app.add_subcommand(
      "lock", "acquisition campaign: attempts at every passage until the lock succeeds");
  sub->add_option(
         "--strategy", args->strategy,
         "none, guided1, guided2, model, or a comma-separated list (overlaid in the figure); "
         "the default is guidelockd's")
      ->capture_default_str();
  sub->add_option("--locks", args->locks, "locks per strategy")
      ->check(CLI::Range(1, 1000000))
      ->capture_default_str();
  sub->add_option("--ratio", args->ratio,
                  "requested terminal speed ratio D = |v_d| / |v0| [1] (guided strategies)")
      ->check(CLI::Range(0.0, 1.0))
      ->capture_default_str();
  sub->add_option("--max-time", args->max_time_s,
                  "simulated time limit of one lock [s] (then counted as a timeout)")
      ->check(CLI::Range(1.0, 1e5))
      ->capture_default_str();
  add_campaign_options(sub, args->common);
  add_plant_option(sub, args->common);
  add_snapshot_options(sub, args->snapshots);

  auto run = [args, &common]() {
    const auto strategies = parse_strategies(args->strategy);
    const studies::StudySetup setup = campaign_setup(common.config_path, args->common);
    const std::vector<Campaign> campaigns = run_campaigns<studies::LockTrial>(
        strategies, static_cast<std::size_t>(args->locks), args->common, "lock",
        [&](lock::Strategy st, std::uint64_t seed) {
          return studies::run_lock_trial(
              setup, studies::LockOptions{st, args->ratio, args->max_time_s, args->snapshots},
              seed);
        });
    nlohmann::json j;
    j["study"] = "lock";
    j["seed"] = args->common.seed;
    j["ratio"] = args->ratio;
    j["locks_per_strategy"] = args->locks;
    j["max_time_s"] = args->max_time_s;
    j["threads"] =
        studies::worker_count(args->common.threads, static_cast<std::size_t>(args->locks));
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
