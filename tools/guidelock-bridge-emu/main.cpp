// guidelock-bridge-emu: plays the DSK6713IF bridge over a pseudo-terminal (or a given serial
// device), paced in real time by the simulated cavity, closed loop with the DAC blocks it
// receives. Prints "pty: /dev/pts/N" (and "link: PATH" with --link, a symlink kept pointing at
// the current pty, as udev's /dev/serial/by-id links do) on stdout, then runs until SIGINT or
// SIGTERM (or --duration).
//
// --no-hold plays a bridge that does not apply DAC_HOLD blocks (it says so in HELLO): every gap
// in the DAC blocks is then output as zero, a servo's drive included.
//
// Fault injection (times in seconds from the first CONFIG start, the start of the stream):
//   --corrupt RATE[@AT+DUR]   flip one random bit of a sent byte with probability RATE
//   --drop RATE[@AT+DUR]      drop a sent byte with probability RATE
//   --stall AT+DUR            send nothing and read nothing for DUR (the link freezes; the
//                             cavity and the bridge's DAC rules go on)
//   --disconnect AT+DUR       close the pty (the host sees a hang-up), power-cycle the bridge,
//                             open a new pty after DUR (and repoint --link)
//   --wrong-version AT+DUR    frames sent carry protocol version 2
//
// --print-lock-config writes the [lock] calibration of the simulated cavity (what guidelockd
// derives itself for the sim backend) as TOML, for a guidelockd running the dsk backend.
#include <fcntl.h>
#include <poll.h>
#include <sched.h>
#include <signal.h>
#include <sys/mman.h>
#include <termios.h>
#include <time.h>
#include <unistd.h>

#include <atomic>
#include <cerrno>
#include <cmath>
#include <cstdio>
#include <cstring>
#include <filesystem>
#include <iostream>
#include <optional>
#include <random>
#include <stdexcept>
#include <string>
#include <vector>

#include <fmt/format.h>
#include <CLI/CLI.hpp>

#include "config/version.hpp"
#include "params/param_table.hpp"
#include "rt/clock.hpp"
#include "rt/sim/sim_backend.hpp"
#include "setup/config.hpp"
#include "setup/pipeline.hpp"
#include "tools/guidelock-bridge-emu/bridge.hpp"

namespace {

namespace fs = std::filesystem;
using gl::tools::bridge::Bridge;
using gl::tools::bridge::BridgeOptions;

std::atomic<bool> g_stop{false};
extern "C" void on_signal(int) { g_stop.store(true); }

using gl::rt::now_ns;

// Sleeps until t, or until a signal asks the emulator to stop.
void sleep_until_ns(std::int64_t t) {
  while (!gl::rt::sleep_until_ns_or_signal(t) && !g_stop) {
  }
}

// A fault window "AT+DUR" [s from stream start]; with a rate: "RATE" (always) or "RATE@AT+DUR".
struct Window {
  double at = 0.0;
  double dur = 0.0;  // < 0: forever
  double rate = 0.0;
  bool active(double t) const { return t >= at && (dur < 0 || t < at + dur); }
};

Window parse_window(const std::string& flag, const std::string& s, bool with_rate) {
  Window w;
  std::string rest = s;
  try {
    if (with_rate) {
      const auto at = s.find('@');
      w.rate = std::stod(s.substr(0, at));
      if (!(w.rate >= 0.0 && w.rate <= 1.0)) throw std::invalid_argument("rate");
      if (at == std::string::npos) {
        w.dur = -1.0;
        return w;
      }
      rest = s.substr(at + 1);
    }
    const auto plus = rest.find('+');
    if (plus == std::string::npos) throw std::invalid_argument("no +");
    w.at = std::stod(rest.substr(0, plus));
    w.dur = std::stod(rest.substr(plus + 1));
    if (!(w.at >= 0.0) || !(w.dur > 0.0)) throw std::invalid_argument("range");
  } catch (const std::exception&) {
    throw std::invalid_argument(fmt::format(
        "{} \"{}\": expected {}AT+DUR (seconds from the stream's start, DUR > 0){}", flag, s,
        with_rate ? "RATE or RATE@" : "", with_rate ? ", RATE in [0, 1]" : ""));
  }
  return w;
}

// Opens a tty read-write and makes it raw (8 bits, no echo, no line editing).
int open_raw(const std::string& path, int flags) {
  const int fd = ::open(path.c_str(), O_RDWR | O_NOCTTY | flags);
  if (fd < 0)
    throw std::runtime_error(fmt::format("cannot open {}: {}", path, std::strerror(errno)));
  termios t{};
  ::tcgetattr(fd, &t);
  ::cfmakeraw(&t);
  ::tcsetattr(fd, TCSANOW, &t);
  return fd;
}

// One pty: the master for the emulator, the slave kept open (raw) so the pty survives the host
// closing it, and so nothing echoes before the host configures it.
struct Pty {
  int master = -1;
  int slave = -1;
  std::string path;

