// bench/dds-roundtrip: command-to-ack round trip through guidelockd next to ddsperf's ping on
// the same machine in the same run, and the RT loop's wake latency with telemetry on and off.
// Prints a summary, or with --json one JSON object:
//   command_roundtrip_us {p50, p99}     write of a Command to its COMPLETED ack (>= 1000 disarms)
//   command_accepted_us {p50, p99}      write to the ACCEPTED ack (validated and queued)
//   ddsperf_ping_us {p50, p99}          ddsperf ping/pong round trip (medians of its 1 s lines)
//   rt_cpu                              the CPU the daemon's RT thread was pinned to (--rt-cpu)
//   loop_p99_us {telemetry_on, telemetry_off}   the daemon's wake latency p99 (Status): medians
//                                       of 3 alternating 3 s runs each (the runs too, under
//                                       telemetry_on_runs / telemetry_off_runs), and
//                                       with_commands: the command run's (telemetry on)
//   discovery_ms                        a new client's participant created to its Command writer
//                                       and CommandAck reader matched with the daemon's (median)
//   secure_command_roundtrip_us {p50, p99}, secure_command_accepted_us, secure_discovery_ms,
//   secure_loop_p99_us                  the same with DDS Security on (daemon and client, a PKI
//                                       made by tools/guidelock-pki in a temporary directory)
// The command run and the secure run are alike (telemetry at 10 kHz with a reliable reader,
// 1000 commands, then the discovery trials), so their figures compare. Every participant uses
// the project's loopback-only configuration (CYCLONEDDS_URI is set to it here unless the caller
// set one), with the security QoS properties in the secure run.
#include <signal.h>
#include <unistd.h>

#include <algorithm>
#include <atomic>
#include <charconv>
#include <chrono>
#include <cstdio>
#include <cstdlib>
#include <fstream>
#include <iostream>
#include <regex>
#include <sstream>
#include <string>
#include <string_view>
#include <thread>
#include <vector>

#include <nlohmann/json.hpp>

#include "clients/client.hpp"
#include "config/version.hpp"
#include "studies/statistics.hpp"
#include "tests/integration/support/process.hpp"

