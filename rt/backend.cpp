#include "rt/backend.hpp"

#include <fmt/format.h>

namespace gl::rt {

std::string_view to_string(BackendStatus s) noexcept {
  switch (s) {
    case BackendStatus::kOk:
      return "ok";
    case BackendStatus::kNotConfigured:
      return "not_configured";
    case BackendStatus::kWrongSize:
      return "wrong_size";
    case BackendStatus::kDeviceError:
      return "device_error";
    case BackendStatus::kTimeout:
      return "timeout";
  }
  return "unknown";
}

std::string health_line(const BackendHealth& h) {
  std::string out = fmt::format("{} blocks read, {} read/write errors", h.blocks_read, h.errors);
  if (h.device_errors >= 0) out += fmt::format(", {} device errors", h.device_errors);
  return out;
}

}  // namespace gl::rt
