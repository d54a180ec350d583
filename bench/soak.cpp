// bench/soak MINUTES [--json] [--check]: guidelockd on the simulated backend in real time for
// MINUTES, under everything a control room does to it at once:
//   - an operator cycling it: arm, lock, hold 2 s, release (it rests 2 s and re-arms by itself),
//     and while it rests a parameter set that the loop applies (rest_s, 2 s or 2.5 s);
//   - a reliable telemetry reader and a LockEvent follower, which must lose nothing;
//   - 100 commands/s from 500 client ids (far more than the daemon's max_clients, so its
//     client table turns over all the time): parameter sets that change nothing (ratio to its
//     own value: answered without reaching the loop) or are invalid (out of range, unknown
//     key), and arms with an unknown strategy; every one must be answered;
//   - a client joining and leaving every 2 s (a participant of its own: reads Status and
//     Parameters, sends one command, goes).
// It reports locks, attempt records lost, telemetry batches lost (sequence gaps) and samples
// missing between batches, commands sent and answered, the round trip of those answered (p50,
// p99, max), and the daemon's RSS and open file descriptors at the baseline (after the first
// minute, or a third of a shorter run) and at the end. --check: exit 1 unless nothing was lost,
// no descriptor was added and, in runs of 3 minutes or more, RSS grew less than 1 MiB after the
// baseline (the first minute is the daemon's warm-up: RSS rises about 4 MiB, then stays).
// Every participant uses the project's loopback-only configuration (CYCLONEDDS_URI is set to it
// unless the caller set one).
#include <dirent.h>
#include <signal.h>
#include <unistd.h>

#include <algorithm>
#include <atomic>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <fstream>
#include <map>
#include <mutex>
#include <optional>
#include <random>
#include <set>
#include <string>
#include <thread>
#include <vector>

#include <nlohmann/json.hpp>

#include "bench/daemon_run.hpp"
#include "clients/client.hpp"
#include "config/version.hpp"
#include "studies/statistics.hpp"
#include "tests/integration/support/process.hpp"

namespace {

using namespace std::chrono_literals;
using Clock = std::chrono::steady_clock;
using gl::testing::Process;
using json = nlohmann::json;

using gl::studies::quantile;

std::uint64_t rss_kib(pid_t pid) {
  std::ifstream in("/proc/" + std::to_string(pid) + "/status");
  for (std::string line; std::getline(in, line);) {
    if (line.rfind("VmRSS:", 0) == 0) return std::stoull(line.substr(6));
  }
  return 0;
}

int open_fds(pid_t pid) {
  const std::string dir = "/proc/" + std::to_string(pid) + "/fd";
  DIR* d = opendir(dir.c_str());
  if (d == nullptr) return -1;
  int n = 0;
  while (const dirent* e = readdir(d)) {
    if (e->d_name[0] != '.') ++n;
  }
  closedir(d);
  return n;
}

struct Sample {
  double t_s;
  std::uint64_t rss_kib;
  int fds;
};

// What the observers saw (each written by its own thread, read at the end).
struct Seen {
  std::atomic<std::uint64_t> batches{0}, batch_gaps{0}, sample_gaps{0};
  std::atomic<std::uint64_t> events{0}, locks_seen{0};
  std::mutex mutex;
  std::set<std::uint32_t> attempts;  // attempt numbers of this boot's records (0: declined)
};

gl_msg_Command command(const std::string& cavity, const std::string& client, std::uint64_t corr,
                       gl_msg_CommandKind kind, const char* strategy, gl_msg_Setting* settings,
                       std::uint32_t n_settings) {
  gl_msg_Command c{};
  c.cavity = const_cast<char*>(cavity.c_str());
  c.client = const_cast<char*>(client.c_str());
  c.correlation = corr;
  c.kind = kind;
  c.strategy = const_cast<char*>(strategy);
  c.mode = const_cast<char*>("");
  c.snapshot = const_cast<char*>("");
  c.ratio = NAN;
  c.settings = {n_settings, n_settings, settings, false};
  return c;
}

}  // namespace

