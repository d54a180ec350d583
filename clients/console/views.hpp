// The messages between guidelock-console and one browser page, over its WebSocket.
//
// Page to console (JSON text, at most 4 KiB):
//   {"type": "view", "span_s": S, "width_px": W}   live traces over the last S seconds
//                                                  (0.1 to 30) for a plot W pixels wide
//                                                  (50 to 8000): buckets of S / W seconds
//   {"type": "range", "id": N, "cavity": C, "t0_s": A, "t1_s": B, "width_px": W}
//                                                  the envelope of [A, B] in W buckets (zoom)
// Console to page (JSON text):
//   {"type": "tick", ...}   every update: per cavity its liveness, the status and parameters
//                           when they changed, new attempt records, and the trace buckets
//                           completed since the last tick ("trace": {"w_s", "reset", "t",
//                           "pdh_min", "pdh_max", "trans_min", "trans_max", "out_min",
//                           "out_max", "state"}), and the newest snapshot when it changed
//                           ("snapshot": snapshot_view(), or {"id", "error"})
//   {"type": "range", "id": N, ...}   the answer to a range request
//   {"type": "ack", ...}    a command's answer (commands go over HTTP POST /api/command)
// Anything else from the page, or a value out of its range, closes that page's connection with
// the reason (policy violation); nothing else is affected.
#pragma once

#include <cstdint>
#include <map>
#include <optional>
#include <string>
#include <string_view>

#include "clients/console/model.hpp"
#include "snapshot/snapshot.hpp"

namespace gl::console {

inline constexpr double kMinSpan = 0.1, kMaxSpan = 30.0;
inline constexpr int kMinWidth = 50, kMaxWidth = 8000;
inline constexpr std::size_t kMaxPageMessage = 4096;  // bytes

struct RangeRequest {
  std::uint64_t id = 0;
  std::string cavity;
  double t0_s = 0, t1_s = 0;
  int width_px = 0;
};

// One page's view and how far each cavity's stream to it has got.
struct View {
  double span_s = 10.0;
  int width_px = 1000;
  struct Stream {
    bool started = false;
    double w_s = 0;
    std::int64_t next_k = 0;  // the first bucket not yet sent
    std::uint64_t epoch = 0;
    std::uint64_t status_version = 0, params_version = 0, snapshot_version = 0;
    std::uint64_t next_event = 0;  // the sequence number of the first record not yet sent
  };
  std::map<std::string, Stream, std::less<>> streams;
};

// JSON text of `j`, any invalid UTF-8 in its strings replaced (strings from DDS peers and
// request headers are bytes; a byte-count cut can end mid-character): never throws for that.
std::string to_text(const nlohmann::json& j);

// Applies a page's message: a view change updates `v`, a range request is returned in `range`.
// Returns an error (what was wrong, what is valid) for anything malformed; `v` is then unchanged.
std::string apply_page_message(std::string_view text, View& v, std::optional<RangeRequest>& range);

// The next tick for this page (model locked by the caller); advances its streams. `wall_ms` is
// the console's CLOCK_REALTIME in ms (the page compares it and each cavity's "written_ms").
std::string tick_message(const Model& m, View& v, Clock::time_point now, std::int64_t wall_ms);

// The answer to a range request (model locked by the caller).
std::string range_message(const Model& m, const RangeRequest& r);

// A snapshot as the page draws it (a tick's "snapshot"): its id, trigger, note and attempt
// record, the three channels reduced to `columns` min/max pairs ("t_ms" from the event, the
// column's first sample), and the controller's marks as times ("marks": {"force_edge",
// "crossing", "servo_on", "record"}, each at most one per column).
nlohmann::json snapshot_view(const snapshot::Snapshot& s, int columns);

}  // namespace gl::console
