// The build's identity, for --version, the start-up log and the daemon's Status: the project
// version (CMakeLists.txt) and the git revision it was built from (`git describe --always
// --dirty`, "unknown" outside a checkout), generated at every build (config/version.cmake).
#pragma once

#include <string>

namespace gl {

const char* version() noexcept;
const char* git_revision() noexcept;

// "PROGRAM 0.1.0 (git 4c2febf0a1b2)": what --version prints.
inline std::string version_line(const char* program) {
  return std::string(program) + " " + version() + " (git " + git_revision() + ")";
}

}  // namespace gl
