// guidelockd and guidelockctl over real Cyclone DDS on loopback (no mocks): each test starts the
// daemons it needs on the simulated backend in real time, with cavity names unique to the test
// process so parallel test runs on one host do not meet, and drives them with guidelockctl.
//
// Covers: arm -> a successful LockEvent and a locked Status; bad commands rejected with the
// reason and nothing changed; late joiners get Status and Parameters; a killed daemon reported
// gone within 2 s and found again when restarted; two cavities on one domain keep their
// commands apart; a reliable telemetry reader sees consecutive batches at the nominal rate
// while the RT thread's own execution time stays small;
// a repeated correlation id is acknowledged but not executed twice; a stalled RT loop shows in
// Status (rt_alive) and in guidelockctl status's exit code.
#include <gtest/gtest.h>
#include <unistd.h>
#include <algorithm>
#include <filesystem>
#include <nlohmann/json.hpp>

#include <chrono>
#include <cmath>
#include <cstdio>
#include <fstream>
#include <memory>
#include <set>
#include <sstream>
#include <string>
#include <thread>
#include <tuple>
#include <vector>

#include "clients/client.hpp"
#include "support/process.hpp"
#include "tests/unit/support/temp_dir.hpp"

namespace {

using gl::testing::Process;
using gl::testing::run;
using json = nlohmann::json;
using namespace std::chrono_literals;

const std::string kDaemon = GL_GUIDELOCKD;
const std::string kCtl = GL_GUIDELOCKCTL;

std::string cavity_name(const std::string& tag) {
  return "t" + std::to_string(getpid()) + "-" + tag;
}

// A daemon on the simulated backend, stopped with SIGTERM (or killed) at the end.
struct Daemon {
  std::string cavity;
  std::unique_ptr<Process> p;
  std::vector<std::string> extra;
  explicit Daemon(std::string name, int seed = 1, std::vector<std::string> extra_args = {})
      : cavity(std::move(name)), extra(std::move(extra_args)) {
    start(seed);
  }
  void start(int seed = 1) {
    std::vector<std::string> args{"--cavity", cavity, "--seed", std::to_string(seed)};
    args.insert(args.end(), extra.begin(), extra.end());
    p = std::make_unique<Process>(kDaemon, args);
  }
  ~Daemon() {
    if (p && p->running()) {
      p->signal(SIGTERM);
      p->wait_exit(10s);
    }
  }
};

gl::testing::Result ctl(const std::string& cavity, std::vector<std::string> args,
                        double timeout_s = 10.0) {
  std::vector<std::string> all = {"--cavity", cavity, "--timeout", std::to_string(timeout_s)};
  all.insert(all.end(), args.begin(), args.end());
  return run(kCtl, all, std::chrono::milliseconds(static_cast<long>(timeout_s * 1000) + 20000));
}

json status_of(const std::string& cavity) {
  const auto r = ctl(cavity, {"status", "--json"});
  EXPECT_EQ(r.code, 0) << r.err;
  return r.code == 0 ? json::parse(r.out) : json();
}

json params_of(const std::string& cavity) {
  const auto r = ctl(cavity, {"params", "--json"});
  EXPECT_EQ(r.code, 0) << r.err;
  return r.code == 0 ? json::parse(r.out) : json();
}

std::vector<json> json_lines(const std::string& text) {
  std::vector<json> out;
  std::istringstream in(text);
  for (std::string line; std::getline(in, line);) {
    if (!line.empty()) out.push_back(json::parse(line));
  }
  return out;
}

TEST(Dds, ArmLeadsToALockEventAndALockedStatus) {
  Daemon d(cavity_name("arm"));
  const auto arm = ctl(d.cavity, {"arm", "--strategy", "guided2", "--ratio", "0.1"});
  ASSERT_EQ(arm.code, 0) << arm.out << arm.err;
  // Follow the attempt records until a lock (bounded: 90 s of the real-time simulation).
  Process follow(kCtl, {"--cavity", d.cavity, "events", "--follow", "--json"});
  bool locked = false;
  const auto deadline = std::chrono::steady_clock::now() + 90s;
  while (!locked && std::chrono::steady_clock::now() < deadline) {
    std::this_thread::sleep_for(200ms);
    for (const auto& e : json_lines(follow.out())) {
      if (e["outcome"] == "locked") locked = true;
    }
  }
  follow.signal(SIGTERM);
  ASSERT_TRUE(locked) << "no successful attempt within 90 s:\n" << follow.out();
  const json s = status_of(d.cavity);
  EXPECT_EQ(s["cavity"], d.cavity);
  EXPECT_GE(s["locks"].get<int>(), 1);
  EXPECT_GE(s["attempts"].get<int>(), 1);
  // Locked, unless a lock loss has already happened (then it is re-armed or trying again).
  EXPECT_TRUE(s["locked"].get<bool>() || s["lock_losses"].get<int>() > 0) << s.dump();
  // Without --follow, events prints the whole history: every attempt up to the one Status
  // counted when it started (fewer than the history's 100 here).
  const auto history = ctl(d.cavity, {"events", "--json"});
  ASSERT_EQ(history.code, 0) << history.out << history.err;
  std::set<int> seen;
  for (const auto& e : json_lines(history.out)) seen.insert(e["attempt"].get<int>());
  // An attempt still running has no record yet (its record is published when it ends).
  const std::string st = s["state"].get<std::string>();
  const bool running = st == "first_passage" || st == "returning" || st == "pulse1" ||
                       st == "pulse2" || st == "coasting" || st == "catching";
  const int counted = s["attempts"].get<int>() - (running ? 1 : 0);
  ASSERT_LT(counted, 100);
  for (int a = 1; a <= counted; ++a) EXPECT_TRUE(seen.count(a)) << "no record of attempt " << a;
  // The text form is for people: a value the attempt never reached is "-", not "nan", and the
  // ratio achieved stands next to the D requested.
  const auto text = ctl(d.cavity, {"events"});
  ASSERT_EQ(text.code, 0) << text.err;
  EXPECT_EQ(text.out.find("nan"), std::string::npos) << text.out;
  EXPECT_NE(text.out.find("for D=0.1)"), std::string::npos) << text.out;
  // Nothing was lost between the RT loop and DDS on the way (and Status says so).
  for (const char* key : {"records_dropped", "log_dropped", "results_dropped"}) {
    ASSERT_TRUE(s["loop"].contains(key)) << key << " missing: " << s.dump();
    EXPECT_EQ(s["loop"][key].get<int>(), 0) << key;
  }
}

TEST(Dds, RejectsBadCommandsWithTheReasonAndChangesNothing) {
  Daemon d(cavity_name("bad"));
  const json before = params_of(d.cavity);
  ASSERT_TRUE(before.contains("revision"));

  auto r = ctl(d.cavity, {"set", "no_such_key=1"});
  EXPECT_EQ(r.code, 3) << r.out << r.err;
  EXPECT_NE(r.err.find("unknown parameter"), std::string::npos) << r.err;
  EXPECT_NE(r.err.find("guidelockctl params lists all"), std::string::npos) << r.err;

  r = ctl(d.cavity, {"set", "ratoi=0.3"});  // a typo: the nearest name is offered
  EXPECT_EQ(r.code, 3);
  EXPECT_NE(r.err.find("did you mean ratio?"), std::string::npos) << r.err;

  // Errors beyond the acknowledgement's 256 characters: cut, saying where the rest is, with
  // the fact that nothing changed first.
  const std::vector<std::string> many = {"set",
                                         "ratio=2",
                                         "a_act_m_s2=1",
                                         "pulse_accel_m_s2=5",
                                         "max_speed_m_s=1",
                                         "max_sequence_s=100",
                                         "pendulum_hz=1000",
                                         "pendulum_q=0.1",
                                         "dac_limit_V=100",
                                         "actuator_gain_m_s2_per_V=5",
                                         "crossing_lag_s=1",
                                         "curve1_c0=5000",
                                         "curve2_c0=5000"};
  r = ctl(d.cavity, many);
  EXPECT_EQ(r.code, 3);
  EXPECT_NE(r.err.find("rejected: nothing was changed: ratio"), std::string::npos) << r.err;
  EXPECT_NE(r.err.find("(the rest in guidelockd's log)"), std::string::npos) << r.err;

  // One parameter twice in a set: refused before anything is sent.
  r = ctl(d.cavity, {"set", "ratio=0.2", "lock.ratio=0.3"});
  EXPECT_EQ(r.code, 2);
  EXPECT_NE(r.err.find("'ratio' is given twice"), std::string::npos) << r.err;

  r = ctl(d.cavity, {"set", "ratio=2"});
  EXPECT_EQ(r.code, 3);
  EXPECT_NE(r.err.find("ratio"), std::string::npos) << r.err;
  EXPECT_NE(r.err.find("[0, 1]"), std::string::npos) << r.err;

  // One bad value in a set: nothing is applied, not even the good one.
  r = ctl(d.cavity, {"set", "ratio=0.3", "a_act_m_s2=5"});
  EXPECT_EQ(r.code, 3);
  EXPECT_NE(r.err.find("a_act_m_s2: "), std::string::npos) << r.err;

  r = ctl(d.cavity, {"arm", "--ratio", "1.5"});
  EXPECT_EQ(r.code, 3);
  EXPECT_NE(r.err.find("ratio: 1.5 is out of range"), std::string::npos) << r.err;

  r = ctl(d.cavity, {"release"});  // not locked
  EXPECT_EQ(r.code, 3);
  EXPECT_NE(r.err.find("not locked"), std::string::npos) << r.err;

  r = ctl(d.cavity, {"set", "ratio"});  // malformed: refused locally, nothing sent
  EXPECT_EQ(r.code, 2);

  const json after = params_of(d.cavity);
  EXPECT_EQ(after["revision"], before["revision"]);
  EXPECT_EQ(after["parameters"]["ratio"]["value"], before["parameters"]["ratio"]["value"]);
  EXPECT_EQ(after["parameters"]["a_act_m_s2"]["value"],
            before["parameters"]["a_act_m_s2"]["value"]);
  EXPECT_EQ(status_of(d.cavity)["state"], "idle");

  // And a good set is applied whole, with a new revision.
  r = ctl(d.cavity, {"set", "ratio=0.3", "a_act_m_s2=300e-6"});
  ASSERT_EQ(r.code, 0) << r.err;
  const json changed = params_of(d.cavity);
  EXPECT_EQ(changed["revision"].get<int>(), before["revision"].get<int>() + 1);
  EXPECT_DOUBLE_EQ(changed["parameters"]["ratio"]["value"].get<double>(), 0.3);
  EXPECT_DOUBLE_EQ(changed["parameters"]["a_act_m_s2"]["value"].get<double>(), 300e-6);
}

// Refused before anything is sent, saying what was wrong and what is valid.
TEST(Dds, AMistypedCommandAndABadTimeoutAreToldWhatIsValid) {
  auto r = run(kCtl, {"--cavity", "nowhere", "stauts", "--json"});
  EXPECT_EQ(r.code, 2);
  EXPECT_NE(r.err.find("'stauts' is not a command; did you mean status?"), std::string::npos)
      << r.err;
  EXPECT_NE(r.err.find("commands: arm, disarm"), std::string::npos) << r.err;
  r = run(kCtl, {"--timeout", "0", "status"});
  EXPECT_EQ(r.code, 2);
  EXPECT_NE(r.err.find("'0' is not a number of seconds in (0, 86400]"), std::string::npos) << r.err;
  EXPECT_LT(r.err.size(), 200U) << r.err;  // not a range printed to DBL_MAX
  r = run(kCtl, {"telemetry", "--duration", "-1"});
  EXPECT_EQ(r.code, 2);
  EXPECT_NE(r.err.find("'-1' is not a number of seconds"), std::string::npos) << r.err;
}

TEST(Dds, LateJoinersGetStatusAndParameters) {
  Daemon d(cavity_name("late"));
  ASSERT_EQ(ctl(d.cavity, {"set", "ratio=0.25"}).code, 0);
  std::this_thread::sleep_for(1s);
  // Fresh participants, long after the daemon published: the transient-local samples arrive.
  const auto t0 = std::chrono::steady_clock::now();
  const json s = status_of(d.cavity);
  const json p = params_of(d.cavity);
  EXPECT_LT(std::chrono::steady_clock::now() - t0, 5s);
  EXPECT_EQ(s["state"], "idle");
  EXPECT_EQ(p["revision"], s["param_revision"]);
  EXPECT_DOUBLE_EQ(p["parameters"]["ratio"]["value"].get<double>(), 0.25);
}

TEST(Dds, ReportsAKilledDaemonGoneWithinTwoSecondsAndFindsItAgain) {
  Daemon d(cavity_name("kill"));
  ASSERT_EQ(status_of(d.cavity)["cavity"], d.cavity);
  Process watch(kCtl, {"--cavity", d.cavity, "status", "--watch", "--json", "--duration", "30"});
  std::this_thread::sleep_for(1500ms);
  const auto killed = std::chrono::steady_clock::now();
  d.p->signal(SIGKILL);
  d.p->wait_exit(5s);
  double gone_after = -1;
  while (std::chrono::steady_clock::now() - killed < 5s && gone_after < 0) {
    std::this_thread::sleep_for(50ms);
    for (const auto& e : json_lines(watch.out())) {
      if (e.value("event", "") == "gone") {
        gone_after =
            std::chrono::duration<double>(std::chrono::steady_clock::now() - killed).count();
      }
    }
  }
  ASSERT_GE(gone_after, 0.0) << "no 'gone' within 5 s:\n" << watch.out();
  EXPECT_LE(gone_after, 2.0);

  d.start();
  bool back = false;
  const auto restarted = std::chrono::steady_clock::now();
  while (!back && std::chrono::steady_clock::now() - restarted < 15s) {
    std::this_thread::sleep_for(100ms);
    for (const auto& e : json_lines(watch.out())) {
      if (e.value("event", "") == "back") back = true;
    }
  }
  watch.signal(SIGTERM);
  EXPECT_TRUE(back) << watch.out();
}

// status --watch started before the daemon waits for it and says so; it then prints a Status
// when something an operator acts on changes (here: a parameter set), not every publication,
// each with its UTC time.
TEST(Dds, StatusWatchWaitsForTheDaemonAndPrintsOnChangeWithTimes) {
  const std::string cavity = cavity_name("watch");
  Process watch(kCtl, {"--cavity", cavity, "--timeout", "1", "status", "--watch", "--json",
                       "--duration", "60"});
  std::this_thread::sleep_for(1500ms);
  Daemon d(cavity);
  ASSERT_EQ(status_of(d.cavity)["cavity"], d.cavity);
  std::this_thread::sleep_for(3s);  // Status is published many times over this
  ASSERT_EQ(ctl(d.cavity, {"set", "ratio=0.3"}).code, 0);
  int statuses = 0;
  bool waiting = false, changed = false;
  const auto deadline = std::chrono::steady_clock::now() + 10s;
  while (!changed && std::chrono::steady_clock::now() < deadline) {
    std::this_thread::sleep_for(100ms);
    statuses = 0;
    for (const auto& e : json_lines(watch.out())) {
      if (e.value("event", "") == "waiting") waiting = true;
      if (!e.contains("state")) continue;
      ++statuses;
      EXPECT_TRUE(e.contains("time")) << e.dump();
      if (e["param_revision"] == 1) changed = true;
    }
  }
  watch.signal(SIGTERM);
  EXPECT_TRUE(waiting) << watch.out();
  EXPECT_TRUE(changed) << watch.out();
  // The first Status, the set's (a state or counter may change once more on the way).
  EXPECT_GE(statuses, 2) << watch.out();
  EXPECT_LE(statuses, 4) << watch.out();
}

// events --follow started before the daemon waits for it, says when it is up and when it goes;
// every record carries the daemon run's boot id (attempt numbers restart with the daemon).
TEST(Dds, EventsFollowWaitsForTheDaemonAndRecordsCarryItsBootId) {
  const std::string cavity = cavity_name("follow");
  Process follow(kCtl, {"--cavity", cavity, "--timeout", "1", "events", "--follow", "--json"});
  std::this_thread::sleep_for(1500ms);
  Daemon d(cavity);
  const json s = status_of(d.cavity);
  const std::string boot = s.value("boot", "");
  ASSERT_EQ(boot.size(), 16u) << s.dump();
  ASSERT_EQ(ctl(d.cavity, {"arm", "--strategy", "model"}).code, 0);
  bool recorded = false;
  const auto deadline = std::chrono::steady_clock::now() + 60s;
  while (!recorded && std::chrono::steady_clock::now() < deadline) {
    std::this_thread::sleep_for(200ms);
    for (const auto& e : json_lines(follow.out())) {
      if (e.value("boot", "") == boot && e["attempt"].get<int>() >= 1) recorded = true;
    }
  }
  EXPECT_TRUE(recorded) << follow.out();
  EXPECT_NE(follow.err().find("waiting for one"), std::string::npos) << follow.err();
  EXPECT_NE(follow.err().find("daemon up"), std::string::npos) << follow.err();
  d.p->signal(SIGKILL);
  d.p->wait_exit(5s);
  const auto killed = std::chrono::steady_clock::now();
  while (follow.err().find("daemon gone") == std::string::npos &&
         std::chrono::steady_clock::now() - killed < 10s) {
    std::this_thread::sleep_for(100ms);
  }
  follow.signal(SIGTERM);
  EXPECT_NE(follow.err().find("daemon gone"), std::string::npos) << follow.err();
}

// A daemon stopped (SIGSTOP) while it rests after a release, for longer than its participant's
// lease (10 s), then continued: a client meanwhile is told it is there but stopped (exit 4, not
// "no daemon"); the stall, with the output held at zero, latches no fault; and a follower that
// is sent the history again when the daemon is rediscovered prints each record once.
TEST(Dds, AStoppedDaemonIsToldApartFromNoneAndItsReturnPrintsNoRecordTwice) {
  Daemon d(cavity_name("sigstop"));
  ASSERT_EQ(ctl(d.cavity, {"set", "rest_s=120"}).code, 0);
  ASSERT_EQ(ctl(d.cavity, {"arm", "--strategy", "model"}).code, 0);
  Process follow(kCtl, {"--cavity", d.cavity, "events", "--follow", "--json"});
  std::string state;
  const auto deadline = std::chrono::steady_clock::now() + 90s;
  while (state != "locked" && std::chrono::steady_clock::now() < deadline) {
    std::this_thread::sleep_for(200ms);
    state = status_of(d.cavity).value("state", "");
  }
  ASSERT_EQ(state, "locked");
  ASSERT_EQ(ctl(d.cavity, {"release"}).code, 0);
  ASSERT_EQ(status_of(d.cavity).value("state", ""), "resting");
  // The follower has the record of the lock before the stop.
  const auto have = std::chrono::steady_clock::now() + 10s;
  while (json_lines(follow.out()).empty() && std::chrono::steady_clock::now() < have) {
    std::this_thread::sleep_for(100ms);
  }
  const std::size_t before = json_lines(follow.out()).size();
  ASSERT_GE(before, 1u);

  d.p->signal(SIGSTOP);
  const auto stopped = std::chrono::steady_clock::now();
  const auto r = ctl(d.cavity, {"status"}, 2.0);
  EXPECT_EQ(r.code, 4) << r.out << r.err;
  EXPECT_NE(r.err.find("is stopped"), std::string::npos) << r.err;
  EXPECT_NE(r.err.find("kill -CONT"), std::string::npos) << r.err;
  EXPECT_EQ(r.err.find("--secure"), std::string::npos) << r.err;
  // A second daemon of the cavity, which DDS cannot show it served, is refused all the same: the
  // two would drive one actuator once the first runs again.
  const auto second = run(kDaemon, {"--cavity", d.cavity, "--seed", "2"}, 30s);
  EXPECT_EQ(second.code, 3) << second.err;
  EXPECT_NE(second.err.find("already served on this host"), std::string::npos) << second.err;
  EXPECT_NE(second.err.find("is stopped"), std::string::npos) << second.err;
  std::this_thread::sleep_until(stopped + 13s);
  d.p->signal(SIGCONT);
  const auto continued = std::chrono::steady_clock::now();
  while (follow.err().find("daemon back") == std::string::npos &&
         std::chrono::steady_clock::now() - continued < 20s) {
    std::this_thread::sleep_for(100ms);
  }
  EXPECT_NE(follow.err().find("stopped"), std::string::npos) << follow.err();
  EXPECT_NE(follow.err().find("daemon back"), std::string::npos) << follow.err();
  std::this_thread::sleep_for(3s);  // the history a rediscovery sends, had it been printed

  const json s = status_of(d.cavity);
  EXPECT_FALSE(s.value("safe_state", true)) << s.dump();
  EXPECT_EQ(s.value("fault", ""), "none") << s.dump();
  EXPECT_EQ(s.value("state", ""), "resting") << s.dump();
  EXPECT_GT(s["loop"]["missed_blocks"].get<long>(), 50000) << "the stop was not a stall";

  follow.signal(SIGTERM);
  follow.wait_exit(5s);
  std::set<std::tuple<std::string, int, double>> seen;
  for (const auto& e : json_lines(follow.out())) {
    const double t = e["t_start_s"].is_number() ? e["t_start_s"].get<double>() : -1.0;
    EXPECT_TRUE(seen.emplace(e.value("boot", ""), e["attempt"].get<int>(), t).second)
        << "printed twice: " << e.dump() << "\n"
        << follow.out();
  }
  EXPECT_GE(seen.size(), before);
}

// The process and its DDS threads stay alive when only the RT loop stalls (the test hook
// freezes it): Status must say so rather than go on reporting the state it froze in.
TEST(Dds, AStalledRtLoopShowsInStatusAndInTheExitCode) {
  Daemon d(cavity_name("stall"), 1, {"--test-stall-after", "1.5"});
  json before = status_of(d.cavity);
  ASSERT_TRUE(before.contains("rt_alive")) << before.dump();
  EXPECT_TRUE(before["rt_alive"].get<bool>());
  EXPECT_EQ(before["rt_stalled_s"].get<double>(), 0.0);
  std::this_thread::sleep_for(3s);
  const auto r = ctl(d.cavity, {"status", "--json"});
  EXPECT_EQ(r.code, 8) << r.out << r.err;
  const json after = json::parse(r.out);
  EXPECT_FALSE(after["rt_alive"].get<bool>()) << r.out;
  EXPECT_GT(after["rt_stalled_s"].get<double>(), 0.5) << r.out;
  const auto line = ctl(d.cavity, {"status"});
  EXPECT_EQ(line.code, 8);
  EXPECT_NE(line.out.find("RT LOOP STALLED"), std::string::npos) << line.out;
}

TEST(Dds, TwoCavitiesOnOneDomainKeepTheirCommandsApart) {
  Daemon a(cavity_name("a"));
  Daemon b(cavity_name("b"), 2);
  ASSERT_EQ(ctl(a.cavity, {"arm", "--ratio", "0.2"}).code, 0);
  ASSERT_EQ(ctl(b.cavity, {"set", "ratio=0.4"}).code, 0);
  const json sa = status_of(a.cavity);
  const json sb = status_of(b.cavity);
  EXPECT_TRUE(sa["armed"].get<bool>());
  EXPECT_FALSE(sb["armed"].get<bool>());
  EXPECT_EQ(sb["state"], "idle");
  EXPECT_EQ(params_of(a.cavity)["revision"], 0);
  EXPECT_EQ(params_of(b.cavity)["revision"], 1);
}

// A capture covers the requested controller time exactly (a wall-clock deadline used to end a
// batch short), `--csv -` is the CSV on standard output with the summary on standard error, a
// write error is an error, and a duration that is not positive is a usage error.
TEST(Dds, TelemetryCapturesTheRequestedTimeAndReportsWriteErrors) {
  Daemon d(cavity_name("capture"));
  ASSERT_EQ(status_of(d.cavity)["cavity"], d.cavity);
  const auto r = ctl(d.cavity, {"telemetry", "--reliable", "--duration", "0.5", "--csv", "-"});
  ASSERT_EQ(r.code, 0) << r.err;
  ASSERT_EQ(r.out.rfind("t_s,pdh_V,trans_V,out_V,state,pdh_min_V,pdh_max_V,trans_min_V,trans_max_V,"
                        "out_min_V,out_max_V\n",
                        0),
            0u)
      << r.out.substr(0, 200);
  // The state by name (an idle daemon), not lock::State's index.
  const auto row = r.out.find('\n') + 1;
  const std::string first_row = r.out.substr(row, r.out.find('\n', row) + 1 - row);
  EXPECT_NE(first_row.find(",idle,"), std::string::npos) << first_row;
  const auto lines = std::count(r.out.begin(), r.out.end(), '\n');
  EXPECT_EQ(lines, 1 + 5000) << "0.5 s at 10 kHz; " << r.err;
  EXPECT_NE(r.err.find("5000 samples over 0.500 s"), std::string::npos) << r.err;
  EXPECT_FALSE(std::filesystem::exists("-")) << "wrote a file named '-'";
  const auto full = ctl(d.cavity, {"telemetry", "--duration", "0.5", "--csv", "/dev/full"});
  EXPECT_EQ(full.code, 9) << full.out << full.err;
  EXPECT_NE(full.err.find("writing /dev/full failed: No space left on device"), std::string::npos)
      << full.err;
  EXPECT_EQ(ctl(d.cavity, {"telemetry", "--duration", "-1"}).code, 2);
  EXPECT_EQ(ctl(d.cavity, {"telemetry", "--duration", "0"}).code, 2);
}

// One daemon per cavity: a second guidelockd for a cavity already served on the domain refuses
// to start (exit 3), naming the running one found over DDS; the first goes on serving it.
TEST(Dds, ASecondDaemonForAServedCavityRefusesToStartNamingTheFirst) {
  Daemon a(cavity_name("twice"));
  const json s = status_of(a.cavity);
  ASSERT_EQ(s["pid"].get<int>(), a.p->pid()) << s.dump();
  EXPECT_FALSE(s["host"].get<std::string>().empty());
  const auto second = run(kDaemon, {"--cavity", a.cavity, "--arm"}, 60s);
  EXPECT_EQ(second.code, 3) << second.err;
  const std::string named = "already served by guidelockd pid " + std::to_string(a.p->pid());
  EXPECT_NE(second.err.find(named), std::string::npos) << second.err;
  // The first was not touched: not armed by the second's --arm, still the one answering.
  const json after = status_of(a.cavity);
  EXPECT_FALSE(after["armed"].get<bool>()) << after.dump();
  EXPECT_EQ(after["pid"].get<int>(), a.p->pid());
}

// Two daemons that miss each other at start (here the second does not check) are reported:
// each logs the other as an error, and a client says that two publish the cavity.
TEST(Dds, TwoDaemonsOnOneCavityAreReportedByBothAndByTheClient) {
  const std::string cfg = "/tmp/gl-dds-test-" + std::to_string(getpid()) + "-nocheck.toml";
  std::ofstream(cfg) << "[daemon]\npeer_check_s = 0\n";
  Daemon a(cavity_name("pair"));
  ASSERT_EQ(status_of(a.cavity)["pid"].get<int>(), a.p->pid());
  Daemon b(a.cavity, 2, {"--config", cfg});
  const auto deadline = std::chrono::steady_clock::now() + 30s;
  const auto reported = [&](const Daemon& d) {
    return d.p->err().find("also serves cavity " + a.cavity) != std::string::npos;
  };
  while (!(reported(a) && reported(b)) && std::chrono::steady_clock::now() < deadline)
    std::this_thread::sleep_for(100ms);
  EXPECT_TRUE(reported(a)) << a.p->err();
  EXPECT_TRUE(reported(b)) << b.p->err();
  EXPECT_NE(a.p->err().find("pid " + std::to_string(b.p->pid())), std::string::npos);
  const auto r = ctl(a.cavity, {"status"});
  EXPECT_NE(r.err.find("2 guidelockd publish cavity '" + a.cavity + "'"), std::string::npos)
      << r.err;
  std::remove(cfg.c_str());
}

TEST(Dds, AReliableTelemetryReaderSeesEveryBatchAtTheNominalRate) {
  Daemon d(cavity_name("tele"));
  ASSERT_EQ(status_of(d.cavity)["cavity"], d.cavity);
  const json before = status_of(d.cavity);
  const auto r = ctl(d.cavity, {"telemetry", "--reliable", "--duration", "3"});
  ASSERT_EQ(r.code, 0) << r.err;
  // "... N batches, M samples over T s of controller time (R samples/s), G gaps ..."
  unsigned long long batches = 0, samples = 0, gaps = 0;
  double span = 0, rate = 0;
  ASSERT_EQ(std::sscanf(r.out.c_str() + r.out.find(": ") + 2,
                        "%llu batches, %llu samples over %lf s of controller time (%lf "
                        "samples/s), %llu gaps",
                        &batches, &samples, &span, &rate, &gaps),
            5)
      << r.out;
  EXPECT_EQ(gaps, 0u) << r.out;
  EXPECT_GT(batches, 200u) << r.out;  // 100 batches/s for ~3 s
  EXPECT_NEAR(rate, 10000.0, 100.0) << r.out;
  // Telemetry leaves the RT thread through a ring and is batched and written elsewhere, so
  // the RT thread's own work per 100 us block stays a few microseconds: its median, which a
  // busy machine's rare preemptions and host stalls (cyclictest sees the same) do not move; the
  // tail is theirs, and printed. Overruns likewise: they occur at the same rate with no
  // telemetry reader at all.
  const json after = status_of(d.cavity);
  EXPECT_LT(after["loop"]["exec_time_p50_us"].get<double>(), 25.0) << after.dump();
  std::printf("RT work per block: median %.1f us, p99 %.1f us\n",
              after["loop"]["exec_time_p50_us"].get<double>(),
              after["loop"]["exec_time_p99_us"].get<double>());
  std::printf("overruns during the capture: %d (wake latency p99 %.1f us)\n",
              after["loop"]["overruns"].get<int>() - before["loop"]["overruns"].get<int>(),
              after["loop"]["wake_latency_p99_us"].get<double>());
}

TEST(Dds, ARepeatedCorrelationIdIsAcknowledgedButNotExecutedTwice) {
  Daemon d(cavity_name("dup"));
  gl::client::Client client(d.cavity, "dup-client");
  gl::client::CommandSpec set;
  set.kind = gl_msg_SET_PARAMETERS;
  set.settings = {{"ratio", 0.2}};
  const auto first = client.send(set, 10s, 4242);
  ASSERT_EQ(first.exit, 0) << first.message;
  EXPECT_EQ(first.final->param_revision, 1u);
  set.settings = {{"ratio", 0.5}};
  const auto again = client.send(set, 10s, 4242);
  ASSERT_TRUE(again.final.has_value()) << again.message;
  EXPECT_EQ(again.final->status, gl_msg_COMPLETED);
  const json p = params_of(d.cavity);
  EXPECT_EQ(p["revision"], 1);
  EXPECT_DOUBLE_EQ(p["parameters"]["ratio"]["value"].get<double>(), 0.2);
}

// A burst: one client writes 500 commands without waiting for any answer. Its reliable ack
// reader gets every final answer (the daemon keeps ack_history, 1024, for a reader that lags;
// with 32 per client, 11-61 % of a burst's final acks were lost).
TEST(Dds, AReliableReaderGetsEveryFinalAckOfABurst) {
  Daemon d(cavity_name("burst"));
  gl::client::Client client(d.cavity, "burst-client");
  ASSERT_TRUE(client.wait_for_daemon(20s));
  gl::dds::Writer<gl_msg_Command> w(client.participant(), d.cavity, gl::dds::Profile::kCommand);
  gl::dds::Reader<gl_msg_CommandAck> acks(client.participant(), d.cavity,
                                          gl::dds::Profile::kCommandAck);
  const auto matched_until = std::chrono::steady_clock::now() + 20s;
  while ((w.matched_readers() < 1 || acks.matched_writers() < 1) &&
         std::chrono::steady_clock::now() < matched_until) {
    std::this_thread::sleep_for(5ms);
  }
  ASSERT_GE(w.matched_readers(), 1);
  std::this_thread::sleep_for(500ms);  // the daemon's side of the match too
  constexpr std::uint64_t kBurst = 500;
  for (std::uint64_t i = 1; i <= kBurst; ++i) {
    gl_msg_Command c{};
    c.cavity = const_cast<char*>(d.cavity.c_str());
    c.client = const_cast<char*>("burst-writer");
    c.correlation = i;
    c.kind = i % 2 == 0 ? gl_msg_ABORT : gl_msg_ARM;  // rejected at once, or by the loop
    c.strategy = const_cast<char*>(i % 2 == 0 ? "" : "burst");
    c.mode = const_cast<char*>("");
    c.snapshot = const_cast<char*>("");
    c.ratio = NAN;
    dds_return_t rc;
    while ((rc = w.write(c)) == DDS_RETCODE_TIMEOUT) {
    }
    ASSERT_EQ(rc, DDS_RETCODE_OK);
  }
  std::set<std::uint64_t> answered;
  const auto until = std::chrono::steady_clock::now() + 60s;
  while (answered.size() < kBurst && std::chrono::steady_clock::now() < until) {
    acks.take_each(
        [&](const gl_msg_CommandAck& a, const dds_sample_info_t&) {
          if (std::string_view(a.client) == "burst-writer" && a.result != gl_msg_ACCEPTED)
            answered.insert(a.correlation);
        },
        256);
    std::this_thread::sleep_for(5ms);
  }
  EXPECT_EQ(answered.size(), kBurst);
}

// `params` says where each value comes from and what it is.
TEST(Dds, ParamsSayWhereEachValueComesFromAndWhatItIs) {
  const std::string cfg = "/tmp/gl-params-source-" + std::to_string(getpid()) + ".toml";
  std::ofstream(cfg) << "[lock]\nratio = 0.15\n";
  Daemon d(cavity_name("source"), 1, {"--config", cfg});
  json p = params_of(d.cavity)["parameters"];
  ASSERT_FALSE(p.empty());
  for (const auto& [key, row] : p.items()) {
    EXPECT_FALSE(row["description"].get<std::string>().empty()) << key;
  }
  EXPECT_EQ(p["ratio"]["source"], "file");
  EXPECT_EQ(p["sample_rate_hz"]["source"], "derived");    // the backend's rate
  EXPECT_EQ(p["pdh_gain_V_per_m"]["source"], "derived");  // the simulated cavity's optics
  EXPECT_EQ(p["gamma"]["source"], "calibrated");          // fitted at start
  EXPECT_EQ(p["curve1_c0"]["source"], "calibrated");
  EXPECT_EQ(p["ugf_hz"]["source"], "default");
  EXPECT_EQ(p["max_sequence_s"]["source"], "default");
  const auto set = ctl(d.cavity, {"set", "ratio=0.2"});
  ASSERT_EQ(set.code, 0) << set.err;
  p = params_of(d.cavity)["parameters"];
  EXPECT_EQ(p["ratio"]["source"], "set");
  EXPECT_EQ(p["max_sequence_s"]["source"], "default");
  const auto text = ctl(d.cavity, {"params"});
  ASSERT_EQ(text.code, 0) << text.err;
  std::istringstream lines(text.out);
  bool found = false;
  for (std::string line; std::getline(lines, line);) {
    if (line.rfind("  ratio ", 0) == 0) {
      found = true;
      EXPECT_NE(line.find(" set "), std::string::npos) << line;
      EXPECT_NE(line.find("terminal speed ratio"), std::string::npos) << line;
    }
    // A boolean reads as `set` takes it, not as 0/1 in [0, 1].
    if (line.rfind("  track_scale ", 0) == 0) {
      EXPECT_NE(line.find(" true "), std::string::npos) << line;
      EXPECT_NE(line.find("true or false"), std::string::npos) << line;
      EXPECT_EQ(line.find("[0, 1]"), std::string::npos) << line;
    }
  }
  EXPECT_TRUE(found) << text.out;
  EXPECT_EQ(p["track_scale"]["value"], true);
  EXPECT_EQ(p["track_scale"]["unit"], "bool");
  std::remove(cfg.c_str());
}

// The detectors' scale, tracked (docs/method.md, Section 13), through the daemon: on a cavity
// whose transmission detector is 35 % weaker than configured (--plant), Status and params show
// the tracked T_max (source tracked) with its drift and the warning; forget starts from the
// configuration again; the values are kept in the state directory at stop and started from at
// the next start, and --forget-tracked drops them.
TEST(Dds, TheTrackedScaleIsShownKeptAndForgotten) {
  const std::string dir = "/tmp/gl-tracked-" + std::to_string(getpid());
  std::filesystem::remove_all(dir);
  const std::string cfg = dir + ".toml";
  std::ofstream(cfg) << "[daemon]\nstate_dir = \"" << dir << "\"\n";
  const std::string cavity = cavity_name("tracked");
  const std::string file = dir + "/tracked-" + cavity + ".toml";
  const auto tracked_t_max = [&] { return status_of(cavity)["tracked"]["trans_max_V"]; };
  {
    Daemon d(cavity, 1, {"--config", cfg, "--plant", "trans_gain_V_per_W*=0.65"});
    // A second of passages: the tracked T_max is the plant's, 35 % below the configured one.
    json t;
    for (int i = 0; i < 50; ++i) {
      t = tracked_t_max();
      if (t["source"] == "passages") break;
      std::this_thread::sleep_for(100ms);
    }
    ASSERT_EQ(t["source"], "passages") << t.dump();
    EXPECT_NEAR(t["drift"].get<double>(), -0.35, 0.005) << t.dump();
    const json s = status_of(cavity);
    EXPECT_NE(s["tracked"]["warning"].get<std::string>().find("drift: T_max"), std::string::npos)
        << s["tracked"].dump();
    const json p = params_of(cavity);
    EXPECT_EQ(p["tracked"]["trans_max_V"]["source"], "tracked");
    EXPECT_EQ(p["parameters"]["trans_max_V"]["source"], "derived") << "the configured row stays";
    EXPECT_NEAR(p["tracked"]["trans_max_V"]["value"].get<double>() /
                    p["parameters"]["trans_max_V"]["value"].get<double>(),
                0.65, 0.005);
    const auto text = ctl(cavity, {"params"});
    EXPECT_NE(text.out.find("tracked    T_max as tracked"), std::string::npos) << text.out;
    const auto line = ctl(cavity, {"status"});
    EXPECT_NE(line.out.find("WARNING drift: T_max"), std::string::npos) << line.out;
    // forget: back to the configuration (its counts start again), then measured again from the
    // next passages.
    const auto before = status_of(cavity)["tracked"]["measurements"]["passages"].get<int>();
    const auto f = ctl(cavity, {"forget"});
    ASSERT_EQ(f.code, 0) << f.err;
    EXPECT_NE(f.out.find("forget"), std::string::npos) << f.out;
    EXPECT_LT(status_of(cavity)["tracked"]["measurements"]["passages"].get<int>(), before);
    for (int i = 0; i < 50 && tracked_t_max()["source"] != "passages"; ++i) {
      std::this_thread::sleep_for(100ms);
    }
    EXPECT_EQ(tracked_t_max()["source"], "passages");
  }
  // Stopped (SIGTERM): the values were written at stop.
  ASSERT_TRUE(std::filesystem::exists(file)) << file;
  {
    Daemon d(cavity, 1, {"--config", cfg, "--plant", "trans_gain_V_per_W*=0.65"});
    const json t = tracked_t_max();
    // Restored at once (or already measured again): not the configured value.
    EXPECT_NE(t["source"], "configured") << t.dump();
    EXPECT_NE(d.p->err().find("detector scale: restored from"), std::string::npos) << d.p->err();
    EXPECT_NEAR(t["drift"].get<double>(), -0.35, 0.005) << t.dump();
  }
  {
    Daemon d(cavity, 1, {"--config", cfg, "--forget-tracked"});  // and the nominal plant
    const json t = tracked_t_max();
    EXPECT_NE(t["source"], "restored") << t.dump();
    EXPECT_NEAR(t["drift"].get<double>(), 0.0, 0.005) << t.dump();
  }
  std::filesystem::remove_all(dir);
  std::remove(cfg.c_str());
}

// A capture the daemon stops feeding (its RT loop stalls) is short, and says so: exit 4, not 0.
TEST(Dds, AShortTelemetryCaptureSaysSoAndExitsWithTimeout) {
  Daemon d(cavity_name("short"), 1, {"--test-stall-after", "3"});
  ASSERT_EQ(status_of(d.cavity)["cavity"], d.cavity);
  const auto r = ctl(d.cavity, {"telemetry", "--duration", "8"}, 2.0);
  EXPECT_EQ(r.code, 4) << r.out << r.err;
  EXPECT_NE(r.err.find("the capture is short"), std::string::npos) << r.err;
  EXPECT_NE(r.out.find(" batches, "), std::string::npos) << "the summary is still printed";
}

// A set that gives every parameter the value it has changes nothing, so it is not applied: no
// new revision, and no attempt in progress is aborted (an applied set aborts one, since its
// plan was made with the old values). A set that changes something is applied.
TEST(Dds, ASetToTheValuesInForceChangesNothingAndDisturbsNothing) {
  Daemon d(cavity_name("noop"));
  gl::client::Client client(d.cavity, "noop-client");
  gl::client::CommandSpec same;
  same.kind = gl_msg_SET_PARAMETERS;
  same.settings = {
      {"ratio", 0.1},
      {"lock.a_act_m_s2", params_of(d.cavity)["parameters"]["a_act_m_s2"]["value"].get<double>()}};
  const auto a = client.send(same, 10s);
  ASSERT_EQ(a.exit, 0) << a.message;
  EXPECT_EQ(a.final->status, gl_msg_COMPLETED);
  EXPECT_EQ(a.final->param_revision, 0u);
  EXPECT_NE(a.final->reason.find("nothing to change"), std::string::npos) << a.final->reason;
  EXPECT_EQ(params_of(d.cavity)["revision"], 0);
  gl::client::CommandSpec changed = same;
  changed.settings = {{"ratio", 0.2}};
  const auto b = client.send(changed, 10s);
  ASSERT_EQ(b.exit, 0) << b.message;
  EXPECT_EQ(b.final->param_revision, 1u);
}

// Every program says what it is (--version) and the daemon's Status carries the same version,
// so an operator can tell which build serves a cavity. The git revision is whatever this build
// was made from; it is checked for its shape, not for a value.
TEST(Dds, TheDaemonAndItsClientNameTheirVersionAndTheStatusCarriesIt) {
  const auto daemon_version = run(kDaemon, {"--version"}, 10s);
  ASSERT_EQ(daemon_version.code, 0) << daemon_version.err;
  const std::string prefix = "guidelockd ";
  ASSERT_EQ(daemon_version.out.rfind(prefix, 0), 0u) << daemon_version.out;
  const std::string version =
      daemon_version.out.substr(prefix.size(), daemon_version.out.find('\n') - prefix.size());
  EXPECT_NE(version.find(" (git "), std::string::npos) << version;
  const auto ctl_version = run(kCtl, {"--version"}, 10s);
  ASSERT_EQ(ctl_version.code, 0) << ctl_version.err;
  EXPECT_EQ(ctl_version.out, "guidelockctl " + version + "\n");
  Daemon d(cavity_name("version"));
  EXPECT_EQ(status_of(d.cavity)["version"], version);
}

// A command the daemon takes after the deadline its client set (the client gave up waiting and
// told its user so) is rejected as expired and not executed; the client's own deadline leaves
// an ordinary command all the time it needs.
TEST(Dds, ACommandPastItsClientsDeadlineIsRejectedAndNotExecuted) {
  Daemon d(cavity_name("expired"));
  gl::client::Client client(d.cavity, "late-client");
  gl::client::CommandSpec set;
  set.kind = gl_msg_SET_PARAMETERS;
  set.settings = {{"ratio", 0.25}};
  set.valid_until = std::chrono::system_clock::now() - 2s;
  const auto late = client.send(set, 10s);
  ASSERT_TRUE(late.final.has_value()) << late.message;
  EXPECT_EQ(late.final->status, gl_msg_REJECTED);
  EXPECT_NE(late.final->reason.find("expired"), std::string::npos) << late.final->reason;
  EXPECT_NE(late.final->reason.find("nothing was done"), std::string::npos) << late.final->reason;
  const json before = params_of(d.cavity);
  EXPECT_NE(before["parameters"]["ratio"]["value"].get<double>(), 0.25) << before.dump();
  set.valid_until.reset();  // the client's own deadline: 10 s less a second from now
  const auto ok = client.send(set, 10s);
  ASSERT_EQ(ok.exit, 0) << ok.message;
  EXPECT_DOUBLE_EQ(params_of(d.cavity)["parameters"]["ratio"]["value"].get<double>(), 0.25);
}

// Two sets written back to back (as two commissioners might): both reach the command thread
// together, and the second must be built on the first, not on the revision both saw.
TEST(Dds, TwoSetsInFlightAreBothApplied) {
  Daemon d(cavity_name("twoset"));
  const json before = params_of(d.cavity);
  ASSERT_TRUE(before.contains("revision"));
  gl::client::Client client(d.cavity, "twoset-client");  // waits for the daemon's reader
  ASSERT_TRUE(client.wait_for_daemon(10s));
  gl::dds::Writer<gl_msg_Command> w(client.participant(), d.cavity, gl::dds::Profile::kCommand);
  const auto deadline = std::chrono::steady_clock::now() + 10s;
  while (w.matched_readers() < 1 && std::chrono::steady_clock::now() < deadline) {
    std::this_thread::sleep_for(5ms);
  }
  ASSERT_GE(w.matched_readers(), 1);
  const auto write_set = [&](const char* client_id, const char* key, double value) {
    gl_msg_Command c{};
    c.cavity = const_cast<char*>(d.cavity.c_str());
    c.client = const_cast<char*>(client_id);
    c.correlation = 1;
    c.kind = gl_msg_SET_PARAMETERS;
    c.ratio = NAN;
    c.strategy = const_cast<char*>("");
    c.mode = const_cast<char*>("");
    c.snapshot = const_cast<char*>("");
    gl_msg_Setting s{};
    s.name = const_cast<char*>(key);
    s.value = value;
    c.settings = {1, 1, &s, false};
    ASSERT_GE(w.write(c), 0);
  };
  write_set("commissioner-a", "ratio", 0.3);
  write_set("commissioner-b", "a_act_m_s2", 300e-6);
  json after;
  for (int i = 0; i < 50; ++i) {
    std::this_thread::sleep_for(100ms);
    after = params_of(d.cavity);
    if (after["revision"].get<int>() >= before["revision"].get<int>() + 2) break;
  }
  EXPECT_EQ(after["revision"].get<int>(), before["revision"].get<int>() + 2) << after.dump();
  EXPECT_DOUBLE_EQ(after["parameters"]["ratio"]["value"].get<double>(), 0.3);
  EXPECT_DOUBLE_EQ(after["parameters"]["a_act_m_s2"]["value"].get<double>(), 300e-6);
}

// Every guidelockctl call is a new client id, and a foreign peer can invent any number: what the
// daemon keeps per client is bounded (max_clients, duplicate_window, ack_history, ack_replay),
// so 100 000 distinct ids cost no memory beyond the warm value and no time to the next client,
// which joins with only the replay of the most recent clients' acks.
std::uint64_t rss_kib(pid_t pid) {
  std::ifstream in("/proc/" + std::to_string(pid) + "/status");
  for (std::string line; std::getline(in, line);) {
    if (line.rfind("VmRSS:", 0) == 0) return std::stoull(line.substr(6));
  }
  return 0;
}

// A new client (as guidelockctl is), from construction to the final ack of a DISARM [s]: the
// median of `n`.
double join_and_command_s(const std::string& cavity, int n) {
  std::vector<double> t;
  for (int i = 0; i < n; ++i) {
    const auto t0 = std::chrono::steady_clock::now();
    gl::client::Client c(cavity);
    const auto out = c.send(gl::client::CommandSpec{}, 20s);
    EXPECT_EQ(out.exit, 0) << out.message;
    t.push_back(std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count());
  }
  std::sort(t.begin(), t.end());
  return t[t.size() / 2];
}

TEST(Dds, AHundredThousandClientIdsCostBoundedMemoryAndNoTimeToTheNextClient) {
  Daemon d(cavity_name("ids"));
  gl::client::Client client(d.cavity, "ids-flood");
  ASSERT_TRUE(client.wait_for_daemon(20s));
  gl::dds::Writer<gl_msg_Command> w(client.participant(), d.cavity, gl::dds::Profile::kCommand);
  const auto deadline = std::chrono::steady_clock::now() + 20s;
  while (w.matched_readers() < 1 && std::chrono::steady_clock::now() < deadline) {
    std::this_thread::sleep_for(5ms);
  }
  ASSERT_GE(w.matched_readers(), 1);
  // Each id sends one command the daemon answers at once (an unknown strategy): the answer is
  // recorded for duplicates and written on the id's own ack instance, like any command's.
  std::uint64_t sent = 0;
  const auto flood = [&](std::uint64_t n) {
    for (std::uint64_t i = 0; i < n; ++i) {
      const std::string id = "flood-" + std::to_string(sent);
      gl_msg_Command c{};
      c.cavity = const_cast<char*>(d.cavity.c_str());
      c.client = const_cast<char*>(id.c_str());
      c.correlation = 1;
      c.kind = gl_msg_ARM;
      c.strategy = const_cast<char*>("flood");
      c.mode = const_cast<char*>("");
      c.snapshot = const_cast<char*>("");
      c.ratio = NAN;
      // The daemon holds command_queue commands; beyond, the writer waits (TIMEOUT: again).
      dds_return_t rc;
      while ((rc = w.write(c)) == DDS_RETCODE_TIMEOUT) {
      }
      ASSERT_EQ(rc, DDS_RETCODE_OK);
      ++sent;
    }
  };
  // The commands of one writer are taken in order: once a marker written after a flood is
  // answered, the whole flood was.
  gl::dds::Reader<gl_msg_CommandAck> acks(client.participant(), d.cavity,
                                          gl::dds::Profile::kCommandAck);
  std::uint64_t marker = 0;
  const auto settled = [&] {
    ++marker;
    gl_msg_Command c{};
    c.cavity = const_cast<char*>(d.cavity.c_str());
    c.client = const_cast<char*>("ids-marker");
    c.correlation = marker;
    c.kind = gl_msg_ABORT;
    c.strategy = const_cast<char*>("");
    c.mode = const_cast<char*>("");
    c.snapshot = const_cast<char*>("");
    c.ratio = NAN;
    dds_return_t rc;
    while ((rc = w.write(c)) == DDS_RETCODE_TIMEOUT) {
    }
    ASSERT_EQ(rc, DDS_RETCODE_OK);
    bool answered = false;
    const auto until = std::chrono::steady_clock::now() + 120s;
    while (!answered && std::chrono::steady_clock::now() < until) {
      acks.take_each([&](const gl_msg_CommandAck& a, const dds_sample_info_t&) {
        answered |= std::string_view(a.client) == "ids-marker" && a.correlation == marker;
      });
      if (!answered) std::this_thread::sleep_for(10ms);
    }
    ASSERT_TRUE(answered) << "the flood was not answered within 120 s";
  };
  flood(10000);
  settled();
  const double before_s = join_and_command_s(d.cavity, 5);
  const std::uint64_t warm = rss_kib(d.p->pid());
  flood(90000);
  settled();
  const double after_s = join_and_command_s(d.cavity, 5);
  const std::uint64_t after = rss_kib(d.p->pid());
  ASSERT_GT(warm, 0U);
  std::printf(
      "RSS %llu KiB after 10 000 ids, %llu KiB after 100 000; a new client's command "
      "%.3f s, then %.3f s\n",
      static_cast<unsigned long long>(warm), static_cast<unsigned long long>(after), before_s,
      after_s);
  EXPECT_LT(after, warm + 4 * 1024) << "more than 4 MiB above the warm value";
  // Unbounded, the join's replay grew with every id (seconds at 20 000). Bounded, it is the
  // same; the margin is for a busy machine.
  EXPECT_LT(after_s, 2.0 * before_s + 0.25);
  // Still the daemon it was: the flood's log is one line a second, not one per command.
  std::size_t lines = 0;
  const std::string err = d.p->err();
  for (auto at = err.find(" rejected: "); at != std::string::npos;
       at = err.find(" rejected: ", at + 1))
    ++lines;
  EXPECT_LT(lines, 1000U);
}

}  // namespace

