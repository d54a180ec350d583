#include "daemon/app.hpp"
#include "config/version.hpp"

#include <signal.h>
#include <unistd.h>

#include <algorithm>
#include <cerrno>
#include <chrono>
#include <csignal>
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <filesystem>
#include <mutex>
#include <optional>
#include <thread>

#include <fmt/format.h>
#include <spdlog/spdlog.h>
#include <nlohmann/json.hpp>

#include "daemon/dds_bridge.hpp"
#include "daemon/log.hpp"
#include "daemon/notify.hpp"
#include "daemon/snapshots.hpp"
#include "daemon/supervisor.hpp"
#include "daemon/tracked_state.hpp"
#include "idl/dds.hpp"
#include "idl/presence.hpp"
#include "rt/factory.hpp"
#include "rt/sim/sim_backend.hpp"
#include "rt/thread_setup.hpp"

namespace gl::daemon {
namespace {

volatile std::sig_atomic_t g_stop = 0;

void on_stop_signal(int) { g_stop = 1; }

SupervisorOptions supervisor_options(const setup::Config& c, const CliOptions& cli) {
  SupervisorOptions s;
  s.cavity = c.daemon.cavity;
  s.ready_cycles = c.daemon.ready_cycles;
  s.heartbeat_timeout_s = c.daemon.heartbeat_timeout_s;
  s.status_interval_s = c.daemon.status_interval_s;
  s.test_stall_after_s = cli.test_stall_after_s;
  return s;
}

rt::Command arm_command(const setup::Config& c) {
  rt::Command cmd;
  cmd.id = 1;
  cmd.kind = rt::CommandKind::kArm;
  cmd.strategy = c.daemon.strategy;
  cmd.mode = c.daemon.mode;
  cmd.ratio = c.lock.ratio;
  return cmd;
}

void log_grant(std::string_view what, const rt::Grant& g) {
  if (!g.requested) {
    spdlog::info("rt: {}: not requested ({})", what, g.detail);
  } else if (g.granted) {
    spdlog::info("rt: {}: {}", what, g.detail);
  } else {
    spdlog::warn("rt: {}: NOT GRANTED: {}", what, g.detail);
  }
}

}  // namespace

namespace {

// A --plant parse error as its own message: the parser names the option ("--plant 'X': ..."),
// which the daemon's error already has as its key.
using setup::plant_error;

// What guidelockd refuses that the offline studies (which load the same file) accept.
// Why the daemon could not keep files in `dir`, or empty: it is (or can be made) a directory
// that takes a new file. Tried, not inferred from permissions: root passes every access()
// check, yet /proc or a read-only mount takes nothing. Leaves nothing behind.
std::string unwritable_directory(const std::filesystem::path& dir) {
  namespace fs = std::filesystem;
  std::error_code ec;
  fs::path existing = dir;
  while (!existing.empty() && !fs::exists(existing, ec)) existing = existing.parent_path();
  if (existing.empty()) existing = ".";
  if (!fs::is_directory(existing, ec)) {
    return fmt::format("{} is not a directory", existing.string());
  }
  // A directory made and removed where the first missing one would go, or a file in dir.
  const fs::path probe = existing / fmt::format(".guidelockd-check-{}", ::getpid());
  if (existing == dir) {
    std::FILE* f = std::fopen(probe.c_str(), "wx");
    if (f == nullptr) {
      return fmt::format("{} does not take a new file: {}", dir.string(), std::strerror(errno));
    }
    std::fclose(f);
  } else if (!fs::create_directory(probe, ec)) {
    return fmt::format("{} cannot be created: {} does not take a new directory ({})", dir.string(),
                       existing.string(), ec.message());
  }
  fs::remove(probe, ec);
  return {};
}

void check_daemon_only(const setup::Config& c, ConfigErrors& errors) {
  // A given snapshot directory (the default one follows the environment the daemon starts in,
  // $STATE_DIRECTORY under systemd, which a check does not share).
  if (c.daemon.snapshots && !c.daemon.snapshot_dir.empty()) {
    if (std::string why = unwritable_directory(c.daemon.snapshot_dir); !why.empty()) {
      errors.push_back({"daemon.snapshot_dir",
                        fmt::format("{} (tried as uid {}; the daemon writes its snapshots there; "
                                    "or snapshots = false)",
                                    why, ::geteuid())});
    }
  }
  if (c.loop.pacing == rt::Pacing::kFreeRun && c.daemon.backend == rt::SimBackend::kName) {
    errors.push_back({"loop.pacing",
                      "freerun runs the loop as fast as the CPU allows (a SCHED_FIFO thread that "
                      "never sleeps, simulated time faster than real time): it is for the "
                      "offline studies (guidelock-sim); guidelockd needs realtime"});
  }
}

}  // namespace

setup::Config load_daemon_config(const CliOptions& cli) {
  setup::Config c;
  ConfigErrors errors;
  if (!cli.config_path.empty()) errors = setup::load_config_file(cli.config_path, c);
  // The command line's texts go through the [daemon] rows, as the file's do.
  const auto set_text_option = [&](std::string_view key, const std::string& value,
                                   const char* option) {
    if (auto e = set_text(c.daemon, *find_param(setup::daemon_params(), key), value)) {
      errors.push_back({option, e->message});
    }
  };
  if (cli.backend) set_text_option("backend", *cli.backend, "--backend");
  if (cli.cavity) set_text_option("cavity", *cli.cavity, "--cavity");
  if (cli.arm) c.daemon.arm_on_start = true;
  if (cli.seed) {
    const auto* p = find_param(setup::daemon_params(), "seed");
    if (auto e = set_param(c.daemon, *p, static_cast<double>(*cli.seed))) {
      errors.push_back({"--seed", e->message});
    }
  }
  check_daemon_only(c, errors);
  for (const auto& text : cli.plant) {
    try {
      (void)sim::parse_plant_change(text);
    } catch (const std::invalid_argument& e) {
      errors.push_back({"--plant", plant_error(e)});
    }
  }
  if (!cli.plant.empty() && c.daemon.backend != rt::SimBackend::kName) {
    errors.push_back({"--plant", fmt::format("sets the simulated cavity apart from [sim]: only for "
                                             "the sim backend, not {}",
                                             c.daemon.backend)});
  }
  // DDS Security files are checked here, before anything starts, and reported with every other
  // error of the file (a [dds] section with errors is not applied, so its files are not read).
  for (auto& e : check_dds_security(c.dds_security)) errors.push_back(std::move(e));
  if (!errors.empty()) throw ConfigException(std::move(errors));
  for (const auto& w : c.warnings) spdlog::warn("{}: {}: {}", cli.config_path, w.key, w.message);
  return c;
}

Runtime build_runtime(setup::Config config, const std::vector<sim::PlantChange>& plant) {
  setup::BuildOptions o;
  o.plant = plant;
  o.snapshot_history = true;
  // A device backend's link reports go to the log; set before the pipeline opens the device.
  o.prepare_backend = [cavity = config.daemon.cavity](rt::Backend& b) {
    if (auto* dsk = dynamic_cast<rt::DskBackend*>(&b)) {
      dsk->set_link_observer(
          [cavity](const std::string& what) { spdlog::warn("[{}] dsk: {}", cavity, what); });
    }
  };
  setup::Built b = setup::build(std::move(config), o);
  Runtime r;
  r.config = std::move(b.config);
  r.controller = b.controller;
  r.backend = std::move(b.backend);
  r.loop = std::make_unique<rt::Loop>(r.config.loop, r.controller, *r.backend);
  return r;
}

void start_rt_thread(Runtime& r) {
  r.thread = std::make_unique<rt::RtThread>(*r.loop);
  const rt::RtSetupReport& rep = r.thread->start();
  log_grant("memory lock", rep.memory_lock);
  log_grant("heap prefault", rep.heap_prefault);
  log_grant("cpu_dma_latency", rep.dma_latency);
  log_grant("priority", rep.priority);
  log_grant("affinity", rep.affinity);
  log_grant("stack prefault", rep.stack_prefault);
  if (!rep.all_granted()) {
    spdlog::warn("*****************************************************************");
    spdlog::warn("* RUNNING WITHOUT REAL-TIME GUARANTEES: some RT steps were refused *");
    spdlog::warn("* (run as root, or under guidelockd.service with LimitRTPRIO and    *");
    spdlog::warn("*  LimitMEMLOCK); expect late and missed blocks                     *");
    spdlog::warn("*****************************************************************");
  }
}

int check_config(const std::string& path) {
  setup::Config c;
  ConfigErrors errors = setup::load_config_file(path, c);
  check_daemon_only(c, errors);
  // The security files are independent of the rest: their problems are listed with the others.
  // The backend and servo checks need every section loaded, so they wait for a clean file.
  ConfigErrors security = check_dds_security(c.dds_security);
  if (errors.empty()) {
    // Checking must not talk to a device (a running daemon may be using it): the dsk backend's
    // rate and latency are the documented bridge's, checked again when guidelockd starts.
    setup::BuildOptions o;
    o.open_device = false;
    errors = setup::check(c, o);
  }
  for (auto& e : security) errors.push_back(std::move(e));
  // A key under its former name is read, not refused: said beside the verdict either way.
  const auto print_warnings = [&] {
    for (const auto& w : c.warnings) fmt::print("  warning: {}: {}\n", w.key, w.message);
  };
  if (errors.empty()) {
    fmt::print(
        "{}: ok{}\n", path,
        c.warnings.empty() ? std::string() : fmt::format(", {} warning(s)", c.warnings.size()));
    print_warnings();
    return 0;
  }
  fmt::print("{}: {} error(s)\n", path, errors.size());
  for (const auto& e : errors) fmt::print("  {}: {}\n", e.key, e.message);
  print_warnings();
  return 2;
}

void install_stop_signals() {
  struct sigaction sa {};
  sa.sa_handler = on_stop_signal;
  sigemptyset(&sa.sa_mask);
  // System calls interrupted by the signal resume (the serial handshake's write must not fail
  // with EINTR); the stop flag is polled.
  sa.sa_flags = SA_RESTART;
  // SIGHUP (a closed terminal) and SIGQUIT stop as SIGTERM does, output ramped to zero, rather
  // than killing the daemon with the actuator driven.
  for (const int sig : {SIGTERM, SIGINT, SIGHUP, SIGQUIT}) sigaction(sig, &sa, nullptr);
}

bool stop_requested() noexcept { return g_stop != 0; }

// One daemon per cavity: before anything drives the actuator, listen for [daemon] peer_check_s for
// the Status of a guidelockd already serving this cavity on the domain (transient-local, so a
// running one's latest Status arrives as soon as it is discovered). Found: refuse, naming it.
// Two daemons started within peer_check_s of each other can both miss the other; the DDS bridge
// then reports the second Status writer (DdsBridge::poll) loudly.
int refuse_if_served(const setup::Config& c) {
  if (!(c.daemon.peer_check_s > 0.0)) return 0;
  dds::Participant p(0, c.dds_security);
  std::optional<dds::Reader<gl_msg_Status>> reader;
  try {
    reader.emplace(p, c.daemon.cavity, dds::Profile::kStatus);
  } catch (const dds::Error& e) {
    if (e.code() != DDS_RETCODE_NOT_ALLOWED_BY_SECURITY) throw;
    // Permissions signed before the daemon subscribed to Status (guidelock-pki grants it now).
    spdlog::warn(
        "[{}] cannot check for another guidelockd serving this cavity: the daemon's DDS "
        "permissions do not grant subscribing to guidelock_v5_Status (re-sign them with "
        "guidelock-pki); starting without the check",
        c.daemon.cavity);
    return 0;
  }
  auto& r = *reader;
  const auto deadline = std::chrono::steady_clock::now() +
                        std::chrono::duration_cast<std::chrono::steady_clock::duration>(
                            std::chrono::duration<double>(c.daemon.peer_check_s));
  std::string found;
  while (found.empty() && std::chrono::steady_clock::now() < deadline) {
    r.take_each([&](const gl_msg_Status& s, const dds_sample_info_t&) {
      if (c.daemon.cavity != s.cavity) return;
      found = fmt::format(
          "cavity '{}' is already served by guidelockd pid {} on host {} (state {}, up {:.0f} s, "
          "backend {}); stop that one first, or give this one another --cavity",
          c.daemon.cavity, s.pid, printable(s.host), printable(s.state), s.uptime_s,
          printable(s.backend));
    });
    if (found.empty()) std::this_thread::sleep_for(std::chrono::milliseconds(20));
  }
  if (found.empty()) return 0;
  spdlog::critical("{}", found);
  return kExitCavityServed;
}

namespace {

double unix_now_s() {
  return std::chrono::duration<double>(std::chrono::system_clock::now().time_since_epoch()).count();
}

// The tracked detector scale across restarts (tracked_state.hpp) and its warnings in the log:
// restored into the controller before the RT thread starts, written from the loop's status
// every kEvery while it changes and once at stop; a warning that appears or clears is logged.
class TrackedKeeper {
 public:
  static constexpr std::chrono::seconds kEvery{10};

