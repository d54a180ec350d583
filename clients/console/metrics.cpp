#include "clients/console/metrics.hpp"
#include "interface/states.hpp"

#include <fmt/format.h>

#include <array>
#include <map>
#include <string_view>
#include <tuple>

#include <prometheus/text_serializer.h>

namespace gl::console {

namespace {

using prometheus::ClientMetric;
using prometheus::MetricFamily;
using prometheus::MetricType;
using json = nlohmann::json;

// The families in the order they are first added, each filled across cavities.
class Families {
 public:
  void add(const std::string& name, const std::string& help, MetricType type,
           std::vector<ClientMetric::Label> labels, double value) {
    auto it = index_.find(name);
    if (it == index_.end()) {
      it = index_.emplace(name, families_.size()).first;
      families_.push_back(MetricFamily{name, help, type, {}});
    }
    ClientMetric m;
    m.label = std::move(labels);
    switch (type) {
      case MetricType::Counter:
        m.counter.value = value;
        break;
      case MetricType::Gauge:
        m.gauge.value = value;
        break;
      default:
        m.untyped.value = value;
        break;
    }
    families_[it->second].metric.push_back(std::move(m));
  }
  std::vector<MetricFamily> take() { return std::move(families_); }

 private:
  std::map<std::string, std::size_t> index_;
  std::vector<MetricFamily> families_;
};

double num(const json& j, const char* key) {
  const auto it = j.find(key);
  return it != j.end() && it->is_number() ? it->get<double>() : 0.0;
}
double flag(const json& j, const char* key) {
  const auto it = j.find(key);
  return it != j.end() && it->is_boolean() && it->get<bool>() ? 1.0 : 0.0;
}
std::string text(const json& j, const char* key) {
  const auto it = j.find(key);
  return it != j.end() && it->is_string() ? it->get<std::string>() : std::string();
}

}  // namespace

std::vector<MetricFamily> cavity_metrics(const Model& m, Clock::time_point now) {
  Families f;
  constexpr auto G = MetricType::Gauge;
  constexpr auto C = MetricType::Counter;
  for (const auto& [name, c] : m.cavities()) {
    const std::vector<ClientMetric::Label> cav = {{"cavity", name}};
    auto with = [&](const char* key, std::string value) {
      auto l = cav;
      l.push_back({key, std::move(value)});
      return l;
    };
    const Liveness live = m.liveness(c, now);
    f.add("guidelock_up", "1 while the daemon's Status arrives (it may still be stalled)", G, cav,
          live == Liveness::kAlive || live == Liveness::kStalled ? 1 : 0);
    f.add("guidelock_status_age_seconds", "time since the daemon's last Status (-1: none yet)", G,
          cav, c.status_rx ? std::chrono::duration<double>(now - *c.status_rx).count() : -1.0);
    f.add("guidelock_console_telemetry_batches_total", "Telemetry batches the console received", C,
          cav, static_cast<double>(c.batches));
    f.add("guidelock_console_telemetry_batches_lost_total",
          "Telemetry batches the console missed (sequence gaps)", C, cav,
          static_cast<double>(c.batches_lost));
    const json& s = c.status;
    if (s.is_null()) continue;
    f.add("guidelock_rt_alive", "1 while the daemon's RT loop runs (its heartbeat advances)", G,
          cav, flag(s, "rt_alive"));
    const std::string state = text(s, "state");
    // Every state of the interface's vocabulary, one of them 1.
    for (const std::string_view state_n : kStateNames) {
      const std::string st(state_n);
      f.add("guidelock_state", "the controller's state (1 for the current one)", G,
            with("state", st), state == st ? 1 : 0);
    }
    f.add("guidelock_armed", "1 while armed", G, cav, flag(s, "armed"));
    f.add("guidelock_locked", "1 while the cavity is locked", G, cav, flag(s, "locked"));
    f.add("guidelock_safe_state", "1 while a fault holds the output at zero", G, cav,
          flag(s, "safe_state"));
    f.add("guidelock_ratio", "the terminal speed ratio D in force", G, cav, num(s, "ratio"));
    f.add("guidelock_param_revision", "the parameter set's revision", G, cav,
          num(s, "param_revision"));
    f.add("guidelock_attempts_total", "acquisition attempts since the daemon started", C, cav,
          num(s, "attempts"));
    f.add("guidelock_locks_total", "locks acquired since the daemon started", C, cav,
          num(s, "locks"));
    f.add("guidelock_decel_trials_total", "deceleration trials since the daemon started", C, cav,
          num(s, "decel_trials"));
    f.add("guidelock_lock_losses_total", "locks lost since the daemon started", C, cav,
          num(s, "lock_losses"));
    f.add("guidelock_faults_total", "faults latched since the daemon started", C, cav,
          num(s, "faults"));
    if (const auto a = s.find("aborts"); a != s.end() && a->is_object()) {
      for (const auto& [reason, count] : a->items()) {
        f.add("guidelock_aborts_total", "attempts aborted, by reason", C, with("reason", reason),
              count.is_number() ? count.get<double>() : 0.0);
      }
    }
    const json& loop = s.contains("loop") ? s["loop"] : json::object();
    // Percentiles over the daemon's recent blocks, as gauges (the daemon gives no sum and
    // count that a summary would need).
    // A figure the daemon did not measure (null: the wake latency of a loop the device paces)
    // is left out, not exported as 0.
    const std::tuple<const char*, const char*, const char*> times[] = {
        {"guidelock_loop_wake_latency_p50_seconds", "median", "wake_latency_p50_us"},
        {"guidelock_loop_wake_latency_p99_seconds", "99th percentile", "wake_latency_p99_us"},
        {"guidelock_loop_wake_latency_p999_seconds", "99.9th percentile", "wake_latency_p999_us"},
        {"guidelock_loop_wake_latency_max_seconds", "maximum", "wake_latency_max_us"},
        {"guidelock_loop_exec_time_p50_seconds", "median", "exec_time_p50_us"},
        {"guidelock_loop_exec_time_p99_seconds", "99th percentile", "exec_time_p99_us"},
        {"guidelock_loop_exec_time_max_seconds", "maximum", "exec_time_max_us"}};
    for (const auto& [metric, what, key] : times) {
      const auto it = loop.find(key);
      if (it == loop.end() || !it->is_number()) continue;
      const bool wake = std::string_view(metric).find("wake") != std::string_view::npos;
      f.add(metric,
            fmt::format("the RT loop's {} ({}) over the daemon's recent blocks",
                        wake ? "wake-up latency" : "work per block", what),
            G, cav, it->get<double>() * 1e-6);
    }
    f.add("guidelock_loop_cycles_total", "blocks the RT loop ran (its heartbeat)", C, cav,
          num(loop, "cycles"));
    f.add("guidelock_loop_overruns_total", "blocks that ended after their deadline", C, cav,
          num(loop, "overruns"));
    f.add("guidelock_loop_missed_blocks_total", "blocks skipped to catch up after an overrun", C,
          cav, num(loop, "missed_blocks"));
    f.add("guidelock_loop_page_faults_total", "page faults on the RT thread since READY", C, cav,
          num(loop, "rt_page_faults"));
    f.add("guidelock_telemetry_dropped_total",
          "telemetry frames the daemon dropped (its ring was full)", C, cav,
          num(loop, "telemetry_dropped"));
    f.add("guidelock_records_dropped_total", "attempt records the daemon dropped", C, cav,
          num(loop, "records_dropped"));
    f.add("guidelock_log_dropped_total", "RT log entries the daemon dropped", C, cav,
          num(loop, "log_dropped"));
    f.add("guidelock_results_dropped_total", "command results the daemon dropped", C, cav,
          num(loop, "results_dropped"));
    const json& backend = s.contains("backend") ? s["backend"] : json::object();
    f.add("guidelock_backend_ok", "1 while the ADC/DAC backend is healthy", G, cav,
          flag(backend, "ok"));
    f.add("guidelock_backend_link_up", "1 while a device backend has its device", G, cav,
          flag(backend, "link_up"));
    if (const auto bc = backend.find("counters"); bc != backend.end() && bc->is_object()) {
      for (const auto& [counter, count] : bc->items()) {
        f.add("guidelock_backend_events_total", "the backend's own counters (CRC errors, ...)", C,
              with("counter", counter), count.is_number() ? count.get<double>() : 0.0);
      }
    }
    // The tracked detector scale (docs/method.md, Section 13).
    const json& tr = s.contains("tracked") ? s["tracked"] : json::object();
    if (flag(tr, "tracking") != 0.0) {
      const json& tmax = tr.contains("trans_max_V") ? tr["trans_max_V"] : json::object();
      const json& h = tr.contains("pdh_gain_V_per_m") ? tr["pdh_gain_V_per_m"] : json::object();
      f.add("guidelock_tracked_trans_max_volts", "T_max (transmission on resonance) as tracked", G,
            cav, num(tmax, "value"));
      f.add("guidelock_tracked_trans_max_drift_ratio",
            "tracked T_max over the configured one, minus 1 (dark level removed)", G, cav,
            num(tmax, "drift"));
      f.add("guidelock_tracked_pdh_gain_volts_per_meter", "H (the PDH slope) as tracked", G, cav,
            num(h, "value"));
      f.add("guidelock_tracked_pdh_gain_drift_ratio", "tracked H over the configured one, minus 1",
            G, cav, num(h, "drift"));
      for (const char* d : {"trans", "pdh"}) {
        const std::string key = std::string(d) + "_offset_V";
        const json& o = tr.contains(key) ? tr[key] : json::object();
        f.add("guidelock_tracked_offset_volts", "a detector's offset as tracked", G,
              with("detector", d), num(o, "value"));
      }
      const json& act = tr.contains("actuator_ratio") ? tr["actuator_ratio"] : json::object();
      f.add("guidelock_tracked_actuator_ratio",
            "the loop's actuator gain over the configured one, from the calibration line", G, cav,
            num(act, "value"));
      const json& line = tr.contains("line") ? tr["line"] : json::object();
      f.add("guidelock_tracked_loop_gain_ratio",
            "the open-loop gain measured at the calibration line (1: the design)", G, cav,
            num(line, "loop_gain"));
      const std::string w = text(tr, "warning");
      for (const char* kind : {"drift", "clipping"}) {
        f.add("guidelock_tracked_warning",
              "1 while the tracked scale asks for a look (drift beyond scale_warn, clipping)", G,
              with("kind", kind), w.find(std::string(kind) + ":") != std::string::npos ? 1 : 0);
      }
      const json& taken = tr.contains("measurements") ? tr["measurements"] : json::object();
      for (const char* kind : {"passages", "lock_chunks", "lines", "darks", "refused"}) {
        f.add("guidelock_tracked_measurements_total",
              "measurements of the detector scale taken (or refused), by kind", C,
              with("kind", kind), num(taken, kind));
      }
    }
    f.add("guidelock_uptime_seconds", "time since the daemon started", G, cav, num(s, "uptime_s"));
    f.add("guidelock_daemon_info", "the daemon run (value 1): version, host, backend, boot id", G,
          {{"cavity", name},
           {"version", text(s, "version")},
           {"host", text(s, "host")},
           {"backend", text(backend, "name")},
           {"boot", text(s, "boot")}},
          1);
  }
  return f.take();
}

std::string metrics_text(const std::vector<MetricFamily>& families) {
  return prometheus::TextSerializer().Serialize(families);
}

}  // namespace gl::console
