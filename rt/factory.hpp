// Picks a backend by name. The only place that knows every backend.
#pragma once

#include <cstdint>
#include <memory>
#include <span>
#include <string_view>

#include "rt/backend.hpp"
#include "rt/dsk/dsk_backend.hpp"
#include "sim/cavity_options.hpp"
#include "sim/plant.hpp"

namespace gl::rt {

// Everything any backend may need; each backend reads its own part.
struct BackendOptions {
  sim::CavityOptions sim;     // "sim": the simulated cavity
  sim::PlantDrift sim_drift;  // "sim": its light level over time (none: constant)
  std::uint64_t seed = 1;     // "sim": seed of every random process of the simulation
  DskOptions dsk;             // "dsk": the DSK6713IF serial bridge
};

// The names make_backend() accepts, for messages and --help.
std::span<const std::string_view> backend_names() noexcept;

// Throws std::invalid_argument naming the valid backends when `name` is unknown, or the
// backend's own setup error.
std::unique_ptr<Backend> make_backend(std::string_view name, const BackendOptions& options);

}  // namespace gl::rt