  TrackedKeeper(Runtime& r, bool forget)
      : r_(r), cavity_(r.config.daemon.cavity), path_(tracked_state_path(r.config.daemon)) {
    const lock::ControllerOptions& o = r.controller.options;
    if (!o.track_scale) {
      spdlog::info("[{}] detector scale: as configured ([lock] track_scale = false)", cavity_);
      return;
    }
    if (path_.empty()) {
      spdlog::info(
          "[{}] detector scale: tracked, not kept across restarts (no state directory: "
          "run under systemd, or set [daemon] state_dir)",
          cavity_);
      return;
    }
    if (forget) {
      std::error_code ec;
      std::filesystem::remove(path_, ec);
      spdlog::info("[{}] detector scale: --forget-tracked: starting from the configuration{}",
                   cavity_, ec ? fmt::format(" ({} not removed: {})", path_, ec.message()) : "");
      return;
    }
    std::string why;
    try {
      if (const auto kept = read_tracked(path_, cavity_, o, unix_now_s(), why)) {
        r.loop->controller().restore_scale(kept->scale);
        const lock::TrackedScale& t = r.loop->controller().tracked();
        spdlog::info(
            "[{}] detector scale: restored from {} ({:.0f} s old): T_max {:.5g} V +- {:.2g} %, "
            "H {:.5g} V/m +- {:.2g} %, offsets {:.3g} V and {:.3g} V",
            cavity_, path_, kept->age_s, t.trans_max_V, 100 * t.trans_max_sigma, t.pdh_gain_V_per_m,
            100 * t.pdh_gain_sigma, t.trans_offset_V, t.pdh_offset_V);
      } else {
        spdlog::info("[{}] detector scale: {}; kept in {}", cavity_, why, path_);
      }
    } catch (const std::runtime_error& e) {
      spdlog::warn("[{}] detector scale: {}; starting from the configuration", cavity_, e.what());
    }
  }

