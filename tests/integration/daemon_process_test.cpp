// guidelockd as a process, with this test playing systemd: its own NOTIFY_SOCKET (a unix
// datagram socket in a temporary directory) and WATCHDOG_USEC. Covers READY=1 after start-up,
// WATCHDOG=1 pings while the RT loop runs and their end when the loop is stalled through the
// hidden test hook (--test-stall-after), STOPPING=1 and a clean exit on SIGTERM after the output
// ramp, and --check-config's report and exit status.
#include <fcntl.h>
#include <poll.h>
#include <signal.h>
#include <spawn.h>
#include <sys/socket.h>
#include <sys/un.h>
#include <sys/wait.h>
#include <unistd.h>

#include <gtest/gtest.h>
#include <nlohmann/json.hpp>

#include <chrono>
#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <sstream>
#include <string>
#include <vector>

#include "tests/unit/support/temp_dir.hpp"

extern char** environ;

namespace {

namespace fs = std::filesystem;
using Clock = std::chrono::steady_clock;

constexpr const char* kDaemon = GUIDELOCKD_PATH;
constexpr const char* kShippedConfig = GL_SOURCE_DIR "/systemd/guidelock.toml";

std::string slurp(const fs::path& p) {
  std::ifstream in(p);
  std::stringstream s;
  s << in.rdbuf();
  return s.str();
}

using gl::testing::TempDir;

struct Message {
  double t_s;  // since spawn
  std::string text;
};

// systemd's side of sd_notify.
class NotifySocket {
 public:
  explicit NotifySocket(const fs::path& path) : path_(path.string()) {
    fd_ = ::socket(AF_UNIX, SOCK_DGRAM, 0);
    sockaddr_un a{};
    a.sun_family = AF_UNIX;
    std::snprintf(a.sun_path, sizeof(a.sun_path), "%s", path_.c_str());
    EXPECT_EQ(::bind(fd_, reinterpret_cast<sockaddr*>(&a), sizeof(a)), 0);
  }
  ~NotifySocket() { ::close(fd_); }
  const std::string& path() const { return path_; }

  // Every message until `until`, stamped relative to `t0`.
  void collect(Clock::time_point t0, Clock::time_point until, std::vector<Message>& out) {
    char buf[1024];
    for (;;) {
      const auto left = std::chrono::duration_cast<std::chrono::milliseconds>(until - Clock::now());
      if (left.count() <= 0) return;
      pollfd p{fd_, POLLIN, 0};
      if (::poll(&p, 1, static_cast<int>(left.count())) <= 0) continue;
      const ssize_t n = ::recv(fd_, buf, sizeof(buf), 0);
      if (n <= 0) continue;
      out.push_back({std::chrono::duration<double>(Clock::now() - t0).count(),
                     std::string(buf, static_cast<std::size_t>(n))});
    }
  }

 private:
  std::string path_;
  int fd_ = -1;
};

// guidelockd with extra environment, stdout and stderr to files.
struct Daemon {
  pid_t pid = -1;
  fs::path out, err;
  Clock::time_point started;
  // A cavity of its own: ctest runs these tests in parallel, and a second daemon for a cavity
  // already served on the domain refuses to start.
  std::string cavity;

