// What guidelock-console knows of the cavities it follows, fed by its DDS thread (ingest_*) and
// read by its web server (the JSON of the page's messages, /metrics). One mutex guards it all;
// neither side holds it for longer than one message's worth of work. No DDS, no sockets: the
// tests feed it samples made by hand.
#pragma once

#include <chrono>
#include <cstdint>
#include <deque>
#include <map>
#include <mutex>
#include <optional>
#include <string>
#include <string_view>
#include <vector>

#include <nlohmann/json.hpp>

#include "clients/console/trace_store.hpp"
#include "idl/guidelock.h"

namespace gl::console {

using Clock = std::chrono::steady_clock;

struct ModelOptions {
  std::vector<std::string> follow;  // cavities to follow; empty: every one discovered
  std::size_t max_cavities = 16;    // discovered beyond this are counted, not followed...
  double forget_s = 60.0;           // ...unless one not heard from for this long makes room
  double trace_seconds = 30.0;      // telemetry kept per cavity (the longest span)
  double telemetry_rate_hz = 10e3;  // to size the trace store: trace_seconds * this samples
  std::size_t max_events = 1000;    // attempt records kept per cavity
  double stale_s = 1.0;             // no Status for this long: the daemon is shown as gone
  double stalled_s = 0.5;           // Status but no Telemetry for this long: shown as stalled
};

// The daemon's liveness as the console sees it.
enum class Liveness { kWaiting, kAlive, kStalled, kGone };
std::string_view to_string(Liveness l) noexcept;

struct Cavity {
  explicit Cavity(std::string n, std::size_t trace_capacity)
      : name(std::move(n)), trace(trace_capacity) {}
  std::string name;
  TraceStore trace;
  std::uint64_t trace_epoch = 0;  // advanced when the trace restarts (a new daemon run)
  nlohmann::json status;          // status_json() of the latest Status; null before one
  std::uint64_t status_version = 0;
  bool rt_alive = true;
  nlohmann::json params;  // {"revision", "items": [...]}; null before one
  std::uint64_t params_version = 0;
  std::deque<nlohmann::json> events;  // event_json() of the last max_events records
  std::uint64_t events_seen = 0;      // the sequence number of the next record
  std::optional<Clock::time_point> status_rx, telemetry_rx;
  Clock::time_point seen;             // the last sample of any topic (or when the cavity was added)
  std::uint64_t batches_refused = 0;  // Telemetry with a non-finite or non-positive time base
  std::int64_t newest_written_ns = 0;  // the newest Telemetry batch's source time (CLOCK_REALTIME)
  std::uint64_t batches = 0;
  std::uint64_t batches_lost = 0;  // sequence gaps within one daemon run
  std::optional<std::uint64_t> last_seq;
  std::uint64_t samples = 0;
  // Snapshots: the daemon's newest (SnapshotList), and the one fetched and reduced for the page
  // (snapshot_view(); null before one), with what became of the latest fetch.
  std::string newest_snapshot;
  std::uint64_t snapshots_listed = 0;
  std::string fetched_snapshot;  // the id last fetched (or tried)
  nlohmann::json snapshot;
  std::uint64_t snapshot_version = 0;
};

class Model {
 public:
  explicit Model(ModelOptions o);

  const ModelOptions& options() const noexcept { return options_; }
  std::mutex& mutex() noexcept { return mutex_; }

  // All of these with mutex() held. `now` is the console's steady clock when the sample arrived;
  // `written_ns` the writer's source time stamp.
  void ingest_status(const gl_msg_Status& s, Clock::time_point now);
  void ingest_telemetry(const gl_msg_Telemetry& t, std::int64_t written_ns, Clock::time_point now);
  void ingest_event(const gl_msg_LockEvent& e, Clock::time_point now);
  void ingest_parameters(const gl_msg_Parameters& p, Clock::time_point now);
  void ingest_snapshot_list(const gl_msg_SnapshotList& l, Clock::time_point now);

  // The cavity, or nullptr when it is not followed (not in --cavity, or over max_cavities).
  Cavity* find(std::string_view name);
  bool follows(std::string_view name) const { return cavities_.find(name) != cavities_.end(); }
  const std::map<std::string, Cavity, std::less<>>& cavities() const noexcept { return cavities_; }
  std::uint64_t cavities_refused() const noexcept { return refused_; }
  Liveness liveness(const Cavity& c, Clock::time_point now) const;

 private:
  Cavity* find_or_add(std::string_view name, Clock::time_point now);

  ModelOptions options_;
  std::mutex mutex_;
  std::map<std::string, Cavity, std::less<>> cavities_;
  std::uint64_t refused_ = 0;
};

}  // namespace gl::console
