// How a configuration becomes a running controller, written once for every program that runs
// one: guidelockd (daemon/app.cpp), guidelockd --check-config, the studies
// (studies/campaign.cpp) and guidelock-bridge-emu --print-lock-config. In order:
//   1. the backend, made from [daemon] backend and configured for the loop's block size (a sim
//      backend runs the plant set apart from [sim] by `plant`, which the controller never sees);
//   2. what the backend determines and the file did not give (derive_from_backend: the rate and
//      latency; on the sim backend the calibration of the simulated cavity);
//   3. every check of the finished configuration, once, and the controller's configuration with
//      its servo designed once (validate_config, through lock::design).
// What each [lock] and [servo] value in force came from (Parameter.source) is recorded beside
// it, so that `guidelockctl params` and `--print-lock-config` read one table.
#pragma once

#include <cstdint>
#include <functional>
#include <map>
#include <memory>
#include <optional>
#include <stdexcept>
#include <string>
#include <vector>

#include "lock/controller.hpp"
#include "rt/backend.hpp"
#include "setup/config.hpp"
#include "setup/options.hpp"
#include "sim/plant.hpp"

namespace gl::setup {

struct BuildOptions {
  std::vector<sim::PlantChange> plant;        // sim backend: its plant apart from [sim]
  std::optional<std::uint64_t> backend_seed;  // sim backend's seed (default: [daemon] seed)
  // Keep the full-rate history [daemon] snapshots need (guidelockd; the studies size their
  // own).
  bool snapshot_history = false;
  // False: a device backend is not opened (--check-config must not talk to a bridge a running
  // daemon may be using); its rate and latency are the documented device's.
  bool open_device = true;
  // False: everything but the servo's design is checked (--print-lock-config reports the
  // calibration of a [sim] whatever servo the defaults would design for it); nothing is built.
  bool design = true;
  // Called with the backend as soon as it is made, before it is configured (guidelockd sets
  // the dsk backend's link observer there).
  std::function<void(rt::Backend&)> prepare_backend;
};

// Where each [lock] and [servo] value comes from: default, file, derived or calibrated.
using Sources = std::map<std::string, std::string, std::less<>>;

struct Built {
  Config config;                         // as derived and checked: what the loop runs with
  std::unique_ptr<rt::Backend> backend;  // configured; absent when !open_device for a device
  rt::BackendInfo info;
  lock::ControllerConfig controller;  // validated, servo designed
  Sources sources;
};

// Steps 1-3. Throws ConfigException listing every error of the configuration (nothing is half
// built); what else a step throws (a calibration's failure) passes through.
Built build(Config config, const BuildOptions& options = {});

// The same steps, for --check-config: every error, none thrown (an exception of a step is one
// error keyed daemon.backend).
ConfigErrors check(Config config, const BuildOptions& options = {});

// A --plant change's error, without the option's name (the caller keys it).
std::string plant_error(const std::invalid_argument& e);

// The sources of every [lock] and [servo] key of `config` after derive_from_backend().
Sources parameter_sources(const Config& config);

}  // namespace gl::setup
