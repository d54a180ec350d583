#include "daemon/dds_bridge.hpp"

#include <spdlog/spdlog.h>

#include <algorithm>
#include <cerrno>
#include <chrono>
#include <cstdio>
#include <cstring>
#include <memory>
#include <optional>
#include <thread>
#include <utility>
#include <vector>

#include <fmt/format.h>

#include "config/version.hpp"
#include "daemon/snapshots.hpp"
#include "idl/wire.hpp"

namespace gl::daemon {
namespace {

using Clock = std::chrono::steady_clock;

// The acks' QoS: the profile's, with the daemon's bounds (one instance per cavity, see the IDL).
// history keeps the ack_history most recent for reliable readers that lag; durability_service
// replays the ack_replay most recent to a reader that joins (every guidelockctl call is one).
void ack_qos(dds::Qos& q, const DdsBridgeOptions& o) {
  dds::apply_profile(q.get(), dds::Profile::kCommandAck, true);
  dds_qset_history(q.get(), DDS_HISTORY_KEEP_LAST, o.ack_history);
  dds_qset_durability_service(q.get(), 0, DDS_HISTORY_KEEP_LAST, o.ack_replay, DDS_LENGTH_UNLIMITED,
                              DDS_LENGTH_UNLIMITED, DDS_LENGTH_UNLIMITED);
}

// The commands' reader: keep-all up to command_queue samples; beyond, reliable writers wait
// (their max_blocking_time, then TIMEOUT) instead of the daemon's memory growing.
void command_qos(dds::Qos& q, const DdsBridgeOptions& o) {
  dds::apply_profile(q.get(), dds::Profile::kCommand, false);
  dds_qset_resource_limits(q.get(), o.command_queue, DDS_LENGTH_UNLIMITED, DDS_LENGTH_UNLIMITED);
}

dds::Qos make_qos(void (*fill)(dds::Qos&, const DdsBridgeOptions&), const DdsBridgeOptions& o) {
  dds::Qos q;
  fill(q, o);
  return q;
}

}  // namespace

ConfigErrors check_dds_security(const dds::SecurityOptions& security) {
  ConfigErrors errors;
  if (!security.enabled) return errors;
  for (const auto& e : dds::security_file_problems(security.files)) {
    errors.push_back({"dds." + e.key(), e.path() + " " + e.reason()});
  }
  return errors;
}

DdsBridge::DdsBridge(rt::Loop& loop, const setup::Config& config,
                     const lock::ControllerConfig& running, DdsBridgeOptions options)
    : loop_(loop),
      options_(std::move(options)),
      participant_(0, options_.security),
      acks_(participant_, options_.cavity, make_qos(ack_qos, options_)),
      snapshot_list_(participant_, options_.cavity, dds::Profile::kSnapshotList),
      commands_reader_(participant_, options_.cavity, make_qos(command_qos, options_)),
      waitset_(participant_),
      server_(config, running, loop.backend_info(),
              {[this] { return loop_.status(); },
               [this](const rt::Command& c) { return loop_.rings().commands.push_to_rt(c); },
               [this](rt::CommandResult& r) { return loop_.rings().results.pop_outside_rt(r); },
               [this](const Ack& a) { send_ack(a); }}),
      publisher_(participant_, static_cast<const PublisherOptions&>(options_), loop,
                 config.loop.telemetry_decimation, running.options.sample_rate_hz,
                 config.daemon.backend, server_, errors_) {
  waitset_.attach_reader(commands_reader_.get());
  spdlog::info("dds: cavity {} on domain 0, partition {}, {}{}", options_.cavity, options_.cavity,
               dds::effective_config_source(),
               options_.security.enabled
                   ? ", DDS Security on (identity " + options_.security.files.certificate + ")"
                   : ", DDS Security off");
}

DdsBridge::~DdsBridge() { stop(); }

void DdsBridge::attach_snapshots(SnapshotService* service) {
  snapshots_ = service;
  if (service == nullptr) return;
  CommandServer::Snapshots desk;
  desk.request = [service](std::uint64_t tag) { return service->request(tag); };
  desk.find = [service](const std::string& id) { return service->find(id); };
  desk.fetch = [this](const CommandServer::Requester& who, const std::string& id,
                      const std::string& path) -> std::optional<std::string> {
    {
      std::lock_guard<std::mutex> g(fetch_mutex_);
      // (Between the fetch thread's stop and the command thread's, nothing would send it.)
      if (fetch_stop_.load()) return std::string("fetch_snapshot: the daemon is stopping");
      if (static_cast<int>(fetches_.size() + active_fetches_) >= options_.snapshot_fetches) {
        return fmt::format(
            "fetch_snapshot: {} fetches are in progress already ([daemon] snapshot_fetches); try "
            "again",
            fetches_.size() + active_fetches_);
      }
      // One at a time per client: a client cannot hold every slot.
      if (fetching_clients_.count(who.client) != 0) {
        return "fetch_snapshot: a fetch of this client is in progress; one at a time per client";
      }
      fetching_clients_.insert(who.client);
      fetches_.push_back({who, id, path});
    }
    fetch_wake_.notify_all();
    return std::nullopt;
  };
  server_.attach_snapshots(std::move(desk));
}

void DdsBridge::start() {
  publisher_.publish_parameters();
  publisher_.publish_status(loop_.status());
  publish_snapshot_list();
  thread_ = std::thread([this] { command_thread(); });
  fetch_thread_ = std::thread([this] { fetch_thread(); });
}

void DdsBridge::stop() {
  // The fetch thread first: its last answers go out through the command thread's final poll.
  fetch_stop_.store(true);
  fetch_wake_.notify_all();
  if (fetch_thread_.joinable()) fetch_thread_.join();
  stop_.store(true);
  waitset_.wake();
  if (thread_.joinable()) thread_.join();
}

void DdsBridge::send_ack(const Ack& a) {
  gl_msg_CommandAck m{};
  dds::set_string(m.cavity, options_.cavity);
  dds::set_string(m.client, a.client);
  m.correlation = a.correlation;
  m.result = a.status;
  dds::set_string(m.reason, a.reason);
  dds::set_string(m.state, lock::to_string(a.state));
  m.param_revision = a.revision;
  errors_.count(acks_.write(m));
}

// --- commands (command thread) --------------------------------------------------------------

void DdsBridge::command_thread() {
  while (!stop_.load()) {
    try {
      // While a command waits for the RT loop's result, look for it every 50 us (the loop
      // applies commands between 100 us blocks); otherwise wake for new commands only.
      waitset_.wait(server_.waiting() ? std::chrono::microseconds(50)
                                      : std::chrono::microseconds(1000));
      commands_reader_.take_each_with_bytes([this](const gl_msg_Command& c,
                                                   std::span<const unsigned char> wire,
                                                   const dds_sample_info_t&) {
        // One command's failure is that command's: the rest of the batch is still handled.
        try {
          server_.handle(c, dds::check_command_strings(wire));
        } catch (const std::exception& e) {
          spdlog::error("dds: command handling: {}", e.what());
        }
      });
    } catch (const std::exception& e) {
      spdlog::error("dds: command handling: {}", e.what());
    }
    server_.poll();
  }
  server_.poll(true);
}

// --- publishing (supervisor thread) ---------------------------------------------------------

void DdsBridge::poll(Clock::time_point now) {
  publisher_.poll(now);
  // The list on every change, and every 10 s besides (files removed by hand show then).
  if (snapshots_ != nullptr &&
      (snapshot_list_dirty_.exchange(false) || now >= next_snapshot_list_)) {
    publish_snapshot_list();
    next_snapshot_list_ = now + std::chrono::seconds(10);
  }
}

// --- snapshots -----------------------------------------------------------------------------

snapshot::Context DdsBridge::snapshot_context() {
  snapshot::Context c;
  c.cavity = options_.cavity;
  c.backend = publisher_.backend_name();
  c.version = version_line("guidelockd");
  c.boot = publisher_.boot();
  c.source = "guidelockd";
  const ParameterSet set = server_.parameters();
  c.param_revision = set.revision;
  const auto add = [&](const char* prefix, const auto& options, const auto& table) {
    for (const auto& p : table) {
      const auto src = set.sources.find(p.key);
      c.parameters.push_back({fmt::format("{}.{}", prefix, p.key), get_param(options, p),
                              std::string(p.unit),
                              src != set.sources.end() ? src->second : std::string("default")});
    }
  };
  add("lock", set.lock, lock::controller_params());
  add("servo", set.servo, lock::servo_params());
  // The detector scale the controller was using (docs/method.md, Section 13), which the
  // record's T_pk/T_max ratios and the thresholds were read with.
  const lock::TrackedScale t = loop_.status().tracked;
  if (t.tracking) {
    const auto tracked = [&](const char* key, double value, const char* unit,
                             lock::ScaleSource source) {
      c.parameters.push_back(
          {fmt::format("tracked.{}", key), value, unit, std::string(lock::to_string(source))});
    };
    tracked("trans_max_V", t.trans_max_V, "V", t.trans_max_source);
    tracked("trans_offset_V", t.trans_offset_V, "V", t.offset_source);
    tracked("pdh_offset_V", t.pdh_offset_V, "V", t.offset_source);
    tracked("pdh_gain_V_per_m", t.pdh_gain_V_per_m, "V/m", t.pdh_gain_source);
    tracked("actuator_ratio", t.actuator_ratio, "1", t.actuator_source);
  }
  return c;
}

void DdsBridge::on_snapshot_done(const snapshot::Done& d) {
  snapshot_list_dirty_.store(true);
  if (d.trigger != snapshot::Trigger::kRequest || d.tag == 0) return;
  server_.answer_later(
      d.tag, {}, d.ok,
      d.ok ? fmt::format("{} ({} bytes, {} samples, on disk {:.3f} s after the event)", d.id,
                         d.bytes, d.samples, d.delay_s)
           : "snapshot: " + d.error);
}

// The fetch thread. Each fetch is written in the requesting client's own partition
// (dds::fetch_partition) by a writer made for it, so that no other SnapshotData reader matches
// it; the fetches in progress (at most [daemon] snapshot_fetches) take turns, a few pieces each.
// A write that would wait (the requester's reader is behind: Cyclone holds at most its WhcHigh
// bytes unacknowledged) returns at once, and that fetch waits kRetryMs before its next try. After
// the last piece the writer stays until the requester has acknowledged everything (deleted
// earlier, Cyclone would drop what was still unacknowledged after its linger time). A requester
// whose reader does not match within kFetchMatchS, or that takes nothing for kSnapshotDataBlockS,
// loses its own fetch; nobody else waits for it. Whatever a turn throws fails that fetch alone.
namespace {
constexpr double kFetchMatchS = 5.0;
constexpr int kPiecesPerTurn = 8;
constexpr auto kRetry = std::chrono::milliseconds(5);
}  // namespace

struct DdsBridge::Transfer {
  Fetch f;
  std::vector<unsigned char> bytes;
  std::unique_ptr<dds::Writer<gl_msg_SnapshotData>> writer;
  std::size_t offset = 0, pieces = 0;
  bool matched = false;
  std::chrono::steady_clock::time_point since;     // made, or its last progress
  std::chrono::steady_clock::time_point next_try;  // not before (a full writer backs off)
};

void DdsBridge::fetch_thread() {
  using Clock = std::chrono::steady_clock;
  const auto over = [](Clock::duration d, double s) {
    return d > std::chrono::duration<double>(s);
  };
  std::vector<std::unique_ptr<Transfer>> active;
  dds::Qos qos;
  dds::apply_profile(qos.get(), dds::Profile::kSnapshotData, true);
  dds_qset_reliability(qos.get(), DDS_RELIABILITY_RELIABLE, 0);  // never wait in write()
  const auto finish = [&](Transfer& t, bool ok, std::string reason) noexcept {
    t.writer.reset();  // its publisher and topic handle with it
    {
      std::lock_guard<std::mutex> g(fetch_mutex_);
      fetching_clients_.erase(t.f.who.client);
      --active_fetches_;
    }
    try {
      server_.answer_later(0, t.f.who, ok, std::move(reason));
    } catch (const std::exception& e) {
      spdlog::error("dds: fetch_snapshot: answering {}: {}", t.f.id, e.what());
    }
  };
  // One turn of transfer t: the answer when it is done (ok, reason), else nothing.
  const auto turn = [&](Transfer& t,
                        Clock::time_point now) -> std::optional<std::pair<bool, std::string>> {
    if (!t.writer) {  // new: the file and the writer
      std::FILE* file = std::fopen(t.f.path.c_str(), "rb");
      if (file == nullptr) {
        return std::pair{false, fmt::format("fetch_snapshot: {} could not be read: {}", t.f.id,
                                            std::strerror(errno))};
      }
      unsigned char buf[1 << 16];
      std::size_t n = 0;
      while ((n = std::fread(buf, 1, sizeof buf, file)) > 0)
        t.bytes.insert(t.bytes.end(), buf, buf + n);
      const bool error = std::ferror(file) != 0;
      std::fclose(file);
      if (error)
        return std::pair{false, fmt::format("fetch_snapshot: {} could not be read", t.f.id)};
      t.writer = std::make_unique<dds::Writer<gl_msg_SnapshotData>>(
          participant_, dds::fetch_partition(options_.cavity, t.f.who.client), qos);
      t.since = now;
      return std::nullopt;
    }
    if (!t.matched) {
      t.matched = t.writer->matched_readers() >= 1;
      if (t.matched) t.since = now;
      if (!t.matched && over(now - t.since, kFetchMatchS)) {
        return std::pair{false,
                         fmt::format("fetch_snapshot: {}: no reader of this client in "
                                     "partition {} within {:g} s (it subscribes before "
                                     "it asks)",
                                     t.f.id, dds::fetch_partition(options_.cavity, t.f.who.client),
                                     kFetchMatchS)};
      }
      return std::nullopt;
    }
    if (t.offset >= t.bytes.size()) {  // all written: done once all is acknowledged
      if (dds_wait_for_acks(t.writer->get(), 0) == DDS_RETCODE_OK) {
        return std::pair{true, fmt::format("{}: {} bytes sent in {} piece(s)", t.f.id,
                                           t.bytes.size(), t.pieces)};
      }
      t.next_try = now + kRetry;
    } else {
      gl_msg_SnapshotData d{};
      dds::set_string(d.cavity, options_.cavity);
      dds::set_string(d.client, t.f.who.client);
      d.correlation = t.f.who.correlation;
      dds::set_string(d.id, t.f.id);
      d.total = t.bytes.size();
      for (int k = 0; k < kPiecesPerTurn && t.offset < t.bytes.size(); ++k) {
        const auto n = static_cast<std::uint32_t>(
            std::min<std::size_t>(gl_msg_MAX_SNAPSHOT_CHUNK, t.bytes.size() - t.offset));
        d.offset = t.offset;
        d.data = {n, n, t.bytes.data() + t.offset, false};
        const dds_return_t rc = t.writer->write(d);
        if (rc == DDS_RETCODE_TIMEOUT) {
          t.next_try = now + kRetry;
          break;
        }
        if (rc != DDS_RETCODE_OK) {
          return std::pair{false, fmt::format("fetch_snapshot: sending {} failed after {} "
                                              "piece(s): {}",
                                              t.f.id, t.pieces, dds_strretcode(rc))};
        }
        t.offset += n;
        ++t.pieces;
        t.since = now;
      }
    }
    if (over(now - t.since, dds::kSnapshotDataBlockS)) {
      return std::pair{false, fmt::format("fetch_snapshot: sending {} failed after {} piece(s): "
                                          "the requester took none for {:g} s",
                                          t.f.id, t.pieces, dds::kSnapshotDataBlockS)};
    }
    return std::nullopt;
  };
  while (!fetch_stop_.load()) {
    {  // New fetches join the turns.
      std::unique_lock<std::mutex> g(fetch_mutex_);
      if (active.empty()) {
        fetch_wake_.wait(g, [&] { return fetch_stop_.load() || !fetches_.empty(); });
      }
      if (fetch_stop_.load()) break;
      active_fetches_ += fetches_.size();
      for (Fetch& f : fetches_) {
        active.push_back(std::make_unique<Transfer>());
        active.back()->f = std::move(f);
      }
      fetches_.clear();
    }
    const auto now = Clock::now();
    auto next = now + std::chrono::milliseconds(50);
    for (auto it = active.begin(); it != active.end();) {
      Transfer& t = **it;
      std::optional<std::pair<bool, std::string>> done;
      if (t.next_try <= now) {
        try {
          done = turn(t, now);
        } catch (const std::exception& e) {
          done.emplace(false, fmt::format("fetch_snapshot: {}: {}", t.f.id, e.what()));
        }
      }
      if (done) {
        finish(t, done->first, std::move(done->second));
        it = active.erase(it);
        continue;
      }
      next = std::min(next, std::max(t.next_try, now + std::chrono::milliseconds(1)));
      ++it;
    }
    if (!active.empty()) std::this_thread::sleep_until(next);
  }
  // Stopping: every fetch in progress or waiting is answered (the command thread, stopped after
  // this one, sends the answers).
  for (auto& t : active) finish(*t, false, "fetch_snapshot: the daemon is stopping");
  std::deque<Fetch> waiting;
  {
    std::lock_guard<std::mutex> g(fetch_mutex_);
    waiting.swap(fetches_);
    active_fetches_ += waiting.size();
  }
  for (Fetch& f : waiting) {
    Transfer t;
    t.f = std::move(f);
    finish(t, false, "fetch_snapshot: the daemon is stopping");
  }
}

void DdsBridge::publish_snapshot_list() {
  gl_msg_SnapshotList msg{};
  dds::set_string(msg.cavity, options_.cavity);
  std::vector<snapshot::Entry> entries;
  if (snapshots_ != nullptr) {
    dds::set_string(msg.directory, snapshots_->directory());
    entries = snapshots_->list();
    const snapshot::TakerCounters c = snapshots_->counters();
    msg.taken = c.taken;
    msg.lost = c.lost;
    msg.failed = c.failed;
    msg.refused = c.refused;
  }
  // The newest MAX_SNAPSHOT_LIST (the directory may hold more, put there by hand).
  if (entries.size() > gl_msg_MAX_SNAPSHOT_LIST)
    entries.erase(entries.begin(), entries.end() - gl_msg_MAX_SNAPSHOT_LIST);
  std::vector<gl_msg_SnapshotInfo> items(entries.size());
  for (std::size_t i = 0; i < entries.size(); ++i) {
    dds::set_string(items[i].id, entries[i].id);
    std::string trigger = "unknown";
    for (const auto t : {snapshot::Trigger::kAttempt, snapshot::Trigger::kLockLoss,
                         snapshot::Trigger::kFault, snapshot::Trigger::kRequest}) {
      if (entries[i].id.find(fmt::format("Z-{}", snapshot::to_string(t))) != std::string::npos)
        trigger = std::string(snapshot::to_string(t));
    }
    dds::set_string(items[i].trigger, trigger);
    items[i].bytes = static_cast<std::uint64_t>(entries[i].bytes);
  }
  const auto n = static_cast<std::uint32_t>(items.size());
  msg.items = {n, n, items.data(), false};
  errors_.count(snapshot_list_.write(msg));
}

}  // namespace gl::daemon
