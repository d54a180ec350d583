// A simulated plant set apart from the configuration the controller was derived from: [sim]
// changes given as `KEY=VALUE` or `KEY*=FACTOR`, and light levels that drift while it runs
// (`KEY*=FACTOR@SECONDS`: linearly to that factor over that many seconds). The studies
// (`guidelock-sim lock|decel|robustness --plant`), guidelockd's sim backend (`--plant`) and the
// bridge emulator (`--plant`) read the same syntax.
//
// A change without `@` applies from the start, to any [sim] key. A change with `@` is a ramp:
// it starts from the key's value when the previous ramp of the same key ends (the start of the
// run, with the changes without `@` applied, for its first), so repeated ramps of one key chain:
// `laser_power_W*=0.7@600 laser_power_W*=1.2@600` goes from x1 to x0.7 in ten minutes, then on
// to x1.2 in ten more, and stays there. FACTOR is relative to the nominal value, never to the
// previous ramp's. Only the light level and the detectors can drift while the cavity runs
// (kDriftKeys): the rest of the plant is built once.
//
// Parsing and make_plant() are setup-time code (allocate, throw std::invalid_argument naming
// what was wrong and what is valid); PlantDrift::at() is real-time safe.
#pragma once

#include <array>
#include <string>
#include <string_view>
#include <utility>
#include <vector>

#include "sim/cavity.hpp"
#include "sim/cavity_options.hpp"

namespace gl::sim {

// The [sim] keys a ramp may drive: LightLevel's fields.
inline constexpr std::array<std::string_view, 5> kDriftKeys = {
    "laser_power_W", "trans_gain_V_per_W", "pdh_gain_V_per_W", "trans_offset_V", "pdh_offset_V"};

struct PlantChange {
  std::string key;        // a [sim] key
  double value = 0.0;     // the value, or the factor of the nominal value (relative)
  bool relative = false;  // KEY*=FACTOR
  double ramp_s = 0.0;    // > 0: reached linearly over this long (KEY...@SECONDS); 0: at once
  std::string text;       // as given, for messages
};

// "KEY=VALUE", "KEY*=FACTOR", either with "@SECONDS". Throws std::invalid_argument naming the
// text, what is wrong with it, and (for an unknown key) the nearest keys.
PlantChange parse_plant_change(std::string_view text);

// The light level over time: per drifting key, its ramps end to end. at(t) is piecewise linear
// in t [s since the run started], constant after the last ramp. Real-time safe.
class PlantDrift {
 public:
  struct Ramp {
    double LightLevel::*field = nullptr;
    double t0_s = 0.0, t1_s = 0.0;  // the ramp runs over [t0, t1]
    double from = 0.0, to = 0.0;
  };
  PlantDrift() = default;
  PlantDrift(const LightLevel& start, std::vector<Ramp> ramps)
      : start_(start), ramps_(std::move(ramps)) {}
  bool empty() const noexcept { return ramps_.empty(); }
  LightLevel at(double t_s) const noexcept;
  double end_s() const noexcept;  // when the last ramp ends
  const LightLevel& start() const noexcept { return start_; }
  const std::vector<Ramp>& ramps() const noexcept { return ramps_; }

 private:
  LightLevel start_{};
  std::vector<Ramp> ramps_;  // in order of start within each field
};

// The plant a run meets: its options at the start (the nominal with every change without `@`)
// and the drift of its light level.
struct Plant {
  CavityOptions options;
  PlantDrift drift;
};

// Applies `changes` to `nominal`. Throws std::invalid_argument naming the change when a ramp
// drives a key that cannot drift, or when the plant at the start, or at any end of a ramp,
// fails the [sim] checks (validate()).
Plant make_plant(const CavityOptions& nominal, const std::vector<PlantChange>& changes);

// The changes as given, joined with ", " (a study's cell name).
std::string describe(const std::vector<PlantChange>& changes);

}  // namespace gl::sim
