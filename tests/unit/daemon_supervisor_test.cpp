// The non-RT side (daemon/supervisor.hpp, daemon/notify.hpp), playing systemd in-process: the
// notification datagrams reach $NOTIFY_SOCKET; READY=1 is sent only after the configured number
// of good blocks; WATCHDOG=1 pings are sent at half the watchdog timeout while the RT heartbeat
// advances and withheld once it stalls (time injected, no sleeping); attempt records are drained
// and formatted.
#include "daemon/dds_bridge.hpp"
#include "daemon/supervisor.hpp"

#include <sys/socket.h>
#include <sys/un.h>
#include <unistd.h>

#include <gtest/gtest.h>

#include <cstdlib>
#include <filesystem>
#include <memory>
#include <string>
#include <vector>

#include "tests/unit/support/rt_test_backends.hpp"
#include "tests/unit/support/temp_dir.hpp"

namespace gl::daemon {
namespace {

using namespace std::chrono_literals;

// A unix datagram socket standing in for systemd's notification socket.
class FakeSystemd {
 public:
  explicit FakeSystemd(const std::string& watchdog_usec) {
    path_ = dir_ / "notify.sock";
    ::unlink(path_.c_str());
    fd_ = ::socket(AF_UNIX, SOCK_DGRAM | SOCK_NONBLOCK, 0);
    sockaddr_un a{};
    a.sun_family = AF_UNIX;
    std::snprintf(a.sun_path, sizeof(a.sun_path), "%s", path_.c_str());
    EXPECT_EQ(::bind(fd_, reinterpret_cast<sockaddr*>(&a), sizeof(a)), 0);
    ::setenv("NOTIFY_SOCKET", path_.c_str(), 1);
    ::setenv("WATCHDOG_USEC", watchdog_usec.c_str(), 1);
    ::unsetenv("WATCHDOG_PID");
  }
  ~FakeSystemd() {
    ::unsetenv("NOTIFY_SOCKET");
    ::unsetenv("WATCHDOG_USEC");
    ::close(fd_);
    ::unlink(path_.c_str());
  }
  std::vector<std::string> received() {
    std::vector<std::string> out;
    char buf[512];
    for (;;) {
      const ssize_t n = ::recv(fd_, buf, sizeof(buf), 0);
      if (n <= 0) break;
      out.emplace_back(buf, static_cast<std::size_t>(n));
    }
    return out;
  }

