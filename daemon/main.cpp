// guidelockd: the guided-lock control daemon. Reads like chrony's main(): logging, then the
// chosen program (daemon, configuration check, latency test); setup errors are caught once here,
// logged, and turned into a non-zero exit status.
#include <cstdlib>
#include <iostream>
#include <string_view>

#include <spdlog/sinks/stdout_color_sinks.h>
#include <spdlog/spdlog.h>
#include <CLI/CLI.hpp>

#include "daemon/app.hpp"

namespace {

// stderr only; journald adds its own timestamps when it collects the stream.
void init_logging() {
  auto logger = spdlog::stderr_color_mt("guidelockd");
  if (std::getenv("JOURNAL_STREAM") != nullptr) {
    logger->set_pattern("[%l] %v");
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
  init_logging();

  CLI::App app{"guidelockd: guided lock acquisition of a suspended optical cavity"};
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
  app.add_option("--check-config", check_path,
                 "check FILE, print every error with its key and valid range; exit 2 on errors");
  app.add_option("--latency-test", latency_s,
                 "run the RT loop for SECONDS and print its timing statistics")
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
  } catch (const gl::daemon::ConfigException& e) {
    spdlog::critical("configuration has {} error(s):", e.errors().size());
    for (const auto& err : e.errors()) spdlog::critical("  {}: {}", err.key, err.message);
    return 1;
  } catch (const std::exception& e) {
    spdlog::critical("{}", e.what());
    return 1;
  }
}