  void open_new() {
    master = ::posix_openpt(O_RDWR | O_NOCTTY | O_NONBLOCK);
    if (master < 0 || ::grantpt(master) != 0 || ::unlockpt(master) != 0) {
      throw std::runtime_error(fmt::format("cannot create a pty: {}", std::strerror(errno)));
    }
    path = ::ptsname(master);
    slave = open_raw(path, 0);
  }
  void close_all() {
    if (slave >= 0) ::close(slave);
    if (master >= 0) ::close(master);
    slave = master = -1;
  }
};

void point_link(const std::string& link, const std::string& target) {
  if (link.empty()) return;
  const fs::path tmp = link + ".new";
  std::error_code ec;
  fs::remove(tmp, ec);
  fs::create_symlink(target, tmp);
  fs::rename(tmp, link);  // atomic: the host never sees the link missing
}

void print_lock_config(const gl::sim::CavityOptions& sim, int seed) {
  gl::setup::Config c;
  c.sim = sim;
  c.daemon.seed = seed;
  // guidelockd's own pipeline on the sim backend, and the table its `params` reads the sources
  // from (setup::parameter_sources): every value derived or calibrated there is printed.
  gl::setup::BuildOptions o;
  o.design = false;  // the calibration, whatever servo the host will run
  const gl::setup::Built b = gl::setup::build(c, o);
  std::cout << "# The simulated cavity's calibration (guidelock-bridge-emu --print-lock-config),\n"
               "# for guidelockd on the dsk backend: every value it derives or calibrates itself\n"
               "# on the sim backend for this [sim], but the loop's rate and latency, which the\n"
               "# dsk backend derives from the bridge.\n"
               "[lock]\n";
  for (const auto& p : gl::lock::controller_params()) {
    if (p.key == "sample_rate_hz" || p.key == "output_latency_samples") continue;
    const std::string& source = b.sources.find(p.key)->second;
    if (source != "derived" && source != "calibrated") continue;
    std::cout << fmt::format("{} = {:.17g}  # {}\n", p.key, gl::get_param(b.config.lock, p),
                             source);
  }
}

}  // namespace

