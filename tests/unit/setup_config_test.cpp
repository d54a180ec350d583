// guidelockd's configuration (setup/config.hpp): the built-in defaults and the shipped
// systemd/guidelock.toml are valid for the sim backend; every error of a bad file is reported,
// keyed "section.key" with its valid range or values (unknown sections and keys, wrong types,
// string keys); the settings the backend determines are derived unless given, and an explicit
// inconsistent latency is rejected with the value it must have; --check-config's exit status.
#include "setup/config.hpp"
#include "setup/pipeline.hpp"

#include <gtest/gtest.h>

#include <algorithm>
#include <utility>

#include <cstdio>
#include <fstream>
#include <string>
#include <string_view>
#include <vector>

#include "idl/guidelock.h"
#include "idl/security.hpp"
#include "lock/options.hpp"
#include "lock/servo.hpp"
#include "params/toml_loader.hpp"
#include "rt/dsk/dsk_backend.hpp"
#include "rt/factory.hpp"
#include "rt/options.hpp"
#include "setup/options.hpp"
#include "sim/cavity_options.hpp"

namespace gl::setup {
namespace {

const ConfigError* find(const ConfigErrors& errors, std::string_view key) {
  for (const auto& e : errors) {
    if (e.key == key) return &e;
  }
  return nullptr;
}

std::string all(const ConfigErrors& errors) { return join_errors(errors); }

// Loads, builds the backend, derives and validates: what --check-config does.
ConfigErrors check_in_place(Config& c) {
  rt::BackendOptions bo;
  bo.sim = c.sim;
  auto backend = rt::make_backend(c.daemon.backend, bo);
  backend->configure(c.loop.block_size);
  derive_from_backend(c, *backend);
  return validate_config(c, backend->info());
}

ConfigErrors load(std::string_view text, Config& c) {
  ConfigErrors errors;
  load_config(params::parse_string(text), c, errors);
  return errors;
}

TEST(Config, BuiltInDefaultsAreValidForTheSimBackend) {
  Config c;
  const ConfigErrors errors = check_in_place(c);
  EXPECT_TRUE(errors.empty()) << all(errors);
  EXPECT_EQ(c.lock.output_latency_samples, 21);
}

TEST(Config, TheShippedConfigurationIsValid) {
  Config c;
  ConfigErrors errors = load_config_file(GL_SOURCE_DIR "/systemd/guidelock.toml", c);
  ASSERT_TRUE(errors.empty()) << all(errors);
  EXPECT_TRUE(c.warnings.empty()) << "the shipped file uses a former key name: " << all(c.warnings);
  errors = check_in_place(c);
  EXPECT_TRUE(errors.empty()) << all(errors);
  EXPECT_EQ(c.daemon.backend, "sim");
}

// The shipped file says it lists every key with its unit and range: check that it does, each in
// its own section (sample_rate_hz is in both [lock] and [sim]), so a new option cannot be left
// out of it. Sections and keys shown commented out ("# [dsk]", "# key = ...") count.
TEST(Config, TheShippedConfigurationListsEveryKey) {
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
  check_table("loop", rt::loop_params());
  check_table("lock", lock::controller_params());
  check_table("servo", lock::servo_params());
  check_table("sim", sim::cavity_params());
  check_table("dsk", rt::dsk_params());
  check("dds", "security");
  check("dds", "secure_dir");
  for (const auto& r : dds::kSecurityFileRoles) check("dds", r.key);
}

// Its header says absent keys keep the values it lists: so every value it sets is the built-in
// default (a differing one would make the installed daemon a different cavity or loop than the
// one documented and tested).
TEST(Config, TheShippedConfigurationSetsTheBuiltInDefaults) {
  Config shipped;
  ASSERT_TRUE(load_config_file(GL_SOURCE_DIR "/systemd/guidelock.toml", shipped).empty());
  const Config defaults;
  // Value by value, numbers and texts alike.
  const auto same = [](std::string_view sec, const auto& a, const auto& b, const auto& table) {
    for (const auto& p : table) {
      if (is_text(p)) {
        EXPECT_EQ(get_text(a, p), get_text(b, p)) << "[" << sec << "] " << p.key;
      } else {
        EXPECT_EQ(get_param(a, p), get_param(b, p)) << "[" << sec << "] " << p.key;
      }
    }
  };
  same("daemon", shipped.daemon, defaults.daemon, daemon_params());
  same("loop", shipped.loop, defaults.loop, rt::loop_params());
  same("lock", shipped.lock, defaults.lock, lock::controller_params());
  same("servo", shipped.servo, defaults.servo, lock::servo_params());
  same("sim", shipped.sim, defaults.sim, sim::cavity_params());
  same("dsk", shipped.dsk, defaults.dsk, rt::dsk_params());
}

TEST(Config, ReportsEveryErrorKeyedBySectionAndKeyWithItsValidRange) {
  Config c;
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

TEST(Config, AcceptsStringKeysAndAppliesThem) {
  Config c;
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

TEST(Config, DerivesTheOutputLatencyFromTheBlockSizeUnlessGiven) {
  Config c;
  ASSERT_TRUE(load("[loop]\nblock_size = 10\n", c).empty());
  const ConfigErrors errors = check_in_place(c);
  EXPECT_TRUE(errors.empty()) << all(errors);
  EXPECT_EQ(c.lock.output_latency_samples, 11);
}

TEST(Config, RejectsAnExplicitLatencyThatDoesNotMatchTheLoopNamingTheRequiredValue) {
  Config c;
  ASSERT_TRUE(load("[loop]\nblock_size = 40\n[lock]\noutput_latency_samples = 21\n", c).empty());
  const ConfigErrors errors = check_in_place(c);
  const ConfigError* e = find(errors, "lock.output_latency_samples");
  ASSERT_NE(e, nullptr) << all(errors);
  EXPECT_NE(e->message.find("must be 41"), std::string::npos) << e->message;
}

TEST(Config, TakesTheSimulatedCavitysCalibrationUnlessGiven) {
  Config c;
  ASSERT_TRUE(load("[lock]\ntrans_max_V = 5.0\n", c).empty());
  ASSERT_TRUE(check_in_place(c).empty());
  EXPECT_DOUBLE_EQ(c.lock.trans_max_V, 5.0);
  EXPECT_GT(c.lock.pdh_gain_V_per_m, 1e10);  // the cavity's analytic H, not the 1e10 default
  // How each value filled in was found, for Parameters' sources; the file's and the defaults'
  // are not there.
  const auto source = [&](std::string_view key) {
    const auto s = c.lock_sources.find(key);
    return s == c.lock_sources.end() ? std::string("-") : s->second;
  };
  EXPECT_EQ(source("sample_rate_hz"), "derived");
  EXPECT_EQ(source("pdh_gain_V_per_m"), "derived");
  EXPECT_EQ(source("pendulum_q"), "derived");
  EXPECT_EQ(source("gamma"), "calibrated");
  EXPECT_EQ(source("crossing_lag_slope_s"), "calibrated");
  EXPECT_EQ(source("curve2_t_hi"), "calibrated");
  EXPECT_EQ(source("velocity_error"), "calibrated");
  EXPECT_EQ(source("trans_max_V"), "-");  // the file's
  EXPECT_EQ(source("ratio"), "-");        // the default
}

// A curve of which the file gives one key is the file's, whole: none of it is fitted.
TEST(Config, ACurveTheFileGivesAKeyOfIsNotFitted) {
  Config c;
  ASSERT_TRUE(load("[lock]\ncurve1_c0 = 0.5\ncurve1_t_lo = -4\ncurve1_t_hi = 0.4\n", c).empty());
  ASSERT_TRUE(check_in_place(c).empty());
  EXPECT_EQ(c.lock.curve1_c1, 0.0);
  EXPECT_EQ(c.lock_sources.count("curve1_c1"), 0u);
  EXPECT_EQ(c.lock_sources.at("curve2_c1"), "calibrated");
}

// A file written before the keys took their units still configures the same daemon: each
// former name is read as its key (and counts as given, so the derivation keeps the file's
// value), with one warning naming the new key.
TEST(Config, AFileWithFormerKeyNamesLoadsWithAWarningPerKeyAndKeepsItsValues) {
  Config c;
  const ConfigErrors errors =
      load("[lock]\ntrans_max = 5.0\na_act = 3e-4\n[daemon]\npeer_check = 0\n", c);
  ASSERT_TRUE(errors.empty()) << all(errors);
  ASSERT_EQ(c.warnings.size(), 3u) << all(c.warnings);
  EXPECT_EQ(c.warnings[0].key, "daemon.peer_check");
  EXPECT_NE(c.warnings[0].message.find("renamed daemon.peer_check_s"), std::string::npos);
  EXPECT_NE(find(c.warnings, "lock.trans_max"), nullptr) << all(c.warnings);
  EXPECT_NE(find(c.warnings, "lock.a_act"), nullptr) << all(c.warnings);
  EXPECT_TRUE(c.lock_key_given("trans_max_V"));
  ASSERT_TRUE(check_in_place(c).empty());
  EXPECT_DOUBLE_EQ(c.lock.trans_max_V, 5.0);  // not the simulated cavity's
  EXPECT_DOUBLE_EQ(c.lock.a_act_m_s2, 3e-4);
  EXPECT_DOUBLE_EQ(c.daemon.peer_check_s, 0.0);
}

// Asking whether a key that is no row was given would always answer no, and let the
// derivation overwrite what the file set: a programming error, thrown as one.
TEST(Config, AskingForAKeyThatIsNoRowThrows) {
  const Config c;
  EXPECT_THROW((void)c.lock_key_given("trans_max"), std::logic_error);
  EXPECT_FALSE(c.lock_key_given("trans_max_V"));
}

// A servo design that the ranges allow but the loop's latency does not: reported under the key
// that decides it, as every other error is, not as one "servo" sentence.
TEST(Config, AServoDesignThatFailsIsReportedUnderTheKeyThatDecidesIt) {
  Config c;
  ASSERT_TRUE(load("[servo]\nugf_hz = 2000\nrolloff_hz = 0\n", c).empty());
  const ConfigErrors errors =
      check_in_place(c);  // 2 kHz needs more phase lead than two stages give
  ASSERT_EQ(errors.size(), 1U) << all(errors);
  EXPECT_EQ(errors[0].key, "servo.phase_margin_deg") << all(errors);
  EXPECT_EQ(errors[0].message.rfind("40 deg at ugf_hz = 2000 Hz needs ", 0), 0U) << all(errors);
}

// The steps after the file throw the same structured errors: the cavity and a backend here, the
// loop in rt_loop_test.cpp (RtLoop's refusal of a DAC limit beyond the backend's full scale).
TEST(Config, EverySetupStepThrowsItsErrorsKeyedAsTheFileKeysThem) {
  sim::CavityOptions bad_sim;
  bad_sim.finesse = 0.5;
  try {
    rt::BackendOptions bo;
    bo.sim = bad_sim;
    (void)rt::make_backend("sim", bo);
    FAIL() << "expected ConfigException";
  } catch (const ConfigException& e) {
    ASSERT_FALSE(e.errors().empty());
    EXPECT_EQ(e.errors()[0].key, "sim.finesse") << e.what();
  }
  rt::BackendOptions bo;
  auto backend = rt::make_backend("sim", bo);
  try {
    backend->configure(0);
    FAIL() << "expected ConfigException";
  } catch (const ConfigException& e) {
    ASSERT_EQ(e.errors().size(), 1U);
    EXPECT_EQ(e.errors()[0].key, "loop.block_size") << e.what();
  }
}

// A [sim] value the sim backend copies into [lock] is one physical quantity: every value [sim]
// accepts, [lock] accepts too, so that a plant the simulator runs never fails as the
// controller's key ([sim] pendulum_q = 0.5 once failed as "lock.pendulum_q").
TEST(Config, TheValuesCopiedFromSimHaveOneRangeInBothTables) {
  ASSERT_FALSE(copied_from_sim().empty());
  for (const SimToLock& k : copied_from_sim()) {
    const auto* from = find_row(sim::cavity_params(), k.sim_key);
    const auto* to = find_row(lock::controller_params(), k.lock_key);
    ASSERT_NE(from, nullptr) << k.sim_key;
    ASSERT_NE(to, nullptr) << k.lock_key;
    EXPECT_GE(from->min, to->min) << k.sim_key << " -> " << k.lock_key;
    EXPECT_LE(from->max, to->max) << k.sim_key << " -> " << k.lock_key;
    EXPECT_EQ(from->unit, to->unit) << k.sim_key;
  }
  // Each end of [sim]'s range passes as a whole configuration, blamed on nothing.
  for (const SimToLock& k : copied_from_sim()) {
    const auto* from = find_row(sim::cavity_params(), k.sim_key);
    for (const double v : {from->min, from->max}) {
      Config c;
      c.sim.*k.sim = v;
      const ConfigErrors errors = setup::check(c);
      EXPECT_EQ(find(errors, "lock." + std::string(k.lock_key)), nullptr)
          << k.sim_key << " = " << v << ": " << all(errors);
    }
  }
}

TEST(Pipeline, BuildsWithTheSourceOfEveryKeyAndRefusesWhole) {
  Config c;
  c.lock.a_act_m_s2 = 300e-6;
  c.lock_keys_given.push_back("a_act_m_s2");
  const Built b = build(c);
  ASSERT_NE(b.backend, nullptr);
  EXPECT_EQ(b.controller.options.a_act_m_s2, 300e-6);
  EXPECT_EQ(b.sources.at("a_act_m_s2"), "file");
  EXPECT_EQ(b.sources.at("pdh_gain_V_per_m"), "derived");
  EXPECT_EQ(b.sources.at("curve1_c0"), "calibrated");
  EXPECT_EQ(b.sources.at("ratio"), "default");
  EXPECT_EQ(b.sources.size(), lock::controller_params().size() + lock::servo_params().size());
  EXPECT_EQ(b.info.sample_rate_hz, b.controller.options.sample_rate_hz);
  // What the pipeline refuses, it refuses whole: every error of every section, nothing built.
  Config bad;
  bad.sim.finesse = -1.0;
  bad.loop.block_size = -3;
  bad.daemon.max_clients = 0;
  try {
    (void)build(bad);
    FAIL() << "built";
  } catch (const ConfigException& e) {
    for (const char* key : {"sim.finesse", "loop.block_size", "daemon.max_clients"})
      EXPECT_NE(find(e.errors(), key), nullptr) << key << " not among: " << all(e.errors());
  }
  // The controller's sections after the derivation, with the rest.
  Config lock_bad;
  lock_bad.servo.output_limit_V = 1e6;
  lock_bad.daemon.max_clients = 0;
  try {
    (void)build(lock_bad);
    FAIL() << "built";
  } catch (const ConfigException& e) {
    EXPECT_NE(find(e.errors(), "daemon.max_clients"), nullptr) << all(e.errors());
  }
  lock_bad.daemon.max_clients = Config{}.daemon.max_clients;
  try {
    (void)build(lock_bad);
    FAIL() << "built";
  } catch (const ConfigException& e) {
    EXPECT_NE(find(e.errors(), "servo.output_limit_V"), nullptr) << all(e.errors());
  }
}

TEST(Pipeline, ACheckOfTheDskBackendDoesNotOpenTheDevice) {
  Config c;
  c.daemon.backend = "dsk";
  c.dsk.device = "/nonexistent/tty-for-a-check";
  for (const char* key : {"pdh_gain_V_per_m", "trans_max_V", "actuator_gain_m_s2_per_V"})
    c.lock_keys_given.push_back(key);
  BuildOptions o;
  o.open_device = false;
  const ConfigErrors errors = check(c, o);
  EXPECT_EQ(find(errors, "daemon.backend"), nullptr) << all(errors);
  EXPECT_EQ(find(errors, "dsk.device"), nullptr) << all(errors);
  // The latency is the documented bridge's: the block, the lead and its one DAC sample.
  c.lock_keys_given.push_back("output_latency_samples");
  c.lock.output_latency_samples = 7;
  EXPECT_NE(find(check(c, o), "lock.output_latency_samples"), nullptr);
}

}  // namespace
}  // namespace gl::setup
