// See common.hpp.
#include "tools/guidelock-sim/common.hpp"

#include <cstdio>
#include <stdexcept>

#include "config/toml_config.hpp"

namespace gl::tools {

std::string config_file_error(const std::string& path, const gl::ConfigErrors& errors) {
  std::string out =
      path +
      (errors.size() == 1 ? ": 1 problem" : ": " + std::to_string(errors.size()) + " problems");
  for (const auto& e : errors) out += "\n  " + e.key + ": " + e.message;
  return out;
}

gl::sim::CavityOptions load_sim_options(const std::string& config_path) {
  gl::sim::CavityOptions o;
  if (config_path.empty()) return o;
  const toml::table root = gl::config::parse_file(config_path);
  gl::ConfigErrors errors;
  gl::config::load_section(root, "sim", o, gl::sim::cavity_params(), errors);
  if (errors.empty()) {
    for (auto& e : gl::sim::validate(o)) {
      e.key = "sim." + e.key;
      errors.push_back(std::move(e));
    }
  }
  if (!errors.empty()) throw std::runtime_error(config_file_error(config_path, errors));
  return o;
}

gl::lock::ControllerOptions load_lock_options(const std::string& config_path) {
  gl::lock::ControllerOptions o;
  if (config_path.empty()) return o;
  const toml::table root = gl::config::parse_file(config_path);
  gl::ConfigErrors errors;
  gl::config::load_section(root, "lock", o, gl::lock::controller_params(), errors);
  if (errors.empty()) {
    for (auto& e : gl::lock::validate(o)) {
      e.key = "lock." + e.key;
      errors.push_back(std::move(e));
    }
  }
  if (!errors.empty()) throw std::runtime_error(config_file_error(config_path, errors));
  return o;
}

void run_gnuplot(const std::string& script) {
  FILE* p = popen("gnuplot", "w");
  if (p == nullptr) throw std::runtime_error("cannot start gnuplot");
  std::fwrite(script.data(), 1, script.size(), p);
  const int status = pclose(p);
  if (status != 0)
    throw std::runtime_error("gnuplot failed (status " + std::to_string(status) + ")");
}

}  // namespace gl::tools