  Daemon(const std::vector<std::string>& given, const std::vector<std::string>& env,
         const fs::path& dir) {
    static int counter = 0;
    cavity = "p" + std::to_string(::getpid()) + "-" + std::to_string(counter++);
    std::vector<std::string> args{"--cavity", cavity};
    args.insert(args.end(), given.begin(), given.end());
    out = dir / "stdout.txt";
    err = dir / "stderr.txt";
    std::vector<std::string> envs(env);
    for (char** e = environ; *e != nullptr; ++e) {
      const std::string s(*e);
      if (s.rfind("NOTIFY_SOCKET=", 0) != 0 && s.rfind("WATCHDOG_", 0) != 0) envs.push_back(s);
    }
    std::vector<char*> argv{const_cast<char*>(kDaemon)};
    for (const auto& a : args) argv.push_back(const_cast<char*>(a.c_str()));
    argv.push_back(nullptr);
    std::vector<char*> envp;
    for (auto& e : envs) envp.push_back(e.data());
    envp.push_back(nullptr);
    posix_spawn_file_actions_t fa;
    posix_spawn_file_actions_init(&fa);
    posix_spawn_file_actions_addopen(&fa, 1, out.c_str(), O_WRONLY | O_CREAT | O_TRUNC, 0644);
    posix_spawn_file_actions_addopen(&fa, 2, err.c_str(), O_WRONLY | O_CREAT | O_TRUNC, 0644);
    started = Clock::now();
    EXPECT_EQ(posix_spawn(&pid, kDaemon, &fa, nullptr, argv.data(), envp.data()), 0);
    posix_spawn_file_actions_destroy(&fa);
  }
  // Exit status, or -1 when killed by a signal.
  int wait() {
    int status = 0;
    ::waitpid(pid, &status, 0);
    pid = -1;
    return WIFEXITED(status) ? WEXITSTATUS(status) : -1;
  }
  ~Daemon() {
    if (pid > 0) {
      ::kill(pid, SIGKILL);
      ::waitpid(pid, nullptr, 0);
    }
  }
};

int count(const std::vector<Message>& m, std::string_view prefix, double from_s, double to_s) {
  int n = 0;
  for (const auto& x : m) {
    if (x.text.find(prefix) != std::string::npos && x.t_s >= from_s && x.t_s < to_s) ++n;
  }
  return n;
}

double first(const std::vector<Message>& m, std::string_view prefix) {
  for (const auto& x : m) {
    if (x.text.find(prefix) != std::string::npos) return x.t_s;
  }
  return -1.0;
}

TEST(Guidelockd, PlaysSystemdReadyThenWatchdogPingsThatStopWhenTheRtLoopStalls) {
  TempDir dir;
  NotifySocket sock(dir.path / "notify.sock");
  // The windows are wide enough for a busy machine, where the (normal-priority) supervisor
  // thread that pings shares the CPUs with everything else: start-up (the estimator's
  // calibration) well before the stall, pings every 0.2 s (half of WATCHDOG_USEC) for several
  // seconds, of which a few are asked for, and a second of margin after the stall's detection.
  constexpr double kStallAfter = 6.0;  // [s] after the supervisor starts
  // The windows below count from the process's start: no peer check (it listens 1.5 s for
  // another daemon of the cavity before anything starts; there is none here).
  const fs::path cfg = dir.path / "no-peer-check.toml";
  std::ofstream(cfg) << "[daemon]\npeer_check_s = 0\n";
  Daemon d({"--config", cfg.string(), "--test-stall-after", std::to_string(kStallAfter)},
           {"NOTIFY_SOCKET=" + sock.path(), "WATCHDOG_USEC=400000"}, dir.path);
  std::vector<Message> msgs;
  sock.collect(d.started, d.started + std::chrono::milliseconds(9500), msgs);
  ::kill(d.pid, SIGTERM);
  sock.collect(d.started, Clock::now() + std::chrono::milliseconds(800), msgs);
  const int status = d.wait();
  const std::string log = slurp(d.err);

  const double ready = first(msgs, "READY=1");
  ASSERT_GE(ready, 0.0) << "no READY=1; daemon log:\n" << log;
  ASSERT_LT(ready, kStallAfter - 1.0) << log;
  // Pings while the loop runs (some 20 on an idle machine) ...
  EXPECT_GE(count(msgs, "WATCHDOG=1", ready, kStallAfter), 3) << log;
  // ... and none once the heartbeat has been still for heartbeat_timeout_s (0.25 s), until stop.
  // The stall starts kStallAfter after the supervisor starts, which is after start-up and
  // before READY: counted from READY the window surely lies after the stall was detected.
  EXPECT_EQ(count(msgs, "WATCHDOG=1", ready + kStallAfter + 1.0, 1e9), 0) << log;
  EXPECT_GE(first(msgs, "STOPPING=1"), 9.5) << log;
  EXPECT_EQ(status, 0) << log;
  EXPECT_NE(log.find("withholding watchdog pings"), std::string::npos) << log;
}

// systemd hears every change of the service's state, not only the one sent with READY: armed at
// start, the daemon reports its acquisition and then its lock.
TEST(Guidelockd, SendsTheServiceStatusToSystemdOnEveryChange) {
  TempDir dir;
  NotifySocket sock(dir.path / "notify.sock");
  Daemon d({"--arm"}, {"NOTIFY_SOCKET=" + sock.path()}, dir.path);
  std::vector<Message> msgs;
  const auto give_up = d.started + std::chrono::seconds(60);  // a slow, busy machine
  const std::string prefix = "STATUS=cavity " + d.cavity + ": ";
  while (first(msgs, prefix + "locked (attempt ") < 0.0 && Clock::now() < give_up)
    sock.collect(d.started, Clock::now() + std::chrono::milliseconds(500), msgs);
  ::kill(d.pid, SIGTERM);
  EXPECT_EQ(d.wait(), 0);
  const std::string log = slurp(d.err);
  const double ready = first(msgs, "READY=1");
  ASSERT_GE(ready, 0.0) << log;
  EXPECT_GE(first(msgs, prefix + "acquiring (model, lock)"), ready) << log;
  EXPECT_GT(first(msgs, prefix + "locked (attempt "), ready) << log;
}

// SIGTERM (systemctl stop), and SIGHUP and SIGQUIT too (a closed terminal, ^\): each stops the
// daemon with the output ramped to zero, never kills it with the actuator driven.
TEST(Guidelockd, StopsCleanlyOnSigtermSighupAndSigquitWithTheOutputRampedToZero) {
  for (const int sig : {SIGTERM, SIGHUP, SIGQUIT}) {
    TempDir dir;
    NotifySocket sock(dir.path / "notify.sock");
    Daemon d({"--arm"}, {"NOTIFY_SOCKET=" + sock.path()}, dir.path);
    std::vector<Message> msgs;
    const auto give_up = d.started + std::chrono::seconds(30);  // a slow, busy machine
    while (first(msgs, "READY=1") < 0.0 && Clock::now() < give_up)
      sock.collect(d.started, Clock::now() + std::chrono::milliseconds(200), msgs);
    ASSERT_GE(first(msgs, "READY=1"), 0.0) << slurp(d.err);
    ::kill(d.pid, sig);
    EXPECT_EQ(d.wait(), 0) << "signal " << sig;
    const std::string log = slurp(d.err);
    EXPECT_NE(log.find("command arm (id 1): ok"), std::string::npos) << log;
    EXPECT_NE(log.find("output ramped to zero"), std::string::npos) << "signal " << sig << log;
    EXPECT_NE(log.find("RT loop stopped"), std::string::npos) << log;
  }
}

// An unknown GUIDELOCK_LOG_LEVEL must not silence the log (spdlog maps it to "off"): the
// configuration error is still printed, with a warning naming the valid levels.
TEST(Guidelockd, AnUnknownLogLevelIsReportedAndErrorsStillPrinted) {
  TempDir dir;
  Daemon d({"--config", (dir.path / "missing.toml").string()}, {"GUIDELOCK_LOG_LEVEL=INFO"},
           dir.path);
  EXPECT_EQ(d.wait(), 1);
  const std::string log = slurp(d.err);
  EXPECT_NE(log.find("GUIDELOCK_LOG_LEVEL=\"INFO\" is not a level"), std::string::npos) << log;
  EXPECT_NE(log.find("missing.toml"), std::string::npos) << log;
}

// Under journald (JOURNAL_STREAM names the stderr stream) every line carries the journal's
// priority prefix, so `journalctl -p err` finds the errors; a JOURNAL_STREAM that names another
// stream (stderr redirected) leaves the plain, timestamped lines.
TEST(Guidelockd, LogsWithJournalPrioritiesWhenStderrIsTheJournal) {
  TempDir dir;
  const fs::path err = dir.path / "stderr.txt";
  std::ofstream(err).flush();
  struct stat st {};
  ASSERT_EQ(::stat(err.c_str(), &st), 0);
  const std::string stream =
      "JOURNAL_STREAM=" + std::to_string(st.st_dev) + ":" + std::to_string(st.st_ino);
  Daemon d({"--config", (dir.path / "missing.toml").string()}, {stream}, dir.path);
  EXPECT_EQ(d.wait(), 1);
  const std::string log = slurp(d.err);
  // The start-up line names the build (info, <6>); a configuration that cannot be read is
  // critical (LOG_CRIT, <2>); every line has a prefix.
  EXPECT_EQ(log.rfind("<6>[info] guidelockd ", 0), 0u) << log;
  EXPECT_NE(log.find(" starting (pid "), std::string::npos) << log;
  EXPECT_NE(log.find("\n<2>[critical] configuration has 1 error(s)"), std::string::npos) << log;
  std::istringstream lines(log);
  for (std::string line; std::getline(lines, line);) {
    EXPECT_TRUE(line.size() > 3 && line[0] == '<' && line[2] == '>') << line;
  }
  Daemon other({"--config", (dir.path / "missing.toml").string()}, {"JOURNAL_STREAM=1:2"},
               dir.path);
  EXPECT_EQ(other.wait(), 1);
  const std::string plain = slurp(other.err);
  EXPECT_EQ(plain.find("<2>"), std::string::npos) << plain;
  EXPECT_NE(plain.find("[critical] configuration has 1 error(s)"), std::string::npos) << plain;
}

// The latency test exercises the snapshot thread, but its snapshots must not land among the
// daemon's (its snapshot_max_files would push the real ones out) nor stay anywhere.
TEST(Guidelockd, TheLatencyTestLeavesNoSnapshotInTheDaemonsDirectoryOrElsewhere) {
  TempDir dir;
  const fs::path cfg = dir.path / "latency.toml";
  std::ofstream(cfg) << "[daemon]\nsnapshot_dir = \"" << dir.path.string() << "\"\n";
  Daemon d({"--latency-test", "1.5", "--json", "--config", cfg.string()}, {}, dir.path);
  ASSERT_EQ(d.wait(), 0) << slurp(d.err);
  const std::string out = slurp(d.out);
  const auto j = nlohmann::json::parse(out.substr(out.find('{')));
  ASSERT_TRUE(j["snapshots"].is_object()) << out;
  EXPECT_GE(j["snapshots"]["taken"].get<int>(), 1) << out;  // the thread did work
  const std::string used = j["snapshots"]["directory"].get<std::string>();
  EXPECT_NE(fs::path(used), dir.path);
  EXPECT_FALSE(fs::exists(used)) << used;
  int files = 0;
  for (const auto& e : fs::directory_iterator(dir.path)) {
    files += e.path().extension() == ".h5" || e.path().filename().string().front() == '.';
  }
  EXPECT_EQ(files, 0);
}

TEST(Guidelockd, CheckConfigPrintsEveryErrorWithKeyAndRangeAndExitsTwo) {
  TempDir dir;
  const fs::path bad = dir.path / "bad.toml";
  std::ofstream(bad) << "[loop]\nblock_size = 0\npacing = \"fast\"\n[lock]\nratio = 3\n";
  Daemon d({"--check-config", bad.string()}, {}, dir.path);
  EXPECT_EQ(d.wait(), 2);
  const std::string out = slurp(d.out);
  EXPECT_NE(out.find("loop.block_size: 0 is out of range; valid range [1, 4096]"),
            std::string::npos)
      << out;
  EXPECT_NE(out.find("loop.pacing"), std::string::npos) << out;
  EXPECT_NE(out.find("lock.ratio"), std::string::npos) << out;
  EXPECT_NE(out.find("3 error(s)"), std::string::npos) << out;
}

TEST(Guidelockd, CheckConfigAcceptsTheShippedConfiguration) {
  TempDir dir;
  Daemon d({"--check-config", kShippedConfig}, {}, dir.path);
  EXPECT_EQ(d.wait(), 0) << slurp(d.out);
}

// A directory is no configuration: refused by name with the reason, for --check-config and for
// --config alike (it used to pass as an empty file and run on the defaults).
TEST(Guidelockd, RefusesADirectoryAsItsConfiguration) {
  TempDir dir;
  Daemon check({"--check-config", dir.path.string()}, {}, dir.path);
  EXPECT_EQ(check.wait(), 2);
  const std::string out = slurp(check.out) + slurp(check.err);
  EXPECT_NE(out.find("a directory, not a regular file"), std::string::npos) << out;
  Daemon run({"--config", dir.path.string()}, {}, dir.path);
  EXPECT_NE(run.wait(), 0);
  const std::string err = slurp(run.out) + slurp(run.err);
  EXPECT_NE(err.find("a directory, not a regular file"), std::string::npos) << err;
}

TEST(Guidelockd, ExitsTwoOnAUsageError) {
  TempDir dir;
  Daemon d({"--no-such-option"}, {}, dir.path);
  EXPECT_EQ(d.wait(), 2);
}

TEST(Guidelockd, RefusesAnUnknownBackendAtStartUpWithANonZeroExit) {
  TempDir dir;
  Daemon d({"--backend", "nidaq"}, {}, dir.path);
  EXPECT_EQ(d.wait(), 1);
  EXPECT_NE(slurp(d.err).find("valid values: sim"), std::string::npos) << slurp(d.err);
}

}  // namespace
