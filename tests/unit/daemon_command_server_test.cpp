// The command server without DDS: Commands as the topic would deliver them, the loop's rings and
// the ack writer replaced by recorders. What reaches the loop, what is answered and with which
// reason, and what is remembered.
#include "daemon/command_server.hpp"

#include <fmt/format.h>
#include <gtest/gtest.h>

#include <cmath>
#include <deque>
#include <memory>
#include <string>
#include <vector>

#include "idl/commands.hpp"
#include "rt/backend.hpp"
#include "rt/factory.hpp"
#include "setup/config.hpp"
#include "setup/pipeline.hpp"

namespace gl::daemon {
namespace {

// The configuration guidelockd runs with on the simulated backend, derived and prepared once.
struct Running {
  setup::Config config;
  lock::ControllerConfig controller;
  rt::BackendInfo backend;
};

const Running& running() {
  static const Running r = [] {
    Running out;
    setup::Built b = setup::build(out.config);
    out.config = b.config;
    out.controller = b.controller;
    out.backend = b.info;
    return out;
  }();
  return r;
}

// The same configuration with room for 4 clients of 8 commands each, to see the bounds act.
const setup::Config& small_tables() {
  static const setup::Config c = [] {
    setup::Config out = running().config;
    out.daemon.max_clients = 4;
    out.daemon.duplicate_window = 8;
    return out;
  }();
  return c;
}

// A Command with its strings kept alive by the test.
struct Cmd {
  std::string cavity = "arm1", client = "ctl-1", strategy, mode, snapshot;
  std::vector<std::string> names;
  std::vector<gl_msg_Setting> settings;
  gl_msg_Command c{};

  explicit Cmd(gl_msg_CommandKind kind, std::uint64_t correlation = 1) {
    c.kind = kind;
    c.correlation = correlation;
    c.ratio = std::nan("");
  }
  Cmd& set(const std::string& name, double value) {
    names.push_back(name);
    settings.push_back({nullptr, value});
    return *this;
  }
  const gl_msg_Command& get() {
    c.cavity = cavity.data();
    c.client = client.data();
    c.strategy = strategy.data();
    c.mode = mode.data();
    c.snapshot = snapshot.data();
    for (std::size_t i = 0; i < settings.size(); ++i) settings[i].name = names[i].data();
    const auto n = static_cast<std::uint32_t>(settings.size());
    c.settings = {n, n, settings.data(), false};
    return c;
  }
};

class CommandServerTest : public ::testing::Test {
 protected:
  CommandServerTest()
      : server_(small_tables(), running().controller, running().backend,
                {[this] { return status_; },
                 [this](const rt::Command& c) {
                   if (queue_full_) return false;
                   pushed_.push_back(c);
                   return true;
                 },
                 [this](rt::CommandResult& r) {
                   if (results_.empty()) return false;
                   r = results_.front();
                   results_.pop_front();
                   return true;
                 },
                 [this](const Ack& a) { acks_.push_back(a); }}) {}

  void handle(Cmd& cmd, dds::WireFinding wire = {}) { server_.handle(cmd.get(), wire); }

  // The loop's answer to the last command pushed.
  void loop_answers(lock::CommandStatus status = lock::CommandStatus::kOk) {
    ASSERT_FALSE(pushed_.empty());
    rt::CommandResult r;
    r.id = pushed_.back().id;
    r.kind = pushed_.back().kind;
    r.status = status;
    r.state = lock::State::kIdle;
    r.config_revision = pushed_.back().kind == rt::CommandKind::kApplyConfig
                            ? pushed_.back().config.revision
                            : running().controller.revision;
    results_.push_back(r);
    server_.poll();
  }

