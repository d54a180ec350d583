// guidelockd's configuration (daemon/config.hpp): the built-in defaults and the shipped
// systemd/guidelock.toml are valid for the sim backend; every error of a bad file is reported,
// keyed "section.key" with its valid range or values (unknown sections and keys, wrong types,
// string keys); the settings the backend determines are derived unless given, and an explicit
// inconsistent latency is rejected with the value it must have; --check-config's exit status.
#include "daemon/config.hpp"

#include <gtest/gtest.h>

#include <algorithm>
#include <utility>

#include <cstdio>
#include <filesystem>
#include <fstream>
#include <string>
#include <string_view>
#include <vector>

#include "config/toml_config.hpp"
#include "daemon/app.hpp"
#include "daemon/dds_bridge.hpp"
#include "daemon/options.hpp"
#include "idl/guidelock.h"
#include "idl/security.hpp"
#include "lock/options.hpp"
#include "lock/servo.hpp"
#include "rt/dsk/dsk_backend.hpp"
#include "rt/factory.hpp"
#include "rt/options.hpp"
#include "sim/cavity_options.hpp"

namespace gl::daemon {
namespace {

const ConfigError* find(const ConfigErrors& errors, std::string_view key) {
  for (const auto& e : errors) {
    if (e.key == key) return &e;
  }
  return nullptr;
}

std::string all(const ConfigErrors& errors) { return join_errors(errors); }

// Loads, builds the backend, derives and validates: what --check-config does.
ConfigErrors check(DaemonConfig& c) {
  rt::BackendOptions bo;
  bo.sim = c.sim;
  auto backend = rt::make_backend(c.daemon.backend, bo);
  backend->configure(c.loop.block_size);
  derive_from_backend(c, *backend);
  return validate_config(c, backend->info());
}

ConfigErrors load(std::string_view text, DaemonConfig& c) {
  ConfigErrors errors;
  load_config(config::parse_string(text), c, errors);
  return errors;
}

std::string write_temp(std::string_view name, std::string_view text) {
  const auto path = std::filesystem::temp_directory_path() / name;
  std::ofstream(path) << text;
  return path.string();
}

TEST(DaemonConfig, BuiltInDefaultsAreValidForTheSimBackend) {
  DaemonConfig c;
  const ConfigErrors errors = check(c);
  EXPECT_TRUE(errors.empty()) << all(errors);
  EXPECT_EQ(c.lock.output_latency_samples, 21);
}

TEST(DaemonConfig, TheShippedConfigurationIsValid) {
  DaemonConfig c;
  ConfigErrors errors = load_config_file(GL_SOURCE_DIR "/systemd/guidelock.toml", c);
  ASSERT_TRUE(errors.empty()) << all(errors);
  errors = check(c);
  EXPECT_TRUE(errors.empty()) << all(errors);
  EXPECT_EQ(c.daemon.backend, "sim");
}

// The shipped file says it lists every key with its unit and range: check that it does, each in
// its own section (sample_rate_hz is in both [lock] and [sim]), so a new option cannot be left
// out of it. Sections and keys shown commented out ("# [dsk]", "# key = ...") count.
TEST(DaemonConfig, TheShippedConfigurationListsEveryKey) {
  std::ifstream in(GL_SOURCE_DIR "/systemd/guidelock.toml");
  ASSERT_TRUE(in.good());
  std::vector<std::pair<std::string, std::string>> listed;  // (section, key)
  std::string section;
  for (std::string line; std::getline(in, line);) {
    std::string_view v = line;
    if (v.starts_with("# ")) v.remove_prefix(2);
    if (v.starts_with("[") && v.find(']') != std::string_view::npos) {
      section = std::string(v.substr(1, v.find(']') - 1));
      continue;
    }
    const auto eq = v.find(" =");
    if (eq == std::string_view::npos || eq == 0 || v.find(' ') < eq) continue;
    listed.emplace_back(section, std::string(v.substr(0, eq)));
  }
  const auto check = [&](std::string_view sec, std::string_view key) {
    const bool found = std::find(listed.begin(), listed.end(),
                                 std::pair<std::string, std::string>(sec, key)) != listed.end();
    EXPECT_TRUE(found) << "[" << sec << "] " << key;
  };
  const auto check_table = [&](std::string_view sec, const auto& table) {
    for (const auto& p : table) check(sec, p.key);
  };
  check_table("daemon", daemon_params());
  check_table("daemon", daemon_string_params());
  check_table("loop", rt::loop_params());
  check_table("loop", loop_string_params());
  check_table("lock", lock::controller_params());
  check_table("servo", lock::servo_params());
  check_table("sim", sim::cavity_params());
  check_table("dsk", rt::dsk_params());
  check_table("dsk", dsk_string_params());
  check("dds", "security");
  check("dds", "secure_dir");
  for (const auto& r : dds::kSecurityFileRoles) check("dds", r.key);
}

// Its header says absent keys keep the values it lists: so every value it sets is the built-in
// default (a differing one would make the installed daemon a different cavity or loop than the
// one documented and tested).
TEST(DaemonConfig, TheShippedConfigurationSetsTheBuiltInDefaults) {
  DaemonConfig shipped;
  ASSERT_TRUE(load_config_file(GL_SOURCE_DIR "/systemd/guidelock.toml", shipped).empty());
  const DaemonConfig defaults;
  const auto same = [](std::string_view sec, const auto& a, const auto& b, const auto& table) {
    for (const auto& p : table) {
      EXPECT_EQ(get_param(a, p), get_param(b, p)) << "[" << sec << "] " << p.key;
    }
  };
  const auto same_strings = [](std::string_view sec, const auto& a, const auto& b,
                               const auto& table) {
    for (const auto& p : table) EXPECT_EQ(p.get(a), p.get(b)) << "[" << sec << "] " << p.key;
  };
  same("daemon", shipped.daemon, defaults.daemon, daemon_params());
  same_strings("daemon", shipped.daemon, defaults.daemon, daemon_string_params());
  same("loop", shipped.loop, defaults.loop, rt::loop_params());
  same_strings("loop", shipped.loop, defaults.loop, loop_string_params());
  same("lock", shipped.lock, defaults.lock, lock::controller_params());
  same("servo", shipped.servo, defaults.servo, lock::servo_params());
  same("sim", shipped.sim, defaults.sim, sim::cavity_params());
  same("dsk", shipped.dsk, defaults.dsk, rt::dsk_params());
  same_strings("dsk", shipped.dsk, defaults.dsk, dsk_string_params());
}

TEST(DaemonConfig, ReportsEveryErrorKeyedBySectionAndKeyWithItsValidRange) {
  DaemonConfig c;
  const ConfigErrors errors = load(R"(
[daemon]
cavity = "ARM 1"
backend = 3
[loop]
block_size = 0
pacing = "fast"
colour = "blue"
[lock]
ratio = 2.0
[servo]
ugf_hz = "high"
[bogus]
x = 1
)",
                                   c);
  for (const char* key : {"daemon.cavity", "daemon.backend", "loop.block_size", "loop.pacing",
                          "loop.colour", "lock.ratio", "servo.ugf_hz", "bogus"}) {
    EXPECT_NE(find(errors, key), nullptr) << key << " missing in: " << all(errors);
  }
  ASSERT_NE(find(errors, "loop.block_size"), nullptr);
  EXPECT_NE(find(errors, "loop.block_size")->message.find("valid range [1, 4096]"),
            std::string::npos);
  ASSERT_NE(find(errors, "loop.pacing"), nullptr);
  EXPECT_NE(find(errors, "loop.pacing")->message.find("realtime or freerun"), std::string::npos);
  ASSERT_NE(find(errors, "loop.colour"), nullptr);
  EXPECT_NE(find(errors, "loop.colour")->message.find("pacing"), std::string::npos)
      << "the valid keys listed include the string keys";
}

TEST(DaemonConfig, AcceptsStringKeysAndAppliesThem) {
  DaemonConfig c;
  const ConfigErrors errors = load(R"(
[daemon]
cavity = "arm2"
strategy = "guided1"
arm_on_start = true
[loop]
pacing = "freerun"
block_size = 40
)",
                                   c);
  ASSERT_TRUE(errors.empty()) << all(errors);
  EXPECT_EQ(c.daemon.cavity, "arm2");
  EXPECT_EQ(c.daemon.strategy, lock::Strategy::kGuided1);
  EXPECT_TRUE(c.daemon.arm_on_start);
  EXPECT_EQ(c.loop.pacing, rt::Pacing::kFreeRun);
  EXPECT_EQ(c.loop.block_size, 40);
}

