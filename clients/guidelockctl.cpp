// guidelockctl: the command client of guidelockd, over DDS.
//
//   guidelockctl [--cavity NAME] [--timeout S] [--secure DIR] COMMAND ...
//
// Exit codes: 0 success, 2 usage error or unusable --secure files (nothing sent), 3 rejected by
// the daemon, 4 timeout (daemon found, no answer in time; the command carried a deadline before
// it, after which the daemon does not execute it), 5 no daemon for the cavity, 6 DDS
// error, 7 not permitted by DDS Security (this identity's permissions do not grant the topic),
// 8 (status) the RT loop is stalled, 9 the output could not be written (telemetry --csv).
#include <fmt/format.h>

#include <CLI/CLI.hpp>
#include <ctime>
#include <nlohmann/json.hpp>

#include <algorithm>
#include <cerrno>
#include <chrono>
#include <cmath>
#include <csignal>
#include <cstdint>
#include <cstdio>
#include <cstring>
#include <deque>
#include <fstream>
#include <iostream>
#include <optional>
#include <set>
#include <string_view>
#include <thread>
#include <tuple>
#include <vector>

#include "clients/client.hpp"
#include "clients/messages_json.hpp"
#include "config/version.hpp"
#include "idl/commands.hpp"
#include "idl/presence.hpp"
#include "interface/states.hpp"
#include "lock/options.hpp"
#include "lock/servo.hpp"
#include "params/suggest.hpp"
#include "snapshot/snapshot.hpp"

