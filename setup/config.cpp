#include "setup/config.hpp"

#include <algorithm>
#include <array>
#include <filesystem>
#include <numbers>
#include <stdexcept>

#include <fmt/format.h>

#include "idl/security.hpp"
#include "params/toml_loader.hpp"
#include "rt/loop.hpp"
#include "rt/sim/sim_backend.hpp"
#include "setup/velocity_calibration.hpp"
#include "sim/cavity.hpp"

namespace gl::setup {
namespace {
// The speed range of the estimator calibration on the simulated backend.
constexpr double kCalibrationMin_m_s = 0.5e-6;
constexpr double kCalibrationMax_m_s = 10e-6;
constexpr int kCalibrationSpeeds = 16;

constexpr std::array<std::string_view, 6> kSections = {"daemon", "loop", "lock",
                                                       "servo",  "sim",  "dsk"};

// The [dds] section of the configuration file (`node`; `file` is its path, against whose
// directory relative paths are resolved):
//   security = false | true       DDS Security (authentication, access control, encryption)
//   secure_dir = "DIR"            a guidelock-pki role directory: sets the six files below
//   identity_ca, certificate, private_key, permissions_ca, governance, permissions = "PATH"
//                                 each file individually (overrides secure_dir's)
// Problems are appended to `errors` keyed "dds.KEY". The files themselves are checked by
// check_dds_security() (or dds::verify_security_files).
void load_dds_section(const toml::node& node, const std::string& file, dds::SecurityOptions& out,
                      ConfigErrors& errors) {
  const toml::table* t = node.as_table();
  if (t == nullptr) {
    errors.push_back({"dds", "must be a table ([dds])"});
    return;
  }
  const std::filesystem::path base = std::filesystem::path(file).parent_path();
  const auto resolve = [&](const std::string& p) {
    const std::filesystem::path path(p);
    return (path.is_absolute() || base.empty() ? path : base / path).string();
  };
  std::string valid = "security, secure_dir";
  for (const auto& r : dds::kSecurityFileRoles) valid += std::string(", ") + r.key;
  dds::SecurityOptions o = out;
  dds::SecurityFiles given;
  const std::size_t before = errors.size();
  for (auto&& [k, v] : *t) {
    const std::string key = "dds." + std::string(k.str());
    if (k.str() == "security") {
      if (const auto* b = v.as_boolean()) {
        o.enabled = b->get();
      } else {
        errors.push_back({key, "wrong type: expected true or false"});
      }
      continue;
    }
    const bool is_dir = k.str() == "secure_dir";
    std::string* slot = is_dir ? nullptr : dds::security_file(given, k.str());
    if (!is_dir && slot == nullptr) {
      std::vector<std::string_view> names = {"security", "secure_dir"};
      for (const auto& r : dds::kSecurityFileRoles) names.push_back(r.key);
      errors.push_back({key, "unknown key" + params::did_you_mean(k.str(), names) +
                                 "; valid keys of [dds]: " + valid});
      continue;
    }
    const auto* str = v.as_string();
    if (str == nullptr || str->get().empty()) {
      errors.push_back({key, "wrong type: expected a non-empty path (a string)"});
      continue;
    }
    if (is_dir) {
      o.files = dds::security_files_in(resolve(str->get()));
    } else {
      *slot = resolve(str->get());
    }
  }
  for (const auto& r : dds::kSecurityFileRoles) {
    if (!(given.*r.member).empty()) o.files.*r.member = given.*r.member;
    if (o.enabled && (o.files.*r.member).empty()) {
      errors.push_back({std::string("dds.") + r.key,
                        "required when dds.security = true (set it, or dds.secure_dir to a "
                        "guidelock-pki role directory)"});
    }
  }
  if (errors.size() == before) out = o;
}

}  // namespace

void load_config(const toml::table& root, Config& c, ConfigErrors& errors) {
  for (auto&& [k, v] : root) {
    if (std::find(kSections.begin(), kSections.end(), k.str()) == kSections.end()) {
      std::vector<std::string_view> names(kSections.begin(), kSections.end());
      names.push_back("dds");
      errors.push_back({std::string(k.str()),
                        fmt::format("unknown section{}{}; valid sections: [daemon], [loop], "
                                    "[lock], [servo], [sim], [dsk], [dds]",
                                    params::detail::at(v), params::did_you_mean(k.str(), names))});
    }
  }
  c.warnings.clear();
  auto& w = c.warnings;
  params::load_section(root, "daemon", c.daemon, daemon_params(), errors, w);
  params::load_section(root, "loop", c.loop, rt::loop_params(), errors, w);
  params::load_section(root, "lock", c.lock, lock::controller_params(), errors, w);
  params::load_section(root, "servo", c.servo, lock::servo_params(), errors, w);
  params::load_section(root, "sim", c.sim, sim::cavity_params(), errors, w);
  params::load_section(root, "dsk", c.dsk, rt::dsk_params(), errors, w);
  c.lock_keys_given.clear();
  if (const toml::table* t = root.get_as<toml::table>("lock")) {
    for (auto&& [k, v] : *t) {
      const auto* row = find_row(lock::controller_params(), k.str());
      c.lock_keys_given.emplace_back(row != nullptr ? row->key : k.str());
    }
  }
}

ConfigErrors load_config_file(const std::string& path, Config& c) {
  ConfigErrors errors;
  toml::table root;
  try {
    root = params::parse_file(path);
  } catch (const ConfigException& e) {
    // Keyed by the file, the position in words ("line 3, column 7: ...").
    return e.errors();
  }
  // [dds] names files relative to the configuration file, so it is read here, not in
  // load_config() (load_dds_section above).
  if (const toml::node* dds = root.get("dds")) {
    load_dds_section(*dds, path, c.dds_security, errors);
    root.erase("dds");
  }
  load_config(root, c, errors);
  return errors;
}

std::span<const SimToLock> copied_from_sim() noexcept {
  using S = sim::CavityOptions;
  using L = lock::ControllerOptions;
  static constexpr SimToLock kCopied[] = {
      {"coil_driver_pole_hz", "actuator_pole_hz", &S::coil_driver_pole_hz, &L::actuator_pole_hz},
      {"pendulum_hz", "pendulum_hz", &S::pendulum_hz, &L::pendulum_hz},
      {"pendulum_q", "pendulum_q", &S::pendulum_q, &L::pendulum_q},
  };
  return kCopied;
}

void derive_from_backend(Config& c, const rt::Backend& backend) {
  // Each value filled in is recorded with how it was found (Config::lock_sources).
  const auto fill = [&c](std::string_view key, const char* how, auto& field, auto value) {
    if (c.lock_key_given(key)) return;
    field = value;
    c.lock_sources[std::string(key)] = how;
  };
  const rt::BackendInfo info = backend.info();
  fill("sample_rate_hz", "derived", c.lock.sample_rate_hz, info.sample_rate_hz);
  fill("output_latency_samples", "derived", c.lock.output_latency_samples,
       rt::required_output_latency(c.loop, info));
  // The simulated cavity's calibration follows from [sim], analytically; on hardware it is
  // measured and written into [lock]. It is the configured plant's, not the running one's: a
  // backend may run a plant set apart from [sim] (`--plant`), which the controller does not know.
  if (backend.simulated_cavity() != nullptr) {
    const sim::Cavity configured(c.sim, static_cast<std::uint64_t>(c.daemon.seed));
    const sim::Cavity* cavity = &configured;
    fill("pdh_gain_V_per_m", "derived", c.lock.pdh_gain_V_per_m,
         cavity->analytic_pdh_gain_V_per_m());
    fill("trans_max_V", "derived", c.lock.trans_max_V, cavity->analytic_trans_max_V());
    fill("actuator_gain_m_s2_per_V", "derived", c.lock.actuator_gain_m_s2_per_V,
         c.sim.actuator_N_per_V / c.sim.mirror_mass_kg);
    // The servo's plant model: the cavity pole from the amplitude storage time, the coil driver.
    fill("cavity_pole_hz", "derived", c.lock.cavity_pole_hz,
         1.0 / (2.0 * std::numbers::pi * cavity->storage_time_s()));
    // The coil driver and the suspension (for the model strategy's plan): [sim]'s own values,
    // one quantity with one range in both tables (copied_from_sim).
    for (const SimToLock& k : copied_from_sim())
      fill(k.lock_key, "derived", c.lock.*k.lock, c.sim.*k.sim);
    // The calibrations below run the controller's own passage detector on the cavity: options
    // it cannot run with would be reported as a failed sweep, blaming the backend. Refused
    // first, by their own keys.
    if (ConfigErrors invalid = lock::validate_all(c.lock, c.servo); !invalid.empty()) {
      // With every other section's errors (the lock's among them), as a clean start lists them.
      ConfigErrors all = validate_config(c, info);
      throw ConfigException(all.empty() ? std::move(invalid) : std::move(all));
    }
    // The velocity estimator's gamma and scale, as `guidelock-sim calibrate-velocity` would
    // fit them for this cavity (constant-speed passages, 0.5-10 um/s), unless [lock] sets them.
    if (!c.lock_key_given("gamma") && !c.lock_key_given("velocity_scale")) {
      const setup::VelocityFit fit = setup::calibrate_velocity(
          c.sim, c.lock, kCalibrationMin_m_s, kCalibrationMax_m_s, kCalibrationSpeeds,
          static_cast<std::uint64_t>(c.daemon.seed) + 1);
      fill("gamma", "calibrated", c.lock.gamma, fit.gamma);
      fill("velocity_scale", "calibrated", c.lock.velocity_scale, fit.scale);
      if (!c.lock_key_given("crossing_lag_s") && !c.lock_key_given("crossing_lag_slope_s")) {
        fill("crossing_lag_s", "calibrated", c.lock.crossing_lag_s, fit.crossing_lag_s);
        fill("crossing_lag_slope_s", "calibrated", c.lock.crossing_lag_slope_s,
             fit.crossing_lag_slope_s);
      }
      c.velocity_calibrated = true;
      c.velocity_calibration_rms = fit.rms_error;
    }
    double curve_error = 0.0;  // the larger of the fitted curves' largest residuals
    // The model strategy's curves, for passages under the force the controller applies at them
    // (setup::first_passage_force, second_passage_force), unless [lock] gives one of their keys.
    const auto fit_curve = [&](const char* prefix, setup::PassageForce force, auto set) {
      std::vector<std::string> keys;
      for (int k = 0; k < lock::VelocityCurve::kTerms; ++k) {
        keys.push_back(fmt::format("{}_c{}", prefix, k));
      }
      for (const char* end : {"_t_lo", "_t_hi"}) keys.push_back(std::string(prefix) + end);
      for (const auto& key : keys) {
        if (c.lock_key_given(key)) return;
      }
      const setup::VelocityCurveFit f = setup::calibrate_velocity_curve(
          c.sim, c.lock, setup::kCurveMin_m_s, setup::kCurveMax_m_s, setup::kCurveSpeeds,
          static_cast<std::uint64_t>(c.daemon.seed) + 2, force);
      set(c.lock, f.curve);
      for (const auto& key : keys) c.lock_sources[key] = "calibrated";
      curve_error = std::max(curve_error, f.max_abs_error);
    };
    fit_curve("curve1", setup::first_passage_force(c.lock), lock::set_first_passage_curve);
    fit_curve("curve2", setup::second_passage_force(c.lock), lock::set_second_passage_curve);
    // The error the gain measurement weighs one velocity estimate with: the curves' own.
    if (curve_error > 0.0) {
      fill("velocity_error", "calibrated", c.lock.velocity_error,
           std::clamp(curve_error, 1e-4, 0.2));
    }
    // The rise curves, which let passages measure T_max and H whatever the light level
    // (docs/method.md, Section 13), unless [lock] gives one of their keys.
    {
      std::vector<std::string> keys;
      for (const char* kind : {"ratio", "speed"}) {
        for (int k = 0; k < lock::RiseCurve::kTerms; ++k) {
          keys.push_back(fmt::format("rise_{}_c{}", kind, k));
        }
      }
      keys.push_back("rise_u_lo");
      keys.push_back("rise_u_hi");
      bool given = false;
      for (const auto& key : keys) given = given || c.lock_key_given(key);
      if (!given) {
        const setup::RiseCurveFit f = setup::calibrate_rise_curve(
            c.sim, c.lock, setup::kCurveMin_m_s, setup::kCurveMax_m_s, setup::kCurveSpeeds,
            static_cast<std::uint64_t>(c.daemon.seed) + 3);
        lock::set_rise_curve(c.lock, f.curve);
        for (const auto& key : keys) c.lock_sources[key] = "calibrated";
        fill("rise_error", "calibrated", c.lock.rise_error,
             std::clamp(f.max_abs_error(), 1e-4, 0.2));
      }
    }
  }
}

ConfigErrors validate_sections(const Config& c) {
  ConfigErrors errors;
  for (auto&& [section, found] :
       {std::pair{"daemon.", validate(c.daemon)}, std::pair{"loop.", rt::validate(c.loop)},
        std::pair{"sim.", sim::validate(c.sim)}, std::pair{"dsk.", rt::validate(c.dsk)}}) {
    for (auto& e : prefixed(found, section)) errors.push_back(std::move(e));
  }
  return errors;
}

ConfigErrors validate_config(const Config& c, const rt::BackendInfo& info,
                             lock::ControllerConfig* prepared, bool design) {
  ConfigErrors errors = validate_sections(c);
  if (c.daemon.backend != rt::SimBackend::kName) {
    // Only the simulated cavity knows its own calibration; on hardware it is measured.
    for (const char* key : {"pdh_gain_V_per_m", "trans_max_V", "actuator_gain_m_s2_per_V"}) {
      if (!c.lock_key_given(key)) {
        errors.push_back({fmt::format("lock.{}", key),
                          fmt::format("must be set in [lock] for the {} backend (it is measured on "
                                      "the cavity; only the sim backend derives it)",
                                      c.daemon.backend)});
      }
    }
  }
  // validate_all() prefixes "lock." and "servo." itself.
  for (auto& e : lock::validate_all(c.lock, c.servo)) errors.push_back(std::move(e));
  for (auto& e : rt::check_consistency(c.loop, info, c.lock)) errors.push_back(std::move(e));
  if (errors.empty() && design) {
    try {
      // The servo design can still fail (margins); designed once, here.
      lock::ControllerConfig designed = lock::design(c.lock, c.servo);
      if (prepared != nullptr) *prepared = designed;
    } catch (const ConfigException& e) {
      for (const auto& x : e.errors()) errors.push_back(x);
    }
  }
  return errors;
}

}  // namespace gl::setup
