// Helpers shared by the guidelock-sim subcommands.
#pragma once

#include <string>
#include <vector>

#include "lock/options.hpp"
#include "sim/cavity_options.hpp"

namespace gl::tools {

// "PATH: N problems" and one problem per line after it ("  key: what is wrong and what is
// valid"), for an exception's message.
std::string config_file_error(const std::string& path, const gl::ConfigErrors& errors);

// Defaults, overridden by the [sim] section of `config_path` when it is not empty. Throws
// std::runtime_error listing every configuration error.
gl::sim::CavityOptions load_sim_options(const std::string& config_path);

// The control core's options (estimator calibration, detector settings), overridden by the
// [lock] section of `config_path` when it is not empty. Throws like load_sim_options().
gl::lock::ControllerOptions load_lock_options(const std::string& config_path);

// Runs gnuplot on `script` (data inline). Throws std::runtime_error if gnuplot fails.
void run_gnuplot(const std::string& script);

}  // namespace gl::tools
