// See common.hpp.
#include "tools/guidelock-sim/common.hpp"

#include <cstdio>
#include <stdexcept>

#include "lock/options.hpp"
#include "sim/cavity_options.hpp"

namespace gl::tools {

std::string config_file_error(const std::string& path, const gl::ConfigErrors& errors) {
  std::string out =
      path +
      (errors.size() == 1 ? ": 1 problem" : ": " + std::to_string(errors.size()) + " problems");
  for (const auto& e : errors) out += "\n  " + e.key + ": " + e.message;
  return out;
}

gl::setup::Config read_config_file(const std::string& config_path) {
  gl::setup::Config c;
  if (config_path.empty()) return c;
  const gl::ConfigErrors errors = gl::setup::load_config_file(config_path, c);
  if (!errors.empty()) throw std::runtime_error(config_file_error(config_path, errors));
  for (const auto& w : c.warnings) {
    std::fprintf(stderr, "guidelock-sim: warning: %s: %s: %s\n", config_path.c_str(), w.key.c_str(),
                 w.message.c_str());
  }
  return c;
}

gl::setup::Config load_config(const std::string& config_path) {
  gl::setup::Config c = read_config_file(config_path);
  gl::ConfigErrors errors = gl::prefixed(gl::sim::validate(c.sim), "sim.");
  for (auto& e : gl::prefixed(gl::lock::validate(c.lock), "lock.")) errors.push_back(e);
  if (!errors.empty()) throw std::runtime_error(config_file_error(config_path, errors));
  return c;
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
