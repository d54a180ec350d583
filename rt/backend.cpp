#include "rt/backend.hpp"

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

}  // namespace gl::rt