  void poll(std::chrono::steady_clock::time_point now) {
    const rt::LoopStatus s = r_.loop->status();
    const std::string w = tracked_warning(s.tracked, r_.controller.options);
    if (w != warning_) {
      if (!w.empty()) {
        spdlog::warn("[{}] detector scale: {}", cavity_, w);
      } else {
        spdlog::info("[{}] detector scale: back within range (T_max {:.5g} V, H {:.5g} V/m)",
                     cavity_, s.tracked.trans_max_V, s.tracked.pdh_gain_V_per_m);
      }
      warning_ = w;
    }
    if (path_.empty() || now < next_write_) return;
    next_write_ = now + kEvery;
    if (s.tracked.sample != written_sample_) write(s.tracked);
  }

  void write() { write(r_.loop->status().tracked); }

 private:
  void write(const lock::TrackedScale& t) {
    if (path_.empty() || !t.tracking) return;
    try {
      write_tracked(path_, cavity_, t, r_.controller.options, unix_now_s());
      written_sample_ = t.sample;
      failing_ = false;
    } catch (const std::runtime_error& e) {
      if (!failing_) spdlog::error("[{}] detector scale not kept: {}", cavity_, e.what());
      failing_ = true;  // said once until it works again
    }
  }

  Runtime& r_;
  std::string cavity_;
  std::string path_;
  std::string warning_;
  std::chrono::steady_clock::time_point next_write_{};
  std::int64_t written_sample_ = -1;
  bool failing_ = false;
};

}  // namespace

int run_daemon(const CliOptions& cli) {
  spdlog::info("{} starting (pid {})", version_line("guidelockd"), ::getpid());
  // Cyclone's own warnings (samples it could not read, ...) into this log, escaped and limited.
  DdsLogSink dds_log;
  // Configuration, the check for another daemon of this cavity, backend, then the loop.
  setup::Config config = load_daemon_config(cli);
  std::vector<sim::PlantChange> plant;
  for (const auto& text : cli.plant) {
    try {
      plant.push_back(sim::parse_plant_change(text));
    } catch (const std::invalid_argument& e) {
      throw ConfigException("--plant", plant_error(e));
    }
  }
  if (const int rc = refuse_if_served(config); rc != 0) return rc;
  // So that a client on this host tells a stopped daemon from none (idl/presence.hpp).
  // Held already by a guidelockd of this host: that daemon is this cavity's, stopped (its DDS
  // participant not seen: a SIGSTOPped process sends nothing) or not; refused as a served cavity
  // (unless peer_check_s = 0 asks for no check), or the two would drive one actuator once it
  // runs again. Held by another program: a warning.
  std::optional<presence::Listener> present;
  try {
    present.emplace(config.daemon.cavity);
  } catch (const std::runtime_error& e) {
    if (dynamic_cast<const presence::Taken*>(&e) != nullptr && config.daemon.peer_check_s > 0.0) {
      const auto holder = presence::find_local(config.daemon.cavity);
      if (holder && (holder->queue_full || presence::process_name(holder->pid) == "guidelockd")) {
        spdlog::critical(
            "[{}] cavity '{}' is already served on this host: {}; stop that one "
            "first, or give this one another --cavity",
            config.daemon.cavity, config.daemon.cavity,
            presence::describe(config.daemon.cavity, *holder));
        return kExitCavityServed;
      }
    }
    spdlog::warn("[{}] {}: clients on this host will not tell this daemon stopped from gone",
                 config.daemon.cavity, e.what());
  }
  Runtime r = build_runtime(std::move(config), plant);
  const setup::Config& c = r.config;
  if (!plant.empty()) {
    spdlog::warn(
        "[{}] the simulated cavity is set apart from [sim]: {} (the controller does not "
        "know it)",
        c.daemon.cavity, sim::describe(plant));
  }
  TrackedKeeper keeper(r, cli.forget_tracked);
  spdlog::info(
      "[{}] backend {}, {} samples per block at {:g} Hz, output latency {} samples, "
      "pdh_gain_V_per_m {:g}, trans_max_V {:g}",
      c.daemon.cavity, c.daemon.backend, c.loop.block_size, c.lock.sample_rate_hz,
      c.lock.output_latency_samples, c.lock.pdh_gain_V_per_m, c.lock.trans_max_V);
  if (c.velocity_calibrated) {
    spdlog::info(
        "[{}] velocity estimator calibrated on the simulated cavity: gamma {:.3f}, "
        "scale {:.3f} (rms error {:.1f} % over 0.5-10 um/s); crossing lag {:.0f} us at 1 um/s, "
        "{:+.0f} us per decade of speed",
        c.daemon.cavity, c.lock.gamma, c.lock.velocity_scale, 100 * c.velocity_calibration_rms,
        1e6 * c.lock.crossing_lag_s, 1e6 * c.lock.crossing_lag_slope_s);
  }
  if (c.daemon.arm_on_start) {
    r.loop->rings().commands.push_to_rt(arm_command(c));
    spdlog::info("[{}] arming on start: strategy {}, mode {}, D = {:g}", c.daemon.cavity,
                 lock::to_string(c.daemon.strategy), lock::to_string(c.daemon.mode), c.lock.ratio);
  }
  install_stop_signals();
  // RT thread, then the non-RT side.
  start_rt_thread(r);
  Notifier notifier = Notifier::from_environment();
  if (notifier.enabled()) {
    spdlog::info("[{}] systemd notification on {}{}", c.daemon.cavity, notifier.socket_path(),
                 notifier.watchdog_timeout()
                     ? fmt::format(", watchdog {} ms", notifier.watchdog_timeout()->count() / 1000)
                     : std::string());
  }
  // The DDS side: created on this (normal-priority) thread, after the RT thread is running.
  DdsBridgeOptions bo;
  bo.cavity = c.daemon.cavity;
  bo.status_rate_hz = c.daemon.status_rate_hz;
  bo.heartbeat_timeout_s = c.daemon.heartbeat_timeout_s;
  bo.telemetry_batch = c.daemon.telemetry_batch;
  bo.rt_tid = r.thread->tid();
  bo.security = c.dds_security;
  bo.ack_history = c.daemon.ack_history;
  bo.ack_replay = c.daemon.ack_replay;
  bo.command_queue = c.daemon.command_queue;
  bo.snapshot_fetches = c.daemon.snapshot_fetches;
  DdsBridge bridge(*r.loop, c, r.controller, bo);
  std::unique_ptr<SnapshotService> snapshots;
  if (c.daemon.snapshots) {
    snapshots = std::make_unique<SnapshotService>(
        *r.loop, snapshot_options(c.daemon), [&bridge] { return bridge.snapshot_context(); },
        [&bridge](const snapshot::Done& d) { bridge.on_snapshot_done(d); });
    bridge.attach_snapshots(snapshots.get());
    spdlog::info(
        "[{}] snapshots: {} s before and {} s after each event ({} attempts{}{}), in {} "
        "(at most {} files, {} MiB)",
        c.daemon.cavity, c.daemon.snapshot_pre_s, c.daemon.snapshot_post_s,
        c.daemon.snapshot_attempts, c.daemon.snapshot_lock_loss ? ", lock losses" : "",
        c.daemon.snapshot_fault ? ", faults" : "", snapshots->directory(),
        c.daemon.snapshot_max_files, c.daemon.snapshot_max_mib);
  } else {
    spdlog::info("[{}] snapshots: off ([daemon] snapshots = false)", c.daemon.cavity);
  }
  SupervisorOptions so = supervisor_options(c, cli);
  so.drain_results = false;  // the bridge's command thread answers the commands' results
  Supervisor::Hooks hooks;
  hooks.on_record = [&](const lock::AttemptRecord& rec) {
    bridge.on_record(rec);
    if (snapshots) snapshots->on_record(rec);
  };
  hooks.on_log = [&](const rt::LogEvent& e) {
    if (snapshots) snapshots->on_log(e);
  };
  hooks.on_telemetry = [&](const rt::TelemetryFrame& f) { bridge.on_telemetry(f); };
  hooks.on_poll = [&](Supervisor::Clock::time_point now) {
    bridge.poll(now);
    dds_log.flush(now);
    keeper.poll(now);
    if (present) present->drain();
  };
  hooks.on_ready = [&] { bridge.set_ready(); };
  Supervisor supervisor(*r.loop, notifier, so, hooks);
  if (snapshots) snapshots->start();
  bridge.start();
  supervisor.run(*r.thread, [] { return stop_requested(); });

  // Tear-down in reverse.
  bridge.stop();
  if (snapshots) snapshots->stop();
  notifier.send("STOPPING=1");
  spdlog::info("[{}] stopping: ramping the output to zero", c.daemon.cavity);
  r.thread->request_stop();
  r.thread->join();
  supervisor.final_pass(Supervisor::Clock::now());
  supervisor.log_summary();  // also flushes pending missed-block reports
  keeper.write();
  return 0;
}

int run_latency_test(const CliOptions& cli, double seconds, bool json) {
  setup::Config config = load_daemon_config(cli);
  config.loop.pacing = rt::Pacing::kRealTime;
  config.daemon.arm_on_start = true;  // the full per-sample path, attempts included
  Runtime r = build_runtime(std::move(config));
  const setup::Config& c = r.config;
  r.loop->rings().commands.push_to_rt(arm_command(c));
  install_stop_signals();
  start_rt_thread(r);
  Notifier notifier;  // no systemd here
  SupervisorOptions so = supervisor_options(c, cli);
  so.status_interval_s = 0.0;
  // Snapshots as the daemon takes them (its attempts), and one requested every 0.1 s besides,
  // so that the snapshot thread copies and writes throughout the measurement.
  std::mutex done_mutex;
  std::vector<double> delays;
  // They go to a directory of the test's own, removed at the end: in the daemon's, with its
  // snapshot_max_files, they would push out the real snapshots kept there.
  // (The directory and its guard first: the service, and its writer thread, go before them.)
  std::string scratch;
  struct Remove {
    const std::string& dir;
    ~Remove() {
      std::error_code ec;
      if (!dir.empty()) std::filesystem::remove_all(dir, ec);
    }
  } remove_scratch{scratch};
  std::unique_ptr<SnapshotService> snapshots;
  Supervisor::Hooks hooks;
  if (c.daemon.snapshots) {
    const char* tmp = std::getenv("TMPDIR");
    std::string pattern = fmt::format("{}/guidelockd-latency-test-XXXXXX",
                                      tmp != nullptr && *tmp != '\0' ? tmp : "/tmp");
    if (::mkdtemp(pattern.data()) == nullptr) {
      throw std::runtime_error(
          fmt::format("--latency-test: cannot make a directory {} for its "
                      "snapshots: {}",
                      pattern, std::strerror(errno)));
    }
    scratch = pattern;
    snapshot::TakerOptions to = snapshot_options(c.daemon);
    to.store.dir = scratch;
    snapshots = std::make_unique<SnapshotService>(
        *r.loop, to,
        [&c] {
          snapshot::Context ctx;
          ctx.cavity = c.daemon.cavity;
          ctx.backend = c.daemon.backend;
          ctx.version = version_line("guidelockd");
          return ctx;
        },
        [&](const snapshot::Done& d) {
          std::lock_guard<std::mutex> g(done_mutex);
          if (d.ok) delays.push_back(d.delay_s);
        });
    hooks.on_record = [&](const lock::AttemptRecord& rec) { snapshots->on_record(rec); };
    hooks.on_log = [&](const rt::LogEvent& e) { snapshots->on_log(e); };
    snapshots->start();
  }
  Supervisor supervisor(*r.loop, notifier, so, hooks);

  using Clock = Supervisor::Clock;
  const auto poll_until = [&](auto done) {
    while (!done() && !stop_requested() && r.thread->running()) {
      supervisor.poll(Clock::now());
      std::this_thread::sleep_for(std::chrono::milliseconds(5));
    }
  };
  poll_until([&] { return supervisor.ready(); });
  // Measure from READY on: statistics restart at the next block, faults counted from here.
  r.loop->request_stats_reset();
  const std::uint64_t hb = r.loop->heartbeat();
  poll_until([&] { return r.loop->heartbeat() > hb + 1; });
  const rt::ThreadCounters before = rt::read_thread_counters(r.thread->tid());
  const auto t_end = Clock::now() + std::chrono::duration_cast<Clock::duration>(
                                        std::chrono::duration<double>(seconds));
  auto next_request = Clock::now();
  std::uint64_t requested = 0;
  poll_until([&] {
    if (snapshots && Clock::now() >= next_request) {
      if (!snapshots->request(0)) ++requested;
      next_request += std::chrono::milliseconds(100);
    }
    return Clock::now() >= t_end;
  });
  const rt::ThreadCounters after = rt::read_thread_counters(r.thread->tid());
  const rt::Percentiles wake = r.loop->wake_latency().percentiles();
  const rt::Percentiles exec = r.loop->exec_time().percentiles();
  const rt::LoopStatus s = r.loop->status();
  const rt::RtSetupReport rep = r.thread->report();
  r.thread->request_stop();
  r.thread->join();
  supervisor.poll(Clock::now());
  nlohmann::json snapshot_json = nullptr;
  if (snapshots) {
    snapshots->stop();
    const snapshot::TakerCounters sc = snapshots->counters();
    std::lock_guard<std::mutex> g(done_mutex);
    std::sort(delays.begin(), delays.end());
    const auto q = [&](double p) {
      return delays.empty()
                 ? 0.0
                 : delays[std::min(delays.size() - 1, static_cast<std::size_t>(
                                                          p * static_cast<double>(delays.size())))];
    };
    snapshot_json = {{"requested", requested},
                     {"taken", sc.taken},
                     {"lost", sc.lost},
                     {"failed", sc.failed},
                     {"refused", sc.refused},
                     {"delay_p50_s", q(0.5)},
                     {"delay_max_s", delays.empty() ? 0.0 : delays.back()},
                     {"directory", snapshots->directory()},
                     {"removed", true}};  // by the time the figures are printed
  }

  const auto pct = [](const rt::Percentiles& p) {
    return nlohmann::json{{"p50", p.p50_us},
                          {"p99", p.p99_us},
                          {"p999", p.p999_us},
                          {"max", p.max_us},
                          {"count", p.count}};
  };
  nlohmann::json j = {
      {"cavity", c.daemon.cavity},
      {"backend", c.daemon.backend},
      {"seconds", seconds},
      {"block_size", c.loop.block_size},
      {"period_us", 1e6 * c.loop.block_size / c.lock.sample_rate_hz},
      {"rt_priority", c.loop.rt_priority},
      {"cpu", c.loop.cpu},
      {"cycles", wake.count},
      {"wake_latency_us", pct(wake)},
      {"exec_time_us", pct(exec)},
      {"missed_blocks", s.missed_blocks},
      {"overruns", s.overruns},
      {"safe_state", s.safe_state},
      {"rt_page_faults",
       (after.minor_faults + after.major_faults) - (before.minor_faults + before.major_faults)},
      {"rt_involuntary_switches", after.involuntary_switches - before.involuntary_switches},
      {"snapshots", snapshot_json},
      {"rt_setup",
       {{"memory_lock", rep.memory_lock.granted},
        {"sched_fifo", rep.priority.granted},
        {"affinity", rep.affinity.granted},
        {"dma_latency", rep.dma_latency.granted}}},
  };
  if (json) {
    fmt::print("{}\n", j.dump());
  } else {
    fmt::print("{}\n", j.dump(2));
  }
  return 0;
}

}  // namespace gl::daemon