namespace {

using namespace std::chrono_literals;
using gl::testing::Process;
using json = nlohmann::json;

using gl::studies::quantile;

// ddsperf's per-second lines: "... size 12 mean 14.2us min 10.9us 50% 12.0us 90% ... 99% 42us".
json ddsperf_baseline(double seconds) {
  Process pong("/usr/bin/ddsperf", {"-D", std::to_string(static_cast<int>(seconds) + 2), "pong"});
  std::this_thread::sleep_for(500ms);
  Process ping("/usr/bin/ddsperf", {"-D", std::to_string(static_cast<int>(seconds)), "ping"});
  ping.wait_exit(std::chrono::seconds(static_cast<int>(seconds) + 10));
  pong.wait_exit(5s);
  const std::regex line(R"(50% ([0-9.]+)us 90% [0-9.]+us 99% ([0-9.]+)us)");
  std::vector<double> p50, p99;
  const std::string out = ping.out();
  for (auto it = std::sregex_iterator(out.begin(), out.end(), line); it != std::sregex_iterator();
       ++it) {
    p50.push_back(std::stod((*it)[1]));
    p99.push_back(std::stod((*it)[2]));
  }
  return {{"p50", quantile(p50, 0.5)}, {"p99", quantile(p99, 0.5)}, {"lines", p50.size()}};
}

// The CPU the daemon's RT thread is pinned to ([loop] cpu), -1 for none; by default the last
// CPU, as a commissioner would isolate it. On the 2-core development VM the medians of the
// telemetry on/off runs differed by 0, 0, 3 and 11 % pinned, and by 5, 16 and 28 % unpinned
// (seven runs of this program); the spread between runs of one side was up to a factor of 2.
int g_rt_cpu = -1;

std::string write_config(const std::string& path, int telemetry_decimation,
                         const std::string& secure_dir = {}) {
  std::ofstream f(path);
  f << "[loop]\ntelemetry_decimation = " << telemetry_decimation << "\ncpu = " << g_rt_cpu << "\n";
  if (!secure_dir.empty()) f << "[dds]\nsecurity = true\nsecure_dir = \"" << secure_dir << "\"\n";
  return path;
}

// Waits for a Status sample and returns it as the client sees it.
bool read_status(gl::dds::Reader<gl_msg_Status>& r, gl_msg_Status& out, double timeout_s) {
  const auto deadline = std::chrono::steady_clock::now() +
                        std::chrono::milliseconds(static_cast<long>(timeout_s * 1000));
  bool got = false;
  while (!got && std::chrono::steady_clock::now() < deadline) {
    r.take_each([&](const gl_msg_Status& s, const dds_sample_info_t&) {
      out = s;
      got = true;
    });
    if (!got) std::this_thread::sleep_for(20ms);
  }
  return got;
}

struct DaemonRun {
  double loop_p99_us = NAN;
  std::vector<double> roundtrip_us, accepted_us, discovery_ms;
  std::uint64_t telemetry_batches = 0;
};

constexpr int kDiscoveryTrials = 7;
constexpr int kLoopPairs = 3;      // telemetry on/off runs of the loop comparison
constexpr double kLoopRunS = 3.0;  // each [s]

DaemonRun run_daemon(const std::string& daemon, const std::string& cavity,
                     const std::string& config, double seconds, int commands, bool read_telemetry,
                     const gl::dds::SecurityOptions& security = {}) {
  DaemonRun result;
  Process d(daemon, {"--cavity", cavity, "--config", config});
  gl::dds::Participant p(0, security);
  gl::dds::Reader<gl_msg_Status> status(p, cavity, gl::dds::Profile::kStatus);
  gl_msg_Status s{};
  if (!read_status(status, s, 20.0))
    throw std::runtime_error("the daemon did not start:\n" + d.err());
  const auto start = std::chrono::steady_clock::now();

  std::atomic<bool> stop{false};
  std::thread tele;
  if (read_telemetry) {
    tele = std::thread([&] {
      gl::dds::Participant tp(0, security);
      gl::dds::Reader<gl_msg_Telemetry> r(tp, cavity, gl::dds::Profile::kTelemetryReliable);
      while (!stop) {
        r.take_each(
            [&](const gl_msg_Telemetry&, const dds_sample_info_t&) { ++result.telemetry_batches; });
        std::this_thread::sleep_for(2ms);
      }
    });
  }
  if (commands > 0) {
    gl::client::Client client(cavity, "bench-roundtrip", security);
    gl::client::CommandSpec disarm;
    disarm.kind = gl_msg_DISARM;
    for (int i = 0; i < commands; ++i) {
      const auto out = client.send(disarm, 5s);
      if (out.exit != 0) throw std::runtime_error("command failed: " + out.message);
      result.roundtrip_us.push_back(
          std::chrono::duration<double, std::micro>(out.to_final).count());
      result.accepted_us.push_back(
          std::chrono::duration<double, std::micro>(out.to_accepted).count());
    }
    // Discovery: a fresh participant each time, until both command endpoints match the daemon.
    for (int i = 0; i < kDiscoveryTrials; ++i) {
      const auto t0 = std::chrono::steady_clock::now();
      gl::client::Client c(cavity, "bench-discovery-" + std::to_string(i), security);
      if (!c.wait_for_daemon(20s)) throw std::runtime_error("discovery trial timed out");
      result.discovery_ms.push_back(
          std::chrono::duration<double, std::milli>(std::chrono::steady_clock::now() - t0).count());
    }
  }
  const auto elapsed = std::chrono::steady_clock::now() - start;
  const auto left = std::chrono::duration<double>(seconds) - elapsed;
  if (left > 0s) std::this_thread::sleep_for(left);
  // The latest Status (published a few times a second) carries the loop's p99 since READY.
  std::this_thread::sleep_for(300ms);
  while (status.take_each([&](const gl_msg_Status& st, const dds_sample_info_t&) { s = st; }) > 0) {
  }
  result.loop_p99_us = s.loop.wake_latency_p99_us;
  stop = true;
  if (tele.joinable()) tele.join();
  d.signal(SIGTERM);
  d.wait_exit(10s);
  return result;
}

}  // namespace

