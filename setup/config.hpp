// The configuration file, read the same way by guidelockd and every tool: its sections onto the
// modules' Options structs, the settings that follow from the backend, and the
// whole-configuration check behind `guidelockd --check-config FILE`.
//
// Sections: [daemon] (DaemonOptions), [loop] (rt::LoopOptions), [lock]
// (lock::ControllerOptions), [servo] (lock::ServoOptions), [sim] (sim::CavityOptions), [dsk]
// (rt::DskOptions), [dds] (dds::SecurityOptions). Every problem is one ConfigError keyed
// "section.key" whose message states the valid range or values.
//
// Setup code: allocates and throws; never on the RT thread.
#pragma once

#include <span>
#include <string>
#include <string_view>

#include <toml++/toml.h>

#include "lock/controller.hpp"
#include "rt/backend.hpp"
#include "setup/options.hpp"

namespace gl::setup {

// Applies every section of `root` to `config`; absent sections and keys keep their defaults.
// Unknown sections and keys, wrong types and out-of-range values are appended to `errors`;
// keys under their former names are applied and listed in config.warnings.
void load_config(const toml::table& root, Config& config, ConfigErrors& errors);

// The same from a file; a file that cannot be read or parsed is one error keyed by its path.
ConfigErrors load_config_file(const std::string& path, Config& config);

// Fills in what the backend determines and the file did not set explicitly: lock.sample_rate_hz
// and lock.output_latency_samples (loop.block_size + the converter latency), and for the sim
// backend the calibration the controller would otherwise measure (lock.pdh_gain_V_per_m and
// lock.trans_max_V from the simulated cavity's analytic responses, lock.actuator_gain_m_s2_per_V
// from its static actuator). `backend` must be configured.
void derive_from_backend(Config& config, const rt::Backend& backend);

// The errors of the sections a backend is made from, [daemon], [loop], [sim] and [dsk], each by
// its own rows ([lock] and [servo] need the backend's derivation first).
ConfigErrors validate_sections(const Config& config);

// Every error of the finished configuration: each module's validate(), the servo design, and the
// consistency of the controller with the loop and the backend. With none, the controller's
// configuration (its servo designed) goes to `prepared` if given. setup::build() runs it.
ConfigErrors validate_config(const Config& config, const rt::BackendInfo& info,
                             lock::ControllerConfig* prepared = nullptr, bool design = true);

// The [sim] keys whose values derive_from_backend() copies into [lock] on the sim backend, as
// (sim key, lock key): one physical quantity, so one range (tests/unit/setup_config_test.cpp).
struct SimToLock {
  std::string_view sim_key;
  std::string_view lock_key;
  double sim::CavityOptions::*sim;
  double lock::ControllerOptions::*lock;
};
std::span<const SimToLock> copied_from_sim() noexcept;

}  // namespace gl::setup