namespace {

// A configuration whose snapshots go to a directory of the test's own, with a short window so
// that a request is answered quickly; removed at the end.
struct SnapshotRig {
  gl::testing::TempDir tmp;
  std::filesystem::path dir;
  std::filesystem::path config;
  explicit SnapshotRig(const std::string& tag, const std::string& extra = {}, double pre_s = 0.05)
      : tmp("dds-snapshots-" + tag) {
    dir = tmp.path;
    config = dir / "guidelock.toml";
    std::ofstream f(config);
    f << "[daemon]\nsnapshot_dir = \"" << (dir / "files").string()
      << "\"\nsnapshot_pre_s = " << pre_s << "\nsnapshot_post_s = 0.02\n"
      << extra;
  }
  std::vector<std::string> args() const { return {"--config", config.string()}; }
};

json snapshots_of(const std::string& cavity) {
  const auto r = ctl(cavity, {"snapshots", "--json"});
  EXPECT_EQ(r.code, 0) << r.err;
  return r.code == 0 ? json::parse(r.out) : json();
}

std::string read_file(const std::filesystem::path& p) {
  std::ifstream f(p, std::ios::binary);
  return std::string(std::istreambuf_iterator<char>(f), std::istreambuf_iterator<char>());
}

}  // namespace

// guidelockctl snapshot takes one (its id printed once the file is written), snapshots lists
// it, and snapshot get fetches it over DDS byte for byte as the daemon wrote it.
TEST(Dds, ARequestedSnapshotIsWrittenListedAndFetchedWhole) {
  SnapshotRig rig("snap");
  Daemon d(cavity_name("snap"), 1, rig.args());
  ASSERT_EQ(status_of(d.cavity)["cavity"], d.cavity);
  const auto r = ctl(d.cavity, {"snapshot"});
  ASSERT_EQ(r.code, 0) << r.out << r.err;
  const auto at = r.out.find(d.cavity + "-");
  ASSERT_NE(at, std::string::npos) << r.out;
  const std::string id = r.out.substr(at, r.out.find(' ', at) - at);
  EXPECT_NE(id.find("-request"), std::string::npos) << id;

  const json list = snapshots_of(d.cavity);
  ASSERT_TRUE(list["snapshots"].is_array()) << list.dump();
  bool listed = false;
  for (const auto& s : list["snapshots"]) listed |= s["id"] == id && s["trigger"] == "request";
  EXPECT_TRUE(listed) << list.dump();
  EXPECT_GE(list["taken"].get<int>(), 1);
  EXPECT_EQ(list["lost"].get<int>(), 0);

  const auto out = rig.dir / "fetched.h5";
  const auto g = ctl(d.cavity, {"snapshot", "get", id, "--out", out.string()});
  ASSERT_EQ(g.code, 0) << g.out << g.err;
  EXPECT_NE(g.out.find("request"), std::string::npos) << g.out;
  const std::string original = read_file(rig.dir / "files" / (id + ".h5"));
  ASSERT_GT(original.size(), 14000u) << "0.07 s of 16-byte samples and more";
  EXPECT_EQ(read_file(out), original) << "the fetched file differs from the daemon's";
}

