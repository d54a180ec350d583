// The controller of a test loop over the simulated backend, configured as guidelockd configures
// itself there (setup::derive_from_backend: the analytic calibration, the servo's plant model,
// the suspension, and the velocity and rise curves fitted at start-up on simulated passages),
// so that a test that needs a lock meets the acquisition the daemon has, not that of a
// controller left at its uncalibrated defaults.
#pragma once

#include "lock/controller.hpp"
#include "rt/options.hpp"
#include "rt/sim/sim_backend.hpp"
#include "setup/config.hpp"

namespace gl::testing {

inline lock::ControllerConfig controller_as_daemon(const rt::SimBackend& backend,
                                                   const rt::LoopOptions& loop) {
  setup::Config c;
  c.sim = backend.cavity_options();
  c.loop = loop;
  setup::derive_from_backend(c, backend);
  return setup::prepare_controller(c);
}

}  // namespace gl::testing
