// The tests' one temporary directory: made fresh under the system's temporary directory
// (mkdtemp, so two tests or two runs never share one), and removed with everything in it when
// the object goes. Unit and integration tests alike include it.
#pragma once

#include <stdlib.h>

#include <filesystem>
#include <stdexcept>
#include <string>
#include <string_view>

namespace gl::testing {

struct TempDir {
  explicit TempDir(std::string_view tag = "test") {
    std::string t =
        (std::filesystem::temp_directory_path() / ("gl-" + std::string(tag) + "-XXXXXX")).string();
    if (::mkdtemp(t.data()) == nullptr) throw std::runtime_error("mkdtemp failed for " + t);
    path = t;
  }
  ~TempDir() {
    std::error_code ec;
    std::filesystem::remove_all(path, ec);
  }
  TempDir(const TempDir&) = delete;
  TempDir& operator=(const TempDir&) = delete;

  std::string str() const { return path.string(); }
  // A path inside it, as a string.
  std::string operator/(std::string_view name) const { return (path / name).string(); }

  std::filesystem::path path;
};

}  // namespace gl::testing