namespace {

using gl::client::Exit;
using Clock = std::chrono::steady_clock;
using json = nlohmann::json;

volatile std::sig_atomic_t g_interrupted = 0;
void on_signal(int) { g_interrupted = 1; }

using gl::client::event_json;
using gl::client::status_json;

std::chrono::milliseconds to_ms(double s) {
  return std::chrono::milliseconds(static_cast<long>(std::llround(s * 1000.0)));
}

// The tracked detector scale, short: T_max and H with their drift from the configured values,
// the loop's gain at the line once measured, and the warning in full.
std::string tracked_part(const gl_msg_TrackedScale& t) {
  if (!t.tracking) return " | scale as configured (track_scale false)";
  const auto pct = [](double a, double b) {
    return b != 0.0 ? fmt::format("{:+.1f} %", 100.0 * (a / b - 1.0)) : std::string("-");
  };
  std::string out = fmt::format(
      " | tracked: T_max {:.4g} V ({} from configured, {}) H {:.4g} V/m ({}, {})", t.trans_max_V,
      pct(t.trans_max_V - t.trans_offset_V, t.trans_max_configured_V - t.trans_offset_V),
      t.trans_max_source, t.pdh_gain_V_per_m,
      pct(t.pdh_gain_V_per_m, t.pdh_gain_configured_V_per_m), t.pdh_gain_source);
  if (t.loop_gain_at_line > 0.0) {
    out += fmt::format(" loop gain {:.3f} at {:.0f} Hz", t.loop_gain_at_line, t.line_hz);
  }
  if (t.warning[0] != '\0') out += fmt::format(" | WARNING {}", t.warning);
  return out;
}

// The loop's wake-up latency, or that there is none to measure (a loop the device paces: the
// daemon sends NaN).
std::string loop_latency(const gl_msg_LoopStats& l) {
  if (!std::isfinite(l.wake_latency_p99_us)) {
    return "loop wake latency not measured (paced by the device)";
  }
  return fmt::format("loop p99 {:.1f} us max {:.1f} us", l.wake_latency_p99_us,
                     l.wake_latency_max_us);
}

std::string status_line(const gl_msg_Status& s) {
  const std::string stalled =
      s.rt_alive
          ? std::string()
          : fmt::format("RT LOOP STALLED for {:.1f} s, state as it stalled: ", s.rt_stalled_s);
  return stalled +
         fmt::format(
             "{}: {}{} strategy {} D={:g} mode {} | attempts {} locks {} losses {} | {}, "
             "overruns {}, missed {} | backend {} ({}) | rev {} | guidelockd {}",
             s.cavity, s.state,
             s.safe_state ? " (safe state, fault " + std::string(s.fault) + ")" : "", s.strategy,
             s.ratio, s.mode, s.attempts, s.locks, s.lock_losses, loop_latency(s.loop),
             s.loop.overruns, s.loop.missed_blocks, s.backend, s.backend_health, s.param_revision,
             s.version[0] ? s.version : "of unknown version") +
         tracked_part(s.tracked);
}

// One value of an attempt record, scaled and formatted, or "-" where the attempt did not get
// that far (NaN in the record).
std::string value_or_dash(double v, double scale, const char* spec) {
  return std::isfinite(v) ? fmt::format(fmt::runtime(spec), v * scale) : std::string("-");
}

std::string event_line(const gl_msg_LockEvent& e) {
  // A declined passage started no sequence: it has no attempt number (0).
  // Attempt numbers restart with the daemon; the run's boot id (its first 8 digits) tells them
  // apart across restarts.
  const std::string boot = std::string(e.boot).substr(0, 8);
  const std::string what = e.attempt == 0 ? "passage" : fmt::format("attempt {}", e.attempt);
  const std::string run = boot.empty() ? std::string() : fmt::format(" [run {}]", boot);
  std::string s = fmt::format("{} {}{} ({} {}, D={:g}): {}", e.cavity, what, run, e.strategy,
                              e.mode, e.ratio, e.outcome);
  const std::string outcome(e.outcome);
  if (outcome == "aborted" || outcome == "declined") s += fmt::format(" ({})", e.reason);
  // The ratio achieved, |v_d / v2|, next to the D requested.
  const double achieved = std::fabs(e.vd_m_s / e.v2_m_s);
  s += fmt::format(
      " | v1 {} um/s v2 {} um/s a0 {} um/s^2 | tau1 {} ms tau2 {} ms tau3 {} ms | vd {} um/s "
      "(|vd/v2| {} for D={:g})",
      value_or_dash(e.v1_m_s, 1e6, "{:+.2f}"), value_or_dash(e.v2_m_s, 1e6, "{:+.2f}"),
      value_or_dash(e.a0_m_s2, 1e6, "{:+.1f}"), value_or_dash(e.tau1_s, 1e3, "{:.1f}"),
      value_or_dash(e.tau2_s, 1e3, "{:.1f}"), value_or_dash(e.tau3_s, 1e3, "{:.1f}"),
      value_or_dash(e.vd_m_s, 1e6, "{:+.3f}"), value_or_dash(achieved, 1.0, "{:.3f}"), e.ratio);
  if (std::isfinite(e.gain_ratio)) s += fmt::format(" | gain {:.3f}", e.gain_ratio);
  return s;
}

// What `events` prints, for its --help.
constexpr const char* kEventLegend =
    "Each line: the attempt (a passage declined before a sequence started has none) and the "
    "daemon run it belongs to (numbers restart with the daemon), strategy, "
    "mode, requested D and outcome (with the reason of an abort); v1, v2: velocities measured at "
    "the first and second passages; a0: the free acceleration the plan used (along the departure "
    "from the second passage); tau1: first to second passage; tau2, tau3: the two pulses as "
    "planned; vd: the velocity at the terminal passage (decel mode), with |vd/v2| against D; "
    "gain: the actuator's gain over the configured one as the model strategy measured it. '-': "
    "the attempt ended before that value was known.";

using gl::dds::SecurityOptions;

std::string no_daemon_hint(const SecurityOptions& security) {
  return gl::client::no_daemon_hint(security.enabled);
}

// When a daemon's liveliness is lost: "gone", unless it still runs on this host (stopped, or
// alive but silent). An event name and its text.
std::pair<const char*, std::string> liveliness_lost(const std::string& cavity) {
  if (const auto local = gl::presence::find_local(cavity)) {
    return {local->stopped ? "stopped" : "silent",
            fmt::format("daemon not answering (liveliness lost): {}",
                        gl::presence::describe(cavity, *local))};
  }
  return {"gone", "daemon gone (liveliness lost)"};
}

// No daemon discovered: says so (or that a local one is stopped) and returns the exit code.
int report_not_found(const char* what, const std::string& cavity, double timeout_s,
                     const SecurityOptions& security) {
  const auto nf = gl::client::not_found(cavity, timeout_s, security.enabled);
  std::fprintf(stderr, "guidelockctl %s: %s\n", what, nf.message.c_str());
  return nf.exit;
}

int run_command(const std::string& cavity, double timeout_s, const SecurityOptions& security,
                const gl::client::CommandSpec& spec, const char* what) {
  gl::client::Client client(cavity, {}, security);
  const auto out = client.send(spec, to_ms(timeout_s));
  if (out.exit != Exit::kOk) {
    std::fprintf(stderr, "guidelockctl %s: %s\n", what, out.message.c_str());
    return out.exit;
  }
  // A completed command may carry a remark ("nothing to change: ..."): said after the result.
  std::printf("%s: %s (state %s, parameters revision %u) in %.1f ms%s%s\n", cavity.c_str(), what,
              out.final->state.c_str(), out.final->param_revision,
              std::chrono::duration<double, std::milli>(out.to_final).count(),
              out.final->reason.empty() ? "" : "; ", out.final->reason.c_str());
  return Exit::kOk;
}

// Waits for the daemon's writer of a topic to match (it exists) and for its transient-local
// history to arrive; false if no writer matched within the timeout.
template <class T>
bool wait_for_writer(gl::dds::Reader<T>& r, double timeout_s) {
  const auto deadline = Clock::now() + to_ms(timeout_s);
  while (r.matched_writers() < 1) {
    if (Clock::now() >= deadline || g_interrupted) return false;
    std::this_thread::sleep_for(std::chrono::milliseconds(5));
  }
  return true;
}

// Wall-clock time for the watch lines, UTC with milliseconds ("2026-12-17T21:58:01.123Z").
std::string utc_now() {
  const auto now = std::chrono::system_clock::now();
  const auto ms = std::chrono::duration_cast<std::chrono::milliseconds>(now.time_since_epoch());
  const std::time_t secs = std::chrono::system_clock::to_time_t(now);
  std::tm tm{};
  gmtime_r(&secs, &tm);
  char buf[32];
  std::strftime(buf, sizeof buf, "%Y-%m-%dT%H:%M:%S", &tm);
  return fmt::format("{}.{:03d}Z", buf, static_cast<int>(ms.count() % 1000));
}

// What a watcher is told about: the state and what an operator acts on, not the loop's
// latency figures, clocks and the backend's running counts, which change with every Status
// (the backend's health text counts only once it is not ok: then it says what is wrong).
std::string status_change_key(const gl_msg_Status& s) {
  return fmt::format("{}|{}|{}|{}|{}|{:g}|{}|{}|{}|{}|{}|{}|{}|{}|{}|{}|{}|{}", s.state,
                     s.safe_state, s.fault, s.strategy, s.mode, s.ratio, s.armed, s.locked,
                     s.attempts, s.locks, s.lock_losses, s.faults, s.backend_ok, s.backend_link_up,
                     s.backend_ok ? "" : s.backend_health, s.param_revision, s.rt_alive,
                     s.tracked.warning);
}

int cmd_status(const std::string& cavity, double timeout_s, const SecurityOptions& security,
               bool as_json, bool watch, bool every, double duration_s) {
  gl::dds::Participant p(0, security);
  gl::dds::Reader<gl_msg_Status> r(p, cavity, gl::dds::Profile::kStatus);
  const auto start = Clock::now();
  const auto deadline = start + to_ms(watch ? duration_s : timeout_s);
  const auto stamp = [&] { return std::chrono::duration<double>(Clock::now() - start).count(); };
  // A watch line: "TIME CAVITY: TEXT", or a JSON event with the same time.
  const auto event = [&](const char* name, const std::string& text) {
    if (as_json) {
      std::cout
          << json{{"event", name}, {"cavity", cavity}, {"time", utc_now()}, {"t_s", stamp()}}.dump()
          << std::endl;
    } else {
      std::cout << utc_now() << " " << cavity << ": " << text << std::endl;
    }
  };
  // A watcher may be started before the daemon: it waits (for the whole --duration) and says so.
  if (!wait_for_writer(r, watch ? std::min(timeout_s, duration_s) : timeout_s)) {
    if (!watch) {
      return report_not_found("status", cavity, timeout_s, security);
    }
    event("waiting", "no guidelockd yet; waiting for one" + no_daemon_hint(security));
    while (r.matched_writers() < 1 && Clock::now() < deadline && !g_interrupted) {
      std::this_thread::sleep_for(std::chrono::milliseconds(20));
    }
    if (r.matched_writers() < 1) return Exit::kNoDaemon;
  }
  bool got = false;
  bool alive = true;
  bool rt_alive = true;  // of the latest Status
  bool warned_two = false;
  std::string last_key;
  while (Clock::now() < deadline && !g_interrupted) {
    r.take_each([&](const gl_msg_Status& s, const dds_sample_info_t&) {
      got = true;
      if (watch && s.rt_alive != rt_alive) {
        event(s.rt_alive ? "rt_resumed" : "rt_stalled",
              s.rt_alive ? "RT loop running again" : "RT loop stalled (heartbeat)");
      }
      rt_alive = s.rt_alive;
      // --watch prints a Status when something an operator acts on changed.
      const std::string key = status_change_key(s);
      if (watch && !every && key == last_key) return;
      last_key = key;
      if (as_json) {
        json j = status_json(s);
        if (watch) {
          j["time"] = utc_now();
          j["t_s"] = stamp();
        }
        std::cout << j.dump() << std::endl;
      } else {
        std::cout << (watch ? utc_now() + " " : std::string()) << status_line(s) << std::endl;
      }
    });
    // Two daemons on one cavity write the same Status instance, which would read as one
    // flapping daemon: say so (each daemon's log reports the other too).
    if (got && r.matched_writers() > 1 && !warned_two) {
      std::fprintf(stderr,
                   "guidelockctl status: %d guidelockd publish cavity '%s' (two daemons serve "
                   "it; see `status --json` host and pid, stop one)\n",
                   r.matched_writers(), cavity.c_str());
      warned_two = true;
    }
    if (got && !watch) return rt_alive ? Exit::kOk : Exit::kRtStalled;
    if (watch) {
      dds_liveliness_changed_status_t lc{};
      gl::dds::check(dds_get_liveliness_changed_status(r.get(), &lc),
                     "dds_get_liveliness_changed_status");
      const bool now_alive = lc.alive_count > 0;
      if (now_alive != alive) {
        alive = now_alive;
        if (alive) {
          event("back", "daemon back");
        } else {
          const auto [name, text] = liveliness_lost(cavity);
          event(name, text);
        }
        if (alive) last_key.clear();  // the first Status after a return is printed whole
      }
    }
    std::this_thread::sleep_for(std::chrono::milliseconds(20));
  }
  if (!got) {
    std::fprintf(stderr, "guidelockctl status: cavity '%s' sent no status within %.1f s\n",
                 cavity.c_str(), timeout_s);
    return Exit::kTimeout;
  }
  return Exit::kOk;
}

// The tracked values as rows of `params`, source "tracked": what the controller uses in place of
// the configured value of the same name (docs/method.md, Section 13).
struct TrackedRow {
  const char* name;
  double value;
  std::string detail;
};
std::vector<TrackedRow> tracked_rows(const gl_msg_TrackedScale& t) {
  const auto drift = [](double a, double b) {
    return b != 0.0 ? fmt::format(", {:+.2f} % from it", 100.0 * (a / b - 1.0)) : std::string();
  };
  return {
      {"trans_max_V", t.trans_max_V,
       fmt::format(
           "T_max as tracked (from {}, +- {:.2g} %); configured {:g} V{}", t.trans_max_source,
           100.0 * t.trans_max_sigma, t.trans_max_configured_V,
           drift(t.trans_max_V - t.trans_offset_V, t.trans_max_configured_V - t.trans_offset_V))},
      {"trans_offset_V", t.trans_offset_V,
       fmt::format("the transmission's dark level as tracked (from {}, +- {:.2g} V)",
                   t.offset_source, t.trans_offset_sigma_V)},
      {"pdh_offset_V", t.pdh_offset_V,
       fmt::format("the PDH signal's offset as tracked (from {}, +- {:.2g} V)", t.offset_source,
                   t.pdh_offset_sigma_V)},
      {"pdh_gain_V_per_m", t.pdh_gain_V_per_m,
       fmt::format("H as tracked (from {}, +- {:.2g} %); configured {:g} V/m{}", t.pdh_gain_source,
                   100.0 * t.pdh_gain_sigma, t.pdh_gain_configured_V_per_m,
                   drift(t.pdh_gain_V_per_m, t.pdh_gain_configured_V_per_m))},
  };
}

int cmd_params(const std::string& cavity, double timeout_s, const SecurityOptions& security,
               bool as_json) {
  gl::dds::Participant p(0, security);
  gl::dds::Reader<gl_msg_Parameters> r(p, cavity, gl::dds::Profile::kParameters);
  gl::dds::Reader<gl_msg_Status> status(p, cavity, gl::dds::Profile::kStatus);
  if (!wait_for_writer(r, timeout_s)) {
    return report_not_found("params", cavity, timeout_s, security);
  }
  const auto deadline = Clock::now() + to_ms(timeout_s);
  // The tracked values come with Status (transient-local, published with the parameters).
  std::optional<gl_msg_TrackedScale> tracked;
  std::vector<TrackedRow> rows;
  const auto take_status = [&] {
    status.take_each([&](const gl_msg_Status& s, const dds_sample_info_t&) {
      tracked = s.tracked;
      rows = tracked_rows(s.tracked);  // the strings are the sample's: copied now
    });
  };
  while (Clock::now() < deadline) {
    bool got = false;
    r.take_each([&](const gl_msg_Parameters& m, const dds_sample_info_t&) {
      got = true;
      const auto status_deadline = std::min(deadline, Clock::now() + to_ms(0.5));
      while (!tracked && Clock::now() < status_deadline) {
        take_status();
        if (!tracked) std::this_thread::sleep_for(std::chrono::milliseconds(5));
      }
      const auto find = [&](std::string_view name) -> const gl_msg_Parameter* {
        for (std::uint32_t i = 0; i < m.items._length; ++i) {
          if (name == m.items._buffer[i].name) return &m.items._buffer[i];
        }
        return nullptr;
      };
      const bool show_tracked = tracked && tracked->tracking;
      if (as_json) {
        json items = json::object();
        for (std::uint32_t i = 0; i < m.items._length; ++i) {
          const auto& it = m.items._buffer[i];
          if (std::string_view(it.unit) == "bool") {  // true or false, not a number
            items[it.name] = {{"value", it.value != 0.0},
                              {"unit", it.unit},
                              {"source", it.source},
                              {"description", it.description}};
            continue;
          }
          items[it.name] = {{"value", it.value},   {"unit", it.unit},
                            {"min", it.min},       {"max", it.max},
                            {"source", it.source}, {"description", it.description}};
        }
        json j{{"cavity", m.cavity}, {"revision", m.revision}, {"parameters", items}};
        if (show_tracked) {
          json t = json::object();
          for (const auto& row : rows) {
            const gl_msg_Parameter* it = find(row.name);
            t[row.name] = {{"value", row.value},
                           {"unit", it != nullptr ? it->unit : ""},
                           {"source", "tracked"},
                           {"configured", it != nullptr ? json(it->value) : json(nullptr)},
                           {"description", row.detail}};
          }
          j["tracked"] = t;
        }
        std::cout << j.dump(2) << std::endl;
      } else {
        // One line per parameter (grep-able): name, value, unit, valid range, where the value
        // comes from, what it is.
        std::printf(
            "%s parameters, revision %u (source: default, file, derived from the "
            "backend, calibrated at start, set, or tracked as the cavity runs)\n",
            m.cavity, m.revision);
        const auto line = [](const char* name, double value, const char* unit,
                             const std::string& range, const char* source, const char* what) {
          std::printf("  %-24s %-14g %-8s %-22s %-10s %s\n", name, value, unit, range.c_str(),
                      source, what);
        };
        for (std::uint32_t i = 0; i < m.items._length; ++i) {
          const auto& it = m.items._buffer[i];
          if (std::string_view(it.unit) == "bool") {  // as `set` takes it: true or false
            std::printf("  %-24s %-14s %-8s %-22s %-10s %s\n", it.name,
                        it.value != 0.0 ? "true" : "false", "", "true or false", it.source,
                        it.description);
            continue;
          }
          line(it.name, it.value, it.unit, fmt::format("[{:g}, {:g}]", it.min, it.max), it.source,
               it.description);
        }
        if (show_tracked) {
          // What the controller uses in place of the configured rows of the same names.
          for (const auto& row : rows) {
            const gl_msg_Parameter* it = find(row.name);
            line(row.name, row.value, it != nullptr ? it->unit : "",
                 it != nullptr ? fmt::format("[{:g}, {:g}]", it->min, it->max) : "", "tracked",
                 row.detail.c_str());
          }
        } else if (tracked) {
          std::printf("  (the detector scale is not tracked: [lock] track_scale = false)\n");
        }
      }
    });
    if (got) return Exit::kOk;
    std::this_thread::sleep_for(std::chrono::milliseconds(5));
  }
  std::fprintf(stderr, "guidelockctl params: no parameters from '%s' within %.1f s\n",
               cavity.c_str(), timeout_s);
  return Exit::kTimeout;
}

int cmd_events(const std::string& cavity, double timeout_s, const SecurityOptions& security,
               bool as_json, bool follow) {
  gl::dds::Participant p(0, security);
  gl::dds::Reader<gl_msg_LockEvent> r(p, cavity, gl::dds::Profile::kLockEvent);
  // --follow waits for a daemon that is not up yet, and says when it goes and comes back (on
  // standard error, so that the records on standard output stay one per line).
  const auto notice = [&](const std::string& text) {
    std::fprintf(stderr, "%s %s: %s\n", utc_now().c_str(), cavity.c_str(), text.c_str());
  };
  bool waited = false;  // the daemon was not there at first
  if (!wait_for_writer(r, timeout_s)) {
    waited = true;
    if (!follow) {
      return report_not_found("events", cavity, timeout_s, security);
    }
    notice("no guidelockd yet; waiting for one" + no_daemon_hint(security));
  }
  std::uint64_t newest = 0;  // the latest attempt printed
  // A daemon that comes back after its participant's lease ran out (stopped for longer than
  // that, or cut off) is discovered anew, and its history arrives again: each record is printed
  // once. A record is its run's (boot id) attempt, or for a declined passage (attempt 0) its
  // time. The daemon keeps kLockEventHistory records, so remembering a few times as many
  // suffices; older ones cannot come again.
  using Key = std::tuple<std::string, std::uint32_t, std::int64_t>;
  std::set<Key> printed;
  std::deque<Key> order;
  const auto print_new = [&] {
    r.take_each([&](const gl_msg_LockEvent& e, const dds_sample_info_t&) {
      // (In nanoseconds: a NaN would not order.)
      Key key{std::string(e.boot), e.attempt,
              std::isfinite(e.t_start_s) ? std::llround(e.t_start_s * 1e9) : -1};
      if (!printed.insert(key).second) return;
      order.push_back(std::move(key));
      if (order.size() > 4 * static_cast<std::size_t>(gl::dds::kLockEventHistory)) {
        printed.erase(order.front());
        order.pop_front();
      }
      std::cout << (as_json ? event_json(e).dump() : event_line(e)) << std::endl;
      newest = std::max<std::uint64_t>(newest, e.attempt);
    });
  };
  if (follow) {
    // The daemon's liveliness is Status's (its lease is short: a gone daemon shows within 2 s).
    gl::dds::Reader<gl_msg_Status> status(p, cavity, gl::dds::Profile::kStatus);
    bool seen = false, alive = false;
    while (!g_interrupted) {
      print_new();
      dds_liveliness_changed_status_t lc{};
      gl::dds::check(dds_get_liveliness_changed_status(status.get(), &lc),
                     "dds_get_liveliness_changed_status");
      const bool now_alive = lc.alive_count > 0;
      if (now_alive && !seen) {
        seen = alive = true;
        if (waited) notice("daemon up");
      } else if (seen && now_alive != alive) {
        alive = now_alive;
        notice(alive ? "daemon back" : liveliness_lost(cavity).second);
      }
      std::this_thread::sleep_for(std::chrono::milliseconds(10));
    }
    return Exit::kOk;
  }
  // The daemon's history (its last kLockEventHistory records) is complete once the record of
  // the latest finished attempt has arrived. Matching does not mean the history has: on a
  // loaded machine it can take longer than any fixed wait. Status counts an attempt once its
  // sequence starts (after the first passage's measurement), and its record is published when
  // it ends: while one runs, the latest record is the one before it.
  gl::dds::Reader<gl_msg_Status> status(p, cavity, gl::dds::Profile::kStatus);
  std::optional<std::uint64_t> attempts;
  std::uint64_t dropped = 0;  // records the daemon could not publish
  const auto in_attempt = [](std::string_view state) {
    // (A passage in first_passage is not counted yet: it may still be declined.)
    for (const char* s : {"returning", "pulse1", "pulse2", "coasting", "catching"})
      if (state == s) return true;
    return false;
  };
  const auto deadline = Clock::now() + to_ms(timeout_s);
  while (!g_interrupted) {
    status.take_each([&](const gl_msg_Status& s, const dds_sample_info_t&) {
      if (!attempts) attempts = s.attempts - (in_attempt(s.state) && s.attempts > 0 ? 1 : 0);
      dropped = s.loop.records_dropped;
    });
    print_new();
    if (attempts && newest >= *attempts) return Exit::kOk;
    if (Clock::now() >= deadline) break;
    std::this_thread::sleep_for(std::chrono::milliseconds(10));
  }
  if (g_interrupted) return Exit::kOk;
  if (!attempts) {
    std::fprintf(stderr, "guidelockctl events: cavity '%s' sent no status within %.1f s\n",
                 cavity.c_str(), timeout_s);
  } else {
    std::fprintf(stderr,
                 "guidelockctl events: the history of '%s' is incomplete: records up to attempt "
                 "%llu arrived within %.1f s, and its status counts %llu finished attempts; "
                 "the daemon dropped %llu records since it started\n",
                 cavity.c_str(), static_cast<unsigned long long>(newest), timeout_s,
                 static_cast<unsigned long long>(*attempts),
                 static_cast<unsigned long long>(dropped));
  }
  return Exit::kTimeout;
}

// Captures duration_s of controller time: from the first batch until the samples received
// cover it (a wall-clock deadline alone ends a batch or two short, by the delivery latency).
// --csv - writes the samples to standard output (the summary then goes to standard error); a
// write error (a full disk) is reported and exits kOutputError.
int cmd_telemetry(const std::string& cavity, double timeout_s, const SecurityOptions& security,
                  double duration_s, const std::string& csv_path, bool reliable) {
  gl::dds::Participant p(0, security);
  gl::dds::Reader<gl_msg_Telemetry> r(
      p, cavity, reliable ? gl::dds::Profile::kTelemetryReliable : gl::dds::Profile::kTelemetry);
  if (!wait_for_writer(r, timeout_s)) {
    return report_not_found("telemetry", cavity, timeout_s, security);
  }
  const bool to_stdout = csv_path == "-";
  std::ofstream file;
  if (!csv_path.empty() && !to_stdout) {
    errno = 0;
    file.open(csv_path);
    if (!file) {
      std::fprintf(stderr, "guidelockctl telemetry: cannot write %s: %s\n", csv_path.c_str(),
                   errno != 0 ? std::strerror(errno) : "cannot open");
      return Exit::kUsage;
    }
  }
  std::ostream* csv = to_stdout ? &std::cout : (file.is_open() ? &file : nullptr);
  // The means over each frame's window, the state at its end, and the window's extremes.
  if (csv) {
    *csv << "t_s,pdh_V,trans_V,out_V,state,pdh_min_V,pdh_max_V,trans_min_V,trans_max_V,out_min_V,"
            "out_max_V\n";
  }
  std::uint64_t batches = 0, samples = 0, gaps = 0;
  std::int64_t last_seq = -1;
  double trans_max = 0.0, t_first = NAN, covered_s = 0.0;
  // The wall-clock bound: the capture itself plus the timeout for the batches to arrive.
  const auto deadline = Clock::now() + to_ms(duration_s + timeout_s);
  const auto done = [&] { return std::isfinite(t_first) && covered_s >= duration_s - 1e-9; };
  while (!done() && Clock::now() < deadline && !g_interrupted) {
    r.take_each(
        [&](const gl_msg_Telemetry& t, const dds_sample_info_t&) {
          if (done()) return;  // the rest of this take lies beyond the capture
          ++batches;
          if (last_seq >= 0 && static_cast<std::int64_t>(t.seq) != last_seq + 1) ++gaps;
          last_seq = static_cast<std::int64_t>(t.seq);
          if (std::isnan(t_first)) t_first = t.t0_s;
          for (std::uint32_t i = 0; i < t.pdh_V._length && !done(); ++i) {
            const double ti = t.t0_s + i * t.dt_s;
            trans_max = std::max(trans_max, static_cast<double>(t.trans_V._buffer[i]));
            if (csv) {
              const auto at = [&](const auto& seq) {
                return i < seq._length ? static_cast<double>(seq._buffer[i]) : NAN;
              };
              *csv << fmt::format(
                  "{:.6f},{:.5g},{:.5g},{:.5g},{},{:.5g},{:.5g},{:.5g},{:.5g},{:.5g},{:.5g}\n", ti,
                  t.pdh_V._buffer[i], t.trans_V._buffer[i], t.out_V._buffer[i],
                  gl::state_name(t.state._buffer[i]), at(t.pdh_min_V), at(t.pdh_max_V),
                  at(t.trans_min_V), at(t.trans_max_V), at(t.out_min_V), at(t.out_max_V));
            }
            ++samples;
            covered_s = ti + t.dt_s - t_first;
          }
        },
        256);
    if (csv && !*csv) break;
    if (!done()) std::this_thread::sleep_for(std::chrono::milliseconds(5));
  }
  if (csv) csv->flush();
  if (csv && !*csv) {
    std::fprintf(stderr, "guidelockctl telemetry: writing %s failed: %s\n",
                 to_stdout ? "standard output" : csv_path.c_str(), std::strerror(errno));
    return Exit::kOutputError;
  }
  if (file.is_open()) {
    file.close();
    if (!file) {
      std::fprintf(stderr, "guidelockctl telemetry: writing %s failed: %s\n", csv_path.c_str(),
                   std::strerror(errno));
      return Exit::kOutputError;
    }
  }
  std::fprintf(to_stdout ? stderr : stdout,
               "%s telemetry: %llu batches, %llu samples over %.3f s of controller time (%.0f "
               "samples/s), %llu gaps in the batch sequence, max transmission %.3f V%s%s\n",
               cavity.c_str(), static_cast<unsigned long long>(batches),
               static_cast<unsigned long long>(samples), covered_s,
               covered_s > 0 ? static_cast<double>(samples) / covered_s : 0.0,
               static_cast<unsigned long long>(gaps), trans_max,
               csv_path.empty() ? "" : ", written to ",
               csv_path.empty() ? "" : (to_stdout ? "standard output" : csv_path.c_str()));
  if (batches == 0) return Exit::kTimeout;
  if (!done() && !g_interrupted) {
    // The wall-clock bound passed first: the daemon stopped sending, or sent too slowly.
    std::fprintf(stderr,
                 "guidelockctl telemetry: the capture is short: %.3f s of the %.3f s asked "
                 "for arrived within %.1f s (--duration + --timeout)\n",
                 covered_s, duration_s, duration_s + timeout_s);
    return Exit::kTimeout;
  }
  return Exit::kOk;
}

// snapshot: the daemon takes one now; COMPLETED names it once the window after now is on disk.
int cmd_snapshot(const std::string& cavity, double timeout_s, const SecurityOptions& security) {
  gl::client::Client client(cavity, {}, security);
  gl::client::CommandSpec spec;
  spec.kind = gl_msg_SNAPSHOT;
  const auto out = client.send(spec, to_ms(timeout_s));
  if (out.exit != Exit::kOk) {
    std::fprintf(stderr, "guidelockctl snapshot: %s\n", out.message.c_str());
    return out.exit;
  }
  std::printf(
      "%s: snapshot %s written in %.0f ms (guidelockctl snapshot get ID --out FILE.h5 "
      "fetches it)\n",
      cavity.c_str(), out.final->reason.c_str(),
      std::chrono::duration<double, std::milli>(out.to_final).count());
  return Exit::kOk;
}

int cmd_snapshots(const std::string& cavity, double timeout_s, const SecurityOptions& security,
                  bool as_json) {
  gl::dds::Participant p(0, security);
  gl::dds::Reader<gl_msg_SnapshotList> r(p, cavity, gl::dds::Profile::kSnapshotList);
  if (!wait_for_writer(r, timeout_s)) {
    return report_not_found("snapshots", cavity, timeout_s, security);
  }
  const auto deadline = Clock::now() + to_ms(timeout_s);
  while (Clock::now() < deadline && !g_interrupted) {
    bool got = false;
    r.take_each([&](const gl_msg_SnapshotList& m, const dds_sample_info_t&) {
      got = true;
      if (as_json) {
        json items = json::array();
        for (std::uint32_t i = 0; i < m.items._length; ++i) {
          const auto& it = m.items._buffer[i];
          items.push_back({{"id", it.id}, {"trigger", it.trigger}, {"bytes", it.bytes}});
        }
        std::cout << json{{"cavity", m.cavity}, {"directory", m.directory}, {"taken", m.taken},
                          {"lost", m.lost},     {"failed", m.failed},       {"refused", m.refused},
                          {"snapshots", items}}
                         .dump(2)
                  << std::endl;
        return;
      }
      std::printf(
          "%s snapshots in %s (on the daemon's host), oldest first: %u file(s); since "
          "start %llu written, %llu lost, %llu failed, %llu refused\n",
          m.cavity, m.directory, m.items._length, static_cast<unsigned long long>(m.taken),
          static_cast<unsigned long long>(m.lost), static_cast<unsigned long long>(m.failed),
          static_cast<unsigned long long>(m.refused));
      for (std::uint32_t i = 0; i < m.items._length; ++i) {
        const auto& it = m.items._buffer[i];
        std::printf("  %-56s %-10s %8.2f MiB\n", it.id, it.trigger,
                    static_cast<double>(it.bytes) / (1 << 20));
      }
    });
    if (got) return Exit::kOk;
    std::this_thread::sleep_for(std::chrono::milliseconds(5));
  }
  std::fprintf(stderr, "guidelockctl snapshots: no list from '%s' within %.1f s\n", cavity.c_str(),
               timeout_s);
  return Exit::kTimeout;
}

// snapshot get ID --out FILE: the file, written whole (a part file renamed), then opened with
// the HDF5 library to say what it holds.
int cmd_snapshot_get(const std::string& cavity, double timeout_s, const SecurityOptions& security,
                     const std::string& id, const std::string& out_path) {
  gl::client::Client client(cavity, {}, security);
  const auto got = gl::client::fetch_snapshot(client, id, to_ms(timeout_s));
  if (got.exit != Exit::kOk) {
    std::fprintf(stderr, "guidelockctl snapshot get: %s\n", got.message.c_str());
    return got.exit;
  }
  const std::string part = out_path + ".part";
  std::FILE* f = std::fopen(part.c_str(), "wb");
  bool ok = f != nullptr;
  if (ok) ok = std::fwrite(got.bytes.data(), 1, got.bytes.size(), f) == got.bytes.size();
  if (f != nullptr && std::fclose(f) != 0) ok = false;
  if (!ok || std::rename(part.c_str(), out_path.c_str()) != 0) {
    std::fprintf(stderr, "guidelockctl snapshot get: writing %s failed: %s\n", out_path.c_str(),
                 std::strerror(errno));
    std::remove(part.c_str());
    return Exit::kOutputError;
  }
  try {
    const gl::snapshot::Snapshot s = gl::snapshot::read_hdf5(out_path);
    std::printf(
        "%s: %s -> %s (%zu bytes in %zu pieces, %.0f ms): %s, %s, %zu samples at %g Hz "
        "from t = %.4f s, event at %.4f s\n",
        cavity.c_str(), id.c_str(), out_path.c_str(), got.bytes.size(), got.pieces,
        std::chrono::duration<double, std::milli>(got.elapsed).count(),
        std::string(gl::snapshot::to_string(s.trigger)).c_str(), s.note.c_str(), s.size(),
        s.sample_rate_hz, s.t0_s(), s.trigger_time_s());
  } catch (const std::exception& e) {
    std::fprintf(stderr, "guidelockctl snapshot get: %s arrived but does not read back: %s\n",
                 out_path.c_str(), e.what());
    return Exit::kOutputError;
  }
  return Exit::kOk;
}

// A duration in seconds in (0, max_s], said so when it is not (CLI11's PositiveNumber prints its
// range up to DBL_MAX in 300 digits).
CLI::Validator seconds_up_to(double max_s) {
  return CLI::Validator(
      [max_s](std::string& text) -> std::string {
        char* end = nullptr;
        const double v = std::strtod(text.c_str(), &end);
        if (end == text.c_str() || *end != '\0' || !(v > 0.0) || v > max_s) {
          return fmt::format("'{}' is not a number of seconds in (0, {:g}]", text, max_s);
        }
        return {};
      },
      fmt::format("SECONDS in (0, {:g}]", max_s));
}

// The first word of the command line that is neither an option nor the value of one of
// `with_value` (given as "--opt VALUE"; "--opt=VALUE" is one word): where a command belongs.
std::optional<std::string_view> first_word(int argc, char** argv,
                                           std::initializer_list<std::string_view> with_value) {
  for (int i = 1; i < argc; ++i) {
    const std::string_view a = argv[i];
    if (a.empty() || a[0] != '-') return a;
    if (std::find(with_value.begin(), with_value.end(), a) != with_value.end()) ++i;
  }
  return std::nullopt;
}

}  // namespace