int main(int argc, char** argv) {
  // dds-roundtrip [--rt-cpu N] [GUIDELOCKD]
  std::string daemon = GL_GUIDELOCKD;
  bool as_json = false;
  g_rt_cpu = static_cast<int>(sysconf(_SC_NPROCESSORS_ONLN)) - 1;
  for (int i = 1; i < argc; ++i) {
    const std::string a = argv[i];
    if (a == "--rt-cpu" && i + 1 < argc) {
      const std::string_view v = argv[++i];
      const int cpus = static_cast<int>(sysconf(_SC_NPROCESSORS_ONLN));
      int cpu = 0;
      const auto [end, ec] = std::from_chars(v.data(), v.data() + v.size(), cpu);
      if (ec != std::errc{} || end != v.data() + v.size() || cpu < -1 || cpu >= cpus) {
        std::cerr << "dds-roundtrip: --rt-cpu '" << v << "' is not valid; valid: -1 (no pinning) "
                  << "or a CPU in [0, " << cpus - 1 << "]\n";
        return 2;
      }
      g_rt_cpu = cpu;
    } else if (a == "--json") {
      as_json = true;
    } else if (a == "--version") {
      std::cout << gl::version_line("dds-roundtrip") << "\n";
      return 0;
    } else if (a == "--help" || a == "-h") {
      std::cout << "dds-roundtrip: command round trips and telemetry rates against a guidelockd it "
                   "starts (default: the one built alongside); prints a summary, or with --json "
                   "one JSON object (its keys: the header of bench/dds_roundtrip.cpp)\n"
                   "usage: dds-roundtrip [--json] [--rt-cpu N (-1: no pinning)] [--version] "
                   "[GUIDELOCKD]\n";
      return 0;
    } else if (a.rfind("--", 0) == 0) {
      std::cerr << "usage: dds-roundtrip [--json] [--rt-cpu N (-1: no pinning)] [--version] "
                   "[GUIDELOCKD]\n";
      return 2;
    } else {
      daemon = a;
    }
  }
  if (std::getenv("CYCLONEDDS_URI") == nullptr) {
    setenv("CYCLONEDDS_URI", "file://" GL_LOOPBACK_XML, 1);
  }
  try {
    const std::string cavity = "bench" + std::to_string(getpid());
    const json ping = ddsperf_baseline(5.0);
    const std::string dir = "/tmp/gl-bench-" + std::to_string(getpid());
    std::system(("mkdir -p " + dir).c_str());
    const std::string on_toml = write_config(dir + "/on.toml", 20);
    const std::string off_toml = write_config(dir + "/off.toml", 0);
    // The loop with telemetry on (10 kHz, a reliable reader) and off, nothing else running:
    // alternating short runs, so a change of the machine's background load (this is a shared
    // VM) falls on both sides alike; the medians of the runs are compared.
    std::vector<double> loop_on, loop_off;
    for (int i = 0; i < kLoopPairs; ++i) {
      const std::string n = std::to_string(i);
      loop_on.push_back(
          run_daemon(daemon, cavity + "t" + n, on_toml, kLoopRunS, 0, true).loop_p99_us);
      loop_off.push_back(
          run_daemon(daemon, cavity + "o" + n, off_toml, kLoopRunS, 0, false).loop_p99_us);
    }
    const DaemonRun on = run_daemon(daemon, cavity, on_toml, 5.0, 1000, true);
    // The secure run, after every plain participant of this process is gone.
    const std::string pki = dir + "/pki";
    const std::string make_pki =
        std::string(GL_GUIDELOCK_PKI) + " --out " + pki + " --cavities " + cavity + "s >/dev/null";
    if (std::system(make_pki.c_str()) != 0) throw std::runtime_error("guidelock-pki failed");
    gl::dds::SecurityOptions operator_identity;
    operator_identity.enabled = true;
    operator_identity.files = gl::dds::security_files_in(pki + "/operator");
    const DaemonRun sec =
        run_daemon(daemon, cavity + "s", write_config(dir + "/sec.toml", 20, pki + "/daemon"), 5.0,
                   1000, true, operator_identity);
    std::system(("rm -rf " + dir).c_str());
    const json out = {
        {"command_roundtrip_us",
         {{"p50", quantile(on.roundtrip_us, 0.5)},
          {"p99", quantile(on.roundtrip_us, 0.99)},
          {"n", on.roundtrip_us.size()}}},
        {"command_accepted_us",
         {{"p50", quantile(on.accepted_us, 0.5)}, {"p99", quantile(on.accepted_us, 0.99)}}},
        {"ddsperf_ping_us", ping},
        {"loop_p99_us",
         {{"telemetry_on", quantile(loop_on, 0.5)},
          {"telemetry_off", quantile(loop_off, 0.5)},
          {"telemetry_on_runs", loop_on},
          {"telemetry_off_runs", loop_off},
          {"with_commands", on.loop_p99_us}}},
        {"telemetry_batches_read", on.telemetry_batches},
        {"discovery_ms", quantile(on.discovery_ms, 0.5)},
        {"secure_command_roundtrip_us",
         {{"p50", quantile(sec.roundtrip_us, 0.5)},
          {"p99", quantile(sec.roundtrip_us, 0.99)},
          {"n", sec.roundtrip_us.size()}}},
        {"secure_command_accepted_us",
         {{"p50", quantile(sec.accepted_us, 0.5)}, {"p99", quantile(sec.accepted_us, 0.99)}}},
        {"secure_discovery_ms", quantile(sec.discovery_ms, 0.5)},
        {"discovery_trials", kDiscoveryTrials},
        {"secure_loop_p99_us", sec.loop_p99_us},
        {"secure_telemetry_batches_read", sec.telemetry_batches},
        {"rt_cpu", g_rt_cpu},
    };
    if (as_json) {
      std::cout << out.dump() << std::endl;
      return 0;
    }
    const auto us = [&](const char* key, const char* q) { return out[key][q].get<double>(); };
    std::printf(
        "command round trip (write to COMPLETED, %zu disarms): p50 %.0f us, p99 %.0f us; to "
        "ACCEPTED p50 %.0f us\n"
        "ddsperf ping/pong round trip on this machine now:      p50 %.0f us, p99 %.0f us\n"
        "a new client's discovery (participant to matched):     %.0f ms (median of %d)\n"
        "RT loop wake latency p99: telemetry on %.1f us, off %.1f us (medians of %d runs each), "
        "with 1000 commands %.1f us (RT thread on CPU %d)\n"
        "with DDS Security: round trip p50 %.0f us, p99 %.0f us; discovery %.0f ms; loop p99 "
        "%.1f us\n",
        on.roundtrip_us.size(), us("command_roundtrip_us", "p50"),
        us("command_roundtrip_us", "p99"), us("command_accepted_us", "p50"), ping.value("p50", NAN),
        ping.value("p99", NAN), out["discovery_ms"].get<double>(), kDiscoveryTrials,
        out["loop_p99_us"]["telemetry_on"].get<double>(),
        out["loop_p99_us"]["telemetry_off"].get<double>(), kLoopPairs, on.loop_p99_us, g_rt_cpu,
        us("secure_command_roundtrip_us", "p50"), us("secure_command_roundtrip_us", "p99"),
        out["secure_discovery_ms"].get<double>(), sec.loop_p99_us);
    return 0;
  } catch (const std::exception& e) {
    std::cerr << "dds-roundtrip: " << e.what() << "\n";
    return 1;
  }
}
