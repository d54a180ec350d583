// The tracked detector scale across restarts, and what it asks of an operator (docs/method.md,
// Section 13).
//
// guidelockd writes the controller's tracked values (lock::TrackedScale: T_max, the offsets, H,
// the actuator ratio, their sigmas and sources) to DIR/tracked-CAVITY.toml every few seconds
// while they change and once at stop, replacing the file atomically. At the next start they are
// the tracking's prior, their sigmas widened by the walk the tracking assumes ([lock] scale_walk)
// over the time the file lay there, unless
// - the configured values they were tracked from (trans_max_V, trans_offset_V, pdh_offset_V,
//   pdh_gain_V_per_m, actuator_gain_m_s2_per_V) differ from today's: a new configuration is a new
//   statement about the plant, and is started from;
// - guidelockd --forget-tracked, or FORGET_TRACKED at run time (which resets the controller; the
//   file is then removed, as it is whenever nothing has been measured).
// DIR is [daemon] state_dir, else systemd's $STATE_DIRECTORY (the unit's /var/lib/guidelock);
// outside systemd without state_dir nothing is kept.
//
// Non-RT code: file I/O on the supervisor's thread.
#pragma once

#include <optional>
#include <string>

#include "lock/options.hpp"
#include "lock/scale_tracker.hpp"
#include "setup/options.hpp"

namespace gl::daemon {

// The file's path for these options; empty when nothing is kept.
std::string tracked_state_path(const setup::DaemonOptions& o);

struct RestoredScale {
  lock::TrackedScale scale;  // sigmas widened by the age
  double age_s = 0.0;        // since it was written
};

// The tracked values in `path`, for a controller configured with `o`; nullopt (with the reason in
// `why`: no file, another cavity's, a changed configuration, nothing measured) when there are
// none to start from. Throws std::runtime_error naming the file and what is wrong when it cannot
// be read as such a file.
std::optional<RestoredScale> read_tracked(const std::string& path, const std::string& cavity,
                                          const lock::ControllerOptions& o, double now_unix_s,
                                          std::string& why);

// Writes `s` (tracked from `o`) to `path` atomically (a temporary file renamed over it), or
// removes the file when nothing has been measured (every source configured). Creates the
// directory. Throws std::runtime_error naming the file and the error.
void write_tracked(const std::string& path, const std::string& cavity, const lock::TrackedScale& s,
                   const lock::ControllerOptions& o, double now_unix_s);

// What the warnings of `s` mean for a controller configured with `o`, in words: empty, or
// "drift: ..." and "clipping: ..." joined by "; ".
std::string tracked_warning(const lock::TrackedScale& s, const lock::ControllerOptions& o);

}  // namespace gl::daemon
