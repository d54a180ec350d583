// snapshot-bench [--seconds S] [--json]: the snapshot goals, measured.
//
//  1. The RT loop's own work with snapshots off and on: `guidelockd --latency-test S` four times,
//     off, on, off, on (on: the daemon's snapshots of its attempts plus one requested every
//     0.1 s), the exec-time p50 and p99 of each; the goal is p99 on within 5 % of off.
//  2. A burst: 100 SNAPSHOT commands at once to a running guidelockd (100 clients in this
//     process, released together): each answered COMPLETED with a file of its own, none refused,
//     lost or failed, and each file on disk within 1 s of its event.
//  3. A fetch over DDS: one of them, FETCH_SNAPSHOT, timed, compared byte for byte.
// Loopback only (config/cyclonedds-loopback.xml unless CYCLONEDDS_URI is set).
#include <sys/wait.h>
#include <unistd.h>

#include <algorithm>
#include <atomic>
#include <chrono>
#include <condition_variable>
#include <cstdio>
#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <iostream>
#include <memory>
#include <mutex>
#include <set>
#include <string>
#include <thread>
#include <vector>

#include <fmt/format.h>
#include <nlohmann/json.hpp>

#include "clients/client.hpp"
#include "studies/statistics.hpp"
#include "tests/integration/support/process.hpp"

namespace {

namespace fs = std::filesystem;
using json = nlohmann::json;
using namespace std::chrono_literals;

const std::string kDaemon = GL_GUIDELOCKD;

std::string slurp(const fs::path& p) {
  std::ifstream f(p, std::ios::binary);
  return std::string(std::istreambuf_iterator<char>(f), std::istreambuf_iterator<char>());
}

json latency_run(const fs::path& work, bool snapshots, double seconds) {
  const fs::path cfg = work / (snapshots ? "on.toml" : "off.toml");
  {
    std::ofstream f(cfg);
    f << "[daemon]\nsnapshots = " << (snapshots ? "true" : "false") << "\nsnapshot_dir = \""
      << (work / "latency-files").string() << "\"\n[loop]\nrt_priority = 80\ncpu = "
      << std::max(0, static_cast<int>(std::thread::hardware_concurrency()) - 1) << "\n";
  }
  const auto r = gl::testing::run(
      kDaemon, {"--latency-test", fmt::format("{}", seconds), "--json", "--config", cfg.string()},
      std::chrono::milliseconds(static_cast<long>(seconds * 1000) + 60000));
  if (r.code != 0) throw std::runtime_error("guidelockd --latency-test failed: " + r.err);
  return json::parse(r.out.substr(r.out.find('{')));
}

using gl::studies::median;

}  // namespace

