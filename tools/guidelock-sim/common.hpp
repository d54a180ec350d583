// Helpers shared by the guidelock-sim subcommands.
#pragma once

#include <string>
#include <vector>

#include "setup/config.hpp"

namespace gl::tools {

// "PATH: N problems" and one problem per line after it ("  key: what is wrong and what is
// valid"), for an exception's message.
std::string config_file_error(const std::string& path, const gl::ConfigErrors& errors);

// The configuration file `config_path` as guidelockd reads it (every section, the same checks;
// empty: the defaults). Throws std::runtime_error listing every configuration error; each key
// the file gives under its former name is one "guidelock-sim: warning:" line on stderr.
gl::setup::Config read_config_file(const std::string& config_path);

// The same, with the plant's and the control core's own cross-field checks.
gl::setup::Config load_config(const std::string& config_path);

// Runs gnuplot on `script` (data inline). Throws std::runtime_error if gnuplot fails.
void run_gnuplot(const std::string& script);

}  // namespace gl::tools
