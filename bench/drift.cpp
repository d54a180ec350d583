// bench/drift MINUTES [--plant SPEC ...] [--hold S] [--rest S] [--json]: guidelockd on the
// simulated backend in real time, cycled by an operator (arm once; then lock, hold 2.5 s, release,
// rest 10 s, re-armed by the daemon itself) for MINUTES while the plant's light level drifts, as a
// lab's does over a day (docs/method.md, Section 13). The rest lets the swing a release leaves
// decay (the pendulum's 3.2 s time constant) as the daemon's own 30 s does, three times faster. By
// default the laser power ramps from x1 to x0.7 over the first half of the run and on to x1.2 over
// the second (`--plant laser_power_W*=0.7@T --plant laser_power_W*=1.2@T`, T half the run); --plant
// replaces that with any [sim] changes (sim/plant.hpp).
//
// It reports, from the daemon's own LockEvent records and Status:
//   - locks, the attempts each took (first-attempt fraction, mean attempts), faults;
//   - after every lock (0.5 s into it, the tracking has had its first lock chunks), the tracked
//     T_max and H against the plant's truth, which the sim backend publishes in its counters
//     (plant_trans_max_uV, plant_pdh_gain_mV_per_nm): the largest and rms errors and every lock's;
//   - the loop gain at the calibration line at the end of each hold (null when the hold ends
//     before the line's first measurement, 1.1 s into the lock), and the light level the run
//     went through.
// The goals of the light-level issue: >= 99 % of the locks at the first attempt, no fault, the
// tracked T_max within 1 % of the truth after every lock. --check: exit 1 unless they are met.
#include <signal.h>
#include <unistd.h>

#include <algorithm>
#include <atomic>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <map>
#include <mutex>
#include <optional>
#include <string>
#include <thread>
#include <vector>

#include <fmt/format.h>
#include <nlohmann/json.hpp>

#include "bench/daemon_run.hpp"
#include "clients/client.hpp"
#include "config/version.hpp"
#include "tests/integration/support/process.hpp"

namespace {

using namespace std::chrono_literals;
using Clock = std::chrono::steady_clock;
using gl::testing::Process;
using json = nlohmann::json;

struct LockSeen {
  double t_s = 0.0;            // run time of the measurement [s]
  std::uint32_t attempts = 0;  // attempts this lock took (since the previous lock)
  double trans_max_truth_V = 0.0, trans_max_tracked_V = 0.0;
  double pdh_gain_truth = 0.0, pdh_gain_tracked = 0.0;  // [V/m]
  double loop_gain = NAN;  // |G| at the line at the end of the hold; NaN (null): not measured
  std::string trans_max_source;
};

double counter(const gl_msg_Status& s, std::string_view name) {
  for (std::uint32_t i = 0; i < s.backend_counters._length; ++i) {
    if (name == s.backend_counters._buffer[i].reason) {
      return static_cast<double>(s.backend_counters._buffer[i].count);
    }
  }
  return NAN;
}

int usage() {
  std::fprintf(stderr,
               "usage: drift MINUTES [--plant KEY*=FACTOR[@SECONDS] ...] [--hold S] [--rest S] "
               "[--json] [--check]\n");
  return 2;
}

}  // namespace