TEST(DaemonConfig, DerivesTheOutputLatencyFromTheBlockSizeUnlessGiven) {
  DaemonConfig c;
  ASSERT_TRUE(load("[loop]\nblock_size = 10\n", c).empty());
  const ConfigErrors errors = check(c);
  EXPECT_TRUE(errors.empty()) << all(errors);
  EXPECT_EQ(c.lock.output_latency_samples, 11);
}

TEST(DaemonConfig, RejectsAnExplicitLatencyThatDoesNotMatchTheLoopNamingTheRequiredValue) {
  DaemonConfig c;
  ASSERT_TRUE(load("[loop]\nblock_size = 40\n[lock]\noutput_latency_samples = 21\n", c).empty());
  const ConfigErrors errors = check(c);
  const ConfigError* e = find(errors, "lock.output_latency_samples");
  ASSERT_NE(e, nullptr) << all(errors);
  EXPECT_NE(e->message.find("must be 41"), std::string::npos) << e->message;
}

TEST(DaemonConfig, TakesTheSimulatedCavitysCalibrationUnlessGiven) {
  DaemonConfig c;
  ASSERT_TRUE(load("[lock]\ntrans_max = 5.0\n", c).empty());
  ASSERT_TRUE(check(c).empty());
  EXPECT_DOUBLE_EQ(c.lock.trans_max_V, 5.0);
  EXPECT_GT(c.lock.pdh_gain_V_per_m, 1e10);  // the cavity's analytic H, not the 1e10 default
}

