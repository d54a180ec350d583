// One rule for every configuration key (README, Layout): a key whose unit is a physical one ends
// with it (`a_act_m_s2`, `rest_s`, `pendulum_hz`, `output_limit_V`), as the Options field it sets
// does; a dimensionless number, a flag, a text or a count (samples, blocks, commands, ...) has no
// suffix. Checked here for every row of every section, so that a new row follows it, and a
// renamed row's former name stays readable (params/toml_loader.hpp) without shadowing a key.
#include <map>
#include <set>
#include <span>
#include <string>
#include <string_view>

#include <gtest/gtest-spi.h>
#include <gtest/gtest.h>

#include "lock/options.hpp"
#include "lock/servo.hpp"
#include "params/param_table.hpp"
#include "rt/dsk/dsk_backend.hpp"
#include "rt/options.hpp"
#include "setup/options.hpp"
#include "sim/cavity_options.hpp"

namespace {

// The suffix each physical unit gives its key.
const std::map<std::string_view, std::string_view> kSuffix = {
    {"s", "_s"},           {"Hz", "_hz"},       {"m", "_m"},
    {"m/s", "_m_s"},       {"m/s^2", "_m_s2"},  {"m/s^2/V", "_m_s2_per_V"},
    {"V", "_V"},           {"V/m", "_V_per_m"}, {"V/W", "_V_per_W"},
    {"V/rtHz", "_V_rtHz"}, {"W", "_W"},         {"N/V", "_N_per_V"},
    {"kg", "_kg"},         {"rad", "_rad"},     {"deg", "_deg"},
    {"dB", "_db"},         {"KiB", "_kib"},     {"MiB", "_mib"},
};

// Units that are no physical unit: dimensionless ("1"), flags and texts (""), and counts, which
// the key names by what it counts (block_size, max_clients, ack_history).
const std::set<std::string_view> kNoSuffix = {"1",      "",        "samples",  "blocks",
                                              "frames", "clients", "commands", "acks",
                                              "files",  "events",  "fetches"};

// The one key named by its unit rather than suffixed with it: a serial line's rate is "the
// baud" (termios speaks of nothing else), and baud_bit_s would say the unit twice.
const std::set<std::string_view> kNamedByItsUnit = {"dsk.baud"};

bool ends_with(std::string_view s, std::string_view tail) {
  return s.size() >= tail.size() && s.substr(s.size() - tail.size()) == tail;
}

template <class O>
void check_section(std::string_view section, std::span<const gl::Param<O>> table) {
  std::set<std::string_view> keys;
  for (const auto& p : table) keys.insert(p.key);
  std::set<std::string_view> formers;
  for (const auto& p : table) {
    const std::string name = std::string(section) + "." + std::string(p.key);
    if (kNamedByItsUnit.count(name) != 0) continue;
    const auto suffix = kSuffix.find(p.unit);
    if (suffix != kSuffix.end()) {
      EXPECT_TRUE(ends_with(p.key, suffix->second))
          << name << " has unit " << p.unit << " and must end with " << suffix->second;
    } else {
      EXPECT_EQ(kNoSuffix.count(p.unit), 1u)
          << name << ": unit \"" << p.unit << "\" is neither a physical unit with a suffix "
          << "(kSuffix) nor a count or dimensionless (kNoSuffix): decide which";
    }
    if (!p.former.empty()) {
      EXPECT_EQ(keys.count(p.former), 0u)
          << name << "'s former name " << p.former << " is a key of [" << section << "] today";
      EXPECT_TRUE(formers.insert(p.former).second)
          << p.former << " is the former name of two keys of [" << section << "]";
    }
  }
}

// `set` takes the keys of [lock] and [servo] without their section, and Parameters names them
// so: no name, current or former, may be in both.
template <class A, class B>
void check_disjoint(std::span<const gl::Param<A>> a, std::span<const gl::Param<B>> b) {
  std::set<std::string_view> names;
  for (const auto& p : a) {
    names.insert(p.key);
    if (!p.former.empty()) names.insert(p.former);
  }
  for (const auto& p : b) {
    EXPECT_EQ(names.count(p.key), 0u) << p.key << " names a row of both tables";
    if (!p.former.empty()) {
      EXPECT_EQ(names.count(p.former), 0u) << p.former << " names a row of both tables";
    }
  }
}

}  // namespace

TEST(KeyNames, EveryKeyWithAPhysicalUnitEndsWithIt) {
  check_section("lock", gl::lock::controller_params());
  check_section("servo", gl::lock::servo_params());
  check_section("sim", gl::sim::cavity_params());
  check_section("loop", gl::rt::loop_params());
  check_section("dsk", gl::rt::dsk_params());
  check_section("daemon", gl::setup::daemon_params());
}

TEST(KeyNames, NoNameIsAKeyOfBothLockAndServo) {
  check_disjoint(gl::lock::controller_params(), gl::lock::servo_params());
}

// The checks themselves: a key without its unit, a unit nobody has decided on, a former name
// that is a key today, one former name on two keys, and a name in both [lock] and [servo] are
// each caught.
TEST(KeyNames, TheChecksCatchEachWayOfBreakingTheRule) {
  struct O {
    double x = 0.0;
  };
  const gl::Param<O> bad[] = {{"hold", "s", "", &O::x, 0.0, 1.0},
                              {"span_furlongs", "furlong", "", &O::x, 0.0, 1.0},
                              {"gain_V", "V", "", &O::x, 0.0, 1.0, "span_furlongs"},
                              {"offset_V", "V", "", &O::x, 0.0, 1.0, "bias"},
                              {"bias_V", "V", "", &O::x, 0.0, 1.0, "bias"}};
  const gl::Param<O> other[] = {{"gain_V", "V", "", &O::x, 0.0, 1.0},
                                {"trim_V", "V", "", &O::x, 0.0, 1.0, "bias"}};
  const auto failures = [](auto check) {
    ::testing::TestPartResultArray results;
    {
      ::testing::ScopedFakeTestPartResultReporter reporter(&results);
      check();
    }
    return results.size();
  };
  EXPECT_EQ(failures([&] { check_section<O>("demo", bad); }), 4);
  EXPECT_EQ(failures([&] { check_disjoint<O, O>(bad, other); }), 2);
}
