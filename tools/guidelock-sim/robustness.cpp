// `guidelock-sim robustness`: the acquisition campaign on plants set apart from the controller's
// model. The controller is configured once, as guidelockd configures itself on the nominal
// simulated cavity (its pendulum, coil driver, actuator gain, velocity curves); each cell then
// runs the lock campaign (studies::run_lock_trial, the same seeds in every cell) on a cavity
// whose [sim] settings differ from that nominal: the suspension's resonance and Q, the actuator's
// strength, the seismic level, the light level and the detectors' gains. One table of
// first-attempt fraction and mean attempts per cell and strategy.
#include <cerrno>
#include <cstdlib>
#include <iostream>
#include <memory>
#include <stdexcept>

#include <fmt/format.h>
#include <nlohmann/json.hpp>

#include "params/param_table.hpp"
#include "studies/campaign.hpp"
#include "tools/guidelock-sim/commands.hpp"
#include "tools/guidelock-sim/common.hpp"
#include "tools/guidelock-sim/output.hpp"

namespace gl::tools {
namespace {

struct Cell {
  std::string name;
  std::vector<sim::PlantChange> changes;
};

Cell cell(std::string name, const std::vector<std::string>& changes) {
  Cell c{std::move(name), {}};
  for (const auto& t : changes) c.changes.push_back(sim::parse_plant_change(t));
  return c;
}

// The grid: the mechanical plant (pendulum frequency +-10 %, Q 5 and 30, actuator strength +-5 %,
// seismic level x0.5 and x2, both cavities: the reference follows the same model) and the light
// level (the transmission detector x0.8 and x1.2, the laser x0.7 to x1.3, which moves T_max and H
// together, the PDH detector x0.7 and x1.3), which the controller tracks (docs/method.md,
// Section 13).
std::vector<Cell> default_cells() {
  return {cell("nominal", {}),
          cell("pendulum x0.9", {"pendulum_hz*=0.9"}),
          cell("pendulum x1.1", {"pendulum_hz*=1.1"}),
          cell("Q = 5", {"pendulum_q=5"}),
          cell("Q = 30", {"pendulum_q=30"}),
          cell("a_act x0.95", {"actuator_N_per_V*=0.95"}),
          cell("a_act x1.05", {"actuator_N_per_V*=1.05"}),
          cell("seismic x0.5", {"seismic_velocity_rms_m_s*=0.5"}),
          cell("seismic x2", {"seismic_velocity_rms_m_s*=2"}),
          cell("transmission x0.8", {"trans_gain_V_per_W*=0.8"}),
          cell("transmission x1.2", {"trans_gain_V_per_W*=1.2"}),
          cell("laser x0.7", {"laser_power_W*=0.7"}),
          cell("laser x0.85", {"laser_power_W*=0.85"}),
          cell("laser x1.15", {"laser_power_W*=1.15"}),
          cell("laser x1.3", {"laser_power_W*=1.3"}),
          cell("PDH x0.7", {"pdh_gain_V_per_W*=0.7"}),
          cell("PDH x1.3", {"pdh_gain_V_per_W*=1.3"})};
}

struct RobustnessArgs {
  CampaignArgs common;
  double ratio = 0.1;
  int locks = 100;
  std::string strategy = "guided2,model";
  double max_time_s = 300.0;
  std::vector<std::string> plant;
};

}  // namespace

Command add_robustness_command(CLI::App& app, const CommonOptions& common) {
  auto args = std::make_shared<RobustnessArgs>();
  CLI::App* sub = app.add_subcommand(
      "robustness",
      "lock campaigns on plants set apart from the controller's model (pendulum, Q, actuator, "
      "seismic level, light level)");
  sub->add_option("--strategy", args->strategy, "comma-separated strategies")
      ->capture_default_str();
  sub->add_option("--locks", args->locks, "locks per strategy and plant")
      ->check(CLI::Range(1, 1000000))
      ->capture_default_str();
  sub->add_option("--ratio", args->ratio, "requested terminal speed ratio D = |v_d| / |v0| [1]")
      ->check(CLI::Range(0.0, 1.0))
      ->capture_default_str();
  sub->add_option("--max-time", args->max_time_s, "simulated time limit of one lock [s]")
      ->check(CLI::Range(1.0, 1e5))
      ->capture_default_str();
  sub->add_option("--plant", args->plant,
                  std::string("one plant instead of the default grid: ") + kPlantHelp);
  add_campaign_options(sub, args->common, false);

  auto run = [args, &common]() {
    const auto strategies = parse_strategies(args->strategy);
    std::vector<Cell> cells;
    if (args->plant.empty()) {
      cells = default_cells();
    } else {
      Cell custom{"", {}};
      for (const auto& t : args->plant) custom.changes.push_back(sim::parse_plant_change(t));
      custom.name = sim::describe(custom.changes);
      cells = {Cell{"nominal", {}}, custom};
    }
    // The controller as guidelockd derives it on the nominal plant (configuration file, if any).
    const studies::StudySetup nominal = campaign_setup(common.config_path, args->common);
    std::vector<studies::StudySetup> setups;
    for (const Cell& c : cells) {
      studies::StudySetup s = nominal;
      sim::Plant plant = sim::make_plant(nominal.cavity, c.changes);  // all checked first
      s.cavity = plant.options;
      s.drift = plant.drift;
      setups.push_back(std::move(s));
    }
    nlohmann::json rows = nlohmann::json::array();
    for (std::size_t i = 0; i < cells.size(); ++i) {
      const auto campaigns = run_campaigns<studies::LockTrial>(
          strategies, static_cast<std::size_t>(args->locks), args->common,
          fmt::format("robustness {}", cells[i].name), [&](lock::Strategy st, std::uint64_t seed) {
            return studies::run_lock_trial(
                setups[i], studies::LockOptions{st, args->ratio, args->max_time_s, {}}, seed);
          });
      nlohmann::json changes = nlohmann::json::object();
      for (const sim::PlantChange& c : cells[i].changes) {
        const auto* p = find_param(sim::cavity_params(), c.key);
        changes[c.key] = c.ramp_s > 0.0 ? nlohmann::json(c.text)
                                        : nlohmann::json(get_param(setups[i].cavity, *p));
      }
      nlohmann::json by_strategy = nlohmann::json::object();
      for (const auto& c : campaigns) {
        const auto& s = c.summary;
        by_strategy[std::string(lock::to_string(c.strategy))] = {
            {"locks", s.locks},
            {"n_timeout", s.n_timeout},
            {"first_attempt_fraction", num(s.first_attempt_fraction)},
            {"mean_attempts", num(s.mean_attempts)},
            {"mean_passages", num(s.mean_passages)},
            {"median_time_to_lock_s", num(s.median_time_to_lock_s)},
            {"p95_time_to_lock_s", num(s.p95_time_to_lock_s)},
            {"aborted", aborts_json(s.aborts)},
            {"wall_time_s", c.wall_time_s}};
        if (!args->common.json) {
          std::cout << fmt::format(
              "{:<16} {:<8} first attempt {:5.1f} %, mean attempts {:.2f}, "
              "{} locks ({} timeouts)\n",
              cells[i].name, lock::to_string(c.strategy), 100.0 * s.first_attempt_fraction,
              s.mean_attempts, s.locks, s.n_timeout);
        }
      }
      rows.push_back({{"plant", cells[i].name}, {"changes", changes}, {"strategies", by_strategy}});
    }
    if (args->common.json) {
      nlohmann::json j;
      j["study"] = "robustness";
      j["seed"] = args->common.seed;
      j["ratio"] = args->ratio;
      j["locks_per_strategy"] = args->locks;
      j["max_time_s"] = args->max_time_s;
      j["setup"] = setup_json(nominal);
      j["cells"] = rows;
      std::cout << j.dump(1) << '\n';
    }
    return 0;
  };
  return Command{sub, run};
}

}  // namespace gl::tools
