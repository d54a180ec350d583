// The controller of a test loop over the simulated backend, configured as guidelockd configures
// itself there (setup::build, which derives from the backend: the analytic calibration, the servo's
// plant model, the suspension, and the velocity and rise curves fitted at start-up on simulated
// passages), so that a test that needs a lock meets the acquisition the daemon has, not that of a
// controller left at its uncalibrated defaults.
#pragma once

#include "lock/controller.hpp"
#include "rt/options.hpp"
#include "rt/sim/sim_backend.hpp"
#include "setup/pipeline.hpp"

namespace gl::testing {

inline lock::ControllerConfig controller_as_daemon(const rt::SimBackend& backend,
                                                   const rt::LoopOptions& loop) {
  setup::Config c;
  c.sim = backend.cavity_options();
  c.loop = loop;
  (void)backend;  // its cavity's options are the plant; the pipeline makes its own from them
  return setup::build(c).controller;
}

}  // namespace gl::testing
