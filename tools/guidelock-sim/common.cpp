// See common.hpp.
#include "tools/guidelock-sim/common.hpp"

#include <cstdio>
#include <set>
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

void print_config_warnings(const std::string& path, const gl::setup::Config& c) {
  // A study may read its file twice (calibrate-velocity: as given, then derived as guidelockd
  // would): each file's warnings are said once a run.
  static std::set<std::string> reported;
  if (!reported.insert(path).second) return;
  for (const auto& w : c.warnings) {
    std::fprintf(stderr, "guidelock-sim: warning: %s: %s: %s\n", path.c_str(), w.key.c_str(),
                 w.message.c_str());
  }
}

gl::setup::Config load_config(const std::string& config_path) {
  gl::setup::Config c;
  if (config_path.empty()) return c;
  gl::ConfigErrors errors = gl::setup::load_config_file(config_path, c);
  if (errors.empty()) {
    for (auto& e : gl::sim::validate(c.sim)) errors.push_back({"sim." + e.key, e.message});
    for (auto& e : gl::lock::validate(c.lock)) errors.push_back({"lock." + e.key, e.message});
  }
  if (!errors.empty()) throw std::runtime_error(config_file_error(config_path, errors));
  print_config_warnings(config_path, c);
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
