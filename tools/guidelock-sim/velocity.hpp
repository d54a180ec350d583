// The velocity studies live in sim/velocity_study.hpp (the daemon calibrates itself with them on
// the simulated backend); the study code of this tool names them from here.
#pragma once

#include "sim/velocity_study.hpp"

namespace gl::studies {
using sim::calibrate_velocity;
using sim::log_space;
using sim::systematic_error;
using sim::velocity_sweep;
using sim::VelocityFit;
using sim::VelocityRow;
}  // namespace gl::studies
