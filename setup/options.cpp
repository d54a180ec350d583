#include "setup/options.hpp"

#include <algorithm>
#include <array>
#include <stdexcept>

#include <fmt/format.h>

#include "idl/dds.hpp"
#include "rt/factory.hpp"
#include "snapshot/taker.hpp"

namespace gl::setup {
namespace {

using P = Param<DaemonOptions>;
using O = DaemonOptions;
using T = TextField<DaemonOptions>;

const std::array kParams = {
    P{"arm_on_start", "", "arm as soon as the loop runs", &O::arm_on_start, 0, 1},
    P{"seed", "1", "seed of the simulated backend's random processes", &O::seed, 0, 2147483647},
    P{"ready_cycles", "blocks", "good blocks before READY=1 is sent to systemd", &O::ready_cycles,
      1, 1e7},
    P{"heartbeat_timeout_s", "s", "watchdog pings stop when the RT heartbeat stalls this long",
      &O::heartbeat_timeout_s, 0.001, 60.0, "heartbeat_timeout"},
    P{"status_interval_s", "s", "a status line in the log this often, 0 = never",
      &O::status_interval_s, 0.0, 86400.0, "status_interval"},
    P{"status_rate_hz", "Hz", "DDS Status published this often, besides on every change",
      &O::status_rate_hz, 2.0, 100.0, "status_rate"},
    P{"telemetry_batch", "frames", "telemetry frames per DDS Telemetry sample", &O::telemetry_batch,
      1, static_cast<double>(gl_msg_MAX_TELEMETRY_FRAMES)},
    P{"peer_check_s", "s",
      "at start, listen this long for a guidelockd already serving the cavity (then refuse to "
      "start, exit 3); 0 = no check",
      &O::peer_check_s, 0.0, 30.0, "peer_check"},
    P{"max_clients", "clients",
      "clients remembered (their recent commands, their ack instance); the least recently heard "
      "from is forgotten first",
      &O::max_clients, 1, 100000},
    P{"duplicate_window", "commands",
      "commands remembered per client: a repeated one is answered again, not executed again",
      &O::duplicate_window, 1, 100000},
    P{"ack_history", "acks", "most recent acks kept for a reliable reader that lags",
      &O::ack_history, 1, 100000},
    P{"ack_replay", "acks", "most recent acks replayed to a reader that joins late", &O::ack_replay,
      1, 10000},
    P{"command_queue", "commands",
      "commands DDS holds for the daemon before a sending client has to wait", &O::command_queue,
      16, 1e6},
    P{"snapshots", "", "full-rate snapshots of attempts, lock losses, faults and requests",
      &O::snapshots, 0, 1},
    P{"snapshot_pre_s", "s", "snapshot window before its event", &O::snapshot_pre_s, 0.001, 10.0,
      "snapshot_pre"},
    P{"snapshot_post_s", "s", "snapshot window after its event", &O::snapshot_post_s, 0.001, 5.0,
      "snapshot_post"},
    P{"snapshot_lock_loss", "", "a snapshot of every lock loss", &O::snapshot_lock_loss, 0, 1},
    P{"snapshot_fault", "", "a snapshot of every fault", &O::snapshot_fault, 0, 1},
    P{"snapshot_max_files", "files", "snapshot files kept; the oldest is removed first",
      &O::snapshot_max_files, 1, 10000},
    P{"snapshot_max_mib", "MiB",
      "total size of the snapshot files kept; the oldest is removed first (the newest is always "
      "kept)",
      &O::snapshot_max_mib, 1, 1048576},
    P{"snapshot_max_pending", "events",
      "events waiting for their snapshot window; more are refused (counted, logged)",
      &O::snapshot_max_pending, 1, 1000},
    P{"snapshot_compression", "", "deflate level of the snapshot files, 0 = none",
      &O::snapshot_compression, 0, 9},
    P{"snapshot_fetches", "fetches",
      "snapshot fetches over DDS in progress at once; more are rejected", &O::snapshot_fetches, 1,
      64},
    P{"cavity", "", "short name keying everything the daemon publishes",
      T{dds::kValidCavityNames,
        [](O& o, std::string_view v) {
          if (!dds::valid_cavity_name(v)) return false;
          o.cavity = std::string(v);
          return true;
        },
        [](const O& o) { return o.cavity; }}},
    P{"backend", "", "device backend",
      T{"sim or dsk",
        [](O& o, std::string_view v) {
          const auto names = rt::backend_names();
          if (std::find(names.begin(), names.end(), v) == names.end()) return false;
          o.backend = std::string(v);
          return true;
        },
        [](const O& o) { return o.backend; }}},
    P{"strategy", "", "strategy armed on start",
      T{"none, guided1, guided2 or model",
        [](O& o, std::string_view v) {
          const auto s = lock::parse_strategy(v);
          if (!s) return false;
          o.strategy = *s;
          return true;
        },
        [](const O& o) { return std::string(lock::to_string(o.strategy)); }}},
    P{"mode", "", "mode armed on start",
      T{"lock or decel",
        [](O& o, std::string_view v) {
          const auto m = lock::parse_mode(v);
          if (!m) return false;
          o.mode = *m;
          return true;
        },
        [](const O& o) { return std::string(lock::to_string(o.mode)); }}},
    P{"snapshot_attempts", "", "which attempts' ends make a snapshot",
      T{"all, failed or none",
        [](O& o, std::string_view v) {
          if (!snapshot::parse_attempt_filter(v)) return false;
          o.snapshot_attempts = std::string(v);
          return true;
        },
        [](const O& o) { return o.snapshot_attempts; }}},
    P{"snapshot_dir", "",
      "directory of the snapshot files; empty: $STATE_DIRECTORY/snapshots/CAVITY under systemd, "
      "else $TMPDIR/guidelock-snapshots/CAVITY",
      T{"a directory path, or empty",
        [](O& o, std::string_view v) {
          if (v.find('\0') != std::string_view::npos) return false;
          o.snapshot_dir = std::string(v);
          return true;
        },
        [](const O& o) { return o.snapshot_dir; }}},
    P{"persist_tracked", "", "keep the tracked detector scale across restarts (state_dir)",
      &O::persist_tracked, 0, 1},
    P{"state_dir", "",
      "directory of the kept tracked values (tracked-CAVITY.toml); empty: $STATE_DIRECTORY "
      "under systemd, else none",
      T{"a directory path, or empty",
        [](O& o, std::string_view v) {
          if (v.find('\0') != std::string_view::npos) return false;
          o.state_dir = std::string(v);
          return true;
        },
        [](const O& o) { return o.state_dir; }}},
};

}  // namespace

std::span<const Param<DaemonOptions>> daemon_params() { return kParams; }

ConfigErrors validate(const DaemonOptions& o) {
  ConfigErrors errors;
  check_ranges(o, daemon_params(), errors);
  if (errors.empty() && o.ack_replay > o.ack_history) {
    errors.push_back({"ack_replay", fmt::format("{} is more than ack_history ({}): a reader can "
                                                "be replayed only what is kept",
                                                o.ack_replay, o.ack_history)});
  }
  return errors;
}

bool Config::lock_key_given(std::string_view key) const {
  // A key that is no row (a typo, a former name) would silently read as "not given" and let the
  // derivation overwrite what the file set: a programming error, not a configuration one.
  if (find_param(lock::controller_params(), key) == nullptr) {
    throw std::logic_error(fmt::format("lock_key_given: [lock] has no key {}", key));
  }
  return std::find(lock_keys_given.begin(), lock_keys_given.end(), key) != lock_keys_given.end();
}

}  // namespace gl::setup