// A SnapshotData reader that stops taking (here: room for one sample, so it stops acknowledging)
// must cost only its own client: the others' fetches go on, whole and in time. Its readers sit
// where they would meet a fetch if the daemon wrote in the cavity's partition, and in another
// client's fetch partition.
TEST(Dds, AStalledSnapshotReaderCostsTheOtherClientsNothing) {
  SnapshotRig rig("stalled", {}, 1.5);  // 1.5 s of samples: ~80 pieces, more than in flight
  Daemon d(cavity_name("stalled"), 1, rig.args());
  ASSERT_EQ(status_of(d.cavity)["cavity"], d.cavity);
  std::this_thread::sleep_for(2s);  // the pre-trigger window filled
  const auto r = ctl(d.cavity, {"snapshot"});
  ASSERT_EQ(r.code, 0) << r.out << r.err;
  const auto at = r.out.find(d.cavity + "-");
  ASSERT_NE(at, std::string::npos) << r.out;
  const std::string id = r.out.substr(at, r.out.find(' ', at) - at);
  const std::string original = read_file(rig.dir / "files" / (id + ".h5"));
  ASSERT_GT(original.size(), 70u * gl_msg_MAX_SNAPSHOT_CHUNK) << "too small to fill the writer";

  gl::dds::Participant stalled_p;
  gl::dds::Qos q;
  gl::dds::apply_profile(q.get(), gl::dds::Profile::kSnapshotData, false);
  dds_qset_resource_limits(q.get(), 1, DDS_LENGTH_UNLIMITED, DDS_LENGTH_UNLIMITED);
  gl::dds::Reader<gl_msg_SnapshotData> in_cavity(stalled_p, d.cavity, q);
  gl::dds::Reader<gl_msg_SnapshotData> in_other(
      stalled_p, gl::dds::fetch_partition(d.cavity, "someone-else"), q);
  std::this_thread::sleep_for(500ms);  // discovered

  for (int i = 0; i < 3; ++i) {
    const auto out = rig.dir / ("fetched-" + std::to_string(i) + ".h5");
    const auto t0 = std::chrono::steady_clock::now();
    const auto g = ctl(d.cavity, {"snapshot", "get", id, "--out", out.string()}, 20.0);
    const double took =
        std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
    ASSERT_EQ(g.code, 0) << "fetch " << i << ": " << g.out << g.err;
    EXPECT_EQ(read_file(out), original) << "fetch " << i;
    // Well below the 5 s a stalled reader would hold each piece for (a loaded machine allowed).
    EXPECT_LT(took, 4.5) << "fetch " << i;
  }
}

