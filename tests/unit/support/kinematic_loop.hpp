// Runs the controller sample by sample against the kinematic test cavity: observe, update,
// advance. Shared by the control-core tests; nothing here allocates inside run().
#pragma once

#include <cstdint>
#include <functional>

#include "lock/controller.hpp"
#include "sim/kinematic_cavity.hpp"

namespace gl::testing {

// Controller options matching a kinematic cavity (same calibration and latency).
inline lock::ControllerOptions options_for(const sim::KinematicCavityOptions& c) {
  lock::ControllerOptions o;
  o.sample_rate_hz = c.sample_rate_hz;
  o.output_latency_samples = c.latency_samples;
  o.pdh_gain_V_per_m = c.pdh_gain_V_per_m;
  o.trans_max_V = c.trans_max_V;
  o.actuator_gain_m_s2_per_V = c.actuator_gain_m_s2_per_V;
  o.output_limit_V = c.dac_limit_V;
  o.cavity_pole_hz = 0.0;  // steady-state optics: no cavity pole, no coil driver
  o.actuator_pole_hz = 0.0;
  return o;
}

struct KinematicLoop {
  sim::KinematicCavity cavity;
  lock::Controller controller;

  KinematicLoop(const sim::KinematicCavityOptions& c, const lock::ControllerOptions& o,
                const lock::ServoOptions& s = {})
      : cavity(c), controller(lock::prepare(o, s)) {}

  void step() noexcept {
    const auto obs = cavity.observe();
    cavity.advance(controller.update(obs.pdh_V, obs.trans_V));
  }

  // Runs until `done` is true or `max_s` of cavity time has passed; returns whether done.
  template <class Done>
  bool run_until(Done done, double max_s) {
    const auto n = static_cast<std::int64_t>(max_s * cavity.options().sample_rate_hz);
    for (std::int64_t i = 0; i < n; ++i) {
      step();
      if (done()) return true;
    }
    return false;
  }

  void run_for(double s) {
    run_until([] { return false; }, s);
  }

  // Runs until the next attempt record is available.
  bool next_record(lock::AttemptRecord& r, double max_s) {
    return run_until([&] { return controller.pop_record(r); }, max_s);
  }
};

// A cavity that crosses the resonance at t_cross_s with velocity v, own acceleration a0.
inline sim::KinematicCavityOptions passing_cavity(double v_m_s, double a0_m_s2,
                                                  double t_cross_s = 2e-3) {
  sim::KinematicCavityOptions c;
  c.v0_m_s = v_m_s - a0_m_s2 * t_cross_s;
  c.x0_m = -(c.v0_m_s * t_cross_s + 0.5 * a0_m_s2 * t_cross_s * t_cross_s);
  c.a0_m_s2 = a0_m_s2;
  return c;
}

}  // namespace gl::testing
