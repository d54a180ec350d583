#include "snapshot/taker.hpp"

#include <algorithm>
#include <cmath>
#include <ctime>
#include <filesystem>
#include <stdexcept>

#include <fmt/format.h>

namespace gl::snapshot {
namespace {

std::int64_t samples_of(double s, double fs) { return std::llround(s * fs); }

std::string utc_stamp(std::chrono::system_clock::time_point t, bool compact) {
  const auto ms = std::chrono::duration_cast<std::chrono::milliseconds>(t.time_since_epoch());
  const std::time_t secs = static_cast<std::time_t>(ms.count() / 1000);
  std::tm tm{};
  gmtime_r(&secs, &tm);
  char buf[32];
  std::strftime(buf, sizeof buf, compact ? "%Y%m%dT%H%M%S" : "%Y-%m-%dT%H:%M:%S", &tm);
  return fmt::format("{}.{:03d}Z", buf, static_cast<int>(ms.count() % 1000));
}

}  // namespace

std::string_view to_string(AttemptFilter f) noexcept {
  switch (f) {
    case AttemptFilter::kAll:
      return "all";
    case AttemptFilter::kFailed:
      return "failed";
    case AttemptFilter::kNone:
      return "none";
  }
  return "unknown";
}

std::optional<AttemptFilter> parse_attempt_filter(std::string_view s) noexcept {
  for (auto f : {AttemptFilter::kAll, AttemptFilter::kFailed, AttemptFilter::kNone})
    if (to_string(f) == s) return f;
  return std::nullopt;
}

std::int64_t history_samples(const TakerOptions& o, double fs) noexcept {
  return samples_of(o.pre_s + o.post_s + 2.0, fs);
}

Taker::Taker(const rt::SampleHistory& history, double sample_rate_hz, TakerOptions options)
    : history_(history), fs_(sample_rate_hz), options_(std::move(options)), store_(options_.store) {
  const std::int64_t window = samples_of(options_.pre_s, fs_) + samples_of(options_.post_s, fs_);
  if (!history_.enabled() || window + samples_of(0.25, fs_) > history_.capacity()) {
    throw std::invalid_argument(fmt::format(
        "snapshots: the loop keeps {} samples of history, too few for a window of {} samples "
        "(pre {} s + post {} s at {} Hz) and a quarter second to copy it",
        history_.capacity(), window, options_.pre_s, options_.post_s, fs_));
  }
  buffer_.resize(static_cast<std::size_t>(window));
  for (auto* v : {&work_.pdh_V, &work_.trans_V, &work_.out_V}) v->reserve(buffer_.size());
  for (auto* v : {&work_.state, &work_.marks, &work_.safe}) v->reserve(buffer_.size());
}

std::optional<Event> Taker::event_for(const lock::AttemptRecord& r) const {
  if (r.attempt == 0 || options_.attempts == AttemptFilter::kNone) return std::nullopt;
  const bool failed =
      r.outcome != lock::Outcome::kLocked && r.outcome != lock::Outcome::kDecelMeasured;
  if (options_.attempts == AttemptFilter::kFailed && !failed) return std::nullopt;
  Event e;
  e.trigger = Trigger::kAttempt;
  e.sample = std::isfinite(r.t_end_s) ? std::llround(r.t_end_s * fs_) : history_.end();
  e.note = fmt::format("attempt {} {}", r.attempt, lock::to_string(r.outcome));
  if (r.outcome == lock::Outcome::kAborted)
    e.note += fmt::format(" ({})", lock::to_string(r.reason));
  e.record = r;
  return e;
}

std::optional<Event> Taker::event_for(const rt::LogEvent& e) const {
  if (e.code != rt::LogCode::kStateChanged) return std::nullopt;
  const auto from = static_cast<lock::State>(e.a);
  const auto to = static_cast<lock::State>(e.b);
  Event ev;
  ev.sample = e.sample;
  if (to == lock::State::kFault && options_.fault) {
    ev.trigger = Trigger::kFault;
    ev.note = fmt::format("fault (from {})", lock::to_string(from));
    return ev;
  }
  if (from == lock::State::kLocked && (to == lock::State::kLost || to == lock::State::kDamping) &&
      options_.lock_loss) {
    ev.trigger = Trigger::kLockLoss;
    ev.note = fmt::format("lock lost ({} -> {})", lock::to_string(from), lock::to_string(to));
    return ev;
  }
  return std::nullopt;
}

std::optional<std::string> Taker::add(Event e) {
  if (static_cast<int>(pending_.size()) >= options_.max_pending) {
    ++counters_.refused;
    return fmt::format("{} snapshots are waiting already ([snapshot] max_pending)",
                       options_.max_pending);
  }
  Pending p;
  p.first = std::max<std::int64_t>(0, e.sample - samples_of(options_.pre_s, fs_));
  p.end = e.sample + samples_of(options_.post_s, fs_);
  // The event's wall-clock time: now, less how long ago the loop processed its sample.
  const double ago_s = static_cast<double>(history_.end() - e.sample) / fs_;
  p.at = Clock::now() - std::chrono::duration_cast<Clock::duration>(
                            std::chrono::duration<double>(std::max(0.0, ago_s)));
  p.event = std::move(e);
  pending_.push_back(std::move(p));
  return std::nullopt;
}

std::string Taker::make_id(const Pending& p) {
  std::string id =
      options_.id_prefix.empty()
          ? fmt::format("{}-{}-{}",
                        p.event.context.cavity.empty() ? "cavity" : p.event.context.cavity,
                        utc_stamp(p.at, true), to_string(p.event.trigger))
          : fmt::format("{}-{}", options_.id_prefix, to_string(p.event.trigger));
  if (p.event.record) id += fmt::format("-a{}", p.event.record->attempt);
  // Two events of one kind in the same millisecond (or a study's trial with two of the kind).
  if (id == last_stamp_) {
    ++same_stamp_;
  } else {
    last_stamp_ = id;
    same_stamp_ = 0;
  }
  const std::string base = id;
  if (same_stamp_ > 0) id = fmt::format("{}-{}", base, same_stamp_ + 1);
  // Never over an existing file (a file of an earlier run, the same study run again).
  for (int n = same_stamp_ + 2; !store_.find(id).empty(); ++n) id = fmt::format("{}-{}", base, n);
  return id;
}

std::vector<Done> Taker::poll() {
  std::vector<Done> done;
  const std::int64_t written = history_.end();
  // Oldest window first: it is the nearest to being overwritten.
  std::stable_sort(pending_.begin(), pending_.end(),
                   [](const Pending& a, const Pending& b) { return a.end < b.end; });
  while (!pending_.empty() && pending_.front().end <= written) {
    Pending p = std::move(pending_.front());
    pending_.pop_front();
    done.push_back(take(p));
  }
  return done;
}

Done Taker::take(Pending& p) {
  Done d;
  d.tag = p.event.tag;
  d.trigger = p.event.trigger;
  // The window, shortened at its start if the history no longer (or never) held all of it.
  std::int64_t first = std::max(p.first, history_.oldest());
  bool copied = false;
  for (int tries = 0; tries < 3 && !copied && first <= p.event.sample; ++tries) {
    copied = history_.copy(first, p.end - first, buffer_.data());
    if (!copied) first = std::max(first, history_.oldest());
  }
  if (!copied) {
    ++counters_.lost;
    d.error = fmt::format("the window of sample {} was overwritten before it could be copied",
                          p.event.sample);
    return d;
  }
  const auto n = static_cast<std::size_t>(p.end - first);
  Snapshot& s = work_;
  s.id = make_id(p);
  s.trigger = p.event.trigger;
  s.note = p.event.note;
  s.sample_rate_hz = fs_;
  s.first_sample = first;
  s.trigger_sample = p.event.sample;
  s.pre_s = options_.pre_s;
  s.post_s = options_.post_s;
  s.created_utc = utc_stamp(Clock::now(), false);
  s.record = p.event.record;
  s.context = std::move(p.event.context);
  for (auto* v : {&s.pdh_V, &s.trans_V, &s.out_V}) v->resize(n);
  for (auto* v : {&s.state, &s.marks, &s.safe}) v->resize(n);
  for (std::size_t i = 0; i < n; ++i) {
    const rt::FullRateSample& f = buffer_[i];
    s.pdh_V[i] = f.pdh_V;
    s.trans_V[i] = f.trans_V;
    s.out_V[i] = f.out_V;
    s.state[i] = f.state;
    s.marks[i] = f.marks;
    s.safe[i] = (f.flags & rt::FullRateSample::kSafe) != 0 ? 1 : 0;
  }
  d.id = s.id;
  d.samples = static_cast<std::int64_t>(n);
  const std::string part = store_.part_path(s.id);
  try {
    write_hdf5(part, s, options_.compression);
    d.removed = store_.commit(s.id);
  } catch (const std::exception& e) {
    store_.discard(s.id);
    ++counters_.failed;
    d.error = e.what();
    return d;
  }
  counters_.removed += d.removed.size();
  ++counters_.taken;
  d.ok = true;
  d.path = store_.find(s.id);
  std::error_code ec;
  d.bytes = static_cast<std::int64_t>(std::filesystem::file_size(d.path, ec));
  d.delay_s = std::chrono::duration<double>(Clock::now() - p.at).count();
  return d;
}

}  // namespace gl::snapshot