 private:
  gl::testing::TempDir dir_{"notify"};
  std::string path_;
  int fd_ = -1;
};

int count_prefix(const std::vector<std::string>& msgs, std::string_view prefix) {
  int n = 0;
  for (const auto& m : msgs) n += m.rfind(prefix, 0) == 0 ? 1 : 0;
  return n;
}

struct Rig {
  rt::testing::ScriptedBackend backend;
  std::unique_ptr<rt::Loop> loop;
  Rig() {
    backend.record_writes = false;
    rt::LoopOptions o;
    o.telemetry_decimation = 0;
    loop = std::make_unique<rt::Loop>(o, lock::prepare({}, {}), backend);
  }
};

TEST(Notifier, SendsDatagramsToTheNotifySocketAndReadsTheWatchdogTimeout) {
  FakeSystemd systemd("200000");
  const Notifier n = Notifier::from_environment();
  ASSERT_TRUE(n.enabled());
  ASSERT_TRUE(n.watchdog_timeout().has_value());
  EXPECT_EQ(n.watchdog_timeout()->count(), 200000);
  EXPECT_TRUE(n.send("READY=1"));
  const auto msgs = systemd.received();
  ASSERT_EQ(msgs.size(), 1U);
  EXPECT_EQ(msgs[0], "READY=1");
}

TEST(Notifier, IsANoOpWithoutNotifySocket) {
  ::unsetenv("NOTIFY_SOCKET");
  const Notifier n = Notifier::from_environment();
  EXPECT_FALSE(n.enabled());
  EXPECT_TRUE(n.send("READY=1"));
}

TEST(Supervisor, SendsReadyOnlyAfterTheConfiguredNumberOfGoodBlocks) {
  FakeSystemd systemd("1000000");
  const Notifier n = Notifier::from_environment();
  Rig rig;
  SupervisorOptions so;
  so.ready_cycles = 50;
  so.status_interval_s = 0.0;
  Supervisor sup(*rig.loop, n, so);
  rig.loop->run_blocks(49);
  sup.poll(Supervisor::Clock::now());
  EXPECT_FALSE(sup.ready());
  EXPECT_EQ(count_prefix(systemd.received(), "READY=1"), 0);
  rig.loop->run_blocks(1);
  sup.poll(Supervisor::Clock::now());
  EXPECT_TRUE(sup.ready());
  EXPECT_EQ(count_prefix(systemd.received(), "READY=1"), 1);
}

TEST(Supervisor, PingsTheWatchdogOnlyWhileTheHeartbeatAdvances) {
  FakeSystemd systemd("100000");  // 100 ms: a ping every 50 ms
  const Notifier n = Notifier::from_environment();
  Rig rig;
  SupervisorOptions so;
  so.heartbeat_timeout_s = 0.2;
  so.status_interval_s = 0.0;
  Supervisor sup(*rig.loop, n, so);
  auto t = Supervisor::Clock::now();
  // 500 ms with the heartbeat advancing every 10 ms: about 10 pings.
  for (int i = 0; i < 50; ++i) {
    rig.loop->run_blocks(1);
    sup.poll(t);
    t += 10ms;
  }
  const int alive_pings = count_prefix(systemd.received(), "WATCHDOG=1");
  EXPECT_GE(alive_pings, 9);
  EXPECT_LE(alive_pings, 11);
  // The heartbeat stops: pings continue only until the heartbeat timeout, then stop.
  for (int i = 0; i < 100; ++i) {
    sup.poll(t);
    t += 10ms;
  }
  const int stalled_pings = count_prefix(systemd.received(), "WATCHDOG=1");
  EXPECT_LE(stalled_pings, 4);  // within the first 200 ms of the stall
  // And resume when it advances again.
  for (int i = 0; i < 20; ++i) {
    rig.loop->run_blocks(1);
    sup.poll(t);
    t += 10ms;
  }
  EXPECT_GE(count_prefix(systemd.received(), "WATCHDOG=1"), 3);
}

TEST(Supervisor, DrainsAttemptRecordsAndFormatsThemWithOutcomeAndReason) {
  lock::AttemptRecord r;
  r.attempt = 3;
  r.outcome = lock::Outcome::kAborted;
  r.reason = lock::AbortReason::kSpeedTooHigh;
  r.v1_m_s = 12.5e-6;
  const std::string line = format_record("arm1", r);
  EXPECT_NE(line.find("[arm1] attempt 3"), std::string::npos) << line;
  EXPECT_NE(line.find(std::string(lock::to_string(lock::AbortReason::kSpeedTooHigh))),
            std::string::npos)
      << line;
  EXPECT_NE(line.find("v1=12.500 um/s"), std::string::npos) << line;
  EXPECT_NE(line.find("tau1=- ms"), std::string::npos) << line;
}

// What `systemctl status guidelockd` shows: the fault loudly, the lock with its attempt, the
// acquisition with its attempt count (not the state of every sample), idle, a stalled loop.
TEST(Supervisor, ServiceStatusNamesTheFaultTheLockAndTheAcquisition) {
  rt::LoopStatus s;
  s.state = lock::State::kFault;
  s.fault = lock::FaultCode::kOutputNotFinite;
  EXPECT_EQ(service_status("arm1", s, nullptr, false),
            "cavity arm1: FAULT " + std::string(lock::to_string(s.fault)) +
                ": output held at zero until `guidelockctl reset`");
  lock::AttemptRecord r;
  r.attempt = 4;
  r.strategy = lock::Strategy::kModel;
  r.t_start_s = 10.0;
  r.t_end_s = 10.3;
  s.state = lock::State::kLocked;
  s.armed = true;
  EXPECT_EQ(service_status("arm1", s, &r, false),
            "cavity arm1: locked (attempt 4, 0.30 s from its first passage), model");
  s.state = lock::State::kPulse1;
  s.counters.attempts = 5;
  const std::string acquiring = service_status("arm1", s, &r, false);
  EXPECT_EQ(acquiring, "cavity arm1: acquiring (model, lock), 5 attempts so far");
  s.state = lock::State::kPulse2;  // another state of the same attempt: the same text
  EXPECT_EQ(service_status("arm1", s, &r, false), acquiring);
  s.armed = false;
  s.state = lock::State::kIdle;
  s.counters.locks = 2;
  s.counters.lock_losses = 1;
  EXPECT_EQ(service_status("arm1", s, nullptr, false),
            "cavity arm1: idle, not armed (2 locks, 1 lock losses)");
  EXPECT_NE(service_status("arm1", s, nullptr, true).find("RT LOOP STALLED"), std::string::npos);
}

// A peer's strings reach the log as one line each: a newline in a host name forges no line.
TEST(Supervisor, PeerStringsAreMadePrintableForTheLog) {
  EXPECT_EQ(printable("vm"), "vm");
  EXPECT_EQ(printable("vm\n2026-12-17 [info] FORGED"), "vm\\x0a2026-12-17 [info] FORGED");
  EXPECT_EQ(printable(std::string("a\0b", 3)), "a\\x00b");
  EXPECT_EQ(printable("C:\\x"), "C:\\\\x") << "a backslash cannot fake an escape";
  EXPECT_EQ(printable("\x1b[2J"), "\\x1b[2J");
  EXPECT_EQ(printable(""), "\"\"");
  EXPECT_EQ(printable(std::string(100, 'x'), 10), std::string(10, 'x') + " (and 90 more bytes)");
}

}  // namespace
}  // namespace gl::daemon
