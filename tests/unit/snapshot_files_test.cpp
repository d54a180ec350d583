// Full-rate snapshots: the history's lock-free copy, the HDF5 file (read back with the HDF5
// library directly, not only with read_hdf5), the directory's retention bound, a write that
// fails (a full disk), and a simulated attempt through the real loop whose snapshot holds the
// pulse edges at the samples the plan scheduled them.
#include <gtest/gtest.h>
#include <hdf5.h>
#include <sys/resource.h>

#include <cmath>
#include <csignal>
#include <filesystem>
#include <memory>
#include <string>
#include <vector>

#include <fmt/format.h>

#include "rt/loop.hpp"
#include "rt/sample_history.hpp"
#include "rt/sim/sim_backend.hpp"
#include "snapshot/snapshot.hpp"
#include "snapshot/store.hpp"
#include "snapshot/taker.hpp"
#include "tests/unit/support/daemon_config.hpp"
#include "tests/unit/support/sample_history.hpp"
#include "tests/unit/support/temp_dir.hpp"

namespace gl::snapshot {
namespace {

namespace fs = std::filesystem;

using gl::testing::TempDir;

using gl::testing::fill;

Snapshot example() {
  Snapshot s;
  s.id = "arm1-20261221T120000.000Z-attempt-a3";
  s.trigger = Trigger::kAttempt;
  s.note = "attempt 3 aborted (catch_failed)";
  s.sample_rate_hz = 200000.0;
  s.first_sample = 123456;
  s.trigger_sample = 123456 + 800;
  s.pre_s = 0.004;
  s.post_s = 0.001;
  s.created_utc = "2026-12-21T12:00:00.250Z";
  lock::AttemptRecord r;
  r.attempt = 3;
  r.strategy = lock::Strategy::kGuided2;
  r.outcome = lock::Outcome::kAborted;
  r.reason = lock::AbortReason::kCatchFailed;
  r.tau2_s = 1.25e-3;
  r.v1_m_s = -3.5e-6;
  s.record = r;
  s.context = {
      "arm1",
      "sim",
      "0.1.0 (git test)",
      "00ff00ff00ff00ff",
      "guidelockd",
      7,
      {{"lock.a_act_m_s2", 3.6e-4, "m/s^2", "default"}, {"servo.ugf_hz", 300.0, "Hz", "set"}}};
  for (int i = 0; i < 1000; ++i) {
    s.pdh_V.push_back(0.001f * static_cast<float>(i));
    s.trans_V.push_back(1.0f);
    s.out_V.push_back(i >= 200 && i < 204 ? 2.0f : 0.0f);
    s.state.push_back(
        static_cast<std::uint8_t>(i < 500 ? lock::State::kPulse1 : lock::State::kCatching));
    s.marks.push_back(i == 200 || i == 204 ? lock::mark::kForceEdge : 0);
    s.safe.push_back(0);
  }
  return s;
}

TEST(SnapshotFile, RoundTripsEveryChannelAttributeAndTheRecord) {
  TempDir dir;
  fs::create_directories(dir.str());
  for (const int compression : {0, 4}) {
    const std::string path = dir / fmt::format("s{}.h5", compression);
    const Snapshot s = example();
    write_hdf5(path, s, compression);
    const Snapshot r = read_hdf5(path);
    EXPECT_EQ(r.id, s.id);
    EXPECT_EQ(r.trigger, Trigger::kAttempt);
    EXPECT_EQ(r.note, s.note);
    EXPECT_EQ(r.first_sample, s.first_sample);
    EXPECT_EQ(r.trigger_sample, s.trigger_sample);
    EXPECT_EQ(r.sample_rate_hz, s.sample_rate_hz);
    EXPECT_EQ(r.pdh_V, s.pdh_V);
    EXPECT_EQ(r.out_V, s.out_V);
    EXPECT_EQ(r.state, s.state);
    EXPECT_EQ(r.marks, s.marks);
    ASSERT_TRUE(r.record.has_value());
    EXPECT_EQ(r.record->attempt, 3u);
    EXPECT_EQ(r.record->reason, lock::AbortReason::kCatchFailed);
    EXPECT_EQ(r.record->tau2_s, 1.25e-3);
    EXPECT_TRUE(std::isnan(r.record->tau3_s));
    EXPECT_EQ(r.context.param_revision, 7u);
    ASSERT_EQ(r.context.parameters.size(), 2u);
    EXPECT_EQ(r.context.parameters[1].name, "servo.ugf_hz");
    EXPECT_EQ(r.context.parameters[1].source, "set");
    EXPECT_EQ(r.context.boot, "00ff00ff00ff00ff");
  }
}

// What another program sees, with the HDF5 library alone: the datasets by name with their
// units and rate, the trigger as a string, and the state as an enumeration with names.
TEST(SnapshotFile, IsReadableWithTheHdf5LibraryAlone) {
  TempDir dir;
  fs::create_directories(dir.str());
  const std::string path = dir / "s.h5";
  write_hdf5(path, example());

  const hid_t f = H5Fopen(path.c_str(), H5F_ACC_RDONLY, H5P_DEFAULT);
  ASSERT_GE(f, 0);
  const hid_t ds = H5Dopen2(f, "out_V", H5P_DEFAULT);
  ASSERT_GE(ds, 0);
  std::vector<float> out(1000);
  ASSERT_GE(H5Dread(ds, H5T_NATIVE_FLOAT, H5S_ALL, H5S_ALL, H5P_DEFAULT, out.data()), 0);
  EXPECT_EQ(out[199], 0.0f);
  EXPECT_EQ(out[200], 2.0f);
  const hid_t rate = H5Aopen(ds, "sample_rate_hz", H5P_DEFAULT);
  double fs_hz = 0.0;
  H5Aread(rate, H5T_NATIVE_DOUBLE, &fs_hz);
  EXPECT_EQ(fs_hz, 200000.0);
  H5Aclose(rate);
  H5Dclose(ds);

  const hid_t trig = H5Aopen(f, "trigger", H5P_DEFAULT);
  const hid_t str = H5Tcopy(H5T_C_S1);
  H5Tset_size(str, H5T_VARIABLE);
  H5Tset_cset(str, H5T_CSET_UTF8);  // the file's strings are UTF-8
  char* text = nullptr;
  ASSERT_GE(H5Aread(trig, str, &text), 0);
  EXPECT_STREQ(text, "attempt");
  H5free_memory(text);
  H5Tclose(str);
  H5Aclose(trig);

  const hid_t st = H5Dopen2(f, "state", H5P_DEFAULT);
  const hid_t type = H5Dget_type(st);
  EXPECT_EQ(H5Tget_class(type), H5T_ENUM);
  char name[32] = {};
  const std::uint8_t catching = static_cast<std::uint8_t>(lock::State::kCatching);
  ASSERT_GE(H5Tenum_nameof(type, &catching, name, sizeof name), 0);
  EXPECT_STREQ(name, "catching");
  // Every state of the interface's vocabulary, by its index, and no other.
  EXPECT_EQ(H5Tget_nmembers(type), static_cast<int>(kStateCount));
  for (std::uint8_t v = 0; v < kStateCount; ++v) {
    ASSERT_GE(H5Tenum_nameof(type, &v, name, sizeof name), 0) << int(v);
    EXPECT_EQ(std::string_view(name), kStateNames[v]);
  }
  H5Tclose(type);
  H5Dclose(st);

  const hid_t g = H5Gopen2(f, "attempt", H5P_DEFAULT);
  ASSERT_GE(g, 0);
  const hid_t tau2 = H5Aopen(g, "tau2_s", H5P_DEFAULT);
  double v = 0.0;
  H5Aread(tau2, H5T_NATIVE_DOUBLE, &v);
  EXPECT_EQ(v, 1.25e-3);
  H5Aclose(tau2);
  H5Gclose(g);
  H5Fclose(f);
}

TEST(SnapshotFile, ReadingSomethingElseSaysWhatIsWrong) {
  TempDir dir;
  fs::create_directories(dir.str());
  const std::string path = dir / "not.h5";
  std::FILE* f = std::fopen(path.c_str(), "w");
  std::fputs("not hdf5", f);
  std::fclose(f);
  try {
    read_hdf5(path);
    FAIL() << "read a text file";
  } catch (const std::runtime_error& e) {
    EXPECT_NE(std::string(e.what()).find("opening the file"), std::string::npos) << e.what();
  }
}

void put_file(Store& store, const std::string& id, std::size_t bytes) {
  std::FILE* f = std::fopen(store.part_path(id).c_str(), "w");
  ASSERT_NE(f, nullptr);
  const std::vector<char> data(bytes, 'x');
  std::fwrite(data.data(), 1, data.size(), f);
  std::fclose(f);
}

TEST(SnapshotStore, KeepsTheNewestWithinTheCountBound) {
  TempDir dir;
  Store store({dir.str(), 3, 1LL << 30});
  for (int i = 0; i < 5; ++i) {
    put_file(store, fmt::format("arm1-2026122{}T000000.000Z-request", i), 100);
    store.commit(fmt::format("arm1-2026122{}T000000.000Z-request", i));
  }
  const auto list = store.list();
  ASSERT_EQ(list.size(), 3u);
  EXPECT_EQ(list.front().id, "arm1-20261222T000000.000Z-request");
  EXPECT_EQ(list.back().id, "arm1-20261224T000000.000Z-request");
}

TEST(SnapshotStore, KeepsTheTotalSizeWithinItsBoundButAlwaysTheNewest) {
  TempDir dir;
  Store store({dir.str(), 100, 2500});
  std::vector<std::string> removed;
  for (int i = 0; i < 4; ++i) {
    put_file(store, fmt::format("a{}", i), 1000);
    const auto r = store.commit(fmt::format("a{}", i));
    removed.insert(removed.end(), r.begin(), r.end());
  }
  EXPECT_EQ(store.list().size(), 2u);
  EXPECT_EQ(removed, (std::vector<std::string>{"a0", "a1"}));
  put_file(store, "a9", 5000);  // alone beyond the bound: kept, everything older goes
  store.commit("a9");
  ASSERT_EQ(store.list().size(), 1u);
  EXPECT_EQ(store.list().front().id, "a9");
}

TEST(SnapshotStore, RefusesIdsThatAreNotPlainNames) {
  EXPECT_TRUE(Store::valid_id("arm1-20261221T120000.000Z-fault"));
  EXPECT_FALSE(Store::valid_id("../etc/passwd"));
  EXPECT_FALSE(Store::valid_id(".hidden"));
  EXPECT_FALSE(Store::valid_id(""));
  EXPECT_FALSE(Store::valid_id("a/b"));
  EXPECT_FALSE(Store::valid_id(std::string(97, 'a')));
}

TEST(SnapshotStore, SaysWhyADirectoryCannotBeUsed) {
  TempDir dir;
  fs::create_directories(dir.str());
  const std::string file = dir / "plain-file";
  std::FILE* f = std::fopen(file.c_str(), "w");
  std::fclose(f);
  try {
    Store store({file + "/sub", 10, 1 << 20});
    FAIL() << "used a directory below a file";
  } catch (const std::runtime_error& e) {
    EXPECT_NE(std::string(e.what()).find(file), std::string::npos) << e.what();
  }
}

TakerOptions small_window(const std::string& dir) {
  TakerOptions o;
  o.pre_s = 0.004;   // 800 samples at 200 kHz
  o.post_s = 0.001;  // 200
  o.store = {dir, 1000, 1LL << 30};
  return o;
}

TEST(SnapshotTaker, WritesTheWindowAroundAnEventOnceItIsComplete) {
  TempDir dir;
  rt::SampleHistory h(200000, 20);
  Taker taker(h, 200000.0, small_window(dir.str()));
  fill(h, 0, 10000);
  Event e;
  e.trigger = Trigger::kRequest;
  e.sample = 9900;
  e.context.cavity = "arm1";
  e.tag = 42;
  ASSERT_FALSE(taker.add(e).has_value());
  EXPECT_TRUE(taker.poll().empty());  // 100 of the 200 samples after it are still to come
  fill(h, 10000, 10100);
  const auto done = taker.poll();
  ASSERT_EQ(done.size(), 1u);
  ASSERT_TRUE(done[0].ok) << done[0].error;
  EXPECT_EQ(done[0].tag, 42u);
  EXPECT_EQ(done[0].samples, 1000);
  const Snapshot s = read_hdf5(done[0].path);
  EXPECT_EQ(s.first_sample, 9100);
  EXPECT_EQ(s.trigger_sample, 9900);
  for (std::size_t i = 0; i < s.size(); ++i) {
    ASSERT_EQ(s.pdh_V[i], static_cast<float>(9100 + i));
    ASSERT_EQ(s.marks[i], (9100 + i) % 32);
  }
}

TEST(SnapshotTaker, CountsAWindowOverwrittenBeforeItsTurnAsLost) {
  TempDir dir;
  rt::SampleHistory h(60000, 20);  // 0.3 s
  Taker taker(h, 200000.0, small_window(dir.str()));
  fill(h, 0, 1000);
  Event e;
  e.sample = 900;
  taker.add(e);
  fill(h, 1000, 200000);  // far beyond: the window is long gone
  const auto done = taker.poll();
  ASSERT_EQ(done.size(), 1u);
  EXPECT_FALSE(done[0].ok);
  EXPECT_NE(done[0].error.find("overwritten"), std::string::npos);
  EXPECT_EQ(taker.counters().lost, 1u);
}

TEST(SnapshotTaker, RefusesEventsBeyondItsQueue) {
  TempDir dir;
  rt::SampleHistory h(200000, 20);
  TakerOptions o = small_window(dir.str());
  o.max_pending = 2;
  Taker taker(h, 200000.0, o);
  EXPECT_FALSE(taker.add(Event{}).has_value());
  EXPECT_FALSE(taker.add(Event{}).has_value());
  const auto why = taker.add(Event{});
  ASSERT_TRUE(why.has_value());
  EXPECT_NE(why->find("max_pending"), std::string::npos);
  EXPECT_EQ(taker.counters().refused, 1u);
}

TEST(SnapshotTaker, PicksTheEventsItsOptionsAskFor) {
  TempDir dir;
  rt::SampleHistory h(200000, 20);
  TakerOptions o = small_window(dir.str());
  o.attempts = AttemptFilter::kFailed;
  Taker taker(h, 200000.0, o);
  lock::AttemptRecord r;
  r.attempt = 4;
  r.t_end_s = 0.5;
  r.outcome = lock::Outcome::kLocked;
  EXPECT_FALSE(taker.event_for(r).has_value());
  r.outcome = lock::Outcome::kAborted;
  const auto e = taker.event_for(r);
  ASSERT_TRUE(e.has_value());
  EXPECT_EQ(e->sample, 100000);
  r.attempt = 0;  // a declined passage is no attempt
  r.outcome = lock::Outcome::kDeclined;
  EXPECT_FALSE(taker.event_for(r).has_value());

  const auto change = [](lock::State a, lock::State b) {
    return rt::LogEvent{rt::LogCode::kStateChanged, 777, static_cast<std::int64_t>(a),
                        static_cast<std::int64_t>(b), 0.0};
  };
  const auto loss = taker.event_for(change(lock::State::kLocked, lock::State::kDamping));
  ASSERT_TRUE(loss.has_value());
  EXPECT_EQ(loss->trigger, Trigger::kLockLoss);
  EXPECT_EQ(loss->sample, 777);
  EXPECT_FALSE(taker.event_for(change(lock::State::kLocked, lock::State::kResting)));  // release
  const auto fault = taker.event_for(change(lock::State::kArmed, lock::State::kFault));
  ASSERT_TRUE(fault.has_value());
  EXPECT_EQ(fault->trigger, Trigger::kFault);
}

// A full disk, simulated with the file size limit: the write fails with the system's reason,
// nothing of it is left in the directory, and the next snapshot (with room again) is written.
TEST(SnapshotTaker, AFailedWriteIsCountedLeavesNothingAndTheNextSucceeds) {
  TempDir dir;
  rt::SampleHistory h(200000, 20);
  Taker taker(h, 200000.0, small_window(dir.str()));
  fill(h, 0, 20000);

  struct sigaction ignore {};
  struct sigaction old {};
  ignore.sa_handler = SIG_IGN;
  sigaction(SIGXFSZ, &ignore, &old);
  rlimit before{};
  getrlimit(RLIMIT_FSIZE, &before);
  rlimit small = before;
  small.rlim_cur = 4096;
  setrlimit(RLIMIT_FSIZE, &small);
  taker.add(Event{Trigger::kRequest, 5000, "", std::nullopt, {}, 1});
  const auto failed = taker.poll();
  setrlimit(RLIMIT_FSIZE, &before);
  sigaction(SIGXFSZ, &old, nullptr);

  ASSERT_EQ(failed.size(), 1u);
  EXPECT_FALSE(failed[0].ok);
  EXPECT_FALSE(failed[0].error.empty());
  EXPECT_EQ(taker.counters().failed, 1u);
  std::size_t files = 0;
  for (const auto& e : fs::directory_iterator(dir.str())) {
    ++files;
    ADD_FAILURE() << "left behind: " << e.path();
  }
  EXPECT_EQ(files, 0u);

  taker.add(Event{Trigger::kRequest, 15000, "", std::nullopt, {}, 2});
  const auto ok = taker.poll();
  ASSERT_EQ(ok.size(), 1u);
  EXPECT_TRUE(ok[0].ok) << ok[0].error;
  EXPECT_EQ(taker.store().list().size(), 1u);
}

// Through the real loop: the simulated cavity, guided2 at D = 0.1 configured as the daemon
// configures it, history on, a snapshot of every attempt. The locking attempt's file, read back,
// holds the plan's pulse edges exactly where tau2 and tau3 put them, the passages the controller
// measured, and the record.
TEST(SnapshotAcquisition, TheAttemptsSnapshotHoldsThePulseEdgesWhereThePlanPutThem) {
  TempDir dir;
  rt::SimBackend backend(sim::CavityOptions{}, 12345);
  rt::LoopOptions lo;
  lo.pacing = rt::Pacing::kFreeRun;
  lo.telemetry_decimation = 0;
  TakerOptions to;
  to.pre_s = 0.5;
  to.post_s = 0.05;
  to.store = {dir.str(), 1000, 1LL << 30};
  const double fs_hz = backend.info().sample_rate_hz;
  lo.history_samples = history_samples(to, fs_hz);
  auto loop = std::make_unique<rt::Loop>(lo, testing::controller_as_daemon(backend, lo), backend);
  Taker taker(loop->history(), fs_hz, to);
  ASSERT_EQ(loop->controller().arm(lock::Strategy::kGuided2, 0.1, lock::Mode::kLock),
            lock::CommandStatus::kOk);

  std::vector<Done> done;
  std::optional<lock::AttemptRecord> lock_record;
  loop->run_until(
      [&](rt::Loop& l) {
        lock::AttemptRecord r;
        while (l.rings().records.pop_outside_rt(r)) {
          if (auto e = taker.event_for(r)) {
            e->context.cavity = "sim";
            taker.add(std::move(*e));
          }
          if (r.outcome == lock::Outcome::kLocked) lock_record = r;
        }
        for (auto& d : taker.poll()) done.push_back(std::move(d));
        return lock_record.has_value() && taker.pending() == 0;
      },
      static_cast<std::int64_t>(60.0 * fs_hz / lo.block_size));
  ASSERT_TRUE(lock_record.has_value()) << "no lock within 60 s simulated";
  ASSERT_FALSE(done.empty());
  for (const auto& d : done) ASSERT_TRUE(d.ok) << d.error;
  EXPECT_EQ(taker.counters().taken, lock_record->attempt);  // one file per attempt

  const Snapshot s = read_hdf5(done.back().path);
  ASSERT_TRUE(s.record.has_value());
  EXPECT_EQ(s.record->attempt, lock_record->attempt);
  EXPECT_EQ(s.record->outcome, lock::Outcome::kLocked);
  EXPECT_EQ(s.record->tau2_s, lock_record->tau2_s);
  EXPECT_EQ(s.trigger_sample, std::llround(lock_record->t_end_s * fs_hz));
  const auto at = [&](double t_s) { return std::llround(t_s * fs_hz) - s.first_sample; };
  ASSERT_GE(at(lock_record->t_start_s), 0) << "the window starts after the attempt";

  // The force edges of this attempt: the tau1 force on at the first crossing, pulse 1 on at the
  // second, its end at flip + tau2 and pulse 2's end at flip + tau2 + tau3 (actuator time),
  // each marked on the sample whose command acts over the boundary.
  std::vector<std::int64_t> edges, crossings;
  for (std::size_t i = static_cast<std::size_t>(at(lock_record->t_start_s)); i < s.size(); ++i) {
    if (s.marks[i] & lock::mark::kForceEdge) edges.push_back(static_cast<std::int64_t>(i));
    if (s.marks[i] & lock::mark::kCrossing) crossings.push_back(static_cast<std::int64_t>(i));
    if (s.marks[i] & lock::mark::kServoOn) break;
  }
  ASSERT_EQ(edges.size(), 4u) << "force edges in the attempt";
  ASSERT_GE(crossings.size(), 2u);
  EXPECT_EQ(edges[0], crossings[0]) << "the tau1 force starts at the first crossing";
  EXPECT_EQ(edges[1], crossings[1]) << "pulse 1 starts at the second crossing";
  EXPECT_EQ(edges[2] - edges[1],
            static_cast<std::int64_t>(std::floor(lock_record->tau2_s * fs_hz)));
  EXPECT_EQ(
      edges[3] - edges[1],
      static_cast<std::int64_t>(std::floor((lock_record->tau2_s + lock_record->tau3_s) * fs_hz)));
  // The output changes at the edges and nowhere between them (constant forces).
  for (std::size_t k = 0; k + 1 < edges.size(); ++k) {
    for (std::int64_t i = edges[k] + 2; i < edges[k + 1]; ++i)
      ASSERT_EQ(s.out_V[i], s.out_V[edges[k] + 1]) << "sample " << i << " between edges " << k;
    EXPECT_NE(s.out_V[edges[k] + 1], s.out_V[edges[k] - 1]) << "edge " << k;
  }
  // The second passage: the PDH signal changes sign between the crossing the record gives
  // (moved back by the crossing lag) and the sample the detector saw it at.
  const std::int64_t t2 = at(lock_record->t_second_s);
  bool sign_change = false;
  for (std::int64_t i = std::max<std::int64_t>(1, t2 - 5); i <= crossings[1]; ++i)
    sign_change |= (s.pdh_V[i - 1] < 0.0f) != (s.pdh_V[i] < 0.0f);
  EXPECT_TRUE(sign_change) << "t_second at " << t2 << ", crossing seen at " << crossings[1];
  EXPECT_LE(t2, crossings[1]);
  // Both passages were measured within the attempt.
  int measured = 0;
  for (std::int64_t i = edges[0]; i <= edges[2]; ++i)
    measured += (s.marks[i] & lock::mark::kMeasured) != 0;
  EXPECT_GE(measured, 2);
}

}  // namespace
}  // namespace gl::snapshot
