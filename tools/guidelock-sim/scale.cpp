// `guidelock-sim scale`: the detectors' scale as the controller tracks it (studies/scale_study.hpp,
// docs/method.md Section 13): the single-passage errors of T_max and H by speed, the tracked
// values against the truth, and with --step the time the tracking takes to follow a change.
#include <algorithm>
#include <cmath>
#include <cstdlib>
#include <iostream>
#include <memory>
#include <stdexcept>

#include <fmt/format.h>
#include <nlohmann/json.hpp>

#include "params/param_table.hpp"
#include "studies/scale_study.hpp"
#include "tools/guidelock-sim/commands.hpp"
#include "tools/guidelock-sim/common.hpp"
#include "tools/guidelock-sim/output.hpp"

namespace gl::tools {
namespace {

struct ScaleArgs {
  CampaignArgs common;
  double duration_s = 60.0;
  std::string step;  // KEY*=FACTOR@T
};

struct Bin {
  double lo, hi;  // [um/s]
  std::vector<double> t, h;
};

nlohmann::json stats(const std::vector<double>& e) {
  std::size_t n = 0;
  double s = 0.0, ss = 0.0, worst = 0.0;
  for (double x : e) {
    if (!std::isfinite(x)) continue;
    ++n;
    s += x;
    ss += x * x;
    worst = std::max(worst, std::fabs(x));
  }
  if (n == 0) return {{"n", 0}};
  const double mean = s / static_cast<double>(n);
  return {{"n", n},
          {"mean", mean},
          {"rms", std::sqrt(ss / static_cast<double>(n))},
          {"max_abs", worst}};
}

}  // namespace

Command add_scale_command(CLI::App& app, const CommonOptions& common) {
  auto args = std::make_shared<ScaleArgs>();
  CLI::App* sub = app.add_subcommand(
      "scale",
      "the detectors' scale as the controller tracks it: single-passage errors of T_max and H, "
      "the tracked values against the truth, the time to follow a step");
  sub->add_option("--duration", args->duration_s, "simulated time [s]")
      ->check(CLI::Range(1.0, 1e5))
      ->capture_default_str();
  sub->add_option("--step", args->step,
                  "a step of the light level: KEY*=FACTOR@T (a [sim] key that drifts, e.g. "
                  "laser_power_W*=0.8@30), held at its start value until T s, then changed "
                  "within 1 ms");
  add_plant_option(sub, args->common);
  add_campaign_options(sub, args->common, false);

  auto run = [args, &common]() {
    studies::StudySetup s = campaign_setup(common.config_path, args->common);
    studies::ScaleStudyOptions o;
    o.duration_s = args->duration_s;
    if (!args->step.empty()) {
      const sim::PlantChange c = [&] {
        try {
          return sim::parse_plant_change(args->step);
        } catch (const std::invalid_argument& e) {  // said of --step, not --plant
          const std::string what = e.what();
          throw std::invalid_argument(what.rfind("--plant", 0) == 0 ? "--step" + what.substr(7)
                                                                    : what);
        }
      }();
      if (!(c.ramp_s > 0.0)) {
        throw std::invalid_argument(
            fmt::format("--step '{}': give the time of the step as @T (seconds)", args->step));
      }
      // Held at the plant's start value until T, then to FACTOR within a millisecond.
      const auto* p = find_param(sim::cavity_params(), c.key);
      std::vector<sim::PlantChange> changes;
      for (const auto& t : args->common.plant) changes.push_back(sim::parse_plant_change(t));
      sim::PlantChange hold{c.key, get_param(s.cavity, *p), false, c.ramp_s, c.text};
      sim::PlantChange step{c.key, c.value, c.relative, 1e-3, c.text};
      changes.push_back(hold);
      changes.push_back(step);
      const studies::StudySetup nominal = campaign_setup(common.config_path, CampaignArgs{});
      const sim::Plant plant = sim::make_plant(nominal.cavity, changes);
      s.cavity = plant.options;
      s.drift = plant.drift;
      o.change_at_s = c.ramp_s;
    }
    const studies::ScaleStudyResult r = studies::scale_study(s, o, args->common.seed);
    std::vector<Bin> bins = {{0, 1, {}, {}},  {1, 2, {}, {}},   {2, 5, {}, {}},
                             {5, 10, {}, {}}, {10, 30, {}, {}}, {30, 1e9, {}, {}}};
    for (const auto& p : r.passages) {
      const double v = p.speed_m_s * 1e6;
      for (auto& b : bins) {
        if (v >= b.lo && v < b.hi) {
          b.t.push_back(p.trans_max_error);
          b.h.push_back(p.pdh_gain_error);
        }
      }
    }
    nlohmann::json by_speed = nlohmann::json::array();
    for (const auto& b : bins) {
      by_speed.push_back({{"speed_um_s", {b.lo, b.hi < 1e8 ? nlohmann::json(b.hi) : nullptr}},
                          {"trans_max_error", stats(b.t)},
                          {"pdh_gain_error", stats(b.h)}});
    }
    // The tracked values after the first second (the first passages' prior has gone) and away
    // from the step's settling.
    std::vector<double> te, he, toe, poe;
    for (const auto& p : r.track) {
      if (p.t_s < 1.0) continue;
      if (o.change_at_s >= 0.0 && p.t_s >= o.change_at_s && p.t_s < o.change_at_s + 1.0) continue;
      te.push_back(p.trans_max_V / p.trans_max_truth_V - 1.0);
      he.push_back(p.pdh_gain_V_per_m / p.pdh_gain_truth_V_per_m - 1.0);
      toe.push_back(p.trans_offset_V - p.trans_offset_truth_V);
      poe.push_back(p.pdh_offset_V - p.pdh_offset_truth_V);
    }
    nlohmann::json j;
    j["study"] = "scale";
    j["seed"] = args->common.seed;
    j["duration_s"] = args->duration_s;
    j["plant"] = args->common.plant;
    j["step"] = args->step.empty() ? nlohmann::json(nullptr) : nlohmann::json(args->step);
    j["passages"] = r.passages.size();
    j["refused"] = r.refused;
    j["passage_errors_by_speed"] = by_speed;
    j["tracked"] = {{"trans_max_error", stats(te)},
                    {"pdh_gain_error", stats(he)},
                    {"trans_offset_error_V", stats(toe)},
                    {"pdh_offset_error_V", stats(poe)}};
    if (o.change_at_s >= 0.0) {
      j["settle_s"] = {{"trans_max_1pc", num(r.trans_max_settle_1pc_s)},
                       {"trans_max_0.1pc", num(r.trans_max_settle_01pc_s)},
                       {"pdh_gain_1pc", num(r.pdh_gain_settle_1pc_s)},
                       {"pdh_gain_0.3pc", num(r.pdh_gain_settle_03pc_s)}};
    }
    if (args->common.json) {
      std::cout << j.dump(1) << '\n';
      return 0;
    }
    std::cout << fmt::format("{} passages in {:g} s (seed {}), {} measurements refused\n",
                             r.passages.size(), args->duration_s, args->common.seed, r.refused);
    std::cout << "one passage's own estimate against the truth, by its speed:\n";
    for (const auto& b : by_speed) {
      const auto& t = b["trans_max_error"];
      const auto& h = b["pdh_gain_error"];
      if (t["n"].get<std::size_t>() == 0) continue;
      std::cout << fmt::format(
          "  {:>5} um/s: {:5} passages, T_max rms {:.3f} %, H rms {}\n", b["speed_um_s"].dump(),
          t["n"].get<std::size_t>(), 100.0 * t["rms"].get<double>(),
          h["n"].get<std::size_t>() > 0 ? fmt::format("{:.3f} %", 100.0 * h["rms"].get<double>())
                                        : std::string("-"));
    }
    const auto& tt = j["tracked"]["trans_max_error"];
    const auto& th = j["tracked"]["pdh_gain_error"];
    if (tt["n"].get<std::size_t>() > 0) {
      std::cout << fmt::format(
          "tracked: T_max rms {:.4f} % (largest {:.4f} %), H rms {:.3f} % (largest {:.3f} %)\n",
          100.0 * tt["rms"].get<double>(), 100.0 * tt["max_abs"].get<double>(),
          100.0 * th["rms"].get<double>(), 100.0 * th["max_abs"].get<double>());
    }
    if (j.contains("settle_s")) {
      const auto f = [](const nlohmann::json& v) {
        return v.is_null() ? std::string("never") : fmt::format("{:.2f} s", v.get<double>());
      };
      const auto& st = j["settle_s"];
      std::cout << fmt::format(
          "after the step: T_max within 1 % after {}, 0.1 % after {}; H within 1 % after {}, "
          "0.3 % after {}\n",
          f(st["trans_max_1pc"]), f(st["trans_max_0.1pc"]), f(st["pdh_gain_1pc"]),
          f(st["pdh_gain_0.3pc"]));
    }
    return 0;
  };
  return Command{sub, run};
}

Command add_loop_gain_command(CLI::App& app, const CommonOptions& common) {
  struct Args {
    CampaignArgs common;
    std::string factors = "0.7,0.85,1,1.15,1.3";
    double locked_s = 4.0;
  };
  auto args = std::make_shared<Args>();
  CLI::App* sub = app.add_subcommand(
      "loop-gain",
      "the servo's unity gain frequency on plants whose PDH gain H differs from the configured "
      "one, the detectors' scale tracked and as configured");
  sub->add_option("--factors", args->factors,
                  "comma-separated factors of [sim] pdh_gain_V_per_W (the plant's H)")
      ->capture_default_str();
  sub->add_option("--locked", args->locked_s, "time held locked before the reading [s]")
      ->check(CLI::Range(1.5, 600.0))
      ->capture_default_str();
  add_campaign_options(sub, args->common, false);
  auto run = [args, &common]() {
    std::vector<double> factors;
    for (std::size_t at = 0; at <= args->factors.size();) {
      const std::size_t comma = std::min(args->factors.find(',', at), args->factors.size());
      const std::string f = args->factors.substr(at, comma - at);
      char* end = nullptr;
      const double v = std::strtod(f.c_str(), &end);
      if (f.empty() || *end != '\0' || !(v > 0.0)) {
        throw std::invalid_argument(
            fmt::format("--factors: '{}' is not a positive number (e.g. 0.7,1,1.3)", f));
      }
      factors.push_back(v);
      at = comma + 1;
    }
    const studies::StudySetup nominal = campaign_setup(common.config_path, args->common);
    nlohmann::json rows = nlohmann::json::array();
    for (const double f : factors) {
      nlohmann::json row = {{"pdh_gain_factor", f}};
      for (const bool tracked : {true, false}) {
        studies::StudySetup s = nominal;
        const sim::Plant plant = sim::make_plant(
            nominal.cavity, {sim::parse_plant_change(fmt::format("pdh_gain_V_per_W*={:g}", f))});
        s.cavity = plant.options;
        s.controller.options.track_scale = tracked;
        const studies::LoopGainResult r =
            studies::loop_gain_study(s, args->locked_s, args->common.seed);
        row[tracked ? "tracked" : "as_configured"] = {
            {"locked", r.locked},
            {"loop_gain_at_line", num(r.loop_gain_at_line)},
            {"line_hz", r.line_hz},
            {"ugf_hz", num(r.ugf_hz)},
            {"ugf_error", num(r.ugf_hz / r.design_ugf_hz - 1.0)},
            {"design_ugf_hz", r.design_ugf_hz},
            {"pdh_gain_error", num(r.pdh_gain_tracked_V_per_m / r.pdh_gain_truth_V_per_m - 1.0)},
            {"actuator_ratio", r.actuator_ratio},
            {"lines", r.lines}};
        if (!args->common.json) {
          std::cout << fmt::format(
              "H x{:<5g} {:<14} {}: |G| {:.3f} at {:.0f} Hz, unity gain at {:.1f} Hz ({:+.1f} % "
              "from the design's {:.1f} Hz)\n",
              f, tracked ? "tracked" : "as configured", r.locked ? "locked" : "NOT LOCKED",
              r.loop_gain_at_line, r.line_hz, r.ugf_hz, 100.0 * (r.ugf_hz / r.design_ugf_hz - 1.0),
              r.design_ugf_hz);
        }
      }
      rows.push_back(row);
    }
    if (args->common.json) {
      nlohmann::json j;
      j["study"] = "loop-gain";
      j["seed"] = args->common.seed;
      j["locked_s"] = args->locked_s;
      j["rows"] = rows;
      std::cout << j.dump(1) << '\n';
    }
    return 0;
  };
  return Command{sub, run};
}

}  // namespace gl::tools
