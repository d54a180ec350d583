// guidelockd's command line over the configuration (--check-config, --backend, --cavity), the
// IDL bounds of the parameter tables, and a set's all-or-nothing application.
#include "daemon/app.hpp"

#include <gtest/gtest.h>
#include <spdlog/sinks/ostream_sink.h>
#include <spdlog/spdlog.h>
#include <unistd.h>

#include <filesystem>
#include <fstream>
#include <memory>
#include <sstream>
#include <string>
#include <string_view>

#include "daemon/dds_bridge.hpp"
#include "idl/dds.hpp"
#include "idl/guidelock.h"
#include "lock/options.hpp"
#include "lock/servo.hpp"
#include "setup/config.hpp"
#include "tests/unit/support/temp_dir.hpp"

namespace gl::daemon {
namespace {

using setup::Config;

const ConfigError* find(const ConfigErrors& errors, std::string_view key) {
  for (const auto& e : errors) {
    if (e.key == key) return &e;
  }
  return nullptr;
}

std::string all(const ConfigErrors& errors) { return join_errors(errors); }

// The files these tests write, in one directory removed at the end of the run.
const gl::testing::TempDir& scratch() {
  static const gl::testing::TempDir dir("daemon-app");
  return dir;
}

std::string write_temp(std::string_view name, std::string_view text) {
  const std::string path = scratch() / name;
  std::ofstream(path) << text;
  return path;
}

TEST(CheckConfig, ExitsZeroForAValidFileAndTwoListingErrors) {
  EXPECT_EQ(check_config(write_temp("gl_ok.toml", "[loop]\nblock_size = 10\n")), 0);
  EXPECT_EQ(check_config(write_temp("gl_bad.toml", "[loop]\nblock_size = -3\n")), 2);
  EXPECT_EQ(check_config(write_temp("gl_syntax.toml", "[loop\n")), 2);
  EXPECT_EQ(check_config("/nonexistent/guidelock.toml"), 2);
}

// What --check-config prints for `text` (and its exit code in `rc`).
std::string checked(std::string_view name, std::string_view text, int& rc) {
  ::testing::internal::CaptureStdout();
  rc = check_config(write_temp(name, text));
  return ::testing::internal::GetCapturedStdout();
}

// The fault is named by its own key, not by the calibration sweep it would break.
TEST(CheckConfig, APassageWindowThatClosesAboveWhereItOpensIsBlamedOnItsKeys) {
  int rc = 0;
  const std::string out =
      checked("gl_window.toml", "[lock]\npassage_threshold = 0.01\npassage_exit = 0.5\n", rc);
  EXPECT_EQ(rc, 2) << out;
  EXPECT_NE(out.find("lock.passage_exit: 0.5 is above passage_threshold 0.01"), std::string::npos)
      << out;
  EXPECT_EQ(out.find("daemon.backend"), std::string::npos) << out;
  EXPECT_EQ(out.find("velocity sweep"), std::string::npos) << out;
}

// A snapshot directory the daemon could not create fails the check (it would fail the start),
// and one that can be created passes and is not left behind.
TEST(CheckConfig, ASnapshotDirectoryThatCannotBeMadeFailsTheCheck) {
  int rc = 0;
  std::string out = checked("gl_proc.toml", "[daemon]\nsnapshot_dir = \"/proc/nope\"\n", rc);
  EXPECT_EQ(rc, 2) << out;
  EXPECT_NE(out.find("daemon.snapshot_dir: /proc/nope cannot be created"), std::string::npos)
      << out;
  const auto fresh = scratch().path / "check" / "snapshots";
  out = checked("gl_fresh.toml", "[daemon]\nsnapshot_dir = \"" + fresh.string() + "\"\n", rc);
  EXPECT_EQ(rc, 0) << out;
  EXPECT_FALSE(std::filesystem::exists(fresh.parent_path()));
  out = checked("gl_off.toml", "[daemon]\nsnapshots = false\nsnapshot_dir = \"/proc/nope\"\n", rc);
  EXPECT_EQ(rc, 0) << out;
}

// A mistyped key or section is told the nearest valid name, and the keys come sorted.
TEST(CheckConfig, AMistypedKeyOrSectionGetsADidYouMean) {
  int rc = 0;
  std::string out = checked("gl_typo.toml", "[daemon]\nsnapshts = true\n", rc);
  EXPECT_EQ(rc, 2) << out;
  EXPECT_NE(out.find("daemon.snapshts: unknown key (at line 2); did you mean snapshots?"),
            std::string::npos)
      << out;
  EXPECT_NE(out.find("(in alphabetical order): ack_history, ack_replay, arm_on_start,"),
            std::string::npos)
      << out;
  out = checked("gl_section.toml", "[lcok]\nratio = 0.1\n", rc);
  EXPECT_NE(out.find("lcok: unknown section (at line 1); did you mean lock?"), std::string::npos)
      << out;
  out = checked("gl_dds.toml", "[dds]\nsecurty = true\n", rc);
  EXPECT_NE(out.find("dds.securty: unknown key; did you mean security?"), std::string::npos) << out;
}

// A key under its former name does not fail the check: the verdict counts it, and the key, its
// new name and its line are listed after it, with the errors or without.
TEST(CheckConfig, ListsFormerKeyNamesAsWarningsBesideTheVerdict) {
  ::testing::internal::CaptureStdout();
  const int ok = check_config(write_temp("gl_former.toml", "[lock]\na_act = 3e-4\n"));
  const std::string ok_out = ::testing::internal::GetCapturedStdout();
  EXPECT_EQ(ok, 0) << ok_out;
  EXPECT_NE(ok_out.find("gl_former.toml: ok, 1 warning(s)\n"), std::string::npos) << ok_out;
  EXPECT_NE(ok_out.find("  warning: lock.a_act: renamed lock.a_act_m_s2 (at line 2)"),
            std::string::npos)
      << ok_out;

  ::testing::internal::CaptureStdout();
  const int bad =
      check_config(write_temp("gl_former_bad.toml", "[lock]\na_act = 3e-4\n[loop]\ncpu = -7\n"));
  const std::string bad_out = ::testing::internal::GetCapturedStdout();
  EXPECT_EQ(bad, 2) << bad_out;
  EXPECT_NE(bad_out.find("gl_former_bad.toml: 1 error(s)\n  loop.cpu: "), std::string::npos)
      << bad_out;
  EXPECT_NE(bad_out.find("  warning: lock.a_act: renamed lock.a_act_m_s2"), std::string::npos)
      << bad_out;
}

// guidelockd itself logs each one when it starts, and runs with the value.
TEST(CheckConfig, TheDaemonLogsAFormerKeyNameAndTakesItsValue) {
  std::ostringstream log;
  // The log captured for the call, the default logger back whatever happens.
  struct Capture {
    std::shared_ptr<spdlog::logger> previous = spdlog::default_logger();
    ~Capture() { spdlog::set_default_logger(previous); }
  } capture;
  spdlog::set_default_logger(std::make_shared<spdlog::logger>(
      "capture", std::make_shared<spdlog::sinks::ostream_sink_st>(log)));
  CliOptions cli;
  cli.config_path = write_temp("gl_former_start.toml", "[daemon]\nstatus_rate = 7\n");
  const Config c = load_daemon_config(cli);
  EXPECT_DOUBLE_EQ(c.daemon.status_rate_hz, 7.0);
  EXPECT_NE(log.str().find("daemon.status_rate: renamed daemon.status_rate_hz"), std::string::npos)
      << log.str();
}

// An unreadable or malformed file: one error keyed by the file, which the message does not
// repeat, with the position in words.
TEST(CheckConfig, NamesTheFileOnceAndThePositionOfASyntaxError) {
  Config c;
  const std::string bad = write_temp("gl_syntax2.toml", "[loop\n");
  ConfigErrors errors = setup::load_config_file(bad, c);
  ASSERT_EQ(errors.size(), 1U);
  EXPECT_EQ(errors[0].key, bad);
  EXPECT_EQ(errors[0].message.rfind("line 1, column 6: ", 0), 0U) << errors[0].message;
  errors = setup::load_config_file("/nonexistent/guidelock.toml", c);
  ASSERT_EQ(errors.size(), 1U);
  EXPECT_EQ(errors[0].message, "cannot open configuration file: No such file or directory");
}

// A directory opens as an empty stream: it must not pass for an empty configuration (which
// --check-config would call valid and --config would run on the defaults).
TEST(CheckConfig, RefusesAPathThatIsNotARegularFile) {
  Config c;
  const std::string dir = ::testing::TempDir();
  ConfigErrors errors = setup::load_config_file(dir, c);
  ASSERT_EQ(errors.size(), 1U);
  EXPECT_EQ(errors[0].message, "cannot open configuration file: a directory, not a regular file");
  EXPECT_EQ(check_config(dir), 2);
  errors = setup::load_config_file("/dev/null", c);
  ASSERT_EQ(errors.size(), 1U);
  EXPECT_EQ(errors[0].message,
            "cannot open configuration file: a special file, not a regular file");
}

// On the dsk backend --check-config does not talk to the bridge, but it must check the servo at
// the latency guidelockd will derive (20 + dac_lead_samples + 1), not at the built-in 21: the
// default 300 Hz servo fails its margins at 81 samples, 150 Hz with a 10 Hz boost meets them.
TEST(CheckConfig, ChecksTheDskServoAtTheLatencyTheDaemonWillDerive) {
  const std::string common =
      "[daemon]\nbackend = \"dsk\"\n[dsk]\ndevice = \"/dev/null\"\n"
      "[lock]\npdh_gain_V_per_m = 1.88e10\ntrans_max_V = 7.99\nactuator_gain_m_s2_per_V = 1.8e-4\n";
  EXPECT_EQ(check_config(write_temp("gl_dsk_300.toml", common)), 2);
  EXPECT_EQ(check_config(write_temp("gl_dsk_150.toml",
                                    common + "[servo]\nugf_hz = 150\nboost_corner_hz = 10\n")),
            0);
  // A latency given in [lock] is checked against the bridge's (20 + 60 + 1 = 81), not trusted.
  const std::string servo150 = "[servo]\nugf_hz = 150\nboost_corner_hz = 10\n";
  EXPECT_EQ(check_config(write_temp("gl_dsk_lat21.toml",
                                    common + "output_latency_samples = 21\n" + servo150)),
            2);
  EXPECT_EQ(check_config(write_temp("gl_dsk_lat81.toml",
                                    common + "output_latency_samples = 81\n" + servo150)),
            0);
}

TEST(DaemonCli, OverridesBackendAndCavityAndRejectsInvalidNames) {
  CliOptions cli;
  cli.cavity = "arm7";
  EXPECT_EQ(load_daemon_config(cli).daemon.cavity, "arm7");
  cli.cavity = "Arm 7";
  EXPECT_THROW(load_daemon_config(cli), ConfigException);
  cli.cavity.reset();
  cli.backend = "nidaq";
  try {
    load_daemon_config(cli);
    FAIL() << "expected a configuration error";
  } catch (const ConfigException& e) {
    ASSERT_EQ(e.errors().size(), 1U);
    EXPECT_EQ(e.errors()[0].key, "--backend");
    EXPECT_NE(e.errors()[0].message.find("sim"), std::string::npos);
  }
}

// A plant set apart from [sim] exists only in the simulator: on the DSK the plant is the hardware.
// A malformed change is reported with the other errors, naming the option.
TEST(DaemonCli, RefusesAPlantOffTheSimBackendAndAMalformedChange) {
  CliOptions cli;
  cli.backend = "dsk";
  cli.plant = {"trans_gain_V_per_W*=0.9"};
  try {
    load_daemon_config(cli);
    FAIL() << "expected a configuration error";
  } catch (const ConfigException& e) {
    const ConfigError* err = find(e.errors(), "--plant");
    ASSERT_NE(err, nullptr) << all(e.errors());
    EXPECT_NE(err->message.find("only for the sim backend, not dsk"), std::string::npos)
        << err->message;
  }
  cli.backend.reset();
  EXPECT_NO_THROW(load_daemon_config(cli));
  cli.plant = {"trans_gain_V_per_W*=0.9", "no_such_key=1"};
  try {
    load_daemon_config(cli);
    FAIL() << "expected a configuration error";
  } catch (const ConfigException& e) {
    ASSERT_EQ(e.errors().size(), 1U) << all(e.errors());
    EXPECT_EQ(e.errors()[0].key, "--plant");
    EXPECT_NE(e.errors()[0].message.find("no_such_key"), std::string::npos)
        << e.errors()[0].message;
    // Keyed --plant once: "--plant: 'no_such_key=1': ...", not "--plant: --plant '...".
    EXPECT_EQ(e.errors()[0].message.rfind("'no_such_key=1': ", 0), 0U) << e.errors()[0].message;
  }
}

// The studies read the same file in free run; guidelockd must not spin an RT core on it.
TEST(DaemonCli, RefusesFreeRunPacingOnTheSimBackend) {
  CliOptions cli;
  cli.config_path = write_temp("gl_freerun.toml", "[loop]\npacing = \"freerun\"\n");
  try {
    load_daemon_config(cli);
    FAIL() << "expected a configuration error";
  } catch (const ConfigException& e) {
    const ConfigError* err = find(e.errors(), "loop.pacing");
    ASSERT_NE(err, nullptr) << all(e.errors());
    EXPECT_NE(err->message.find("guidelockd needs realtime"), std::string::npos) << err->message;
  }
  EXPECT_EQ(check_config(cli.config_path), 2);
}

// A file with a bad [loop] value and unusable DDS Security files gets both errors at once, not
// the security one only after the rest is mended.
TEST(DaemonCli, ReportsSecurityFileErrorsTogetherWithTheOtherErrors) {
  CliOptions cli;
  cli.config_path = write_temp("gl_sec_and_loop.toml",
                               "[loop]\nblock_size = -3\n"
                               "[dds]\nsecurity = true\nsecure_dir = \"/nonexistent/pki\"\n");
  try {
    load_daemon_config(cli);
    FAIL() << "expected a configuration error";
  } catch (const ConfigException& e) {
    EXPECT_NE(find(e.errors(), "loop.block_size"), nullptr) << all(e.errors());
    const auto dds_error = std::find_if(e.errors().begin(), e.errors().end(),
                                        [](const auto& x) { return x.key.rfind("dds.", 0) == 0; });
    ASSERT_NE(dds_error, e.errors().end()) << all(e.errors());
    EXPECT_NE(dds_error->message.find("/nonexistent/pki"), std::string::npos) << dds_error->message;
  }
  EXPECT_EQ(check_config(cli.config_path), 2);
}

// The Parameters topic carries every lock.* and servo.* row, and a Command's settings name them:
// the tables must fit the IDL bounds (a key truncated in DDS could name another parameter).
TEST(DdsTopics, EveryParameterFitsTheParametersAndCommandTopics) {
  const auto lock_rows = lock::controller_params();
  const auto servo_rows = lock::servo_params();
  EXPECT_LE(lock_rows.size() + servo_rows.size(), gl_msg_MAX_PARAMETERS);
  const auto check = [](const auto& rows) {
    for (const auto& p : rows) {
      const std::string_view key = p.key, unit = p.unit;
      EXPECT_LT(key.size(), sizeof(gl_msg_Parameter{}.name)) << key;
      EXPECT_LE(key.size(), gl::dds::kMaxSettingName) << key;
      EXPECT_LT(unit.size(), sizeof(gl_msg_Parameter{}.unit)) << key << " [" << unit << "]";
    }
  };
  check(lock_rows);
  check(servo_rows);
}

}  // namespace
}  // namespace gl::daemon

namespace gl::daemon {
namespace {

// A set applies as a whole or not at all; one that names a parameter twice (under one name or
// with its section prefix) is refused, naming both, and changes nothing. Booleans come as 0/1.
TEST(ApplySettings, RefusesAParameterGivenTwiceAndChangesNothing) {
  lock::ControllerOptions l;
  lock::ServoOptions s;
  const double ratio = l.ratio;
  ConfigErrors e = apply_settings({{"ratio", 0.2}, {"lock.ratio", 0.3}}, l, s);
  ASSERT_EQ(e.size(), 1u);
  EXPECT_EQ(e[0].key, "lock.ratio");
  EXPECT_NE(e[0].message.find("also as 'ratio'"), std::string::npos) << e[0].message;
  EXPECT_EQ(l.ratio, ratio);
  e = apply_settings({{"ratio", 0.2}, {"anti_windup", 0.0}}, l, s);
  EXPECT_TRUE(e.empty()) << join_errors(e);
  EXPECT_EQ(l.ratio, 0.2);
  EXPECT_FALSE(s.anti_windup);
}

}  // namespace
}  // namespace gl::daemon
