#include "tools/guidelock-sim/output.hpp"

#include <unistd.h>

#include <cerrno>
#include <cmath>
#include <cstring>
#include <filesystem>
#include <sstream>
#include <stdexcept>

#include "setup/config.hpp"
#include "tools/guidelock-sim/common.hpp"

namespace gl::tools {

// gnuplot writes its PNG to standard output when it cannot open the file: check the path before
// a study runs, without creating anything (an existing file must be writable, or else its
// directory).
const CLI::Validator& writable_file() {
  static const CLI::Validator v(
      [](std::string& path) -> std::string {
        namespace fs = std::filesystem;
        std::error_code ec;
        const fs::path p(path);
        if (fs::exists(p, ec)) {
          if (fs::is_directory(p, ec)) return "cannot write " + path + ": it is a directory";
          if (::access(path.c_str(), W_OK) != 0)
            return "cannot write " + path + ": " + std::strerror(errno);
          return {};
        }
        const fs::path dir = p.has_parent_path() ? p.parent_path() : fs::path(".");
        if (!fs::is_directory(dir, ec))
          return "cannot write " + path + ": no directory " + dir.string();
        if (::access(dir.c_str(), W_OK) != 0)
          return "cannot write " + path + ": " + dir.string() + ": " + std::strerror(errno);
        return {};
      },
      "PNG");
  return v;
}

void add_snapshot_options(CLI::App* sub, studies::StudySnapshots& out) {
  auto* dir = sub->add_option("--snapshots", out.dir,
                              "write a full-rate HDF5 snapshot of the trials' attempts into this "
                              "directory (created if missing), as guidelockd does; plot one with "
                              "plot-snapshot");
  sub->add_option_function<std::string>(
         "--which",
         [&out](const std::string& v) { out.which = *snapshot::parse_attempt_filter(v); },
         "with --snapshots: all attempts, or only the failed ones (default: all)")
      ->check(CLI::IsMember({"all", "failed"}))
      ->needs(dir);
}

void add_campaign_options(CLI::App* sub, CampaignArgs& args, bool draws) {
  sub->add_option("--seed", args.seed, "campaign seed (trial i runs with trial_seed(seed, i))")
      ->capture_default_str();
  sub->add_flag("--json", args.json, "print the full result as JSON (else a short summary)");
  if (draws) {
    sub->add_option("--plot", args.plot_path, "also write a PNG figure (gnuplot)")
        ->check(writable_file());
  }
  sub->add_option("--threads", args.threads,
                  "worker threads, 0 = all cores (results do not "
                  "depend on it)")
      ->check(CLI::Range(0, 1024))
      ->capture_default_str();
  sub->add_option("--calibration", args.calibration,
                  "velocity estimator: fit (gamma and scale fitted on this cavity) or nominal "
                  "(gamma 1.4, scale 1)")
      ->check(CLI::IsMember({"fit", "nominal"}))
      ->capture_default_str();
  sub->add_flag("--no-progress", args.no_progress, "no progress bar on stderr");
}

studies::StudySetup campaign_setup(const setup::Config& config, const CampaignArgs& args) {
  studies::SetupOptions o;
  o.calibration = parse_calibration(args.calibration);
  std::vector<sim::PlantChange> changes;
  for (const auto& t : args.plant) changes.push_back(sim::parse_plant_change(t));
  // The whole guidelockd configuration: the study runs what the daemon would run with it.
  studies::StudySetup s = studies::make_setup(config, o);
  if (!changes.empty()) {
    sim::Plant plant = sim::make_plant(s.cavity, changes);
    s.cavity = plant.options;
    s.drift = plant.drift;
  }
  return s;
}

studies::StudySetup campaign_setup(const std::string& config_path, const CampaignArgs& args) {
  return campaign_setup(read_config_file(config_path), args);
}

void add_plant_option(CLI::App* sub, CampaignArgs& args) {
  sub->add_option("--plant", args.plant, kPlantHelp);
}

nlohmann::json num(double v) {
  return std::isfinite(v) ? nlohmann::json(v) : nlohmann::json(nullptr);
}

nlohmann::json curve_json(const lock::VelocityCurve& c) {
  return {{"c", c.c}, {"t_range", {c.t_lo, c.t_hi}}};
}

nlohmann::json setup_json(const studies::StudySetup& s) {
  const lock::ControllerOptions& c = s.controller.options;
  const sim::CavityOptions& k = s.cavity;
  nlohmann::json j;
  j["calibration"] = {
      {"mode", s.calibration == studies::Calibration::kFit ? "fit" : "nominal"},
      {"gamma", num(c.gamma)},
      {"velocity_scale", num(c.velocity_scale)},
      {"rms_error", num(s.fit.rms_error)},
      {"max_abs_error", num(s.fit.max_abs_error)},
      {"v_min_m_s", s.fit.rows.empty() ? num(NAN) : num(s.fit.rows.front().v_true_m_s)},
      {"v_max_m_s", s.fit.rows.empty() ? num(NAN) : num(s.fit.rows.back().v_true_m_s)}};
  j["controller"] = {{"sample_rate_hz", c.sample_rate_hz},
                     {"output_latency_samples", c.output_latency_samples},
                     {"pdh_gain_V_per_m", c.pdh_gain_V_per_m},
                     {"trans_max_V", c.trans_max_V},
                     {"actuator_gain_m_s2_per_V", c.actuator_gain_m_s2_per_V},
                     {"a_act_m_s2", c.a_act_m_s2},
                     {"pendulum_hz", c.pendulum_hz},
                     {"pendulum_q", c.pendulum_q},
                     {"actuator_pole_hz", c.actuator_pole_hz},
                     {"curve1", curve_json(lock::first_passage_curve(c))},
                     {"curve2", curve_json(lock::second_passage_curve(c))},
                     {"max_speed_m_s", c.max_speed_m_s},
                     {"max_sequence_s", c.max_sequence_s},
                     {"engage_threshold", c.engage_threshold},
                     {"success_threshold", c.success_threshold},
                     {"success_time_s", c.success_time_s},
                     {"catch_timeout_s", c.catch_timeout_s}};
  j["servo"] = {{"ugf_hz", s.controller.servo.options.ugf_hz},
                {"phase_margin_deg", s.controller.servo.options.phase_margin_deg},
                {"output_limit_V", s.controller.servo.options.output_limit_V},
                {"designed_ugf_hz", num(s.controller.servo.ugf_hz)},
                {"designed_phase_margin_deg", num(s.controller.servo.phase_margin_deg)}};
  j["cavity"] = {{"length_m", k.length_m},
                 {"finesse", k.finesse},
                 {"wavelength_m", k.wavelength_m},
                 {"seismic_velocity_rms_m_s", k.seismic_velocity_rms_m_s},
                 {"reference_cavity_level", k.reference_cavity_level},
                 {"coil_driver_pole_hz", k.coil_driver_pole_hz}};
  j["loop"] = {{"block_size", s.loop.block_size}};
  return j;
}

nlohmann::json aborts_json(const studies::AbortCounts& a) {
  nlohmann::json j = nlohmann::json::object();
  for (std::size_t i = 0; i < a.size(); ++i) {
    if (a[i] > 0) j[std::string(lock::to_string(static_cast<lock::AbortReason>(i)))] = a[i];
  }
  return j;
}

std::vector<lock::Strategy> parse_strategies(const std::string& list) {
  std::vector<lock::Strategy> out;
  std::stringstream ss(list);
  std::string item;
  while (std::getline(ss, item, ',')) {
    const auto s = lock::parse_strategy(item);
    if (!s) {
      throw std::invalid_argument("--strategy: \"" + item +
                                  "\" is not a strategy; valid: none, guided1, guided2, model");
    }
    out.push_back(*s);
  }
  if (out.empty()) throw std::invalid_argument("--strategy: empty list");
  return out;
}

studies::Calibration parse_calibration(const std::string& name) {
  if (name == "fit") return studies::Calibration::kFit;
  if (name == "nominal") return studies::Calibration::kNominal;
  throw std::invalid_argument("--calibration: \"" + name + "\" is not valid; valid: fit, nominal");
}

std::string png_preamble(const std::string& path, int width, int height) {
  std::ostringstream s;
  s << "set terminal pngcairo size " << width << "," << height
    << " enhanced font 'Sans,11'\nset output '" << path << "'\nset grid\n";
  return s.str();
}

double seconds_since(std::chrono::steady_clock::time_point t0) {
  return std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
}

}  // namespace gl::tools