  rt::LoopStatus status_{};
  bool queue_full_ = false;
  std::vector<rt::Command> pushed_;
  std::deque<rt::CommandResult> results_;
  std::vector<Ack> acks_;
  CommandServer server_;
};

// The command table (CommandServer::rows) and the kinds' names (idl/commands.hpp) have one row
// for every enumerator of CommandKind, and the loop's kinds each have a name.
TEST(CommandTable, EveryKindOfTheIdlHasOneRowInBothTables) {
  constexpr int kKinds = gl_msg_FORGET_TRACKED + 1;  // the IDL's last enumerator
  ASSERT_EQ(CommandServer::rows().size(), static_cast<std::size_t>(kKinds));
  ASSERT_EQ(dds::kCommandKinds.size(), static_cast<std::size_t>(kKinds));
  for (int k = 0; k < kKinds; ++k) {
    const auto kind = static_cast<gl_msg_CommandKind>(k);
    const CommandServer::Row* row = CommandServer::row(kind);
    ASSERT_NE(row, nullptr) << k;
    EXPECT_EQ(row->kind, kind);
    EXPECT_NE(row->handler, nullptr);
    const dds::CommandKindInfo* info = dds::find_command(kind);
    ASSERT_NE(info, nullptr) << k;
    EXPECT_EQ(dds::find_command(info->name), info);
    EXPECT_FALSE(info->help.empty());
    // A refusal names the kind as the clients do and the state it was refused in.
    if (!row->not_applicable.empty()) {
      EXPECT_EQ(row->not_applicable.substr(0, info->name.size()), info->name) << info->name;
      EXPECT_NE(row->not_applicable.find("{state}"), std::string_view::npos) << info->name;
    }
  }
  EXPECT_EQ(CommandServer::row(static_cast<gl_msg_CommandKind>(kKinds)), nullptr);
  EXPECT_EQ(dds::command_enumerators(),
            "ARM, DISARM, ABORT, SET_PARAMETERS, RESET_FAULT, RELEASE, SNAPSHOT, FETCH_SNAPSHOT, "
            "FORGET_TRACKED");
  // What the loop executes has a loop kind; what the snapshot threads answer has none.
  EXPECT_FALSE(CommandServer::row(gl_msg_SNAPSHOT)->rt_kind);
  EXPECT_EQ(CommandServer::row(gl_msg_RELEASE)->rt_kind, rt::CommandKind::kRelease);
}

TEST_F(CommandServerTest, AnArmIsQueuedAcceptedAndCompletedWhenTheLoopHasDoneIt) {
  Cmd arm(gl_msg_ARM);
  arm.strategy = "guided2";
  arm.mode = "decel";
  arm.c.ratio_given = true;
  arm.c.ratio = 0.3;
  handle(arm);
  ASSERT_EQ(pushed_.size(), 1U);
  EXPECT_EQ(pushed_[0].kind, rt::CommandKind::kArm);
  EXPECT_EQ(pushed_[0].strategy, lock::Strategy::kGuided2);
  EXPECT_EQ(pushed_[0].mode, lock::Mode::kDecel);
  EXPECT_EQ(pushed_[0].ratio, 0.3);
  ASSERT_EQ(acks_.size(), 1U);
  EXPECT_EQ(acks_[0].status, gl_msg_ACCEPTED);
  EXPECT_EQ(acks_[0].client, "ctl-1");
  EXPECT_TRUE(server_.waiting());
  loop_answers();
  ASSERT_EQ(acks_.size(), 2U);
  EXPECT_EQ(acks_[1].status, gl_msg_COMPLETED);
  EXPECT_FALSE(server_.waiting());
}

TEST_F(CommandServerTest, AnArmWithoutRatioTakesTheOneInForceAndBadValuesAreRefusedNamingTheValid) {
  Cmd arm(gl_msg_ARM, 1);
  handle(arm);
  ASSERT_EQ(pushed_.size(), 1U);
  EXPECT_EQ(pushed_[0].strategy, lock::Strategy::kModel);  // the defaults: model, lock
  EXPECT_EQ(pushed_[0].ratio, running().controller.options.ratio);
  // A Command as another vendor's generated type starts it, zero throughout: ratio 0.0 is not
  // given, so it is not D = 0.
  Cmd zeroed(gl_msg_ARM, 7);
  zeroed.c.ratio = 0.0;
  handle(zeroed);
  ASSERT_EQ(pushed_.size(), 2U);
  EXPECT_EQ(pushed_[1].ratio, running().controller.options.ratio);
  EXPECT_NE(pushed_[1].ratio, 0.0);
  pushed_.pop_back();

  Cmd bad(gl_msg_ARM, 2);
  bad.strategy = "guided3";
  handle(bad);
  ASSERT_EQ(acks_.back().status, gl_msg_REJECTED);
  EXPECT_EQ(acks_.back().reason,
            "strategy \"guided3\" is not valid; valid: none, guided1, guided2, model");
  // A value that reads like a valid one shows what it is: quoted.
  Cmd padded(gl_msg_ARM, 5);
  padded.strategy = "guided2 ";
  handle(padded);
  EXPECT_EQ(acks_.back().reason,
            "strategy \"guided2 \" is not valid; valid: none, guided1, guided2, model");
  Cmd bad_mode(gl_msg_ARM, 6);
  bad_mode.mode = "lock\n";
  handle(bad_mode);
  EXPECT_EQ(acks_.back().reason, "mode \"lock\\x0a\" is not valid; valid: lock, decel");
  Cmd ratio(gl_msg_ARM, 3);
  ratio.c.ratio_given = true;
  ratio.c.ratio = 1.5;
  handle(ratio);
  EXPECT_EQ(acks_.back().reason,
            "ratio: 1.5 is out of range; valid range [0, 1] (or ratio_given false for the "
            "daemon's default, " +
                fmt::format("{:g}", running().controller.options.ratio) + ")");
  Cmd decel(gl_msg_ARM, 4);
  decel.strategy = "none";
  decel.mode = "decel";
  handle(decel);
  EXPECT_NE(acks_.back().reason.find("mode decel needs a guided strategy"), std::string::npos);
  EXPECT_EQ(pushed_.size(), 1U);  // none of the three reached the loop
}

TEST_F(CommandServerTest, ARepeatedCommandIsAnsweredAgainWithItsAnswerAndNotExecutedAgain) {
  Cmd arm(gl_msg_ARM, 7);
  handle(arm);
  loop_answers();
  handle(arm);  // the same (client, correlation): a client's resend
  EXPECT_EQ(pushed_.size(), 1U);
  ASSERT_EQ(acks_.size(), 3U);
  EXPECT_EQ(acks_[2].status, gl_msg_COMPLETED);
  EXPECT_EQ(acks_[2].correlation, 7U);
  // Another client's command with the same correlation is its own.
  Cmd other(gl_msg_ARM, 7);
  other.client = "ctl-2";
  handle(other);
  EXPECT_EQ(pushed_.size(), 2U);
}

TEST_F(CommandServerTest, WhatCannotBeAnsweredIsNeitherExecutedNorAnswered) {
  Cmd elsewhere(gl_msg_ARM);
  elsewhere.cavity = "arm2";
  handle(elsewhere);
  Cmd anonymous(gl_msg_ARM);
  anonymous.client = "";
  handle(anonymous);
  Cmd nul(gl_msg_ARM);
  handle(nul, {dds::WireCheck::kNul, "client"});
  Cmd malformed(gl_msg_ARM);
  handle(malformed, {dds::WireCheck::kMalformed, ""});
  EXPECT_TRUE(pushed_.empty());
  EXPECT_TRUE(acks_.empty());
  EXPECT_EQ(server_.commands_unanswerable(), 4U);
  EXPECT_EQ(server_.commands_received(), 4U);
}

TEST_F(CommandServerTest, ANulInsideAnotherStringIsRefusedAndAnExpiredCommandIsNotExecuted) {
  Cmd nul(gl_msg_ARM, 1);
  handle(nul, {dds::WireCheck::kNul, "strategy"});
  ASSERT_EQ(acks_.size(), 1U);
  EXPECT_EQ(acks_[0].reason, "strategy has a NUL byte inside it; nothing was done");
  Cmd late(gl_msg_DISARM, 2);
  late.c.valid_until_ns = 1;  // 1970
  handle(late);
  ASSERT_EQ(acks_.size(), 2U);
  EXPECT_EQ(acks_[1].status, gl_msg_REJECTED);
  EXPECT_EQ(acks_[1].reason.rfind("expired: taken ", 0), 0U) << acks_[1].reason;
  EXPECT_TRUE(pushed_.empty());
}

TEST_F(CommandServerTest, AFullCommandQueueAndTheLoopsRefusalAreSaidInWords) {
  queue_full_ = true;
  Cmd arm(gl_msg_ARM, 1);
  handle(arm);
  EXPECT_EQ(acks_.back().reason, "the control loop's command queue is full; try again");
  queue_full_ = false;
  Cmd release(gl_msg_RELEASE, 2);
  handle(release);
  loop_answers(lock::CommandStatus::kNotApplicable);
  EXPECT_EQ(acks_.back().status, gl_msg_REJECTED);
  EXPECT_EQ(acks_.back().reason, "release: not locked (state idle); valid only when locked");
}

TEST_F(CommandServerTest, ASetIsCheckedAsAWholeAndOnlyAValidOneReachesTheLoop) {
  const std::uint32_t revision = running().controller.revision;
  Cmd set(gl_msg_SET_PARAMETERS, 1);
  set.set("ratio", 0.2).set("servo.anti_windup", 0.0);
  handle(set);
  ASSERT_EQ(pushed_.size(), 1U);
  EXPECT_EQ(pushed_[0].kind, rt::CommandKind::kApplyConfig);
  EXPECT_EQ(pushed_[0].config.options.ratio, 0.2);
  EXPECT_FALSE(pushed_[0].config.servo.options.anti_windup);
  EXPECT_EQ(pushed_[0].config.revision, revision + 1);
  // Until the loop has applied it, the set in force is the old one.
  EXPECT_EQ(server_.parameters().lock.ratio, running().controller.options.ratio);
  loop_answers();
  EXPECT_EQ(acks_.back().status, gl_msg_COMPLETED);
  const ParameterSet in_force = server_.parameters(true);
  EXPECT_EQ(in_force.lock.ratio, 0.2);
  EXPECT_EQ(in_force.revision, revision + 1);
  EXPECT_EQ(in_force.sources.at("ratio"), "set");
  EXPECT_EQ(in_force.sources.at("anti_windup"), "set");
  EXPECT_EQ(in_force.sources.at("a_act_m_s2"), "default");
  EXPECT_FALSE(server_.parameters_changed());

  // A mistyped key and a value out of range: both named, nothing applied.
  Cmd bad(gl_msg_SET_PARAMETERS, 2);
  bad.set("ratoi", 0.3).set("a_act_m_s2", -1.0);
  handle(bad);
  EXPECT_EQ(pushed_.size(), 1U);
  EXPECT_EQ(acks_.back().status, gl_msg_REJECTED);
  EXPECT_NE(acks_.back().reason.find("\"ratoi\": unknown parameter; did you mean ratio?"),
            std::string::npos)
      << acks_.back().reason;
  EXPECT_NE(acks_.back().reason.find("a_act_m_s2: "), std::string::npos) << acks_.back().reason;
  EXPECT_EQ(server_.parameters().lock.ratio, 0.2);
  // An empty key is named as one, not as nothing.
  Cmd empty(gl_msg_SET_PARAMETERS, 31);
  empty.set("", 0.3);
  handle(empty);
  EXPECT_EQ(acks_.back().status, gl_msg_REJECTED);
  EXPECT_NE(acks_.back().reason.find("nothing was changed: \"\": unknown parameter"),
            std::string::npos)
      << acks_.back().reason;

  // A key under the name it had before it took its unit: told the new name, nothing applied.
  Cmd former(gl_msg_SET_PARAMETERS, 4);
  former.set("ratio", 0.3).set("lock.a_act", 3e-4);
  handle(former);
  EXPECT_EQ(pushed_.size(), 1U);
  EXPECT_EQ(acks_.back().status, gl_msg_REJECTED);
  EXPECT_NE(acks_.back().reason.find("lock.a_act: renamed lock.a_act_m_s2"), std::string::npos)
      << acks_.back().reason;
  EXPECT_EQ(server_.parameters().lock.ratio, 0.2);
  // Given bare, as `set` and `params` show the keys, it is told the new name bare.
  Cmd bare(gl_msg_SET_PARAMETERS, 5);
  bare.set("a_act", 3e-4);
  handle(bare);
  EXPECT_NE(acks_.back().reason.find("a_act: renamed a_act_m_s2: keys"), std::string::npos)
      << acks_.back().reason;
  EXPECT_EQ(acks_.back().reason.find("lock."), std::string::npos) << acks_.back().reason;

  // The values in force: completed at once, nothing disturbed.
  Cmd same(gl_msg_SET_PARAMETERS, 3);
  same.set("ratio", 0.2);
  handle(same);
  EXPECT_EQ(pushed_.size(), 1U);
  EXPECT_EQ(acks_.back().status, gl_msg_COMPLETED);
  EXPECT_EQ(acks_.back().reason, "nothing to change: every value given is the one in force");
}

// A set whose servo cannot be designed: refused under the key that decides it.
TEST_F(CommandServerTest, ASetWhoseServoCannotBeDesignedIsRefusedNamingTheKey) {
  Cmd set(gl_msg_SET_PARAMETERS, 1);
  set.set("ugf_hz", 2000.0).set("rolloff_hz", 0.0);
  handle(set);
  EXPECT_TRUE(pushed_.empty());
  EXPECT_EQ(acks_.back().status, gl_msg_REJECTED);
  EXPECT_EQ(acks_.back().reason.rfind("nothing was changed: servo.phase_margin_deg: 40 deg at "
                                      "ugf_hz = 2000 Hz needs ",
                                      0),
            0U)
      << acks_.back().reason;
}

TEST_F(CommandServerTest, ASecondSetWaitsForTheFirstAndIsRefusedWhenTheLoopNeverAppliesIt) {
  Cmd first(gl_msg_SET_PARAMETERS, 1);
  first.set("ratio", 0.2);
  handle(first);
  ASSERT_EQ(pushed_.size(), 1U);
  Cmd second(gl_msg_SET_PARAMETERS, 2);
  second.set("ratio", 0.25);
  handle(second);  // the loop never answers the first
  EXPECT_EQ(pushed_.size(), 1U);
  EXPECT_EQ(acks_.back().status, gl_msg_REJECTED);
  EXPECT_NE(acks_.back().reason.find("the previous parameter set was not applied within 200 ms"),
            std::string::npos);
}

TEST_F(CommandServerTest, SnapshotsOffAreRefusedAndARequestIsAnsweredWhenItsFileIsWritten) {
  Cmd snap(gl_msg_SNAPSHOT, 1);
  handle(snap);
  EXPECT_EQ(acks_.back().reason,
            "snapshot: snapshots are off on this daemon ([daemon] "
            "snapshots = false)");
  std::vector<std::uint64_t> requested;
  CommandServer::Snapshots desk;
  desk.request = [&](std::uint64_t tag) -> std::optional<std::string> {
    requested.push_back(tag);
    return std::nullopt;
  };
  desk.find = [](const std::string& id) { return id == "s1" ? std::string("/x/s1.h5") : ""; };
  desk.fetch = [](const CommandServer::Requester&, const std::string&,
                  const std::string&) -> std::optional<std::string> { return "busy"; };
  server_.attach_snapshots(desk);
  Cmd snap2(gl_msg_SNAPSHOT, 2);
  handle(snap2);
  ASSERT_EQ(requested.size(), 1U);
  EXPECT_EQ(acks_.back().status, gl_msg_ACCEPTED);
  server_.answer_later(requested[0], {}, true, "s1 written");
  server_.poll();
  EXPECT_EQ(acks_.back().status, gl_msg_COMPLETED);
  EXPECT_EQ(acks_.back().correlation, 2U);
  EXPECT_EQ(acks_.back().reason, "s1 written");
  Cmd fetch(gl_msg_FETCH_SNAPSHOT, 3);
  fetch.snapshot = "nope";
  handle(fetch);
  EXPECT_NE(acks_.back().reason.find("fetch_snapshot: no snapshot nope"), std::string::npos);
  Cmd fetch2(gl_msg_FETCH_SNAPSHOT, 4);
  fetch2.snapshot = "s1";
  handle(fetch2);
  EXPECT_EQ(acks_.back().reason, "busy");
  EXPECT_TRUE(pushed_.empty());  // none of these is the loop's business
}

// What a client makes the server remember is bounded: 4 clients, 8 commands each here.
TEST_F(CommandServerTest, TheLeastRecentlyHeardFromClientIsForgottenFirst) {
  for (int i = 0; i < 5; ++i) {
    Cmd c(gl_msg_DISARM, 1);
    c.client = "ctl-" + std::to_string(i);
    handle(c);
    loop_answers();
  }
  Cmd first_again(gl_msg_DISARM, 1);
  first_again.client = "ctl-0";  // forgotten: executed again
  handle(first_again);
  EXPECT_EQ(pushed_.size(), 6U);
  Cmd recent(gl_msg_DISARM, 1);
  recent.client = "ctl-4";  // remembered: answered, not executed
  handle(recent);
  EXPECT_EQ(pushed_.size(), 6U);
}

}  // namespace
}  // namespace gl::daemon
