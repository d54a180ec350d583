#include "rt/factory.hpp"

#include <array>
#include <stdexcept>

#include <fmt/format.h>
#include <fmt/ranges.h>

#include "rt/sim/sim_backend.hpp"

namespace gl::rt {
namespace {

constexpr std::array<std::string_view, 2> kNames = {SimBackend::kName, DskBackend::kName};

}  // namespace

std::span<const std::string_view> backend_names() noexcept { return kNames; }

std::unique_ptr<Backend> make_backend(std::string_view name, const BackendOptions& options) {
  if (name == SimBackend::kName) {
    return std::make_unique<SimBackend>(sim::Plant{options.sim, options.sim_drift}, options.seed);
  }
  if (name == DskBackend::kName) return std::make_unique<DskBackend>(options.dsk);
  throw std::invalid_argument(fmt::format(
      "daemon.backend: unknown backend \"{}\"; valid backends: {}", name, fmt::join(kNames, ", ")));
}

}  // namespace gl::rt
