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

#include <string>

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

// Every error of the finished configuration: each module's validate(), the servo design, and the
// consistency of the controller with the loop and the backend.
ConfigErrors validate_config(const Config& config, const rt::BackendInfo& info);

// The controller configuration to run with; throws std::invalid_argument listing every error.
lock::ControllerConfig prepare_controller(const Config& config);

}  // namespace gl::setup
