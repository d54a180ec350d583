// See plant.hpp.
#include "sim/plant.hpp"

#include <algorithm>
#include <cerrno>
#include <cmath>
#include <cstdlib>
#include <map>
#include <set>
#include <span>
#include <stdexcept>

#include <fmt/format.h>

#include "params/param_table.hpp"
#include "params/suggest.hpp"

namespace gl::sim {
namespace {

double LightLevel::*drift_field(std::string_view key) noexcept {
  if (key == "laser_power_W") return &LightLevel::laser_power_W;
  if (key == "trans_gain_V_per_W") return &LightLevel::trans_gain_V_per_W;
  if (key == "pdh_gain_V_per_W") return &LightLevel::pdh_gain_V_per_W;
  if (key == "trans_offset_V") return &LightLevel::trans_offset_V;
  if (key == "pdh_offset_V") return &LightLevel::pdh_offset_V;
  return nullptr;
}

std::string joined(std::span<const std::string_view> names) {
  std::string out;
  for (const auto n : names) out += (out.empty() ? "" : ", ") + std::string(n);
  return out;
}

bool parse_number(std::string_view text, double& out) {
  const std::string s(text);
  char* end = nullptr;
  errno = 0;
  out = std::strtod(s.c_str(), &end);
  return !s.empty() && end == s.c_str() + s.size() && errno == 0 && std::isfinite(out);
}

// Sets one [sim] key of `o` to `value`; throws naming the change.
void set_key(CavityOptions& o, const PlantChange& c, double value) {
  const auto* p = find_param(cavity_params(), c.key);
  if (auto e = set_param(o, *p, value)) {
    throw std::invalid_argument(fmt::format("--plant '{}': {}: {}", c.text, e->key, e->message));
  }
}

}  // namespace

PlantChange parse_plant_change(std::string_view text) {
  PlantChange c;
  c.text = std::string(text);
  const auto eq = text.find('=');
  if (eq == std::string_view::npos || eq == 0) {
    throw std::invalid_argument(fmt::format(
        "--plant '{}': expected KEY=VALUE or KEY*=FACTOR with a [sim] key, optionally with "
        "@SECONDS (a ramp to it over that long)",
        text));
  }
  c.relative = text[eq - 1] == '*';
  c.key = std::string(text.substr(0, c.relative ? eq - 1 : eq));
  if (find_param(cavity_params(), c.key) == nullptr) {
    std::vector<std::string_view> names;
    for (const auto& p : cavity_params()) names.push_back(p.key);
    const std::string near = params::did_you_mean(c.key, names);
    throw std::invalid_argument(fmt::format("--plant '{}': '{}' is not a [sim] key{}{}", text,
                                            c.key, near,
                                            near.empty() ? "; valid: " + joined(names) : ""));
  }
  std::string_view number = text.substr(eq + 1);
  if (const auto at = number.find('@'); at != std::string_view::npos) {
    const std::string_view ramp = number.substr(at + 1);
    number = number.substr(0, at);
    if (!parse_number(ramp, c.ramp_s) || !(c.ramp_s > 0.0)) {
      throw std::invalid_argument(fmt::format(
          "--plant '{}': '{}' after @ is not a ramp duration; it must be a number of seconds "
          "above 0",
          text, ramp));
    }
    if (drift_field(c.key) == nullptr) {
      throw std::invalid_argument(
          fmt::format("--plant '{}': '{}' cannot drift while the cavity runs; the keys that can "
                      "(@SECONDS): {}",
                      text, c.key, joined(kDriftKeys)));
    }
  }
  if (!parse_number(number, c.value)) {
    throw std::invalid_argument(fmt::format("--plant '{}': '{}' is not a number", text, number));
  }
  return c;
}

LightLevel PlantDrift::at(double t_s) const noexcept {
  LightLevel l = start_;
  for (const Ramp& r : ramps_) {
    if (t_s <= r.t0_s) continue;  // not started (its field holds the previous ramp's end)
    const double f = t_s >= r.t1_s ? 1.0 : (t_s - r.t0_s) / (r.t1_s - r.t0_s);
    l.*r.field = r.from + f * (r.to - r.from);
  }
  return l;
}

double PlantDrift::end_s() const noexcept {
  double end = 0.0;
  for (const Ramp& r : ramps_) end = std::max(end, r.t1_s);
  return end;
}

Plant make_plant(const CavityOptions& nominal, const std::vector<PlantChange>& changes) {
  Plant plant;
  plant.options = nominal;
  const auto target = [&](const PlantChange& c) {
    const auto* p = find_param(cavity_params(), c.key);
    return c.relative ? get_param(nominal, *p) * c.value : c.value;
  };
  for (const PlantChange& c : changes) {
    if (c.ramp_s == 0.0) set_key(plant.options, c, target(c));
  }
  {
    const ConfigErrors errors = validate(plant.options);
    if (!errors.empty()) {
      throw std::invalid_argument(
          fmt::format("plant '{}': {}", describe(changes), join_errors(errors)));
    }
  }
  const LightLevel start = light_level_of(plant.options);
  std::vector<PlantDrift::Ramp> ramps;
  std::map<std::string, double> end_of;  // each drifting key's last ramp: its end time
  LightLevel level = start;
  for (const PlantChange& c : changes) {
    if (c.ramp_s == 0.0) continue;
    double LightLevel::*field = drift_field(c.key);
    PlantDrift::Ramp r;
    r.field = field;
    r.t0_s = end_of[c.key];
    r.t1_s = r.t0_s + c.ramp_s;
    r.from = level.*field;
    r.to = target(c);
    level.*field = r.to;
    end_of[c.key] = r.t1_s;
    ramps.push_back(r);
  }
  plant.drift = PlantDrift(start, std::move(ramps));
  const PlantDrift& d = plant.drift;
  // The plant must pass the [sim] checks all along: at the ends and middles of every ramp (a
  // product of two keys ramping at once, the transmission's power times its gain, peaks at
  // neither end only when they ramp in opposite directions, which the middles catch).
  std::set<double> times = {0.0};
  for (const auto& r : d.ramps()) {
    times.insert(r.t1_s);
    times.insert(0.5 * (r.t0_s + r.t1_s));
  }
  for (const double t : times) {
    const LightLevel l = d.at(t);
    CavityOptions o = plant.options;
    o.laser_power_W = l.laser_power_W;
    o.trans_gain_V_per_W = l.trans_gain_V_per_W;
    o.pdh_gain_V_per_W = l.pdh_gain_V_per_W;
    o.trans_offset_V = l.trans_offset_V;
    o.pdh_offset_V = l.pdh_offset_V;
    const ConfigErrors errors = validate(o);
    if (!errors.empty()) {
      throw std::invalid_argument(fmt::format("plant '{}' at {:g} s of its drift: {}",
                                              describe(changes), t, join_errors(errors)));
    }
  }
  return plant;
}

std::string describe(const std::vector<PlantChange>& changes) {
  std::string out;
  for (const auto& c : changes) out += (out.empty() ? "" : ", ") + c.text;
  return out;
}

}  // namespace gl::sim
