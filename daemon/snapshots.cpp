#include "daemon/snapshots.hpp"

#include <cstdlib>
#include <filesystem>

#include <fmt/format.h>
#include <spdlog/spdlog.h>

#include "daemon/log.hpp"

namespace gl::daemon {

std::string snapshot_directory(const setup::DaemonOptions& o) {
  if (!o.snapshot_dir.empty()) return o.snapshot_dir;
  namespace fs = std::filesystem;
  // systemd's StateDirectory= (the unit's /var/lib/guidelock) is passed as $STATE_DIRECTORY;
  // it may list several, separated by ':' (the first is ours).
  if (const char* state = std::getenv("STATE_DIRECTORY"); state != nullptr && *state != '\0') {
    std::string first(state);
    first = first.substr(0, first.find(':'));
    return (fs::path(first) / "snapshots" / o.cavity).string();
  }
  const char* tmp = std::getenv("TMPDIR");
  const fs::path base = tmp != nullptr && *tmp != '\0' ? fs::path(tmp) : fs::path("/tmp");
  return (base / "guidelock-snapshots" / o.cavity).string();
}

snapshot::TakerOptions snapshot_options(const setup::DaemonOptions& o) {
  snapshot::TakerOptions t;
  t.pre_s = o.snapshot_pre_s;
  t.post_s = o.snapshot_post_s;
  t.attempts =
      snapshot::parse_attempt_filter(o.snapshot_attempts).value_or(snapshot::AttemptFilter::kAll);
  t.lock_loss = o.snapshot_lock_loss;
  t.fault = o.snapshot_fault;
  t.max_pending = o.snapshot_max_pending;
  t.compression = o.snapshot_compression;
  t.store.dir = snapshot_directory(o);
  t.store.max_files = o.snapshot_max_files;
  t.store.max_bytes = static_cast<std::int64_t>(o.snapshot_max_mib) << 20;
  return t;
}

SnapshotService::SnapshotService(const rt::Loop& loop, snapshot::TakerOptions options,
                                 ContextFn context, DoneFn on_done)
    : loop_(loop),
      context_(std::move(context)),
      on_done_(std::move(on_done)),
      directory_(options.store.dir),
      max_pending_(options.max_pending),
      taker_(loop.history(), loop.backend_info().sample_rate_hz, std::move(options)) {
  inbox_.reserve(static_cast<std::size_t>(max_pending_));
}

SnapshotService::~SnapshotService() { stop(); }

void SnapshotService::start() {
  cavity_ = context_ ? context_().cavity : std::string();
  thread_ = std::thread([this] { run(); });
}

void SnapshotService::stop() {
  if (!thread_.joinable()) return;
  stop_.store(true);
  wake_.notify_all();
  thread_.join();
}

void SnapshotService::queue(snapshot::Event e) {
  if (context_) e.context = context_();
  std::lock_guard<std::mutex> g(mutex_);
  if (static_cast<int>(inbox_.size()) >= max_pending_) {
    ++refused_;
    return;
  }
  inbox_.push_back(std::move(e));
  wake_.notify_all();
}

void SnapshotService::on_record(const lock::AttemptRecord& r) {
  if (auto e = taker_.event_for(r)) queue(std::move(*e));
}

void SnapshotService::on_log(const rt::LogEvent& e) {
  if (auto ev = taker_.event_for(e)) {
    if (ev->trigger == snapshot::Trigger::kFault) {
      ev->note = fmt::format("{}: {}", ev->note, lock::to_string(loop_.status().fault));
    }
    queue(std::move(*ev));
  }
}

std::optional<std::string> SnapshotService::request(std::uint64_t tag) {
  snapshot::Event e;
  e.trigger = snapshot::Trigger::kRequest;
  e.sample = loop_.history().end();
  e.note = "requested";
  e.tag = tag;
  if (context_) e.context = context_();
  std::lock_guard<std::mutex> g(mutex_);
  if (inbox_.size() + taker_pending_.load() >= static_cast<std::size_t>(max_pending_)) {
    ++refused_;
    return fmt::format("{} snapshots are waiting already ([daemon] snapshot_max_pending)",
                       max_pending_);
  }
  inbox_.push_back(std::move(e));
  wake_.notify_all();
  return std::nullopt;
}

std::vector<snapshot::Entry> SnapshotService::list() const {
  // The store only reads the directory here; the snapshot thread's commits rename files in
  // place, which a listing sees either before or after.
  return taker_.store().list();
}

std::string SnapshotService::find(const std::string& id) const { return taker_.store().find(id); }

snapshot::TakerCounters SnapshotService::counters() const {
  std::lock_guard<std::mutex> g(mutex_);
  snapshot::TakerCounters c = counters_;
  c.refused += refused_;
  return c;
}

void SnapshotService::report(const snapshot::Done& d) {
  const std::string what = fmt::format("snapshot ({})", snapshot::to_string(d.trigger));
  if (d.ok) {
    if (failures_in_a_row_ > 0) {
      spdlog::warn("[{}] snapshots: writing works again after {} failed snapshot(s)", cavity_,
                   failures_in_a_row_);
      failures_in_a_row_ = 0;
    }
    spdlog::info("[{}] {} {}: {:.1f} MiB, {} samples, on disk {:.2f} s after the event", cavity_,
                 what, d.id, static_cast<double>(d.bytes) / (1 << 20), d.samples, d.delay_s);
    for (const auto& id : d.removed)
      spdlog::debug("[{}] snapshot {} removed (retention)", cavity_, id);
    return;
  }
  if (d.error.find("overwritten") != std::string::npos) {
    spdlog::warn("[{}] {} lost: {}", cavity_, what, printable_line(d.error));
    return;
  }
  // A full disk or a directory gone fails every snapshot: said once, loudly; counted after.
  if (failures_in_a_row_++ == 0) {
    spdlog::error(
        "[{}] {} could not be written: {} (further failures are counted in "
        "SnapshotList.failed, not logged, until a snapshot is written again)",
        cavity_, what, printable_line(d.error));
  }
}

void SnapshotService::run() {
  std::vector<snapshot::Event> batch;
  batch.reserve(static_cast<std::size_t>(max_pending_));
  while (!stop_.load()) {
    {
      std::unique_lock<std::mutex> g(mutex_);
      // Woken by a new event; otherwise every 10 ms, to see the windows complete.
      wake_.wait_for(g, std::chrono::milliseconds(10),
                     [&] { return stop_.load() || !inbox_.empty(); });
      batch.swap(inbox_);
    }
    for (auto& e : batch) {
      snapshot::Done refused;
      refused.tag = e.tag;
      refused.trigger = e.trigger;
      if (auto why = taker_.add(std::move(e))) {
        refused.error = *why;
        if (on_done_) on_done_(refused);
      }
    }
    batch.clear();
    for (const auto& d : taker_.poll()) {
      report(d);
      {
        std::lock_guard<std::mutex> g(mutex_);
        counters_ = taker_.counters();
      }
      if (on_done_) on_done_(d);
    }
    {
      std::lock_guard<std::mutex> g(mutex_);
      counters_ = taker_.counters();
    }
    taker_pending_.store(taker_.pending());
  }
  if (taker_.pending() > 0) {
    spdlog::info("[{}] stopping: {} snapshot(s) whose window had not ended are not taken", cavity_,
                 taker_.pending());
  }
}

}  // namespace gl::daemon