TEST(Dds, FetchingASnapshotThatIsNotThereIsRejectedWithTheReason) {
  SnapshotRig rig("nosnap");
  Daemon d(cavity_name("nosnap"), 1, rig.args());
  ASSERT_EQ(status_of(d.cavity)["cavity"], d.cavity);
  const auto out = (rig.dir / "x.h5").string();
  const auto missing =
      ctl(d.cavity, {"snapshot", "get", "arm1-19700101T000000.000Z-request", "--out", out});
  EXPECT_EQ(missing.code, 3) << missing.out << missing.err;
  EXPECT_NE(missing.err.find("no snapshot"), std::string::npos) << missing.err;
  const auto bad = ctl(d.cavity, {"snapshot", "get", "../../etc/passwd", "--out", out});
  EXPECT_EQ(bad.code, 3) << bad.out << bad.err;
  EXPECT_NE(bad.err.find("is not a snapshot id"), std::string::npos) << bad.err;
  EXPECT_FALSE(std::filesystem::exists(out));
}

TEST(Dds, SnapshotsOffAreRejectedSayingSo) {
  SnapshotRig rig("snapoff", "snapshots = false\n");
  Daemon d(cavity_name("snapoff"), 1, rig.args());
  ASSERT_EQ(status_of(d.cavity)["cavity"], d.cavity);
  const auto r = ctl(d.cavity, {"snapshot"});
  EXPECT_EQ(r.code, 3) << r.out << r.err;
  EXPECT_NE(r.err.find("snapshots are off"), std::string::npos) << r.err;
}

