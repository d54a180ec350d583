// Validation of the control core's options: every key of the table, the relations between
// fields, and prepare() refusing an invalid set as a whole with every error named.
#include <gtest/gtest.h>

#include <algorithm>
#include <cctype>
#include <cmath>
#include <set>
#include <stdexcept>
#include <string_view>

#include "lock/controller.hpp"
#include "lock/options.hpp"

namespace gl::lock {
namespace {

TEST(ControllerOptions, DefaultsAreValid) {
  EXPECT_TRUE(validate(ControllerOptions{}).empty()) << join_errors(validate(ControllerOptions{}));
  EXPECT_TRUE(validate_all(ControllerOptions{}, ServoOptions{}).empty());
}

TEST(ControllerOptions, EveryKeyRejectsValuesOutsideItsRange) {
  for (const auto& p : controller_params()) {
    for (double bad : {p.min - (1 + std::fabs(p.min)), p.max + (1 + std::fabs(p.max))}) {
      ControllerOptions o;
      ControllerOptions copy = o;
      const auto e = set_param(copy, p, bad);
      ASSERT_TRUE(e.has_value()) << p.key;
      EXPECT_EQ(e->key, p.key);
      EXPECT_NE(e->message.find("valid range"), std::string::npos) << e->message;
    }
  }
}

// Snake case, but a unit keeps its own letters (trans_max_V, as [servo] and [sim] write theirs):
// a word of the key is lower case or digits, or one of the units' capitalised symbols.
TEST(ControllerOptions, KeysAreUniqueSnakeCase) {
  const auto table = controller_params();
  for (std::size_t i = 0; i < table.size(); ++i) {
    const std::string_view key = table[i].key;
    std::size_t start = 0;
    while (start <= key.size()) {
      const std::size_t end = std::min(key.find('_', start), key.size());
      const std::string_view word = key.substr(start, end - start);
      const bool lower = !word.empty() && std::all_of(word.begin(), word.end(), [](char ch) {
        return std::islower(static_cast<unsigned char>(ch)) ||
               std::isdigit(static_cast<unsigned char>(ch));
      });
      EXPECT_TRUE(lower || word == "V" || word == "W" || word == "N" || word == "rtHz")
          << key << ": word \"" << word << "\"";
      start = end + 1;
    }
    for (std::size_t j = i + 1; j < table.size(); ++j) EXPECT_NE(table[i].key, table[j].key);
  }
}

TEST(ControllerOptions, NamesTheFieldAndItsRange) {
  ControllerOptions o;
  o.gamma = 7.0;
  const auto errors = validate(o);
  ASSERT_EQ(errors.size(), 1u);
  EXPECT_EQ(errors[0].key, "gamma");
  EXPECT_NE(errors[0].message.find("[0, 5]"), std::string::npos) << errors[0].message;
}

TEST(ControllerOptions, ChecksRelationsBetweenFields) {
  ControllerOptions o;
  o.a_act_m_s2 = 2e-3;  // above 180e-6 x 10 V
  o.slope_span_samples = 21;
  o.passage_exit = 0.5;
  const auto errors = validate(o);
  std::set<std::string> keys;
  for (const auto& e : errors) keys.insert(e.key);
  EXPECT_TRUE(keys.count("a_act_m_s2"));
  EXPECT_TRUE(keys.count("slope_span_samples"));
  EXPECT_TRUE(keys.count("passage_exit"));
}

// Velocity-curve coefficients without the range they were fitted over would be ignored (an
// empty range is no curve): refused, naming the range and what writes it.
TEST(ControllerOptions, RefusesCurveCoefficientsWithoutTheirRange) {
  ControllerOptions o;
  o.curve2_c1 = -1.4;  // a cubic of the old format, in ln(T_pk/T_max)
  const auto errors = validate(o);
  ASSERT_EQ(errors.size(), 1u);
  EXPECT_EQ(errors[0].key, "curve2_t_hi");
  EXPECT_NE(errors[0].message.find("calibrate-velocity"), std::string::npos) << errors[0].message;
  o.curve2_t_lo = -4.0;
  o.curve2_t_hi = 0.4;
  EXPECT_TRUE(validate(o).empty());
}

TEST(ControllerOptions, PrepareRefusesAnInvalidSetListingEveryError) {
  ControllerOptions o;
  o.ratio = 2.0;
  o.trans_max_V = -1.0;
  try {
    prepare(o, ServoOptions{});
    FAIL() << "prepare accepted invalid options";
  } catch (const std::invalid_argument& e) {
    const std::string what = e.what();
    EXPECT_NE(what.find("lock.ratio"), std::string::npos) << what;
    EXPECT_NE(what.find("lock.trans_max_V"), std::string::npos) << what;
  }
}

TEST(ControllerOptions, SetParamLeavesTheOptionsUntouchedOnError) {
  ControllerOptions o;
  const auto* p = find_param(controller_params(), "output_latency_samples");
  ASSERT_NE(p, nullptr);
  EXPECT_TRUE(set_param(o, *p, 2.5).has_value());  // not a whole number
  EXPECT_EQ(o.output_latency_samples, 21);
  EXPECT_FALSE(set_param(o, *p, 41.0).has_value());
  EXPECT_EQ(o.output_latency_samples, 41);
}

}  // namespace
}  // namespace gl::lock
