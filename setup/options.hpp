// Options of guidelockd itself ([daemon] in the configuration file), and the full configuration
// the daemon and the tools run with (Config): one Options struct per module, each loaded from its
// own section. Here, below daemon/, so that the tools read the daemon's file without it.
#pragma once

#include <functional>
#include <map>
#include <optional>
#include <span>
#include <string>
#include <string_view>
#include <vector>

#include "idl/security.hpp"
#include "lock/options.hpp"
#include "lock/servo.hpp"
#include "params/param_table.hpp"
#include "rt/dsk/dsk_backend.hpp"
#include "rt/options.hpp"
#include "sim/cavity_options.hpp"

namespace gl::setup {

struct DaemonOptions {
  std::string cavity = "arm1";  // short name keying everything the daemon publishes;
                                // [a-z0-9_-], 1..32 characters
  std::string backend = "sim";  // device backend (rt::backend_names())
  bool arm_on_start = false;    // arm as soon as the loop runs (until the DDS commands land)
  lock::Strategy strategy = lock::Strategy::kModel;  // strategy armed on start
  lock::Mode mode = lock::Mode::kLock;               // mode armed on start
  int seed = 1;                       // seed of the simulated backend [1]; [0, 2147483647]
  int ready_cycles = 2000;            // on-time blocks before READY=1 [blocks]; [1, 1e7]
  double heartbeat_timeout_s = 0.25;  // watchdog pings stop when the RT heartbeat stalls this
                                      // long [s]; [0.001, 60]
  double status_interval_s = 10.0;    // a status line in the log this often, 0 = never [s];
                                      // [0, 86400]
  double status_rate_hz = 5.0;        // DDS Status published this often, besides on every
                                      // change [Hz]; [2, 100] (readers' deadline is 1 s)
  int telemetry_batch = 100;          // telemetry frames per DDS Telemetry sample; [1, 1000]
  double peer_check_s = 1.5;          // at start, listen this long for a guidelockd already
                                      // serving the cavity (then refuse, exit 3) [s]; [0, 30],
                                      // 0 = no check
  // Bounds on the state remote clients create (see the IDL's Command and CommandAck).
  int max_clients = 64;        // clients remembered, least recently heard from out; [1, 100000]
  int duplicate_window = 256;  // commands remembered per client for duplicates; [1, 100000]
  int ack_history = 1024;      // most recent acks kept for a reader that lags; [1, 100000]
  int ack_replay = 64;         // most recent acks replayed to a reader that joins; [1, 10000]
  int command_queue = 256;     // commands DDS holds for the daemon before writers wait; [16, 1e6]

  // Full-rate snapshots (docs/snapshots.md): the window around every attempt's end, lock loss,
  // fault and request, one HDF5 file each.
  bool snapshots = true;
  double snapshot_pre_s = 1.0;            // window before the event [s]; [0.001, 10]
  double snapshot_post_s = 0.2;           // window after the event [s]; [0.001, 5]
  std::string snapshot_attempts = "all";  // which attempts' ends: all, failed or none
  bool snapshot_lock_loss = true;
  bool snapshot_fault = true;
  std::string snapshot_dir;        // empty: $STATE_DIRECTORY/snapshots/CAVITY under systemd,
                                   // else $TMPDIR (or /tmp)/guidelock-snapshots/CAVITY
  int snapshot_max_files = 100;    // files kept, the oldest removed first; [1, 10000]
  int snapshot_max_mib = 1024;     // their total size [MiB]; [1, 1048576]
  int snapshot_max_pending = 128;  // events waiting for their window; [1, 1000]
  int snapshot_compression = 0;    // deflate level of the files, 0 = none; [0, 9]
  int snapshot_fetches = 4;        // fetches over DDS in progress at once; [1, 64]

  // The tracked detector scale kept across restarts (daemon/tracked_state.hpp): in
  // state_dir/tracked-CAVITY.toml; empty: $STATE_DIRECTORY under systemd, else not kept.
  bool persist_tracked = true;
  std::string state_dir;
};

// The keys of [daemon]: numbers, booleans and texts (cavity, backend, strategy, mode,
// snapshot_attempts, snapshot_dir, state_dir).
std::span<const Param<DaemonOptions>> daemon_params();

ConfigErrors validate(const DaemonOptions& o);

// Everything guidelockd runs with.
struct Config {
  DaemonOptions daemon;
  rt::LoopOptions loop;
  lock::ControllerOptions lock;
  lock::ServoOptions servo;
  sim::CavityOptions sim;
  dds::SecurityOptions dds_security;  // [dds] (setup/config.cpp reads it)
  rt::DskOptions dsk;                 // [dsk]: the DSK6713IF serial bridge (backend = "dsk")
  // Keys of [lock] the file set explicitly, by their current names (a former name counts as
  // its row's key): the others that the backend determines (sample_rate_hz,
  // output_latency_samples; pdh_gain_V_per_m and trans_max_V for the sim backend) are derived
  // from it instead of taking the built-in defaults.
  std::vector<std::string> lock_keys_given;
  // Keys the file gave under their former names ("lock.a_act": "renamed lock.a_act_m_s2 ..."):
  // applied, and to be reported by whoever loaded the file (guidelockd logs them, --check-config
  // and the tools print them).
  ConfigErrors warnings;

  bool lock_key_given(std::string_view key) const;

  // The [lock] keys derive_from_backend() filled in, and how: "derived" (from the backend: its
  // rate and latency, the simulated cavity's optics and mechanics) or "calibrated" (fitted on
  // the simulated cavity at start). With lock_keys_given ("file"), the Parameter.source of each.
  std::map<std::string, std::string, std::less<>> lock_sources;

  // Set by derive_from_backend() when it fitted gamma and velocity_scale on the simulated cavity.
  bool velocity_calibrated = false;
  double velocity_calibration_rms = 0.0;  // rms fractional error of that fit [1]
};

}  // namespace gl::setup