// Requests in a burst, from clients of their own at once: every one answered with a file of its
// own, none refused or lost.
TEST(Dds, ABurstOfSnapshotRequestsIsAnsweredWithAFileEach) {
  SnapshotRig rig("burst");
  Daemon d(cavity_name("burst"), 1, rig.args());
  ASSERT_EQ(status_of(d.cavity)["cavity"], d.cavity);
  constexpr int kRequests = 20;
  std::vector<std::string> ids(kRequests);
  // The clients first (each its own participant, made one after the other), then the commands
  // from all of them at once.
  std::vector<std::unique_ptr<gl::client::Client>> clients;
  for (int i = 0; i < kRequests; ++i) {
    clients.push_back(std::make_unique<gl::client::Client>(d.cavity));
    ASSERT_TRUE(clients.back()->wait_for_daemon(20s));
  }
  std::vector<std::thread> threads;
  for (int i = 0; i < kRequests; ++i) {
    threads.emplace_back([&, i] {
      try {
        gl::client::CommandSpec spec;
        spec.kind = gl_msg_SNAPSHOT;
        const auto out = clients[i]->send(spec, 20s);
        if (out.exit == gl::client::kOk) {
          ids[i] = out.final->reason.substr(0, out.final->reason.find(' '));
        } else {
          ids[i] = "";
        }
      } catch (const std::exception& e) {
        ids[i] = "";
        std::fprintf(stderr, "client %d: %s\n", i, e.what());
      }
    });
  }
  for (auto& t : threads) t.join();
  std::set<std::string> distinct;
  for (const auto& id : ids) {
    EXPECT_FALSE(id.empty());
    distinct.insert(id);
  }
  EXPECT_EQ(distinct.size(), static_cast<std::size_t>(kRequests));
  for (const auto& id : distinct) {
    EXPECT_TRUE(std::filesystem::exists(rig.dir / "files" / (id + ".h5"))) << id;
  }
  const json list = snapshots_of(d.cavity);
  EXPECT_EQ(list["refused"].get<int>(), 0) << list.dump();
  EXPECT_EQ(list["lost"].get<int>(), 0) << list.dump();
  EXPECT_EQ(list["failed"].get<int>(), 0) << list.dump();
}

// An armed daemon snapshots its attempts by itself: the list shows one with its attempt number.
TEST(Dds, AnArmedDaemonSnapshotsItsAttempts) {
  SnapshotRig rig("snapatt");
  auto args = rig.args();
  args.push_back("--arm");
  Daemon d(cavity_name("snapatt"), 3, args);
  ASSERT_EQ(status_of(d.cavity)["cavity"], d.cavity);
  const auto deadline = std::chrono::steady_clock::now() + 60s;
  std::string found;
  while (found.empty() && std::chrono::steady_clock::now() < deadline) {
    const json list = snapshots_of(d.cavity);
    for (const auto& s : list["snapshots"]) {
      if (s["trigger"] == "attempt") found = s["id"];
    }
    if (found.empty()) std::this_thread::sleep_for(500ms);
  }
  ASSERT_FALSE(found.empty()) << "no attempt snapshot within 60 s";
  EXPECT_NE(found.find("-attempt-a"), std::string::npos) << found;
}