int main(int argc, char** argv) {
  std::signal(SIGINT, on_signal);
  std::signal(SIGTERM, on_signal);

  CLI::App app{
      "guidelockctl: command and observe guidelockd over DDS.\n"
      "Exit codes: 0 ok, 2 usage or unusable --secure files (nothing sent), 3 rejected, "
      "4 timeout (the daemon is there but did not answer; a stopped one on this host is named), "
      "5 no daemon, 6 DDS error, 7 not permitted by DDS Security, 8 (status) the "
      "daemon's RT loop is stalled, 9 the output could not be written (telemetry --csv)."};
  app.set_version_flag("--version", gl::version_line("guidelockctl"));
  std::string cavity = "arm1";
  double timeout_s = 5.0;
  app.add_option("--cavity", cavity, "cavity name (the daemon's --cavity)")->capture_default_str();
  app.add_option("--timeout", timeout_s, "seconds to wait for the daemon's answer")
      ->check(seconds_up_to(86400.0))
      ->capture_default_str();
  std::string secure_dir;
  app.add_option("--secure", secure_dir,
                 "DDS Security: a role directory made by guidelock-pki (identity_ca.pem, "
                 "cert.pem, key.pem, permissions_ca.pem, governance.p7s, permissions.p7s)")
      ->envname("GUIDELOCK_SECURE_DIR");
  app.require_subcommand(1);

  gl::client::CommandSpec arm_spec;
  arm_spec.kind = gl_msg_ARM;
  std::string strategy = "model", mode = "lock";
  auto* arm = app.add_subcommand("arm", "arm the guided lock");
  arm->add_option("--strategy", strategy, "model | guided2 | guided1 | none")
      ->check(CLI::IsMember({"model", "guided2", "guided1", "none"}))
      ->capture_default_str();
  arm->add_option("--ratio", arm_spec.ratio,
                  "requested terminal speed ratio D (default: the "
                  "daemon's 'ratio' parameter)");
  arm->add_option("--mode", mode, "lock | decel")
      ->check(CLI::IsMember({"lock", "decel"}))
      ->capture_default_str();
  // The commands without arguments, from the command table (idl/commands.hpp).
  std::vector<std::pair<CLI::App*, const gl::dds::CommandKindInfo*>> simple_commands;
  for (const auto& k : gl::dds::kCommandKinds) {
    if (!k.simple) continue;
    simple_commands.emplace_back(app.add_subcommand(std::string(k.name), std::string(k.help)), &k);
  }
  std::vector<std::string> assignments;
  auto* set = app.add_subcommand("set", "change parameters, all or none (KEY=VALUE, SI units)");
  bool list_keys = false;
  auto* keys = set->add_flag("--keys", list_keys,
                             "print the parameters this client knows, one per line, and send "
                             "nothing (for completion; `params` shows the daemon's)");
  set->add_option("assignments", assignments, "KEY=VALUE ...")->excludes(keys);
  bool as_json = false, watch = false, follow = false, reliable = false;
  double duration_s = 1.0;
  auto* params = app.add_subcommand("params", "print the current parameter set");
  params->add_flag("--json", as_json, "JSON output");
  auto* status = app.add_subcommand("status", "print the daemon's status");
  status->add_flag("--json", as_json, "JSON output (one object per line with --watch)");
  status->add_flag("--watch", watch,
                   "keep watching: print the status when it changes (state, counters, fault, "
                   "backend, parameters), with UTC time stamps; wait for a daemon that is not "
                   "up yet; report one that goes away and comes back");
  bool every = false;
  status->add_flag("--every", every,
                   "with --watch: print every Status the daemon publishes (several a second), "
                   "not only changes (for monitoring scripts)");
  status->add_option("--duration", duration_s, "with --watch: stop after this many seconds")
      ->default_val(1e9);
  auto* events = app.add_subcommand(
      "events", fmt::format("print the attempt records (the daemon keeps the last {})",
                            gl::dds::kLockEventHistory));
  events->footer(kEventLegend);
  events->add_flag("--json", as_json, "JSON lines, one per attempt");
  events->add_flag("--follow", follow, "keep printing new attempts");
  std::string csv_path;
  double tele_s = 1.0;
  auto* telemetry = app.add_subcommand("telemetry", "capture telemetry");
  telemetry->add_option("--duration", tele_s, "seconds of controller time to capture")
      ->check(seconds_up_to(86400.0))
      ->capture_default_str();
  telemetry->add_option("--csv", csv_path, "write the samples to this CSV file (- for stdout)");
  telemetry->add_flag("--reliable", reliable, "reliable reader (sees every batch)");

  auto* snap = app.add_subcommand(
      "snapshot",
      "take a full-rate snapshot now (the daemon writes it [daemon] snapshot_post_s later); "
      "`snapshot get ID --out FILE.h5` fetches one");
  std::string snap_id, snap_out;
  auto* snap_get = snap->add_subcommand("get", "fetch a snapshot file from the daemon");
  snap_get->add_option("id", snap_id, "the snapshot's id (guidelockctl snapshots)")->required();
  snap_get->add_option("--out", snap_out, "the HDF5 file to write")->required();
  auto* snaps = app.add_subcommand("snapshots", "list the daemon's snapshot files");
  snaps->add_flag("--json", as_json, "JSON output");

  try {
    app.parse(argc, argv);
  } catch (const CLI::ParseError& e) {
    // A mistyped command ("stauts"): CLI11 says only that a subcommand is required.
    if (app.get_subcommands().empty()) {
      std::vector<std::string_view> names;
      for (const auto* s : app.get_subcommands({})) names.push_back(s->get_name());
      const auto word = first_word(argc, argv, {"--cavity", "--timeout", "--secure"});
      if (word && std::find(names.begin(), names.end(), *word) == names.end()) {
        std::string all;
        for (const auto n : names) all += (all.empty() ? "" : ", ") + std::string(n);
        std::fprintf(stderr, "guidelockctl: '%s' is not a command%s (commands: %s)\n",
                     std::string(*word).c_str(), gl::params::did_you_mean(*word, names).c_str(),
                     all.c_str());
        return Exit::kUsage;
      }
    }
    const int rc = app.exit(e);
    return rc == 0 ? Exit::kOk : Exit::kUsage;
  }
  if (!gl::dds::valid_cavity_name(cavity)) {
    std::fprintf(stderr, "guidelockctl: --cavity \"%s\" is not a cavity name (%s)\n",
                 cavity.c_str(), gl::dds::kValidCavityNames);
    return Exit::kUsage;
  }

  SecurityOptions security;
  if (!secure_dir.empty()) {
    security.enabled = true;
    security.files = gl::dds::security_files_in(secure_dir);
  }
  try {
    if (arm->parsed()) {
      arm_spec.strategy = strategy;
      arm_spec.mode = mode;
      return run_command(cavity, timeout_s, security, arm_spec, "arm");
    }
    const auto simple = [&](gl_msg_CommandKind k, const char* what) {
      gl::client::CommandSpec s;
      s.kind = k;
      return run_command(cavity, timeout_s, security, s, what);
    };
    for (const auto& [sub, k] : simple_commands) {
      if (sub->parsed()) return simple(k->kind, std::string(k->name).c_str());
    }
    if (set->parsed() && list_keys) {
      for (const auto& p : gl::lock::controller_params())
        std::printf("%.*s\n", static_cast<int>(p.key.size()), p.key.data());
      for (const auto& p : gl::lock::servo_params())
        std::printf("%.*s\n", static_cast<int>(p.key.size()), p.key.data());
      return Exit::kOk;
    }
    if (set->parsed() && assignments.empty()) {
      std::fprintf(stderr, "guidelockctl set: KEY=VALUE required (`set --keys` lists the keys)\n");
      return Exit::kUsage;
    }
    if (set->parsed()) {
      gl::client::CommandSpec s;
      s.kind = gl_msg_SET_PARAMETERS;
      for (const auto& a : assignments) {
        std::string error;
        const auto kv = gl::client::parse_setting(a, error);
        if (!kv) {
          std::fprintf(stderr, "guidelockctl set: %s\n", error.c_str());
          return Exit::kUsage;
        }
        s.settings.push_back(*kv);
      }
      if (const std::string dup = gl::client::duplicate_setting_error(s.settings); !dup.empty()) {
        std::fprintf(stderr, "guidelockctl set: %s (nothing was sent)\n", dup.c_str());
        return Exit::kUsage;
      }
      return run_command(cavity, timeout_s, security, s, "set");
    }
    if (params->parsed()) return cmd_params(cavity, timeout_s, security, as_json);
    if (status->parsed())
      return cmd_status(cavity, timeout_s, security, as_json, watch, every, duration_s);
    if (events->parsed()) return cmd_events(cavity, timeout_s, security, as_json, follow);
    if (telemetry->parsed())
      return cmd_telemetry(cavity, timeout_s, security, tele_s, csv_path, reliable);
    if (snap_get->parsed()) return cmd_snapshot_get(cavity, timeout_s, security, snap_id, snap_out);
    if (snap->parsed()) return cmd_snapshot(cavity, timeout_s, security);
    if (snaps->parsed()) return cmd_snapshots(cavity, timeout_s, security, as_json);
  } catch (const gl::dds::SecurityError& e) {
    std::fprintf(stderr, "guidelockctl: %s (nothing was sent)\n", e.what());
    return Exit::kUsage;
  } catch (const gl::dds::Error& e) {
    if (e.code() == DDS_RETCODE_NOT_ALLOWED_BY_SECURITY) {
      std::fprintf(stderr,
                   "guidelockctl: not permitted by DDS Security: %s (the permissions of %s do "
                   "not grant this for cavity '%s'; nothing was sent)\n",
                   e.what(), secure_dir.c_str(), cavity.c_str());
      return Exit::kNotPermitted;
    }
    std::fprintf(stderr, "guidelockctl: DDS: %s\n", e.what());
    return Exit::kDdsError;
  } catch (const std::exception& e) {
    std::fprintf(stderr, "guidelockctl: %s\n", e.what());
    return Exit::kDdsError;
  }
  return Exit::kUsage;
}
