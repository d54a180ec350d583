// Turns events into snapshot files: for each event, waits until the loop's full-rate history
// (rt::SampleHistory) holds the window after it, copies the window out, writes the HDF5 file
// into the store and applies the retention bound. The daemon and the studies use it alike; the
// daemon runs poll() on a thread of its own (daemon/snapshots.hpp), a study after every block.
//
// Never on the RT thread and never blocking it: the history is read lock-free. Events wait in a
// bounded queue (max_pending); an event beyond it is refused at once. An event whose window was
// overwritten before it could be copied (the history is pre + post + history_slack long) is
// lost and counted. A write that fails (a full disk, a directory gone) is counted and its part
// file removed; the next event is tried again.
#pragma once

#include <chrono>
#include <cstdint>
#include <deque>
#include <optional>
#include <string>
#include <vector>

#include "lock/types.hpp"
#include "rt/messages.hpp"
#include "rt/sample_history.hpp"
#include "snapshot/snapshot.hpp"
#include "snapshot/store.hpp"

namespace gl::snapshot {

enum class AttemptFilter : std::uint8_t { kAll, kFailed, kNone };
std::string_view to_string(AttemptFilter f) noexcept;
std::optional<AttemptFilter> parse_attempt_filter(std::string_view s) noexcept;

struct TakerOptions {
  double pre_s = 1.0;   // window before the event [s]
  double post_s = 0.2;  // window after the event [s]
  // Which attempts' ends make a snapshot: all, failed (every outcome but locked and decel
  // measured), none. Declined passages (no attempt started) never do.
  AttemptFilter attempts = AttemptFilter::kAll;
  bool lock_loss = true;
  bool fault = true;
  int max_pending = 128;  // events waiting for their window or their turn
  int compression = 0;    // deflate level of the files, 0 = none
  StoreOptions store;
  // Ids: CAVITY-TIME-TRIGGER[-aN] by default (the event's UTC time); with a prefix (a study's
  // trial), PREFIX-TRIGGER[-aN], the same for every run of the study.
  std::string id_prefix;
};

// The history a taker needs for `options` at `sample_rate_hz`: the window plus two seconds in
// which a window, once complete, can wait for its copy (behind the files of a burst of events).
std::int64_t history_samples(const TakerOptions& options, double sample_rate_hz) noexcept;

struct Event {
  Trigger trigger = Trigger::kRequest;
  std::int64_t sample = 0;  // controller sample index of the event
  std::string note;
  std::optional<lock::AttemptRecord> record;
  Context context;        // parameters in force when the event happened
  std::uint64_t tag = 0;  // the caller's, returned in Done (a request's command id)
};

struct Done {
  std::uint64_t tag = 0;
  Trigger trigger = Trigger::kRequest;
  bool ok = false;
  std::string id;
  std::string path;
  std::string error;  // when not ok
  std::int64_t bytes = 0;
  std::int64_t samples = 0;
  double delay_s = 0.0;              // event to file in place (the post window included) [s]
  std::vector<std::string> removed;  // ids the retention bound removed
};

struct TakerCounters {
  std::uint64_t taken = 0;
  std::uint64_t refused = 0;  // the pending queue was full
  std::uint64_t lost = 0;     // the window was overwritten before it was copied
  std::uint64_t failed = 0;   // the file could not be written
  std::uint64_t removed = 0;  // removed by the retention bound
};

class Taker {
 public:
  // Creates the store (throws std::runtime_error when its directory is unusable) and the copy
  // buffers for the window.
  Taker(const rt::SampleHistory& history, double sample_rate_hz, TakerOptions options);

  const TakerOptions& options() const noexcept { return options_; }
  Store& store() noexcept { return store_; }
  const Store& store() const noexcept { return store_; }
  const TakerCounters& counters() const noexcept { return counters_; }
  std::size_t pending() const noexcept { return pending_.size(); }

  // The event an attempt record or a log event of the loop makes, if any (by the options).
  std::optional<Event> event_for(const lock::AttemptRecord& r) const;
  std::optional<Event> event_for(const rt::LogEvent& e) const;

  // Queues an event; an empty optional when queued, else why not (the queue is full).
  std::optional<std::string> add(Event e);

  // Works off every queued event whose window is complete, oldest first. Returns what was
  // finished (written, lost or failed).
  std::vector<Done> poll();

 private:
  using Clock = std::chrono::system_clock;
  struct Pending {
    Event event;
    std::int64_t first = 0;
    std::int64_t end = 0;
    Clock::time_point at;  // wall-clock time of the event
  };
  Done take(Pending& p);
  std::string make_id(const Pending& p);

  const rt::SampleHistory& history_;
  double fs_;
  TakerOptions options_;
  Store store_;
  std::deque<Pending> pending_;
  std::vector<rt::FullRateSample> buffer_;
  Snapshot work_;
  std::string last_stamp_;  // the last id made (before its counter)
  int same_stamp_ = 0;
  TakerCounters counters_;
};

}  // namespace gl::snapshot