int main(int argc, char** argv) {
  double seconds = 20.0;
  bool as_json = false;
  for (int i = 1; i < argc; ++i) {
    const std::string a = argv[i];
    if (a == "--json") {
      as_json = true;
    } else if (a == "--seconds" && i + 1 < argc) {
      seconds = std::atof(argv[++i]);
    } else {
      std::fprintf(stderr, "usage: snapshot-bench [--seconds S] [--json]\n");
      return 2;
    }
  }
  if (std::getenv("CYCLONEDDS_URI") == nullptr) {
    setenv("CYCLONEDDS_URI", "file://" GL_LOOPBACK_XML, 1);
  }
  const fs::path work = fs::temp_directory_path() / fmt::format("gl-snapshot-bench-{}", getpid());
  fs::create_directories(work);
  json out;
  try {
    // 1. exec time, off and on, interleaved.
    std::vector<double> p99_off, p99_on, p50_off, p50_on;
    json runs = json::array();
    for (int k = 0; k < 4; ++k) {
      const bool on = k % 2 == 1;
      const json j = latency_run(work, on, seconds);
      (on ? p99_on : p99_off).push_back(j["exec_time_us"]["p99"].get<double>());
      (on ? p50_on : p50_off).push_back(j["exec_time_us"]["p50"].get<double>());
      runs.push_back({{"snapshots", on},
                      {"exec_time_us", j["exec_time_us"]},
                      {"wake_latency_us", j["wake_latency_us"]},
                      {"missed_blocks", j["missed_blocks"]},
                      {"snapshot_counts", j["snapshots"]}});
    }
    const double off99 = median(p99_off), on99 = median(p99_on);
    out["exec_time"] = {{"runs", runs},
                        {"p50_off_us", median(p50_off)},
                        {"p50_on_us", median(p50_on)},
                        {"p99_off_us", off99},
                        {"p99_on_us", on99},
                        {"p99_ratio", off99 > 0 ? on99 / off99 : 0.0}};

    // 2. a burst of 100 requests.
    const fs::path files = work / "burst-files";
    const fs::path cfg = work / "burst.toml";
    {
      std::ofstream f(cfg);
      f << "[daemon]\nsnapshot_dir = \"" << files.string() << "\"\n";
    }
    const std::string cavity = fmt::format("bench{}", getpid());
    gl::testing::Process daemon(kDaemon, {"--cavity", cavity, "--config", cfg.string()});
    constexpr int kBurst = 100;
    std::vector<std::unique_ptr<gl::client::Client>> clients;
    for (int i = 0; i < kBurst; ++i)
      clients.push_back(std::make_unique<gl::client::Client>(cavity));
    for (auto& c : clients) {
      if (!c->wait_for_daemon(30s)) throw std::runtime_error("no daemon within 30 s");
    }
    std::mutex m;
    std::condition_variable go;
    bool released = false;
    std::vector<std::string> reasons(kBurst);
    std::vector<int> exits(kBurst, -1);
    std::vector<std::thread> threads;
    for (int i = 0; i < kBurst; ++i) {
      threads.emplace_back([&, i] {
        {
          std::unique_lock<std::mutex> g(m);
          go.wait(g, [&] { return released; });
        }
        gl::client::CommandSpec spec;
        spec.kind = gl_msg_SNAPSHOT;
        const auto r = clients[i]->send(spec, 30s);
        exits[i] = r.exit;
        reasons[i] = r.final ? r.final->reason : r.message;
      });
    }
    const auto t0 = std::chrono::steady_clock::now();
    {
      std::lock_guard<std::mutex> g(m);
      released = true;
    }
    go.notify_all();
    for (auto& t : threads) t.join();
    const double burst_s =
        std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
    int completed = 0;
    std::vector<double> delays;
    std::set<std::string> ids;
    std::string first_error;
    for (int i = 0; i < kBurst; ++i) {
      if (exits[i] != gl::client::kOk) {
        if (first_error.empty()) first_error = reasons[i];
        continue;
      }
      ++completed;
      ids.insert(reasons[i].substr(0, reasons[i].find(' ')));
      const auto at = reasons[i].find("on disk ");
      if (at != std::string::npos) delays.push_back(std::atof(reasons[i].c_str() + at + 8));
    }
    std::size_t on_disk = 0;
    for (const auto& id : ids) on_disk += fs::exists(files / (id + ".h5")) ? 1 : 0;
    std::sort(delays.begin(), delays.end());
    const auto list =
        gl::testing::run(GL_GUIDELOCKCTL, {"--cavity", cavity, "snapshots", "--json"}, 20s);
    json counters = list.code == 0 ? json::parse(list.out) : json();
    counters.erase("snapshots");
    out["burst"] = {{"requests", kBurst},
                    {"completed", completed},
                    {"distinct_files", ids.size()},
                    {"files_on_disk", on_disk},
                    {"seconds", burst_s},
                    {"delay_p50_s", delays.empty() ? 0.0 : delays[delays.size() / 2]},
                    {"delay_max_s", delays.empty() ? 0.0 : delays.back()},
                    {"daemon_counters", counters},
                    {"first_error", first_error}};

    // 3. one fetch.
    if (!ids.empty()) {
      const std::string id = *ids.rbegin();
      const auto f = gl::client::fetch_snapshot(*clients[0], id, 30s);
      const std::string original = slurp(files / (id + ".h5"));
      const double s = std::chrono::duration<double>(f.elapsed).count();
      out["fetch"] = {
          {"id", id},
          {"exit", f.exit},
          {"bytes", f.bytes.size()},
          {"pieces", f.pieces},
          {"seconds", s},
          {"mib_per_s", s > 0 ? static_cast<double>(f.bytes.size()) / (1 << 20) / s : 0.0},
          {"identical", std::string(f.bytes.begin(), f.bytes.end()) == original}};
    }
    clients.clear();
    daemon.signal(SIGTERM);
    daemon.wait_exit(10s);
  } catch (const std::exception& e) {
    std::fprintf(stderr, "snapshot-bench: %s\n", e.what());
    fs::remove_all(work);
    return 1;
  }
  fs::remove_all(work);
  if (as_json) {
    std::cout << out.dump(2) << '\n';
    return 0;
  }
  const json& e = out["exec_time"];
  const json& b = out["burst"];
  std::cout << fmt::format(
      "snapshot-bench ({} s per latency run)\n"
      "  RT loop exec time p99: {:.2f} us off, {:.2f} us on (ratio {:.3f}; goal <= 1.05); p50 "
      "{:.2f} / {:.2f} us\n"
      "  burst: {} requests, {} completed, {} distinct files on disk, in {:.2f} s; event to file "
      "p50 {:.3f} s, max {:.3f} s (goal < 1 s); daemon: {}\n",
      seconds, e["p99_off_us"].get<double>(), e["p99_on_us"].get<double>(),
      e["p99_ratio"].get<double>(), e["p50_off_us"].get<double>(), e["p50_on_us"].get<double>(),
      b["requests"].get<int>(), b["completed"].get<int>(), b["files_on_disk"].get<std::size_t>(),
      b["seconds"].get<double>(), b["delay_p50_s"].get<double>(), b["delay_max_s"].get<double>(),
      b["daemon_counters"].dump());
  if (out.contains("fetch")) {
    const json& f = out["fetch"];
    std::cout << fmt::format(
        "  fetch: {} bytes in {} pieces, {:.3f} s ({:.1f} MiB/s), identical: {}\n",
        f["bytes"].get<std::size_t>(), f["pieces"].get<std::size_t>(), f["seconds"].get<double>(),
        f["mib_per_s"].get<double>(), f["identical"].get<bool>());
  }
  return 0;
}