int main(int argc, char** argv) {
  double minutes = -1;
  bool as_json = false, check = false;
  for (int i = 1; i < argc; ++i) {
    const std::string a = argv[i];
    if (a == "--json") {
      as_json = true;
    } else if (a == "--check") {
      check = true;
    } else if (a == "--version") {
      std::printf("%s\n", gl::version_line("soak").c_str());
      return 0;
    } else if (a == "-h" || a == "--help") {
      std::printf("usage: soak MINUTES [--json] [--check]\n");
      return 0;
    } else {
      const auto m = gl::bench::parse_minutes("soak", a);
      if (!m) return 2;
      minutes = *m;
    }
  }
  if (minutes <= 0) {
    std::fprintf(stderr, "usage: soak MINUTES [--json] [--check]\n");
    return 2;
  }
  gl::bench::use_loopback(GL_LOOPBACK_XML);
  const std::string cavity = "soak-" + std::to_string(getpid());
  Process daemon(GL_GUIDELOCKD, {"--cavity", cavity, "--seed", "1"});
  const pid_t pid = daemon.pid();
  const auto t_start = Clock::now();
  const auto duration = std::chrono::duration<double>(minutes * 60.0);
  const double baseline_s = std::min(60.0, minutes * 60.0 / 3.0);

  gl::client::Client op(cavity, "soak-operator");
  if (!op.wait_for_daemon(30s)) {
    std::fprintf(stderr, "soak: guidelockd did not come up within 30 s:\n%s\n",
                 daemon.err().c_str());
    return 1;
  }
  // A rest of 2 s after each release (30 s by default) makes the cycle a few seconds long.
  if (!gl::bench::set_rest(op, 2.0, "soak")) return 1;
  gl::dds::Participant& part = op.participant();
  gl::dds::Reader<gl_msg_Status> status_reader(part, cavity, gl::dds::Profile::kStatus);
  std::atomic<bool> stop{false};            // the load, the joins and the operator stop
  std::atomic<bool> stop_observing{false};  // then the readers, once the last answers are in
  Seen seen;
  std::mutex status_mutex;
  std::optional<gl_msg_Status> status;
  std::string boot;

  // Observers: the reliable telemetry reader, the LockEvent follower, Status.
  std::thread observer([&] {
    gl::dds::Participant p;
    gl::dds::Reader<gl_msg_Telemetry> tele(p, cavity, gl::dds::Profile::kTelemetryReliable);
    gl::dds::Reader<gl_msg_LockEvent> events(p, cavity, gl::dds::Profile::kLockEvent);
    gl::dds::WaitSet ws(p);
    ws.attach_reader(tele.get());
    ws.attach_reader(events.get());
    std::optional<std::uint64_t> last_seq;
    std::int64_t next_sample = -1;
    while (!stop_observing.load()) {
      ws.wait(50ms);
      tele.take_each(
          [&](const gl_msg_Telemetry& t, const dds_sample_info_t&) {
            ++seen.batches;
            if (last_seq && t.seq != *last_seq + 1) seen.batch_gaps += t.seq - *last_seq - 1;
            last_seq = t.seq;
            // Controller samples per frame: dt_s over the controller's sample interval (t0_s is
            // first_sample's time).
            if (t.first_sample > 0 && t.t0_s > 0.0) {
              const auto per_frame = static_cast<std::int64_t>(
                  std::llround(t.dt_s * static_cast<double>(t.first_sample) / t.t0_s));
              if (next_sample >= 0 && t.first_sample != next_sample) ++seen.sample_gaps;
              next_sample = t.first_sample + static_cast<std::int64_t>(t.pdh_V._length) * per_frame;
            }
          },
          256);
      events.take_each([&](const gl_msg_LockEvent& e, const dds_sample_info_t&) {
        ++seen.events;
        if (std::string_view(e.outcome) == "locked") ++seen.locks_seen;
        std::lock_guard<std::mutex> g(seen.mutex);
        if (e.attempt > 0) seen.attempts.insert(e.attempt);
      });
    }
  });
  const auto latest_status = [&]() -> std::optional<gl_msg_Status> {
    status_reader.take_each([&](const gl_msg_Status& s, const dds_sample_info_t&) {
      std::lock_guard<std::mutex> g(status_mutex);
      status = s;
    });
    std::lock_guard<std::mutex> g(status_mutex);
    return status;
  };

  // The load: 100 commands/s from 500 client ids, answers matched on their own reader.
  struct Load {
    std::uint64_t sent = 0, answered = 0, rejected = 0;
    std::vector<double> rtt_ms;
    std::map<std::pair<std::string, std::uint64_t>, Clock::time_point> waiting;
  } load;
  std::mutex load_mutex;
  std::thread loader([&] {
    gl::dds::Participant p;
    gl::dds::Writer<gl_msg_Command> w(p, cavity, gl::dds::Profile::kCommand);
    gl::dds::Reader<gl_msg_CommandAck> acks(p, cavity, gl::dds::Profile::kCommandAck);
    while (!stop.load() && (w.matched_readers() < 1 || acks.matched_writers() < 1)) {
      std::this_thread::sleep_for(10ms);
    }
    std::this_thread::sleep_for(500ms);  // both sides matched (the daemon's too)
    std::mt19937 rng(1);
    const auto period = 10ms;
    auto next = Clock::now();
    std::uint64_t corr = 0;
    // After the stop, the answers still on their way are waited for (10 s at most).
    Clock::time_point drain_until{};
    for (;;) {
      const auto now = Clock::now();
      if (stop.load()) {
        if (drain_until == Clock::time_point{}) drain_until = now + 10s;
        std::lock_guard<std::mutex> g(load_mutex);
        if (load.waiting.empty() || now >= drain_until) break;
      } else if (now >= next) {
        next += period;
        const std::string client = "soak-load-" + std::to_string(rng() % 500);
        ++corr;
        gl_msg_Setting s{};
        gl_msg_Command c{};
        switch (corr % 4) {
          case 0:  // valid: ratio to the value it has
            s = {const_cast<char*>("ratio"), 0.1};
            c = command(cavity, client, corr, gl_msg_SET_PARAMETERS, "", &s, 1);
            break;
          case 1:  // out of range
            s = {const_cast<char*>("ratio"), 2.0};
            c = command(cavity, client, corr, gl_msg_SET_PARAMETERS, "", &s, 1);
            break;
          case 2:  // unknown key
            s = {const_cast<char*>("ratoi"), 0.1};
            c = command(cavity, client, corr, gl_msg_SET_PARAMETERS, "", &s, 1);
            break;
          default:  // unknown strategy
            c = command(cavity, client, corr, gl_msg_ARM, "soak", nullptr, 0);
            break;
        }
        {
          std::lock_guard<std::mutex> g(load_mutex);
          load.waiting[{client, corr}] = Clock::now();
          ++load.sent;
        }
        if (w.write(c) < 0) {
          std::lock_guard<std::mutex> g(load_mutex);
          load.waiting.erase({client, corr});
          --load.sent;
        }
      }
      acks.take_each(
          [&](const gl_msg_CommandAck& a, const dds_sample_info_t&) {
            if (a.result == gl_msg_ACCEPTED) return;
            std::lock_guard<std::mutex> g(load_mutex);
            const auto it = load.waiting.find({a.client, a.correlation});
            if (it == load.waiting.end()) return;
            load.rtt_ms.push_back(
                std::chrono::duration<double, std::milli>(Clock::now() - it->second).count());
            ++load.answered;
            if (a.result == gl_msg_REJECTED) ++load.rejected;
            load.waiting.erase(it);
          },
          256);
      std::this_thread::sleep_for(1ms);
    }
  });

  // Clients joining and leaving.
  std::atomic<std::uint64_t> joins{0}, join_failures{0};
  std::thread joiner([&] {
    while (!stop.load()) {
      {
        gl::client::Client c(cavity);
        gl::client::CommandSpec spec;
        spec.kind = gl_msg_SET_PARAMETERS;
        spec.settings = {{"ratio", 5.0}};  // refused: answered, nothing changed
        const auto out = c.send(spec, 10s);
        ++joins;
        if (!out.final) ++join_failures;
      }
      for (int i = 0; i < 20 && !stop.load(); ++i) std::this_thread::sleep_for(100ms);
    }
  });

  // The operator's cycle, and the daemon's memory and descriptors once a second.
  std::vector<Sample> samples;
  std::uint64_t arms = 0, releases = 0, applied_sets = 0;
  bool rest_toggle = false;
  Clock::time_point locked_since{};
  std::optional<gl_msg_Status> first_status;
  while (Clock::now() - t_start < duration) {
    std::this_thread::sleep_for(1s);
    const double t = std::chrono::duration<double>(Clock::now() - t_start).count();
    samples.push_back({t, rss_kib(pid), open_fds(pid)});
    if (!daemon.running()) break;
    const auto s = latest_status();
    if (!s) continue;
    if (!first_status) first_status = s;
    const std::string_view state = s->state;
    if (state == "idle") {
      gl::client::CommandSpec arm;
      arm.kind = gl_msg_ARM;
      arm.strategy = "model";
      if (op.send(arm, 10s).final) ++arms;
    } else if (state == "locked") {
      if (locked_since == Clock::time_point{}) locked_since = Clock::now();
      if (Clock::now() - locked_since >= 2s) {
        gl::client::CommandSpec rel;
        rel.kind = gl_msg_RELEASE;
        if (op.send(rel, 10s).final) ++releases;
        locked_since = {};
      }
    } else if (state == "resting") {
      locked_since = {};
      gl::client::CommandSpec rest;
      rest.kind = gl_msg_SET_PARAMETERS;
      rest_toggle = !rest_toggle;
      rest.settings = {{"rest_s", rest_toggle ? 2.5 : 2.0}};
      const auto out = op.send(rest, 10s);
      if (out.final && out.final->status == gl_msg_COMPLETED) ++applied_sets;
    } else {
      locked_since = {};
    }
  }
  // Stop the load and the operator's cycle (a disarm ends an attempt in progress, whose record
  // then goes out), let the last answers and records arrive, then read the end state.
  stop.store(true);
  loader.join();
  joiner.join();
  op.send(gl::client::CommandSpec{}, 10s);
  std::this_thread::sleep_for(2s);
  const auto end_status = latest_status();
  std::this_thread::sleep_for(1s);  // the records Status counted are on their way
  stop_observing.store(true);
  observer.join();
  const bool alive = daemon.running();
  const Sample end = {std::chrono::duration<double>(Clock::now() - t_start).count(), rss_kib(pid),
                      open_fds(pid)};
  daemon.signal(SIGTERM);
  daemon.wait_exit(20s);

  Sample base = samples.empty() ? end : samples.front();
  for (const auto& s : samples) {
    if (s.t_s <= baseline_s) base = s;
  }
  std::uint64_t attempts_status = end_status ? end_status->attempts : 0;
  std::uint64_t locks_status = end_status ? end_status->locks : 0;
  // Every attempt Status counted (1..attempts) must have had its record seen.
  std::uint64_t records_lost = 0;
  {
    std::lock_guard<std::mutex> g(seen.mutex);
    for (std::uint64_t a = 1; a <= attempts_status; ++a) {
      if (seen.attempts.count(static_cast<std::uint32_t>(a)) == 0) ++records_lost;
    }
  }
  std::uint64_t unanswered = 0;
  std::vector<double> rtt;
  {
    std::lock_guard<std::mutex> g(load_mutex);
    unanswered = load.waiting.size();
    rtt = load.rtt_ms;
  }
  std::vector<std::uint64_t> rss_trace;
  for (std::size_t i = 9; i < samples.size(); i += 10) rss_trace.push_back(samples[i].rss_kib);
  const long rss_growth = static_cast<long>(end.rss_kib) - static_cast<long>(base.rss_kib);
  json j = {
      {"minutes", minutes},
      {"daemon_alive_at_end", alive},
      {"locks", locks_status},
      {"attempts", attempts_status},
      {"arms", arms},
      {"releases", releases},
      {"parameter_sets_applied", applied_sets},
      {"lock_events_seen", seen.events.load()},
      {"lock_event_records_lost", records_lost},
      {"telemetry_batches", seen.batches.load()},
      {"telemetry_batches_lost", seen.batch_gaps.load()},
      {"telemetry_sample_gaps", seen.sample_gaps.load()},
      {"daemon_telemetry_dropped", end_status ? end_status->loop.telemetry_dropped : 0},
      {"commands_sent", load.sent},
      {"commands_answered", load.answered},
      {"commands_rejected", load.rejected},
      {"acks_lost", unanswered},
      {"command_roundtrip_ms",
       {{"p50", quantile(rtt, 0.5)}, {"p99", quantile(rtt, 0.99)}, {"max", quantile(rtt, 1.0)}}},
      {"clients_joined", joins.load()},
      {"client_joins_unanswered", join_failures.load()},
      {"rss_kib",
       {{"baseline_t_s", base.t_s},
        {"baseline", base.rss_kib},
        {"end", end.rss_kib},
        {"growth_after_baseline", rss_growth}}},
      {"open_fds", {{"baseline", base.fds}, {"end", end.fds}}},
      {"rss_kib_every_10_s", rss_trace},
      {"overruns", end_status ? end_status->loop.overruns : 0},
      {"missed_blocks", end_status ? end_status->loop.missed_blocks : 0},
  };
  // The daemon's memory warms up over its first minute (Cyclone's and the allocator's pools):
  // RSS is judged from a baseline at 60 s, so in runs of 3 minutes and more.
  const bool rss_judged = minutes >= 3.0;
  const bool ok = alive && records_lost == 0 && seen.batch_gaps.load() == 0 && unanswered == 0 &&
                  join_failures.load() == 0 && (!rss_judged || rss_growth < 1024) &&
                  end.fds <= base.fds && locks_status > 0;
  j["rss_judged"] = rss_judged;
  j["goals_met"] = ok;
  if (as_json) {
    std::printf("%s\n", j.dump(2).c_str());
  } else {
    std::printf(
        "soak %.1f min: %llu locks in %llu attempts (%llu arms, %llu releases, %llu parameter "
        "sets applied)\n"
        "  lock events seen %llu, records lost %llu\n"
        "  telemetry batches %llu, lost %llu, sample gaps %llu (daemon dropped %llu frames)\n"
        "  commands sent %llu, answered %llu (%llu rejected as meant), unanswered %llu; round "
        "trip p50 %.2f ms, p99 %.2f ms, max %.1f ms\n"
        "  clients joined and left %llu (unanswered %llu)\n"
        "  daemon RSS %llu KiB at %.0f s, %llu KiB at the end (%+ld KiB); open fds %d -> %d\n"
        "  RT loop: %llu overruns, %llu missed blocks (the host's stalls: compare cyclictest)\n"
        "  goals (nothing lost, RSS < +1 MiB after the baseline%s, no fd growth): %s\n",
        minutes, static_cast<unsigned long long>(locks_status),
        static_cast<unsigned long long>(attempts_status), static_cast<unsigned long long>(arms),
        static_cast<unsigned long long>(releases), static_cast<unsigned long long>(applied_sets),
        static_cast<unsigned long long>(seen.events.load()),
        static_cast<unsigned long long>(records_lost),
        static_cast<unsigned long long>(seen.batches.load()),
        static_cast<unsigned long long>(seen.batch_gaps.load()),
        static_cast<unsigned long long>(seen.sample_gaps.load()),
        static_cast<unsigned long long>(end_status ? end_status->loop.telemetry_dropped : 0),
        static_cast<unsigned long long>(load.sent), static_cast<unsigned long long>(load.answered),
        static_cast<unsigned long long>(load.rejected), static_cast<unsigned long long>(unanswered),
        quantile(rtt, 0.5), quantile(rtt, 0.99), quantile(rtt, 1.0),
        static_cast<unsigned long long>(joins.load()),
        static_cast<unsigned long long>(join_failures.load()),
        static_cast<unsigned long long>(base.rss_kib), base.t_s,
        static_cast<unsigned long long>(end.rss_kib), rss_growth, base.fds, end.fds,
        static_cast<unsigned long long>(end_status ? end_status->loop.overruns : 0),
        static_cast<unsigned long long>(end_status ? end_status->loop.missed_blocks : 0),
        rss_judged ? "" : " (not judged under 3 min)", ok ? "met" : "NOT MET");
  }
  if (!alive) std::fprintf(stderr, "soak: guidelockd died:\n%s\n", daemon.err().c_str());
  return check && !ok ? 1 : 0;
}
