// guidelockd: the guided-lock control daemon. Reads like chrony's main(): logging, then the
// chosen program (daemon, configuration check, latency test); setup errors are caught once here,
// logged, and turned into a non-zero exit status.
#include <malloc.h>
#include <sys/stat.h>
#include <unistd.h>

#include <cstdio>
#include <cstdlib>
#include <iostream>
#include <iterator>
#include <memory>
#include <string_view>

#include <spdlog/pattern_formatter.h>
#include <spdlog/sinks/stdout_color_sinks.h>
#include <spdlog/spdlog.h>
#include <CLI/CLI.hpp>

#include "config/version.hpp"
#include "daemon/app.hpp"

namespace {

// True when standard error is the journal's stream: systemd sets JOURNAL_STREAM to its
// "device:inode" (systemd.exec(5)); a service whose stderr was redirected elsewhere keeps the
// variable, so the stream itself is compared.
bool stderr_is_journal() {
  const char* js = std::getenv("JOURNAL_STREAM");
  if (js == nullptr) return false;
  unsigned long long dev = 0, ino = 0;
  if (std::sscanf(js, "%llu:%llu", &dev, &ino) != 2) return false;
  struct stat st {};
  if (::fstat(STDERR_FILENO, &st) != 0) return false;
  return static_cast<unsigned long long>(st.st_dev) == dev &&
         static_cast<unsigned long long>(st.st_ino) == ino;
}

// The journal's priority prefix (sd-daemon(3): "<3>" is LOG_ERR), which journald strips and
// keeps as the line's PRIORITY, so that `journalctl -p err -u guidelockd` finds the errors. The
// lines stay on the stream (in order with anything else the process writes, and kept when
// journald restarts), with no library call on the logging path.
class JournalPriority final : public spdlog::custom_flag_formatter {
 public:
  void format(const spdlog::details::log_msg& msg, const std::tm&,
              spdlog::memory_buf_t& dest) override {
    static constexpr std::string_view kPrefix[] = {"<7>", "<7>", "<6>", "<4>", "<3>", "<2>", "<6>"};
    const auto i = static_cast<std::size_t>(msg.level);
    const std::string_view p = i < std::size(kPrefix) ? kPrefix[i] : "<6>";
    dest.append(p.data(), p.data() + p.size());
  }
  std::unique_ptr<custom_flag_formatter> clone() const override {
    return std::make_unique<JournalPriority>();
  }
};

// stderr only. Under journald: the priority prefix, no timestamp (the journal adds its own).
void init_logging() {
  auto logger = spdlog::stderr_color_mt("guidelockd");
  if (stderr_is_journal()) {
    auto f = std::make_unique<spdlog::pattern_formatter>();
    f->add_flag<JournalPriority>('*').set_pattern("%*[%l] %v");
    logger->set_formatter(std::move(f));
  } else {
    logger->set_pattern("%Y-%m-%d %H:%M:%S.%e [%^%l%$] %v");
  }
  spdlog::set_default_logger(logger);
  if (const char* level = std::getenv("GUIDELOCK_LOG_LEVEL")) {
    // from_str() turns any unknown name into "off", which would silence even the fatal errors.
    const spdlog::level::level_enum l = spdlog::level::from_str(level);
    if (l == spdlog::level::off && std::string_view(level) != "off") {
      spdlog::warn(
          "GUIDELOCK_LOG_LEVEL=\"{}\" is not a level (trace, debug, info, warning, error, "
          "critical, off); logging at info",
          level);
    } else {
      spdlog::set_level(l);
    }
  }
}

}  // namespace

int main(int argc, char** argv) {
  // One malloc arena for every thread, from the first one on: a thread started before the RT
  // set-up (the peer check's DDS threads) would otherwise leave an arena of its own behind,
  // which later threads reuse and which the heap prefault does not cover (rt/thread_setup.cpp).
  mallopt(M_ARENA_MAX, 1);
  init_logging();

  CLI::App app{"guidelockd: guided lock acquisition of a suspended optical cavity"};
  app.set_version_flag("--version", gl::version_line("guidelockd"));
  gl::daemon::CliOptions cli;
  std::string check_path;
  double latency_s = 0.0;
  bool json = false;
  std::string backend;
  std::string cavity;
  // A missing file is a configuration error like any other (exit 1, reported by
  // load_config_file), not a command-line error.
  app.add_option("--config", cli.config_path, "configuration file (TOML); default: built-in");
  app.add_option("--backend", backend, "device backend (overrides daemon.backend): sim or dsk");
  app.add_option("--cavity", cavity,
                 "short cavity name keying everything published (overrides daemon.cavity)");
  int seed = -1;
  app.add_option("--seed", seed, "seed of the simulated backend (overrides daemon.seed)")
      ->check(CLI::Range(0, 2147483647));
  app.add_flag("--arm", cli.arm, "arm on start (guided lock with the [daemon] strategy)");
  app.add_option("--plant", cli.plant,
                 "sim backend: run a plant set apart from [sim], which the controller is derived "
                 "from and does not know: KEY=VALUE or KEY*=FACTOR, or KEY*=FACTOR@SECONDS for a "
                 "light level that drifts there over that long (repeatable; repeated ramps of one "
                 "key follow each other)");
  app.add_flag("--forget-tracked", cli.forget_tracked,
               "start from the configured detector scale, and remove the one kept by an earlier "
               "run ([daemon] state_dir)");
  app.add_option("--check-config", check_path,
                 "check FILE, print every error with its key and valid range; exit 2 on errors");
  app.add_option("--latency-test", latency_s,
                 "run the RT loop for SECONDS and print its timing statistics (with [daemon] "
                 "snapshots on, it takes the daemon's snapshots and requests one every 0.1 s "
                 "besides, so that the snapshot thread works throughout; they go to a temporary "
                 "directory, removed at the end, not to snapshot_dir)")
      ->check(CLI::Range(0.1, 86400.0));
  app.add_flag("--json", json, "--latency-test: one JSON object on one line");
  // Test hook for the watchdog test: stall the RT loop after SECONDS. Hidden (empty group).
  app.add_option("--test-stall-after", cli.test_stall_after_s)->group("");
  try {
    app.parse(argc, argv);
  } catch (const CLI::ParseError& e) {
    // --help and --version exit 0; every usage error exits 2, as documented (CLI11's own
    // codes are 105-114).
    return app.exit(e) == 0 ? 0 : 2;
  }
  if (!backend.empty()) cli.backend = backend;
  if (!cavity.empty()) cli.cavity = cavity;
  if (seed >= 0) cli.seed = seed;

  try {
    if (!check_path.empty()) return gl::daemon::check_config(check_path);
    if (latency_s > 0.0) return gl::daemon::run_latency_test(cli, latency_s, json);
    return gl::daemon::run_daemon(cli);
  } catch (const gl::ConfigException& e) {
    spdlog::critical("configuration has {} error(s):", e.errors().size());
    for (const auto& err : e.errors()) spdlog::critical("  {}: {}", err.key, err.message);
    return 1;
  } catch (const std::exception& e) {
    spdlog::critical("{}", e.what());
    return 1;
  }
}