TEST(CheckConfig, ExitsZeroForAValidFileAndTwoListingErrors) {
  EXPECT_EQ(check_config(write_temp("gl_ok.toml", "[loop]\nblock_size = 10\n")), 0);
  EXPECT_EQ(check_config(write_temp("gl_bad.toml", "[loop]\nblock_size = -3\n")), 2);
  EXPECT_EQ(check_config(write_temp("gl_syntax.toml", "[loop\n")), 2);
  EXPECT_EQ(check_config("/nonexistent/guidelock.toml"), 2);
}

// An unreadable or malformed file: one error keyed by the file, which the message does not
// repeat, with the position in words.
TEST(CheckConfig, NamesTheFileOnceAndThePositionOfASyntaxError) {
  DaemonConfig c;
  const std::string bad = write_temp("gl_syntax2.toml", "[loop\n");
  ConfigErrors errors = load_config_file(bad, c);
  ASSERT_EQ(errors.size(), 1U);
  EXPECT_EQ(errors[0].key, bad);
  EXPECT_EQ(errors[0].message.rfind("line 1, column 6: ", 0), 0U) << errors[0].message;
  errors = load_config_file("/nonexistent/guidelock.toml", c);
  ASSERT_EQ(errors.size(), 1U);
  EXPECT_EQ(errors[0].message, "cannot open configuration file: No such file or directory");
}

// A directory opens as an empty stream: it must not pass for an empty configuration (which
// --check-config would call valid and --config would run on the defaults).
TEST(CheckConfig, RefusesAPathThatIsNotARegularFile) {
  DaemonConfig c;
  const std::string dir = ::testing::TempDir();
  ConfigErrors errors = load_config_file(dir, c);
  ASSERT_EQ(errors.size(), 1U);
  EXPECT_EQ(errors[0].message, "cannot open configuration file: a directory, not a regular file");
  EXPECT_EQ(check_config(dir), 2);
  errors = load_config_file("/dev/null", c);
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
      "[lock]\npdh_gain = 1.88e10\ntrans_max = 7.99\nactuator_gain = 1.8e-4\n";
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
