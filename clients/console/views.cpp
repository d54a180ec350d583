#include "clients/console/views.hpp"
#include "clients/messages_json.hpp"

#include <fmt/format.h>

#include <algorithm>
#include <cmath>
#include <vector>

namespace gl::console {

using json = nlohmann::json;

namespace {

std::string range_error(std::string_view key, double v, double lo, double hi) {
  return fmt::format("\"{}\" is {:g}; valid: {:g} to {:g}", key, v, lo, hi);
}

// A number member of `j`, or an error naming it.
std::optional<double> number_of(const json& j, const char* key, std::string& error) {
  const auto it = j.find(key);
  if (it == j.end() || !it->is_number()) {
    error = fmt::format("\"{}\" is missing or not a number", key);
    return std::nullopt;
  }
  return it->get<double>();
}

void append_number(std::string& out, float v) {
  if (std::isfinite(v)) {
    fmt::format_to(std::back_inserter(out), "{:.5g}", v);
  } else {
    out += "null";
  }
}

// "name":[...] of one member of each bucket.
template <class Get>
void append_array(std::string& out, std::string_view name, const std::vector<Bucket>& b, Get get) {
  fmt::format_to(std::back_inserter(out), ",\"{}\":[", name);
  for (std::size_t i = 0; i < b.size(); ++i) {
    if (i > 0) out += ',';
    get(out, b[i]);
  }
  out += ']';
}

void append_buckets(std::string& out, const std::vector<Bucket>& b) {
  append_array(out, "t", b, [](std::string& o, const Bucket& x) {
    fmt::format_to(std::back_inserter(o), "{:.6f}", x.t_s);
  });
  append_array(out, "pdh_min", b,
               [](std::string& o, const Bucket& x) { append_number(o, x.pdh_min); });
  append_array(out, "pdh_max", b,
               [](std::string& o, const Bucket& x) { append_number(o, x.pdh_max); });
  append_array(out, "trans_min", b,
               [](std::string& o, const Bucket& x) { append_number(o, x.trans_min); });
  append_array(out, "trans_max", b,
               [](std::string& o, const Bucket& x) { append_number(o, x.trans_max); });
  append_array(out, "out_min", b,
               [](std::string& o, const Bucket& x) { append_number(o, x.out_min); });
  append_array(out, "out_max", b,
               [](std::string& o, const Bucket& x) { append_number(o, x.out_max); });
  append_array(out, "state", b, [](std::string& o, const Bucket& x) {
    fmt::format_to(std::back_inserter(o), "{}", x.state);
  });
}

double age_s(const std::optional<Clock::time_point>& t, Clock::time_point now) {
  return t ? std::chrono::duration<double>(now - *t).count() : -1.0;
}

}  // namespace

std::string to_text(const json& j) {
  return j.dump(-1, ' ', false, json::error_handler_t::replace);
}

std::string apply_page_message(std::string_view text, View& v, std::optional<RangeRequest>& range) {
  range.reset();
  if (text.size() > kMaxPageMessage) {
    return fmt::format("message of {} bytes; at most {}", text.size(), kMaxPageMessage);
  }
  const json j = json::parse(text, nullptr, false);
  if (j.is_discarded() || !j.is_object()) return "not a JSON object";
  const auto type = j.find("type");
  if (type == j.end() || !type->is_string()) return "\"type\" is missing; valid: view, range";
  std::string error;
  if (*type == "view") {
    const auto span = number_of(j, "span_s", error);
    if (!span) return error;
    const auto width = number_of(j, "width_px", error);
    if (!width) return error;
    if (!(*span >= kMinSpan && *span <= kMaxSpan))
      return range_error("span_s", *span, kMinSpan, kMaxSpan);
    if (!(*width >= kMinWidth && *width <= kMaxWidth)) {
      return range_error("width_px", *width, kMinWidth, kMaxWidth);
    }
    v.span_s = *span;
    v.width_px = static_cast<int>(*width);
    // The page clears its traces on a view change: each stream starts again with a reset.
    for (auto& [name, stream] : v.streams) stream.started = false;
    return {};
  }
  if (*type == "range") {
    RangeRequest r;
    const auto id = number_of(j, "id", error);
    if (!id) return error;
    if (!(*id >= 0 && *id <= 9007199254740992.0 && std::floor(*id) == *id)) {
      return "\"id\" must be an integer from 0 to 2^53";
    }
    const auto cavity = j.find("cavity");
    if (cavity == j.end() || !cavity->is_string()) return "\"cavity\" is missing or not a string";
    const auto t0 = number_of(j, "t0_s", error);
    if (!t0) return error;
    const auto t1 = number_of(j, "t1_s", error);
    if (!t1) return error;
    const auto width = number_of(j, "width_px", error);
    if (!width) return error;
    if (!(*width >= kMinWidth && *width <= kMaxWidth)) {
      return range_error("width_px", *width, kMinWidth, kMaxWidth);
    }
    if (!(std::isfinite(*t0) && std::isfinite(*t1) && *t1 > *t0)) {
      return "\"t0_s\" and \"t1_s\" must be finite with t0_s < t1_s";
    }
    if (*t1 - *t0 > kMaxSpan + 1.0) {
      return range_error("t1_s - t0_s", *t1 - *t0, 0.0, kMaxSpan + 1.0);
    }
    if (std::fabs(*t0) > 1e12 || std::fabs(*t1) > 1e12) {
      return "\"t0_s\" and \"t1_s\" must be within 1e12 s";  // bucket indices stay in range
    }
    r.id = static_cast<std::uint64_t>(*id);
    r.cavity = cavity->get<std::string>();
    r.t0_s = *t0;
    r.t1_s = *t1;
    r.width_px = static_cast<int>(*width);
    range = std::move(r);
    return {};
  }
  return fmt::format("unknown \"type\" {}; valid: view, range", to_text(*type));
}

std::string tick_message(const Model& m, View& v, Clock::time_point now, std::int64_t wall_ms) {
  std::string out;
  out.reserve(4096);
  fmt::format_to(std::back_inserter(out),
                 "{{\"type\":\"tick\",\"wall_ms\":{},\"refused\":{},\"cavities\":[", wall_ms,
                 m.cavities_refused());
  bool first_cavity = true;
  std::vector<Bucket> buckets;
  for (const auto& [name, c] : m.cavities()) {
    View::Stream& s = v.streams[name];
    if (!first_cavity) out += ',';
    first_cavity = false;
    json head = {{"name", name},
                 {"liveness", to_string(m.liveness(c, now))},
                 {"status_age_s", age_s(c.status_rx, now)},
                 {"telemetry_age_s", age_s(c.telemetry_rx, now)},
                 {"batches", c.batches},
                 {"batches_lost", c.batches_lost},
                 {"written_ms", c.newest_written_ns / 1000000}};
    if (c.status_version != s.status_version && !c.status.is_null()) {
      head["status"] = c.status;
      s.status_version = c.status_version;
    }
    if (c.params_version != s.params_version && !c.params.is_null()) {
      head["params"] = c.params;
      s.params_version = c.params_version;
    }
    if (c.snapshot_version != s.snapshot_version && !c.snapshot.is_null()) {
      head["snapshot"] = c.snapshot;
      s.snapshot_version = c.snapshot_version;
    }
    // New attempt records (those that fell out of the bounded list are gone).
    const std::uint64_t oldest = c.events_seen - c.events.size();
    if (s.next_event < oldest) s.next_event = oldest;
    if (s.next_event < c.events_seen) {
      json events = json::array();
      for (std::uint64_t i = s.next_event; i < c.events_seen; ++i)
        events.push_back(c.events[i - oldest]);
      head["events"] = std::move(events);
      s.next_event = c.events_seen;
    }
    std::string text = to_text(head);
    text.pop_back();  // the closing brace: the trace follows
    out += text;

    const auto last = c.trace.last_t();
    const double w = v.span_s / v.width_px;
    if (last) {
      const std::int64_t k1 = TraceStore::bucket_of(*last, w);  // buckets before it are complete
      const auto per_span = static_cast<std::int64_t>(std::ceil(v.span_s / w)) + 1;
      bool reset = false;
      if (!s.started || s.epoch != c.trace_epoch || s.w_s != w || k1 - s.next_k > per_span ||
          s.next_k > k1) {
        reset = true;
        s.started = true;
        s.epoch = c.trace_epoch;
        s.w_s = w;
        s.next_k = std::max(TraceStore::bucket_of(*c.trace.first_t(), w), k1 - per_span);
      }
      buckets.clear();
      c.trace.envelope(s.next_k, k1, w, buckets);
      s.next_k = k1;
      fmt::format_to(std::back_inserter(out), ",\"trace\":{{\"w_s\":{:.9g},\"reset\":{}", w, reset);
      append_buckets(out, buckets);
      out += '}';
    }
    out += '}';
  }
  out += "]}";
  return out;
}

std::string range_message(const Model& m, const RangeRequest& r) {
  std::string out;
  fmt::format_to(std::back_inserter(out), "{{\"type\":\"range\",\"id\":{},\"cavity\":{}", r.id,
                 to_text(json(r.cavity)));
  const auto it = m.cavities().find(r.cavity);
  if (it == m.cavities().end()) {
    out += ",\"error\":\"not a cavity this console follows\"}";
    return out;
  }
  const double w = (r.t1_s - r.t0_s) / r.width_px;
  std::vector<Bucket> buckets;
  it->second.trace.envelope(TraceStore::bucket_of(r.t0_s, w), TraceStore::bucket_of(r.t1_s, w) + 1,
                            w, buckets);
  fmt::format_to(std::back_inserter(out), ",\"t0_s\":{:.6f},\"t1_s\":{:.6f},\"w_s\":{:.9g}", r.t0_s,
                 r.t1_s, w);
  append_buckets(out, buckets);
  out += '}';
  return out;
}

json snapshot_view(const snapshot::Snapshot& s, int columns) {
  const std::size_t n = s.size();
  const std::size_t cols = std::max<std::size_t>(1, std::min<std::size_t>(n, std::max(columns, 1)));
  const double ms_per_sample = 1e3 / s.sample_rate_hz;
  const auto t_ms = [&](std::size_t i) {
    return static_cast<double>(s.first_sample + static_cast<std::int64_t>(i) - s.trigger_sample) *
           ms_per_sample;
  };
  json t = json::array();
  json ch[6] = {json::array(), json::array(), json::array(),
                json::array(), json::array(), json::array()};
  const std::vector<float>* data[3] = {&s.pdh_V, &s.trans_V, &s.out_V};
  json marks = {{"force_edge", json::array()},
                {"crossing", json::array()},
                {"servo_on", json::array()},
                {"record", json::array()}};
  const std::pair<const char*, std::uint8_t> kinds[] = {{"force_edge", lock::mark::kForceEdge},
                                                        {"crossing", lock::mark::kCrossing},
                                                        {"servo_on", lock::mark::kServoOn},
                                                        {"record", lock::mark::kRecord}};
  for (std::size_t c = 0; c < cols && n > 0; ++c) {
    const std::size_t i0 = c * n / cols, i1 = std::max(i0 + 1, (c + 1) * n / cols);
    t.push_back(t_ms(i0));
    for (int k = 0; k < 3; ++k) {
      float lo = (*data[k])[i0], hi = lo;
      for (std::size_t i = i0; i < i1 && i < n; ++i) {
        lo = std::min(lo, (*data[k])[i]);
        hi = std::max(hi, (*data[k])[i]);
      }
      ch[2 * k].push_back(lo);
      ch[2 * k + 1].push_back(hi);
    }
    std::uint8_t seen = 0;
    for (std::size_t i = i0; i < i1 && i < n; ++i) seen |= snapshot::drawn_marks(s, i);
    for (const auto& [name, bit] : kinds) {
      if (seen & bit) {
        // The first such sample of the column, to the sample.
        for (std::size_t i = i0; i < i1 && i < n; ++i) {
          if (snapshot::drawn_marks(s, i) & bit) {
            marks[name].push_back(t_ms(i));
            break;
          }
        }
      }
    }
  }
  json out = {{"id", s.id},
              {"trigger", std::string(snapshot::to_string(s.trigger))},
              {"note", s.note},
              {"samples", n},
              {"rate_hz", s.sample_rate_hz},
              {"created_utc", s.created_utc},
              {"t_ms", std::move(t)},
              {"pdh_min", std::move(ch[0])},
              {"pdh_max", std::move(ch[1])},
              {"trans_min", std::move(ch[2])},
              {"trans_max", std::move(ch[3])},
              {"out_min", std::move(ch[4])},
              {"out_max", std::move(ch[5])},
              {"marks", std::move(marks)}};
  if (s.record) {
    const lock::AttemptRecord& r = *s.record;
    out["record"] = {{"attempt", r.attempt},
                     {"strategy", std::string(lock::to_string(r.strategy))},
                     {"outcome", std::string(lock::to_string(r.outcome))},
                     {"reason", std::string(lock::to_string(r.reason))},
                     {"v1_m_s", client::json_number(r.v1_m_s)},
                     {"v2_m_s", client::json_number(r.v2_m_s)},
                     {"tau1_s", client::json_number(r.tau1_s)},
                     {"tau2_s", client::json_number(r.tau2_s)},
                     {"tau3_s", client::json_number(r.tau3_s)},
                     {"vd_m_s", client::json_number(r.vd_m_s)}};
  }
  return out;
}

}  // namespace gl::console
