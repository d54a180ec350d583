// guidelockd's programs: the daemon itself, the configuration check and the latency test. main()
// parses the command line into CliOptions, calls one of these, and catches setup errors once.
//
// Start-up order (chrony-style, torn down in reverse): logging (main), configuration, backend,
// RT loop and thread, then the non-RT side (supervisor, systemd notification).
#pragma once

#include <memory>
#include <optional>
#include <stdexcept>
#include <string>
#include <vector>

#include "rt/backend.hpp"
#include "rt/loop.hpp"
#include "rt/rt_thread.hpp"
#include "setup/config.hpp"
#include "setup/pipeline.hpp"
#include "sim/plant.hpp"

namespace gl::daemon {

struct CliOptions {
  std::string config_path;             // empty: built-in defaults
  std::optional<std::string> backend;  // overrides daemon.backend
  std::optional<std::string> cavity;   // overrides daemon.cavity
  bool arm = false;                    // arm on start (overrides daemon.arm_on_start = false)
  std::optional<int> seed;             // overrides daemon.seed (simulated backend)
  double test_stall_after_s = -1.0;    // test hook, hidden
  // The simulated cavity set apart from [sim] (sim/plant.hpp): a plant the daemon does not know.
  std::vector<std::string> plant;
  bool forget_tracked = false;  // start from the configured scale, remove the kept one
};

// The configuration from the file (or defaults) with the command line's overrides applied.
// Throws ConfigException (params/param_table.hpp) listing every error.
setup::Config load_daemon_config(const CliOptions& cli);

// guidelockd's exit status when another guidelockd already serves its cavity (run_daemon).
inline constexpr int kExitCavityServed = 3;

// What start-up builds; members are declared in start-up order, so destruction is the reverse.
struct Runtime {
  setup::Config config;
  // What the loop was built with: the non-RT side's copy, so that nothing reads the controller's
  // own once the RT thread runs it.
  lock::ControllerConfig controller;
  std::unique_ptr<rt::Backend> backend;
  std::unique_ptr<rt::Loop> loop;
  std::unique_ptr<rt::RtThread> thread;
};

// Configuration, backend and loop (not yet running). Throws ConfigException listing every error
// of the configuration, the backend's set-up and the loop's. On the sim backend, `plant` sets the
// simulated cavity apart from [sim] (and lets its light level drift), after the controller was
// derived from [sim].
Runtime build_runtime(setup::Config config, const std::vector<sim::PlantChange>& plant = {});

// Starts the RT thread and logs each real-time step (loudly when one was refused).
void start_rt_thread(Runtime& rt);

// guidelockd --check-config FILE: prints "FILE: ok" or every error ("key: message") to stdout.
// Returns 0 when clean, 2 otherwise.
int check_config(const std::string& path);

// The daemon: runs until SIGTERM or SIGINT, then ramps the output to zero and stops.
int run_daemon(const CliOptions& cli);

// guidelockd --latency-test SECONDS [--json]: the RT loop on the configured (default: sim)
// backend in real time, timing measured from READY on; prints the result to stdout.
int run_latency_test(const CliOptions& cli, double seconds, bool json);

// SIGTERM/SIGINT handlers that only set a flag; stop_requested() reads it.
void install_stop_signals();
bool stop_requested() noexcept;

}  // namespace gl::daemon