int main(int argc, char** argv) {
  CLI::App app{"guidelock-bridge-emu: the DSK6713IF bridge, emulated over a pty"};
  app.set_version_flag("--version", gl::version_line("guidelock-bridge-emu"));
  std::string config_path, device, link;
  int seed = 1;
  double duration = 0.0;
  bool print_config = false;
  bool no_hold = false;
  std::string corrupt, drop, stall, disconnect, wrong_version;
  std::vector<std::string> plant_changes;
  app.add_option("--config", config_path,
                 "guidelockd configuration file, read and checked as guidelockd reads it; its "
                 "[sim] section sets the emulated cavity")
      ->check(CLI::ExistingFile);
  app.add_option("--device", device, "play the bridge on this serial device instead of a new pty");
  app.add_option("--link", link, "keep a symlink at this path pointing at the current pty");
  app.add_option("--seed", seed, "seed of the simulated cavity")->check(CLI::Range(0, 2147483647));
  app.add_option("--duration", duration, "stop after this many seconds (0 = run until signalled)")
      ->check(CLI::NonNegativeNumber);
  int rt_priority = 0;
  app.add_option("--rt-priority", rt_priority,
                 "run at this SCHED_FIFO priority (0 = normal), below guidelockd's RT thread")
      ->check(CLI::Range(0, 99));
  app.add_flag("--print-lock-config", print_config,
               "print the [lock] calibration guidelockd derives for the configured cavity ([sim], "
               "without --plant) as TOML and exit");
  app.add_option("--plant", plant_changes,
                 "emulate a plant set apart from [sim], which the host does not know: KEY=VALUE "
                 "or KEY*=FACTOR, or KEY*=FACTOR@SECONDS for a light level that drifts there over "
                 "that long (repeatable; repeated ramps of one key follow each other)");
  app.add_flag("--no-hold", no_hold,
               "play a bridge without DAC_HOLD: every gap in the DAC blocks is output as zero");
  app.add_option("--corrupt", corrupt,
                 "RATE[@AT+DUR]: flip a bit of a sent byte with this probability");
  app.add_option("--drop", drop, "RATE[@AT+DUR]: drop a sent byte with this probability");
  app.add_option("--stall", stall, "AT+DUR: the link sends and reads nothing");
  app.add_option("--disconnect", disconnect, "AT+DUR: close the pty; a new one after DUR");
  app.add_option("--wrong-version", wrong_version, "AT+DUR: frames carry protocol version 2");
  try {
    app.parse(argc, argv);
  } catch (const CLI::ParseError& e) {
    // --help and --version exit 0; every usage error exits 2, as documented (CLI11's own
    // codes are 105-114).
    return app.exit(e) == 0 ? 0 : 2;
  }

  try {
    gl::sim::CavityOptions sim;
    if (!config_path.empty()) {
      // The daemon's file, read as guidelockd reads it; the emulated cavity is its [sim].
      gl::setup::Config c;
      gl::ConfigErrors errors = gl::setup::load_config_file(config_path, c);
      if (errors.empty()) errors = gl::prefixed(gl::sim::validate(c.sim), "sim.");
      if (!errors.empty()) throw gl::ConfigException(std::move(errors));
      for (const auto& w : c.warnings) {
        std::cerr << fmt::format("guidelock-bridge-emu: warning: {}: {}: {}\n", config_path, w.key,
                                 w.message);
      }
      sim = c.sim;
    }
    if (print_config) {
      print_lock_config(sim, seed);
      return 0;
    }
    std::optional<Window> w_corrupt, w_drop, w_stall, w_disconnect, w_version;
    if (!corrupt.empty()) w_corrupt = parse_window("--corrupt", corrupt, true);
    if (!drop.empty()) w_drop = parse_window("--drop", drop, true);
    if (!stall.empty()) w_stall = parse_window("--stall", stall, false);
    if (!disconnect.empty()) w_disconnect = parse_window("--disconnect", disconnect, false);
    if (!wrong_version.empty()) w_version = parse_window("--wrong-version", wrong_version, false);
    if (w_disconnect && !device.empty()) {
      throw std::invalid_argument("--disconnect needs the pty (it cannot unplug --device)");
    }

    std::vector<gl::sim::PlantChange> changes;
    for (const auto& t : plant_changes) changes.push_back(gl::sim::parse_plant_change(t));
    const gl::sim::Plant plant = gl::sim::make_plant(sim, changes);
    if (!changes.empty()) {
      std::cerr << fmt::format(
          "guidelock-bridge-emu: the emulated cavity is set apart from [sim]: {}\n",
          gl::sim::describe(changes));
    }
    BridgeOptions bridge_options;
    bridge_options.holds = !no_hold;
    Bridge bridge(plant, static_cast<std::uint64_t>(seed), bridge_options);
    Pty pty;
    int fd = -1;
    if (device.empty()) {
      pty.open_new();
      fd = pty.master;
      point_link(link, pty.path);
      std::cout << "pty: " << pty.path << "\n";
      if (!link.empty()) std::cout << "link: " << link << "\n";
    } else {
      fd = open_raw(device, O_NONBLOCK);
      std::cout << "device: " << device << "\n";
    }
    std::cout.flush();

    if (rt_priority > 0) {
      sched_param sp{};
      sp.sched_priority = rt_priority;
      if (::sched_setscheduler(0, SCHED_FIFO, &sp) != 0 ||
          ::mlockall(MCL_CURRENT | MCL_FUTURE) != 0) {
        std::cerr << fmt::format(
            "guidelock-bridge-emu: warning: SCHED_FIFO {} or mlockall refused ({}); running at "
            "normal priority, expect late DAC blocks on a busy machine\n",
            rt_priority, std::strerror(errno));
      }
    }
    struct sigaction sa {};
    sa.sa_handler = on_signal;
    sigaction(SIGINT, &sa, nullptr);
    sigaction(SIGTERM, &sa, nullptr);
    signal(SIGPIPE, SIG_IGN);

    std::mt19937_64 rng(static_cast<std::uint64_t>(seed) * 7919 + 1);
    std::uniform_real_distribution<double> u01(0.0, 1.0);
    std::uniform_int_distribution<int> bit(0, 7);
    const double fs = bridge.sample_rate_hz();
    const std::int64_t t_start = now_ns();
    std::int64_t grid = t_start;
    std::optional<std::int64_t> stream_t0;
    bool disconnected = false;
    bool version_set = false;
    bool on_corrupt = false, on_drop = false, on_stall = false, on_disconnect = false,
         on_version = false;
    std::vector<std::uint8_t> rx(8192), tx, backlog;
    constexpr std::size_t kTxFifoBytes = 65536;  // the bridge's transmit buffer: 64 ms of stream
    std::uint64_t sent_bytes = 0, reanchors = 0, overflows = 0;
    std::int64_t max_behind_ns = 0;  // the longest this process fell behind its clock

    while (!g_stop.load()) {
      const std::int64_t now = now_ns();
      if (duration > 0.0 && now - t_start > static_cast<std::int64_t>(duration * 1e9)) break;
      if (!stream_t0 && bridge.streaming()) stream_t0 = now;
      const double t = stream_t0 ? static_cast<double>(now - *stream_t0) * 1e-9 : -1.0;
      const bool stalled = w_stall && t >= 0 && w_stall->active(t);
      // Announce each fault window on stdout as it opens and closes (tests time the reaction).
      const auto announce = [&](const char* name, const std::optional<Window>& w, bool& was) {
        const bool on = w && t >= 0 && w->active(t);
        if (on != was) std::cout << "fault " << name << (on ? " on" : " off") << std::endl;
        was = on;
      };
      announce("corrupt", w_corrupt, on_corrupt);
      announce("drop", w_drop, on_drop);
      announce("stall", w_stall, on_stall);
      announce("disconnect", w_disconnect, on_disconnect);
      announce("wrong-version", w_version, on_version);

      // Disconnect and reconnect.
      if (w_disconnect && t >= 0) {
        const bool want_down = w_disconnect->active(t);
        if (want_down && !disconnected) {
          pty.close_all();
          fd = -1;
          bridge.reset_link();
          backlog.clear();
          disconnected = true;
          std::cerr << fmt::format("guidelock-bridge-emu: t={:.3f} s disconnected\n", t);
        } else if (!want_down && disconnected) {
          pty.open_new();
          fd = pty.master;
          point_link(link, pty.path);
          disconnected = false;
          std::cout << "pty: " << pty.path << std::endl;
          std::cerr << fmt::format("guidelock-bridge-emu: t={:.3f} s reconnected on {}\n", t,
                                   pty.path);
        }
      }
      const bool bad_version = w_version && t >= 0 && w_version->active(t);
      if (bad_version != version_set) {
        bridge.set_version(bad_version ? 2 : gl::rt::dsk::kProtocolVersion);
        version_set = bad_version;
      }

      // Host bytes in.
      if (fd >= 0 && !stalled) {
        for (;;) {
          const ssize_t n = ::read(fd, rx.data(), rx.size());
          if (n > 0) {
            bridge.receive({rx.data(), static_cast<std::size_t>(n)});
            continue;
          }
          break;  // EAGAIN, or EIO while no host has the pty open
        }
      }

      // One tick of the sample clock.
      const int samples = bridge.advance();

      // Bytes out, through the fault injectors.
      if (fd < 0 || stalled) {
        bridge.discard_output();  // the link is down or frozen: what the bridge sent is lost
      } else {
        const auto out = bridge.output();
        tx.clear();
        const bool corrupting = w_corrupt && t >= 0 && w_corrupt->active(t);
        const bool dropping = w_drop && t >= 0 && w_drop->active(t);
        for (std::uint8_t b : out) {
          if (dropping && u01(rng) < w_drop->rate) continue;
          if (corrupting && u01(rng) < w_corrupt->rate)
            b ^= static_cast<std::uint8_t>(1U << bit(rng));
          tx.push_back(b);
        }
        bridge.discard_output();
        // The pty takes what fits; the rest waits for the next tick (the bridge's transmit
        // FIFO), so a frame is never cut. A FIFO that overflows loses whole ticks of output.
        if (backlog.size() + tx.size() > kTxFifoBytes) {
          ++overflows;
        } else {
          backlog.insert(backlog.end(), tx.begin(), tx.end());
        }
        std::size_t off = 0;
        while (off < backlog.size()) {
          const ssize_t n = ::write(fd, backlog.data() + off, backlog.size() - off);
          if (n <= 0) break;
          off += static_cast<std::size_t>(n);
        }
        backlog.erase(backlog.begin(), backlog.begin() + static_cast<std::ptrdiff_t>(off));
        sent_bytes += off;
      }

      // Real-time pacing on an absolute grid. A real bridge never falls behind; this process
      // can (it is not alone on the machine). Catching up would send a burst of blocks whose
      // DAC answers cannot be back in time, so a late tick re-anchors the grid instead: the
      // simulated cavity just runs slower than the wall clock for that tick, and the host
      // gets more time, never less.
      const std::int64_t tick = static_cast<std::int64_t>(std::llround(samples * 1e9 / fs));
      grid += tick;
      const std::int64_t after = now_ns();
      if (after - grid > tick) {
        max_behind_ns = std::max(max_behind_ns, after - grid);
        grid = after;
        ++reanchors;
      }
      sleep_until_ns(grid);
    }
    const auto& c = bridge.counters();
    std::cerr << fmt::format(
        "guidelock-bridge-emu: {} ADC blocks, {} DAC blocks applied, {} late (at most {} "
        "samples), {} early, {} samples without a value (zero, or held after DAC_HOLD), {} DAC "
        "timeouts, {} "
        "host CRC errors, {} bytes sent, {} re-anchors, {} transmit overflows, {} host sequence "
        "gaps\n",
        c.adc_blocks, c.dac_blocks, c.heartbeat.late_dac_blocks, c.max_late_samples,
        c.early_dac_blocks, c.heartbeat.held_samples, c.heartbeat.dac_timeouts,
        c.heartbeat.crc_errors, sent_bytes, reanchors, overflows, c.sequence_gaps);
    const auto& lh = c.late_histogram;
    std::cerr << fmt::format(
        "guidelock-bridge-emu: late DAC blocks by lateness [samples]: <=20 {}, <=40 {}, <=100 {}, "
        "<=200 {}, <=1000 {}, more {}; this process fell behind by up to {:.1f} ms\n",
        lh[0], lh[1], lh[2], lh[3], lh[4], lh[5], static_cast<double>(max_behind_ns) * 1e-6);
    pty.close_all();
    if (!link.empty()) {
      std::error_code ec;
      fs::remove(link, ec);
    }
    return 0;
  } catch (const std::exception& e) {
    std::cerr << "guidelock-bridge-emu: " << e.what() << "\n";
    return 1;
  }
}
