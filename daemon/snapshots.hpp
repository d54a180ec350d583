// guidelockd's snapshots: a thread of its own that turns the loop's events (attempt records and
// state changes, handed over by the supervisor) and operators' requests into HDF5 files
// (snapshot::Taker), and says so in the log: every file in one line, the first failure of a run
// of failures loudly and the rest summed until writing works again.
//
// Threads: on_record(), on_log() come from the supervisor thread, request() from the DDS command
// thread; they only queue (under a mutex, never touched by the RT thread). The snapshot thread
// copies the windows out of the loop's lock-free history and writes the files; `on_done` is
// called on it.
#pragma once

#include <atomic>
#include <condition_variable>
#include <cstdint>
#include <functional>
#include <mutex>
#include <optional>
#include <string>
#include <thread>
#include <vector>

#include "rt/loop.hpp"
#include "setup/options.hpp"
#include "snapshot/taker.hpp"

namespace gl::daemon {

// The directory the snapshots go to: [daemon] snapshot_dir, or the default for the cavity
// ($STATE_DIRECTORY/snapshots/CAVITY under systemd's StateDirectory=, else $TMPDIR or /tmp).
std::string snapshot_directory(const setup::DaemonOptions& o);

// The taker's options from [daemon].
snapshot::TakerOptions snapshot_options(const setup::DaemonOptions& o);

class SnapshotService {
 public:
  using ContextFn = std::function<snapshot::Context()>;
  using DoneFn = std::function<void(const snapshot::Done&)>;

  // Throws std::runtime_error when the directory cannot be used (the daemon then refuses to
  // start: snapshots were asked for).
  SnapshotService(const rt::Loop& loop, snapshot::TakerOptions options, ContextFn context,
                  DoneFn on_done);
  ~SnapshotService();

  void start();
  void stop();

  // Supervisor thread: the loop's attempt records and log events.
  void on_record(const lock::AttemptRecord& r);
  void on_log(const rt::LogEvent& e);
  // Any thread: a snapshot now. Empty when queued (on_done reports it with `tag`), else why not.
  std::optional<std::string> request(std::uint64_t tag);

  const std::string& directory() const noexcept { return directory_; }
  // The files, oldest first, and the counters (any thread).
  std::vector<snapshot::Entry> list() const;
  std::string find(const std::string& id) const;
  snapshot::TakerCounters counters() const;

 private:
  void run();
  void queue(snapshot::Event e);
  void report(const snapshot::Done& d);

  const rt::Loop& loop_;
  ContextFn context_;
  DoneFn on_done_;
  std::string directory_;
  std::string cavity_;

  mutable std::mutex mutex_;
  std::condition_variable wake_;
  std::vector<snapshot::Event> inbox_;  // bounded by the taker's max_pending
  int max_pending_ = 0;
  snapshot::TakerCounters counters_;  // a copy of the taker's, under mutex_
  std::uint64_t refused_ = 0;         // refused before reaching the taker
  snapshot::Taker taker_;             // snapshot thread only (but for its store's listing)

  std::atomic<std::size_t> taker_pending_{0};
  std::uint64_t failures_in_a_row_ = 0;
  std::atomic<bool> stop_{false};
  std::thread thread_;
};

}  // namespace gl::daemon
