#include "clients/console/model.hpp"

#include <algorithm>
#include <cmath>

#include "clients/messages_json.hpp"

namespace gl::console {

std::string_view to_string(Liveness l) noexcept {
  switch (l) {
    case Liveness::kWaiting:
      return "waiting";
    case Liveness::kAlive:
      return "alive";
    case Liveness::kStalled:
      return "stalled";
    case Liveness::kGone:
      return "gone";
  }
  return "unknown";
}

Model::Model(ModelOptions o) : options_(std::move(o)) {
  for (const std::string& name : options_.follow) find_or_add(name, Clock::now());
}

Cavity* Model::find_or_add(std::string_view name, Clock::time_point now) {
  if (auto it = cavities_.find(name); it != cavities_.end()) {
    it->second.seen = std::max(it->second.seen, now);
    return &it->second;
  }
  const bool listed =
      std::find(options_.follow.begin(), options_.follow.end(), name) != options_.follow.end();
  if (!listed && !options_.follow.empty()) {
    ++refused_;
    return nullptr;
  }
  if (!listed && cavities_.size() >= options_.max_cavities) {
    // Discovering: the one heard from least recently makes room if it has been quiet for
    // forget_s (a daemon gone for good, a test's cavity); otherwise this one is refused.
    auto oldest = cavities_.begin();
    for (auto it = cavities_.begin(); it != cavities_.end(); ++it) {
      if (it->second.seen < oldest->second.seen) oldest = it;
    }
    if (oldest == cavities_.end() ||
        std::chrono::duration<double>(now - oldest->second.seen).count() < options_.forget_s) {
      ++refused_;
      return nullptr;
    }
    cavities_.erase(oldest);
  }
  const auto capacity = static_cast<std::size_t>(
      std::max(1.0, std::ceil(options_.trace_seconds * options_.telemetry_rate_hz)));
  auto [it, added] = cavities_.try_emplace(std::string(name), std::string(name), capacity);
  it->second.seen = now;
  return &it->second;
}

Cavity* Model::find(std::string_view name) {
  if (auto it = cavities_.find(name); it != cavities_.end()) return &it->second;
  return nullptr;
}

void Model::ingest_status(const gl_msg_Status& s, Clock::time_point now) {
  Cavity* c = find_or_add(s.cavity, now);
  if (c == nullptr) return;
  c->status = client::status_json(s);
  c->status["exec_time_p50_us"] = s.loop.exec_time_p50_us;
  c->rt_alive = s.rt_alive;
  c->status_rx = now;
  ++c->status_version;
}

void Model::ingest_telemetry(const gl_msg_Telemetry& t, std::int64_t written_ns,
                             Clock::time_point now) {
  Cavity* c = find_or_add(t.cavity, now);
  if (c == nullptr) return;
  // Times the page must be able to plot: a peer's NaN or infinite time base is refused.
  if (!std::isfinite(t.t0_s) || !std::isfinite(t.dt_s) || !(t.dt_s > 0.0) ||
      std::fabs(t.t0_s) > 1e12) {
    ++c->batches_refused;
    return;
  }
  const std::uint32_t n = std::min({t.pdh_V._length, t.trans_V._length, t.out_V._length});
  // A new daemon run numbers its batches from 0 again; its controller time restarts too.
  if (c->last_seq && t.seq > *c->last_seq + 1) c->batches_lost += t.seq - *c->last_seq - 1;
  c->last_seq = t.seq;
  ++c->batches;
  c->telemetry_rx = now;
  c->newest_written_ns = std::max(c->newest_written_ns, written_ns);
  // The extremes of each frame's window, when the batch carries them whole.
  const auto extreme = [n](const auto& seq, std::uint32_t i) {
    return seq._length >= n ? seq._buffer[i] : TraceSample::kNone;
  };
  for (std::uint32_t i = 0; i < n; ++i) {
    const std::uint8_t state = i < t.state._length ? t.state._buffer[i] : 0;
    TraceSample s{t.t0_s + t.dt_s * i, t.pdh_V._buffer[i], t.trans_V._buffer[i], t.out_V._buffer[i],
                  state};
    s.pdh_min = extreme(t.pdh_min_V, i);
    s.pdh_max = extreme(t.pdh_max_V, i);
    s.trans_min = extreme(t.trans_min_V, i);
    s.trans_max = extreme(t.trans_max_V, i);
    s.out_min = extreme(t.out_min_V, i);
    s.out_max = extreme(t.out_max_V, i);
    if (c->trace.append(s)) ++c->trace_epoch;
  }
  c->samples += n;
}

void Model::ingest_event(const gl_msg_LockEvent& e, Clock::time_point now) {
  Cavity* c = find_or_add(e.cavity, now);
  if (c == nullptr) return;
  nlohmann::json j = client::event_json(e);
  j["seq"] = c->events_seen++;
  c->events.push_back(std::move(j));
  while (c->events.size() > options_.max_events) c->events.pop_front();
}

void Model::ingest_parameters(const gl_msg_Parameters& p, Clock::time_point now) {
  Cavity* c = find_or_add(p.cavity, now);
  if (c == nullptr) return;
  nlohmann::json items = nlohmann::json::array();
  for (std::uint32_t i = 0; i < p.items._length; ++i) {
    const gl_msg_Parameter& q = p.items._buffer[i];
    items.push_back({{"name", q.name},
                     {"value", client::json_number(q.value)},
                     {"unit", q.unit},
                     {"min", client::json_number(q.min)},
                     {"max", client::json_number(q.max)},
                     {"source", q.source}});
  }
  c->params = {{"revision", p.revision}, {"items", std::move(items)}};
  ++c->params_version;
}

Liveness Model::liveness(const Cavity& c, Clock::time_point now) const {
  if (!c.status_rx) return Liveness::kWaiting;
  const auto age = [&](Clock::time_point t) {
    return std::chrono::duration<double>(now - t).count();
  };
  if (age(*c.status_rx) > options_.stale_s) return Liveness::kGone;
  if (!c.rt_alive) return Liveness::kStalled;
  if (!c.telemetry_rx || age(*c.telemetry_rx) > options_.stalled_s) return Liveness::kStalled;
  return Liveness::kAlive;
}

void Model::ingest_snapshot_list(const gl_msg_SnapshotList& l, Clock::time_point now) {
  Cavity* c = find_or_add(l.cavity, now);
  if (c == nullptr) return;
  c->seen = now;
  c->snapshots_listed = l.items._length;
  c->newest_snapshot = l.items._length > 0 ? l.items._buffer[l.items._length - 1].id : "";
}

}  // namespace gl::console
