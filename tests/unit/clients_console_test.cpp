// guidelock-console's parts that need no socket or DDS: the trace store's envelopes, the model
// fed by hand-made samples, the page messages, the command requests and the metrics.
#include <fmt/format.h>
#include <gmock/gmock.h>
#include <gtest/gtest.h>

#include <cmath>
#include <cstring>
#include <set>
#include <vector>

#include <prometheus/check_names.h>
#include <nlohmann/json.hpp>

#include "clients/console/metrics.hpp"
#include "clients/console/model.hpp"
#include "clients/console/server.hpp"
#include "clients/console/trace_store.hpp"
#include "clients/console/views.hpp"
#include "interface/states.hpp"

namespace {

using namespace gl::console;
using gl::kStateCount;
using gl::kStateNames;
using json = nlohmann::json;

TraceSample sample(double t, float pdh, std::uint8_t state = 0) {
  return TraceSample{t, pdh, 2.0F * pdh, -pdh, state};
}

TEST(TraceStore, KeepsTheLastCapacitySamplesInOrder) {
  TraceStore s(4);
  for (int i = 0; i < 10; ++i) s.append(sample(i * 0.1, static_cast<float>(i)));
  EXPECT_EQ(s.size(), 4U);
  EXPECT_DOUBLE_EQ(*s.first_t(), 0.6);
  EXPECT_DOUBLE_EQ(*s.last_t(), 0.9);
}

TEST(TraceStore, ASampleFromAnEarlierTimeRestartsTheStore) {
  TraceStore s(100);
  for (int i = 0; i < 10; ++i) EXPECT_FALSE(s.append(sample(5.0 + i * 0.1, 1.0F)));
  EXPECT_TRUE(s.append(sample(0.0, 1.0F)));  // a daemon that restarted
  EXPECT_EQ(s.size(), 1U);
}

// A single-sample pulse in a long flat trace: whatever the bucket width, exactly one bucket
// holds it, with the pulse as its max and the others stay at the baseline.
TEST(TraceStore, ASingleSamplePulseSurvivesEveryBucketWidth) {
  const double dt = 1e-4;  // 10 kHz
  TraceStore s(300000);
  const int n = 300000, pulse_at = 123457;
  for (int i = 0; i < n; ++i) s.append(sample(i * dt, i == pulse_at ? 5.0F : 0.1F));
  for (const double w : {dt / 4, dt, 3.3 * dt, 1e-3, 0.0173, 0.3, 3.0}) {
    std::vector<Bucket> b;
    s.envelope(TraceStore::bucket_of(0.0, w), TraceStore::bucket_of(n * dt, w) + 1, w, b);
    int with_pulse = 0;
    std::size_t buckets_seen = 0;
    for (const Bucket& x : b) {
      if (x.pdh_max == 5.0F) {
        ++with_pulse;
        EXPECT_EQ(x.k, TraceStore::bucket_of(pulse_at * dt, w)) << "w " << w;
        EXPECT_EQ(x.trans_max, 10.0F);
        EXPECT_EQ(x.out_min, -5.0F);
      } else {
        EXPECT_EQ(x.pdh_max, 0.1F);
      }
      // The pulse's bucket holds the baseline too unless it is narrower than a sample interval.
      if (x.pdh_max != 5.0F || w > 1.5 * dt) {
        EXPECT_EQ(x.pdh_min, 0.1F) << "w " << w;
      }
      ++buckets_seen;
    }
    EXPECT_EQ(with_pulse, 1) << "w " << w;
    // Buckets wider than a sample interval are all non-empty: as many as the span holds.
    if (w > 1.5 * dt) {
      EXPECT_NEAR(static_cast<double>(buckets_seen), std::ceil(n * dt / w), 1.0) << "w " << w;
    }
  }
}

TEST(TraceStore, EnvelopeTakesOnlyTheAskedBucketsAndTheLastStateOfEach) {
  TraceStore s(100);
  for (int i = 0; i < 20; ++i) {
    s.append(sample(i * 0.1, static_cast<float>(i), static_cast<std::uint8_t>(i)));
  }
  std::vector<Bucket> b;
  s.envelope(2, 4, 0.5, b);  // [1.0, 2.0): samples 10..19
  ASSERT_EQ(b.size(), 2U);
  EXPECT_EQ(b[0].k, 2);
  EXPECT_FLOAT_EQ(b[0].pdh_min, 10.0F);
  EXPECT_FLOAT_EQ(b[0].pdh_max, 14.0F);
  EXPECT_EQ(b[0].state, 14);
  EXPECT_DOUBLE_EQ(b[0].t_s, 1.0);
  EXPECT_FLOAT_EQ(b[1].pdh_max, 19.0F);
}

// Hand-made DDS samples for the model.
struct TelemetryBatch {
  std::vector<float> pdh, trans, out;
  std::vector<std::uint8_t> state;
  gl_msg_Telemetry msg{};
  TelemetryBatch(const char* cavity, std::uint64_t seq, double t0, int n, float value = 0.0F)
      : pdh(n, value), trans(n, value), out(n, value), state(n, 1) {
    std::strncpy(msg.cavity, cavity, sizeof msg.cavity - 1);
    msg.seq = seq;
    msg.t0_s = t0;
    msg.dt_s = 1e-4;
    auto seq_of = [](auto& v, auto& s) {
      s._buffer = v.data();
      s._length = static_cast<std::uint32_t>(v.size());
      s._maximum = s._length;
    };
    seq_of(pdh, msg.pdh_V);
    seq_of(trans, msg.trans_V);
    seq_of(out, msg.out_V);
    seq_of(state, msg.state);
  }
};

gl_msg_Status status_of(const char* cavity, const char* state, std::uint64_t attempts) {
  gl_msg_Status s{};
  std::strncpy(s.cavity, cavity, sizeof s.cavity - 1);
  std::strncpy(s.state, state, sizeof s.state - 1);
  std::strncpy(s.version, "0.1.0 (git test)", sizeof s.version - 1);
  std::strncpy(s.backend, "sim", sizeof s.backend - 1);
  s.attempts = attempts;
  s.locks = attempts / 2;
  s.rt_alive = true;
  s.backend_ok = true;
  s.loop.wake_latency_p99_us = 12.5;
  s.loop.overruns = 3;
  return s;
}

gl_msg_LockEvent event_of(const char* cavity, std::uint32_t attempt, const char* outcome) {
  gl_msg_LockEvent e{};
  std::strncpy(e.cavity, cavity, sizeof e.cavity - 1);
  std::strncpy(e.outcome, outcome, sizeof e.outcome - 1);
  std::strncpy(e.mode, "lock", sizeof e.mode - 1);
  e.attempt = attempt;
  e.v1_m_s = 1e-6 * attempt;
  e.vd_m_s = -1e-7;
  return e;
}

TEST(Model, FollowsOnlyTheListedCavitiesAndBoundsTheDiscoveredOnes) {
  ModelOptions o;
  o.trace_seconds = 0.1;
  o.max_cavities = 2;
  Model open(o);
  const auto now = Clock::now();
  for (const char* c : {"a1", "a2", "a3", "a4"}) open.ingest_status(status_of(c, "idle", 0), now);
  EXPECT_EQ(open.cavities().size(), 2U);
  EXPECT_EQ(open.cavities_refused(), 2U);

  o.follow = {"b1"};
  Model listed(o);
  listed.ingest_status(status_of("b2", "idle", 0), now);
  EXPECT_EQ(listed.cavities().size(), 1U);
  EXPECT_NE(listed.find("b1"), nullptr);
  EXPECT_EQ(listed.find("b2"), nullptr);
}

TEST(Model, CountsTelemetryGapsAndRestartsTheTraceWithANewDaemonRun) {
  ModelOptions o;
  o.trace_seconds = 1.0;
  Model m(o);
  const auto now = Clock::now();
  m.ingest_telemetry(TelemetryBatch("c", 0, 10.00, 100).msg, 1, now);
  m.ingest_telemetry(TelemetryBatch("c", 1, 10.01, 100).msg, 2, now);
  m.ingest_telemetry(TelemetryBatch("c", 4, 10.04, 100).msg, 3, now);  // 2 and 3 lost
  const Cavity& c = *m.find("c");
  EXPECT_EQ(c.batches, 3U);
  EXPECT_EQ(c.batches_lost, 2U);
  EXPECT_EQ(c.trace.size(), 300U);
  EXPECT_EQ(c.trace_epoch, 0U);
  m.ingest_telemetry(TelemetryBatch("c", 0, 0.0, 100).msg, 4, now);  // a new run
  EXPECT_EQ(c.trace_epoch, 1U);
  EXPECT_EQ(c.trace.size(), 100U);
  EXPECT_EQ(c.batches_lost, 2U);
  EXPECT_EQ(c.newest_written_ns, 4);
}

TEST(Model, RefusesTelemetryWhoseTimesCannotBePlotted) {
  ModelOptions o;
  o.trace_seconds = 1.0;
  Model m(o);
  const auto now = Clock::now();
  TelemetryBatch nan("c", 0, NAN, 10);
  TelemetryBatch inf("c", 1, 1.0, 10);
  inf.msg.dt_s = INFINITY;
  TelemetryBatch zero("c", 2, 1.0, 10);
  zero.msg.dt_s = 0.0;
  for (auto* b : {&nan, &inf, &zero}) m.ingest_telemetry(b->msg, 1, now);
  const Cavity& c = *m.find("c");
  EXPECT_EQ(c.batches_refused, 3U);
  EXPECT_EQ(c.trace.size(), 0U);
}

TEST(Model, ADiscoveredCavityQuietForForgetSecondsMakesRoomForANewOne) {
  ModelOptions o;
  o.trace_seconds = 0.1;
  o.max_cavities = 2;
  o.forget_s = 60.0;
  Model m(o);
  const auto t0 = Clock::now();
  m.ingest_status(status_of("old", "idle", 0), t0);
  m.ingest_status(status_of("busy", "idle", 0), t0 + std::chrono::seconds(50));
  m.ingest_status(status_of("new1", "idle", 0), t0 + std::chrono::seconds(59));
  EXPECT_EQ(m.find("new1"), nullptr);  // "old" is quiet for 59 s only
  m.ingest_status(status_of("new2", "idle", 0), t0 + std::chrono::seconds(61));
  EXPECT_NE(m.find("new2"), nullptr);
  EXPECT_EQ(m.find("old"), nullptr);
  EXPECT_NE(m.find("busy"), nullptr);
  EXPECT_EQ(m.cavities_refused(), 1U);
}

TEST(Model, KeepsTheLastMaxEventsRecords) {
  ModelOptions o;
  o.trace_seconds = 0.1;
  o.max_events = 5;
  Model m(o);
  for (std::uint32_t i = 1; i <= 12; ++i) m.ingest_event(event_of("c", i, "aborted"), Clock::now());
  const Cavity& c = *m.find("c");
  EXPECT_EQ(c.events.size(), 5U);
  EXPECT_EQ(c.events.front()["attempt"], 8);
  EXPECT_EQ(c.events_seen, 12U);
}

TEST(Model, ADaemonWithoutStatusForStaleSecondsIsGoneAndWithoutTelemetryStalled) {
  ModelOptions o;
  o.trace_seconds = 0.1;
  o.stale_s = 1.0;
  o.stalled_s = 0.5;
  Model m(o);
  const auto t0 = Clock::now();
  using std::chrono::milliseconds;
  m.ingest_status(status_of("c", "idle", 0), t0);
  m.ingest_telemetry(TelemetryBatch("c", 0, 1.0, 10).msg, 1, t0);
  const Cavity& c = *m.find("c");
  EXPECT_EQ(m.liveness(c, t0 + milliseconds(400)), Liveness::kAlive);
  EXPECT_EQ(m.liveness(c, t0 + milliseconds(600)), Liveness::kStalled);
  EXPECT_EQ(m.liveness(c, t0 + milliseconds(1100)), Liveness::kGone);
  gl_msg_Status stalled = status_of("c", "idle", 0);
  stalled.rt_alive = false;
  m.ingest_status(stalled, t0);
  EXPECT_EQ(m.liveness(c, t0 + milliseconds(100)), Liveness::kStalled);
}

TEST(PageMessages, AViewSetsSpanAndWidthAndBadOnesSayWhatIsValid) {
  View v;
  std::optional<RangeRequest> r;
  EXPECT_EQ(apply_page_message(R"({"type":"view","span_s":0.3,"width_px":800})", v, r), "");
  EXPECT_DOUBLE_EQ(v.span_s, 0.3);
  EXPECT_EQ(v.width_px, 800);
  EXPECT_THAT(apply_page_message(R"({"type":"view","span_s":31,"width_px":800})", v, r),
              testing::HasSubstr("valid: 0.1 to 30"));
  EXPECT_THAT(apply_page_message(R"({"type":"view","span_s":1,"width_px":"x"})", v, r),
              testing::HasSubstr("\"width_px\" is missing or not a number"));
  EXPECT_THAT(apply_page_message("{\"type\":\"view\"", v, r), testing::HasSubstr("not a JSON"));
  EXPECT_THAT(apply_page_message(R"({"type":"shell"})", v, r),
              testing::HasSubstr("valid: view, range"));
  EXPECT_THAT(apply_page_message(std::string(kMaxPageMessage + 1, ' '), v, r),
              testing::HasSubstr("at most 4096"));
  EXPECT_DOUBLE_EQ(v.span_s, 0.3);  // unchanged by the refused ones
  EXPECT_EQ(apply_page_message(
                R"({"type":"range","id":7,"cavity":"c","t0_s":1,"t1_s":1.5,"width_px":500})", v, r),
            "");
  ASSERT_TRUE(r);
  EXPECT_EQ(r->id, 7U);
  EXPECT_THAT(apply_page_message(
                  R"({"type":"range","id":7,"cavity":"c","t0_s":2,"t1_s":1,"width_px":500})", v, r),
              testing::HasSubstr("t0_s < t1_s"));
  EXPECT_THAT(
      apply_page_message(
          R"({"type":"range","id":1e300,"cavity":"c","t0_s":1,"t1_s":2,"width_px":500})", v, r),
      testing::HasSubstr("integer from 0 to 2^53"));
  EXPECT_THAT(
      apply_page_message(
          R"({"type":"range","id":1,"cavity":"c","t0_s":1e300,"t1_s":1e300,"width_px":500})", v, r),
      testing::HasSubstr("must be"));
}

// The buckets a page receives over successive ticks are the envelope of the whole trace, each
// bucket once, in order.
TEST(PageMessages, TicksStreamEveryBucketOnceInOrder) {
  ModelOptions o;
  o.trace_seconds = 5.0;
  Model m(o);
  View v;
  v.span_s = 1.0;
  v.width_px = 100;  // 10 ms buckets: 100 samples each
  const auto now = Clock::now();
  std::vector<double> t;
  std::vector<double> pmax;
  for (int batch = 0; batch < 300; ++batch) {
    TelemetryBatch b("c", batch, batch * 0.01, 100);
    b.pdh.assign(100, 0.0F);
    b.pdh[batch % 100] = static_cast<float>(batch);  // one marked sample per batch
    m.ingest_telemetry(b.msg, batch, now);
    if (batch % 7 == 0) {
      const json j = json::parse(tick_message(m, v, now, 0));
      const json& tr = j["cavities"][0]["trace"];
      for (std::size_t i = 0; i < tr["t"].size(); ++i) {
        t.push_back(tr["t"][i]);
        pmax.push_back(tr["pdh_max"][i]);
      }
    }
  }
  ASSERT_GT(t.size(), 100U);
  for (std::size_t i = 1; i < t.size(); ++i) ASSERT_GT(t[i], t[i - 1]) << i;
  // The bucket of batch n (10 ms, aligned) has max n: none was lost or repeated.
  const auto first = static_cast<int>(std::lround(t.front() / 0.01));
  for (std::size_t i = 0; i < t.size(); ++i) {
    EXPECT_EQ(pmax[i], static_cast<double>(first + static_cast<int>(i))) << i;
  }
}

TEST(PageMessages, TickCarriesStatusOnceAndEachRecordOnce) {
  ModelOptions o;
  o.trace_seconds = 0.1;
  Model m(o);
  View v;
  const auto now = Clock::now();
  m.ingest_status(status_of("c", "armed", 1), now);
  m.ingest_event(event_of("c", 1, "aborted"), now);
  json j = json::parse(tick_message(m, v, now, 0));
  EXPECT_EQ(j["cavities"][0]["status"]["state"], "armed");
  EXPECT_EQ(j["cavities"][0]["events"].size(), 1U);
  j = json::parse(tick_message(m, v, now, 0));
  EXPECT_FALSE(j["cavities"][0].contains("status"));
  EXPECT_FALSE(j["cavities"][0].contains("events"));
  EXPECT_EQ(j["cavities"][0]["liveness"], "stalled");  // Status, but no Telemetry yet
}

// The daemon's frames carry the extremes of their windows: a pulse the frame means smooth away
// is in the envelope all the same.
TEST(TraceStore, TheEnvelopeIsMadeOfTheFramesExtremesWhenTheyAreSent) {
  TraceStore s(1000);
  for (int i = 0; i < 100; ++i) {
    TraceSample f = sample(i * 1e-4, 0.1F);
    f.out_V = 0.0F;
    f.out_min = 0.0F;
    f.out_max = i == 42 ? 3.0F : 0.0F;  // one 5 us sample at 3 V: a mean of 0.15 V
    if (i == 42) f.out_V = 0.15F;
    s.append(f);
  }
  std::vector<Bucket> b;
  s.envelope(0, 1, 1.0, b);  // everything in one bucket
  ASSERT_EQ(b.size(), 1U);
  EXPECT_EQ(b[0].out_max, 3.0F);
  EXPECT_EQ(b[0].out_min, 0.0F);
  EXPECT_EQ(b[0].pdh_max, 0.1F) << "a frame without extremes stands for them with its mean";
}

gl::snapshot::Snapshot snapshot_with_pulse() {
  gl::snapshot::Snapshot s;
  s.id = "c-20261221T000000.000Z-attempt-a2";
  s.trigger = gl::snapshot::Trigger::kAttempt;
  s.note = "attempt 2 aborted (catch_failed)";
  s.sample_rate_hz = 200000.0;
  s.first_sample = 1000;
  s.trigger_sample = 1000 + 8000;
  for (int i = 0; i < 10000; ++i) {
    s.pdh_V.push_back(0.0F);
    s.trans_V.push_back(0.5F);
    s.out_V.push_back(i == 4321 ? 2.0F : 0.0F);
    s.state.push_back(0);
    s.marks.push_back(i == 4321 ? gl::lock::mark::kForceEdge : 0);
    s.safe.push_back(0);
  }
  gl::lock::AttemptRecord r;
  r.attempt = 2;
  r.outcome = gl::lock::Outcome::kAborted;
  s.record = r;
  return s;
}

// The page's view of a snapshot: every column's extremes (the one-sample pulse in one of 100
// columns), the marks at their sample's time from the event, the record.
TEST(SnapshotView, KeepsEverySamplesExtremesAndTheMarksToTheSample) {
  const json v = snapshot_view(snapshot_with_pulse(), 100);
  ASSERT_EQ(v["t_ms"].size(), 100U);
  EXPECT_DOUBLE_EQ(v["t_ms"][0].get<double>(), -8000 / 200.0);  // -40 ms
  int with_pulse = 0;
  for (std::size_t c = 0; c < 100; ++c) with_pulse += v["out_max"][c].get<double>() == 2.0;
  EXPECT_EQ(with_pulse, 1);
  ASSERT_EQ(v["marks"]["force_edge"].size(), 1U);
  EXPECT_DOUBLE_EQ(v["marks"]["force_edge"][0].get<double>(), (4321 - 8000) / 200.0);
  EXPECT_EQ(v["record"]["attempt"], 2);
  EXPECT_EQ(v["record"]["outcome"], "aborted");
}

TEST(PageMessages, TickCarriesANewSnapshotOnce) {
  Model m(ModelOptions{});
  View v;
  const auto now = Clock::now();
  m.ingest_status(status_of("c", "armed", 1), now);
  m.find("c")->snapshot = snapshot_view(snapshot_with_pulse(), 50);
  ++m.find("c")->snapshot_version;
  json j = json::parse(tick_message(m, v, now, 0));
  EXPECT_EQ(j["cavities"][0]["snapshot"]["id"], "c-20261221T000000.000Z-attempt-a2");
  j = json::parse(tick_message(m, v, now, 0));
  EXPECT_FALSE(j["cavities"][0].contains("snapshot"));
}

// Strings from DDS are bytes: a cut in the middle of a UTF-8 character (or a peer's garbage)
// must still give the page valid JSON, not an exception.
TEST(PageMessages, InvalidUtf8FromAPeerStillGivesValidJson) {
  ModelOptions o;
  o.trace_seconds = 0.1;
  Model m(o);
  View v;
  const auto now = Clock::now();
  gl_msg_Status s = status_of("c", "idle", 0);
  std::strncpy(s.backend_health, "ok \xc3", sizeof s.backend_health - 1);  // a cut "\xc3\xa9"
  m.ingest_status(s, now);
  std::string text;
  ASSERT_NO_THROW(text = tick_message(m, v, now, 0));
  const json j = json::parse(text, nullptr, false);
  ASSERT_FALSE(j.is_discarded()) << text;
  EXPECT_THAT(j["cavities"][0]["status"]["backend"]["health"].get<std::string>(),
              testing::StartsWith("ok "));
}

TEST(PageMessages, AViewChangeRestartsEveryTraceStreamWithAReset) {
  ModelOptions o;
  o.trace_seconds = 1.0;
  Model m(o);
  View v;
  std::optional<RangeRequest> r;
  const auto now = Clock::now();
  m.ingest_telemetry(TelemetryBatch("c", 0, 1.0, 100).msg, 1, now);
  EXPECT_EQ(json::parse(tick_message(m, v, now, 0))["cavities"][0]["trace"]["reset"], true);
  m.ingest_telemetry(TelemetryBatch("c", 1, 1.01, 100).msg, 1, now);
  EXPECT_EQ(json::parse(tick_message(m, v, now, 0))["cavities"][0]["trace"]["reset"], false);
  // The same view again (the page cleared its traces, say for a span changed and back).
  ASSERT_EQ(apply_page_message(R"({"type":"view","span_s":10,"width_px":1000})", v, r), "");
  EXPECT_EQ(json::parse(tick_message(m, v, now, 0))["cavities"][0]["trace"]["reset"], true);
}

TEST(CommandRequests, AreCheckedBeforeAnythingIsSent) {
  CommandRequest r;
  EXPECT_EQ(parse_command_request(R"({"cavity":"arm1","kind":"arm"})", r), "");
  EXPECT_EQ(r.strategy, "model");
  EXPECT_EQ(r.mode, "lock");
  EXPECT_TRUE(std::isnan(r.ratio));
  EXPECT_EQ(
      parse_command_request(
          R"({"cavity":"arm1","kind":"arm","strategy":"guided2","ratio":0.2,"mode":"decel"})", r),
      "");
  EXPECT_DOUBLE_EQ(r.ratio, 0.2);
  EXPECT_THAT(parse_command_request(R"({"cavity":"arm1","kind":"format"})", r),
              testing::HasSubstr("valid: arm, disarm, abort, release, reset"));
  EXPECT_THAT(parse_command_request(R"({"cavity":"arm1","kind":"arm","ratio":2})", r),
              testing::HasSubstr("valid: 0 to 1"));
  EXPECT_THAT(parse_command_request(R"({"cavity":"arm1","kind":"arm","strategy":"x"})", r),
              testing::HasSubstr("valid: model, guided2, guided1, none"));
  EXPECT_THAT(parse_command_request(R"({"cavity":"arm1","kind":"disarm","ratio":0.1})", r),
              testing::HasSubstr("takes no strategy"));
  EXPECT_THAT(parse_command_request(R"({"kind":"disarm"})", r),
              testing::HasSubstr("\"cavity\" is missing"));
  EXPECT_THAT(parse_command_request("[]", r), testing::HasSubstr("not a JSON object"));
}

TEST(Metrics, NamesFollowPrometheusConventionsAndValuesComeFromTheStatus) {
  ModelOptions o;
  o.trace_seconds = 0.1;
  Model m(o);
  const auto now = Clock::now();
  m.ingest_status(status_of("c1", "locked", 8), now);
  m.ingest_status(status_of("c2", "idle", 2), now);
  const auto families = cavity_metrics(m, now);
  std::set<std::string> names;
  for (const auto& f : families) {
    names.insert(f.name);
    EXPECT_TRUE(prometheus::CheckMetricName(f.name)) << f.name;
    EXPECT_EQ(f.name.rfind("guidelock_", 0), 0U) << f.name;
    if (f.type == prometheus::MetricType::Counter) {
      EXPECT_EQ(f.name.substr(f.name.size() - 6), "_total") << f.name;
    } else {
      EXPECT_NE(f.name.substr(f.name.size() - 6), "_total") << f.name;
    }
    for (const auto& metric : f.metric) {
      for (const auto& l : metric.label) EXPECT_TRUE(prometheus::CheckLabelName(l.name)) << l.name;
    }
  }
  for (const char* n :
       {"guidelock_up", "guidelock_state", "guidelock_locked", "guidelock_attempts_total",
        "guidelock_locks_total", "guidelock_lock_losses_total", "guidelock_faults_total",
        "guidelock_loop_wake_latency_p99_seconds", "guidelock_loop_overruns_total",
        "guidelock_loop_missed_blocks_total", "guidelock_telemetry_dropped_total",
        "guidelock_backend_ok"}) {
    EXPECT_TRUE(names.contains(n)) << n;
  }
  const std::string text = metrics_text(families);
  EXPECT_THAT(text, testing::HasSubstr("guidelock_attempts_total{cavity=\"c1\"} 8\n"));
  EXPECT_THAT(text, testing::HasSubstr("guidelock_attempts_total{cavity=\"c2\"} 2\n"));
  EXPECT_THAT(text, testing::HasSubstr("guidelock_state{cavity=\"c1\",state=\"locked\"} 1\n"));
  EXPECT_THAT(text, testing::HasSubstr("guidelock_state{cavity=\"c1\",state=\"idle\"} 0\n"));
  // One row per state of the interface's vocabulary, and only those.
  for (const std::string_view st : kStateNames) {
    EXPECT_THAT(text,
                testing::HasSubstr(fmt::format("guidelock_state{{cavity=\"c1\",state=\"{}\"}} {}\n",
                                               st, st == "locked" ? 1 : 0)));
  }
  std::size_t rows = 0;
  for (std::size_t at = 0;
       (at = text.find("guidelock_state{cavity=\"c1\"", at)) != std::string::npos; ++at)
    ++rows;
  EXPECT_EQ(rows, kStateCount);
  EXPECT_THAT(text, testing::HasSubstr(
                        "guidelock_loop_wake_latency_p99_seconds{cavity=\"c1\"} 1.25e-05\n"));
  EXPECT_THAT(text, testing::HasSubstr("# TYPE guidelock_loop_overruns_total counter\n"));
}

}  // namespace