int main(int argc, char** argv) {
  double minutes = -1, hold_s = 2.5, rest_s = 10.0;
  bool as_json = false, check = false;
  std::vector<std::string> plant;
  for (int i = 1; i < argc; ++i) {
    const std::string a = argv[i];
    const auto value = [&](double lo, double hi) -> double {
      if (i + 1 >= argc) return NAN;
      char* end = nullptr;
      const double v = std::strtod(argv[++i], &end);
      return *end == '\0' && v >= lo && v <= hi ? v : NAN;
    };
    if (a == "--json") {
      as_json = true;
    } else if (a == "--check") {
      check = true;
    } else if (a == "--version") {
      std::printf("%s\n", gl::version_line("drift").c_str());
      return 0;
    } else if (a == "-h" || a == "--help") {
      usage();
      return 0;
    } else if (a == "--plant" && i + 1 < argc) {
      plant.push_back(argv[++i]);
    } else if (a == "--hold") {
      if (!std::isfinite(hold_s = value(0.6, 600))) return usage();
    } else if (a == "--rest") {
      if (!std::isfinite(rest_s = value(0, 600))) return usage();
    } else {
      const auto m = gl::bench::parse_minutes("drift", a);
      if (!m) return 2;
      minutes = *m;
    }
  }
  if (minutes <= 0) return usage();
  if (plant.empty()) {
    const std::string half = fmt::format("{:g}", minutes * 30.0);
    plant = {"laser_power_W*=0.7@" + half, "laser_power_W*=1.2@" + half};
  }
  gl::bench::use_loopback(GL_LOOPBACK_XML);
  const std::string cavity = "drift-" + std::to_string(getpid());
  std::vector<std::string> args = {"--cavity", cavity, "--seed", "1"};
  for (const auto& p : plant) {
    args.push_back("--plant");
    args.push_back(p);
  }
  Process daemon(GL_GUIDELOCKD, args);
  const auto t_start = Clock::now();
  const auto run_s = [&] { return std::chrono::duration<double>(Clock::now() - t_start).count(); };

  gl::client::Client op(cavity, "drift-operator");
  if (!op.wait_for_daemon(30s)) {
    std::fprintf(stderr, "drift: guidelockd did not come up within 30 s:\n%s\n",
                 daemon.err().c_str());
    return 1;
  }
  if (!gl::bench::set_rest(op, rest_s, "drift")) return 1;
  gl::dds::Participant& part = op.participant();
  gl::dds::Reader<gl_msg_Status> status_reader(part, cavity, gl::dds::Profile::kStatus);
  gl::dds::Reader<gl_msg_LockEvent> events(part, cavity, gl::dds::Profile::kLockEvent);
  // The latest Status; its sequences belong to the sample, so the plant's truth is read out of
  // the backend counters while it is on loan.
  std::optional<gl_msg_Status> status;
  double truth_V = NAN, truth_H = NAN;
  std::vector<std::uint32_t> lock_attempts;  // attempt numbers of the locking records
  std::uint64_t records = 0, declined = 0;
  std::map<std::string, std::uint64_t> aborted;  // aborted attempts by reason
  const auto take = [&] {
    status_reader.take_each([&](const gl_msg_Status& s, const dds_sample_info_t&) {
      status = s;
      status->aborts = {};
      status->backend_counters = {};
      truth_V = counter(s, "plant_trans_max_uV") * 1e-6;
      truth_H = counter(s, "plant_pdh_gain_mV_per_nm") * 1e6;
    });
    events.take_each([&](const gl_msg_LockEvent& e, const dds_sample_info_t&) {
      ++records;
      if (e.attempt == 0) ++declined;
      if (std::string_view(e.outcome) == "aborted") ++aborted[e.reason];
      if (std::string_view(e.outcome) == "locked") lock_attempts.push_back(e.attempt);
    });
  };

  std::vector<LockSeen> locks;
  std::uint64_t arms = 0, releases = 0;
  double truth_min = INFINITY, truth_max = 0.0;
  Clock::time_point locked_since{};
  bool measured = false;
  const auto duration = std::chrono::duration<double>(minutes * 60.0);
  while (Clock::now() - t_start < duration && daemon.running()) {
    std::this_thread::sleep_for(100ms);
    take();
    if (!status) continue;
    const gl_msg_Status& s = *status;
    if (std::isfinite(truth_V)) {
      truth_min = std::min(truth_min, truth_V);
      truth_max = std::max(truth_max, truth_V);
    }
    const std::string_view state = s.state;
    if (state == "idle") {
      gl::client::CommandSpec arm;
      arm.kind = gl_msg_ARM;
      arm.strategy = "model";
      if (op.send(arm, 10s).final) ++arms;
    } else if (state == "locked") {
      if (locked_since == Clock::time_point{}) {
        locked_since = Clock::now();
        measured = false;
      }
      // 0.5 s into the lock: its first lock chunks are in, the status is fresh.
      if (!measured && Clock::now() - locked_since >= 500ms && s.tracked.lock_chunks > 0) {
        LockSeen l;
        l.t_s = run_s();
        l.trans_max_truth_V = truth_V;
        l.trans_max_tracked_V = s.tracked.trans_max_V;
        l.pdh_gain_truth = truth_H;
        l.pdh_gain_tracked = std::fabs(s.tracked.pdh_gain_V_per_m);
        l.trans_max_source = s.tracked.trans_max_source;
        locks.push_back(l);
        measured = true;
      }
      if (Clock::now() - locked_since >= std::chrono::duration<double>(hold_s)) {
        // The line measures after 0.1 s of settling and line_average_s (1 s) of lock: a hold
        // shorter than that ends before its first measurement.
        if (measured && !locks.empty() && s.tracked.lines > 0) {
          locks.back().loop_gain = s.tracked.loop_gain_at_line;
        }
        gl::client::CommandSpec rel;
        rel.kind = gl_msg_RELEASE;
        if (op.send(rel, 10s).final) ++releases;
        locked_since = {};
      }
    } else {
      locked_since = {};
    }
  }
  op.send(gl::client::CommandSpec{}, 10s);  // disarm
  std::this_thread::sleep_for(1s);
  take();
  const bool alive = daemon.running();
  daemon.signal(SIGTERM);
  daemon.wait_exit(20s);

  // Attempts per lock from the records: the attempt numbers of consecutive locks.
  std::vector<std::uint32_t> per_lock;
  std::uint32_t previous = 0;
  for (const std::uint32_t a : lock_attempts) {
    per_lock.push_back(a - previous);
    previous = a;
  }
  const std::size_t n = per_lock.size();
  std::size_t first = 0;
  double sum = 0.0;
  for (const auto a : per_lock) {
    first += a == 1 ? 1 : 0;
    sum += a;
  }
  double worst_t = 0.0, rms_t = 0.0, worst_h = 0.0;
  double gain_min = NAN, gain_max = NAN;  // over the holds that measured the line
  std::size_t gains = 0;
  json every = json::array();
  for (const auto& l : locks) {
    const double e = l.trans_max_tracked_V / l.trans_max_truth_V - 1.0;
    const double eh = l.pdh_gain_tracked / l.pdh_gain_truth - 1.0;
    worst_t = std::max(worst_t, std::fabs(e));
    worst_h = std::max(worst_h, std::fabs(eh));
    if (std::isfinite(l.loop_gain)) {
      ++gains;
      gain_min = std::fmin(gain_min, l.loop_gain);
      gain_max = std::fmax(gain_max, l.loop_gain);
    }
    rms_t += e * e;
    every.push_back({{"t_s", l.t_s},
                     {"trans_max_truth_V", l.trans_max_truth_V},
                     {"trans_max_tracked_V", l.trans_max_tracked_V},
                     {"trans_max_error", e},
                     {"trans_max_source", l.trans_max_source},
                     {"pdh_gain_error", eh},
                     {"loop_gain_at_line", l.loop_gain}});
  }
  rms_t = locks.empty() ? NAN : std::sqrt(rms_t / static_cast<double>(locks.size()));
  const std::uint64_t faults = status ? status->faults : 0;
  const double first_fraction = n > 0 ? static_cast<double>(first) / static_cast<double>(n) : NAN;
  const double mean_attempts = n > 0 ? sum / static_cast<double>(n) : NAN;
  const bool ok =
      alive && n > 0 && first_fraction >= 0.99 && faults == 0 && !locks.empty() && worst_t <= 0.01;
  json j = {
      {"minutes", minutes},
      {"plant", plant},
      {"hold_s", hold_s},
      {"rest_s", rest_s},
      {"daemon_alive_at_end", alive},
      {"locks", n},
      {"first_attempt_fraction", first_fraction},
      {"mean_attempts", mean_attempts},
      {"attempts_per_lock_max", n > 0 ? *std::max_element(per_lock.begin(), per_lock.end()) : 0},
      {"records", records},
      {"declined", declined},
      {"aborted", aborted},
      {"faults", faults},
      {"arms", arms},
      {"releases", releases},
      {"trans_max_truth_V", {{"min", truth_min}, {"max", truth_max}}},
      {"trans_max_error_after_lock", {{"max_abs", worst_t}, {"rms", rms_t}}},
      {"pdh_gain_error_after_lock", {{"max_abs", worst_h}}},
      {"locks_measured", locks.size()},
      {"loop_gain_at_line", {{"holds_measured", gains}, {"min", gain_min}, {"max", gain_max}}},
      {"every_lock", every},
      {"overruns", status ? status->loop.overruns : 0},
      {"missed_blocks", status ? status->loop.missed_blocks : 0},
      {"goals_met", ok},
  };
  std::string joined;
  for (const auto& p : plant) joined += (joined.empty() ? "" : " ") + p;
  if (as_json) {
    std::printf("%s\n", j.dump(2).c_str());
  } else {
    std::printf(
        "drift %.1f min (%s): %zu locks, first attempt %.1f %%, mean attempts %.3f, faults %llu\n"
        "  T_max truth %.3f-%.3f V; tracked after each lock within %.3f %% (rms %.4f %%) of it, "
        "H within %.3f %%\n"
        "  loop gain at the line: %.4f-%.4f (%zu holds measured it)\n"
        "  RT loop: %llu overruns, %llu missed blocks (the host's stalls: compare cyclictest)\n"
        "  goals (>= 99 %% first attempt, no fault, T_max within 1 %% after every lock): %s\n",
        minutes, joined.c_str(), n, 100.0 * first_fraction, mean_attempts,
        static_cast<unsigned long long>(faults), truth_min, truth_max, 100.0 * worst_t,
        100.0 * rms_t, 100.0 * worst_h, gain_min, gain_max, gains,
        static_cast<unsigned long long>(status ? status->loop.overruns : 0),
        static_cast<unsigned long long>(status ? status->loop.missed_blocks : 0),
        ok ? "met" : "NOT MET");
  }
  if (!alive) std::fprintf(stderr, "drift: guidelockd died:\n%s\n", daemon.err().c_str());
  return check && !ok ? 1 : 0;
}
