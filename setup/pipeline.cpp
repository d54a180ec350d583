#include "setup/pipeline.hpp"

#include <stdexcept>

#include "rt/dsk/dsk_backend.hpp"
#include "rt/factory.hpp"
#include "rt/loop.hpp"
#include "snapshot/taker.hpp"

namespace gl::setup {
std::string plant_error(const std::invalid_argument& e) {
  std::string_view m = e.what();
  if (m.rfind("--plant ", 0) == 0) m.remove_prefix(8);
  return std::string(m);
}

namespace {

// Steps 1-3; the controller's configuration goes to `controller` when there is no error.
ConfigErrors run(Config& c, const BuildOptions& o, std::unique_ptr<rt::Backend>& backend,
                 rt::BackendInfo& info, lock::ControllerConfig& controller) {
  // What the backend is made from first, every section's errors together: a backend refuses
  // the first it meets.
  if (ConfigErrors early = validate_sections(c); !early.empty()) return early;
  rt::BackendOptions bo;
  bo.sim = c.sim;
  if (!o.plant.empty()) {
    try {
      const sim::Plant p = sim::make_plant(c.sim, o.plant);
      bo.sim = p.options;
      bo.sim_drift = p.drift;
    } catch (const std::invalid_argument& e) {
      return {{"--plant", plant_error(e)}};
    }
  }
  bo.seed = o.backend_seed.value_or(static_cast<std::uint64_t>(c.daemon.seed));
  bo.dsk = c.dsk;
  try {
    backend = rt::make_backend(c.daemon.backend, bo);
    if (o.prepare_backend) o.prepare_backend(*backend);
    if (!o.open_device && c.daemon.backend == rt::DskBackend::kName) {
      // The device's rate and latency as the documented bridge has them: derived from it
      // unless [lock] gives them, a given one checked against it, as guidelockd will.
      backend.reset();
      info = rt::DskBackend::documented_info(c.dsk, c.lock.sample_rate_hz);
      if (!c.lock_key_given("output_latency_samples")) {
        c.lock.output_latency_samples = rt::required_output_latency(c.loop, info);
      }
    } else {
      backend->configure(c.loop.block_size);
      derive_from_backend(c, *backend);
      info = backend->info();
    }
  } catch (const ConfigException& e) {
    return e.errors();
  }
  if (o.snapshot_history && c.daemon.snapshots) {
    snapshot::TakerOptions t;
    t.pre_s = c.daemon.snapshot_pre_s;
    t.post_s = c.daemon.snapshot_post_s;
    c.loop.history_samples = snapshot::history_samples(t, info.sample_rate_hz);
  } else if (o.snapshot_history) {
    c.loop.history_samples = 0;
  }
  return validate_config(c, info, &controller, o.design);
}

}  // namespace

Built build(Config config, const BuildOptions& options) {
  Built b;
  ConfigErrors errors = run(config, options, b.backend, b.info, b.controller);
  if (!errors.empty()) throw ConfigException(std::move(errors));
  b.sources = parameter_sources(config);
  b.config = std::move(config);
  return b;
}

ConfigErrors check(Config config, const BuildOptions& options) {
  std::unique_ptr<rt::Backend> backend;
  rt::BackendInfo info;
  lock::ControllerConfig controller;
  try {
    return run(config, options, backend, info, controller);
  } catch (const std::exception& e) {
    // A backend that cannot be made, a calibration that fails: one error, where a start would
    // throw it.
    return {{"daemon.backend", e.what()}};
  }
}

Sources parameter_sources(const Config& config) {
  Sources out;
  for (const auto& p : lock::controller_params()) {
    std::string source = "default";
    if (config.lock_key_given(p.key)) {
      source = "file";
    } else if (const auto d = config.lock_sources.find(p.key); d != config.lock_sources.end()) {
      source = d->second;  // what derive_from_backend() filled in
    }
    out.emplace(std::string(p.key), source);
  }
  // The servo's keys are never derived: a value other than the built-in one is the file's.
  static const lock::ServoOptions defaults{};
  for (const auto& p : lock::servo_params()) {
    out.emplace(std::string(p.key), same_param(config.servo, defaults, p) ? "default" : "file");
  }
  return out;
}

}  // namespace gl::setup
