// Configuration loader (params/toml_loader.hpp): a TOML section is applied to an Options struct
// through its Param table, all or nothing, and every problem (unknown key, wrong type, out of
// range, not whole) comes back as one error keyed "section.key" whose message names the valid
// range. Also the parser's error text (file:line:col) and the handling of absent sections.
#include "params/toml_loader.hpp"

#include <array>
#include <cstdio>
#include <fstream>
#include <stdexcept>
#include <string>

#include <gmock/gmock.h>
#include <gtest/gtest.h>

namespace {

using ::testing::HasSubstr;

enum class Colour { kRed, kGreen };

struct DemoOptions {
  double gain_V_per_m = 1.0e10;
  int count = 3;
  bool enabled = false;
  Colour colour = Colour::kRed;  // an enum: a text row
  std::string name = "demo";     // a string: a text row
};

const std::array<gl::Param<DemoOptions>, 5> kDemoParams{{
    {"gain_V_per_m", "V/m", "optical gain", &DemoOptions::gain_V_per_m, 1.0, 1.0e12, "gain"},
    {"count", "1", "how many", &DemoOptions::count, 1, 100},
    {"enabled", "", "switch", &DemoOptions::enabled, 0, 1},
    {"colour", "", "a colour",
     gl::TextField<DemoOptions>{"red or green",
                                [](DemoOptions& o, std::string_view v) {
                                  if (v != "red" && v != "green") return false;
                                  o.colour = v == "red" ? Colour::kRed : Colour::kGreen;
                                  return true;
                                },
                                [](const DemoOptions& o) {
                                  return std::string(o.colour == Colour::kRed ? "red" : "green");
                                }}},
    {"name", "", "a name",
     gl::TextField<DemoOptions>{"a non-empty name",
                                [](DemoOptions& o, std::string_view v) {
                                  if (v.empty()) return false;
                                  o.name = std::string(v);
                                  return true;
                                },
                                [](const DemoOptions& o) { return o.name; }}},
}};

std::span<const gl::Param<DemoOptions>> demo_params() { return kDemoParams; }

DemoOptions load(std::string_view text, gl::ConfigErrors& errors, gl::ConfigErrors& warnings) {
  DemoOptions o;
  const toml::table root = gl::params::parse_string(text);
  gl::params::load_section(root, "demo", o, demo_params(), errors, warnings);
  return o;
}

// The same, for the tests of files without former names: any warning fails them.
DemoOptions load(std::string_view text, gl::ConfigErrors& errors) {
  gl::ConfigErrors warnings;
  const DemoOptions o = load(text, errors, warnings);
  EXPECT_TRUE(warnings.empty()) << gl::join_errors(warnings);
  return o;
}

}  // namespace

TEST(ConfigLoader, AppliesEveryTypedKeyOfTheSection) {
  gl::ConfigErrors errors;
  const DemoOptions o = load("[demo]\ngain_V_per_m = 2.5e9\ncount = 7\nenabled = true\n", errors);
  EXPECT_TRUE(errors.empty()) << gl::join_errors(errors);
  EXPECT_DOUBLE_EQ(o.gain_V_per_m, 2.5e9);
  EXPECT_EQ(o.count, 7);
  EXPECT_TRUE(o.enabled);
}

// Numbers, booleans, enums and strings are rows of one table, loaded, checked and reported
// alike.
TEST(ConfigLoader, TextRowsTakeStringsOfTheirValidValuesAndAreReportedLikeTheOthers) {
  gl::ConfigErrors errors;
  DemoOptions o = load("[demo]\ncolour = \"green\"\nname = \"x\"\ncount = 5\n", errors);
  EXPECT_TRUE(errors.empty()) << gl::join_errors(errors);
  EXPECT_EQ(o.colour, Colour::kGreen);
  EXPECT_EQ(o.name, "x");
  EXPECT_EQ(o.count, 5);

  errors.clear();
  o = load("[demo]\ncolour = \"blue\"\nname = 3\ncount = 5\n", errors);
  ASSERT_EQ(errors.size(), 2U) << gl::join_errors(errors);
  EXPECT_EQ(errors[0].key, "demo.colour");
  EXPECT_EQ(errors[0].message, "\"blue\" is not valid; valid values: red or green (at line 2)");
  EXPECT_EQ(errors[1].key, "demo.name");
  EXPECT_EQ(
      errors[1].message,
      "wrong type (at line 3): expected a string, got an integer; valid values: a non-empty name");
  EXPECT_EQ(o.count, 3);  // nothing of the section applied

  // The generic accessors know the kinds apart.
  const auto& colour = kDemoParams[3];
  EXPECT_TRUE(gl::is_text(colour));
  EXPECT_FALSE(gl::is_text(kDemoParams[0]));
  DemoOptions d;
  EXPECT_EQ(gl::get_text(d, colour), "red");
  EXPECT_FALSE(gl::set_text(d, colour, "green").has_value());
  EXPECT_EQ(d.colour, Colour::kGreen);
  EXPECT_TRUE(gl::set_param(d, colour, 1.0).has_value());         // a number to a text
  EXPECT_TRUE(gl::set_text(d, kDemoParams[1], "7").has_value());  // a text to a number
  d.name.clear();  // an invalid text found by check_ranges, as an out-of-range number is
  d.count = 0;
  gl::ConfigErrors found;
  gl::check_ranges<DemoOptions>(d, kDemoParams, found, "demo.");
  ASSERT_EQ(found.size(), 2U) << gl::join_errors(found);
  EXPECT_EQ(found[0].key, "demo.count");
  EXPECT_EQ(found[1].key, "demo.name");
  EXPECT_EQ(found[1].message, "\"\" is not valid; valid values: a non-empty name");
}

TEST(ConfigLoader, AcceptsAnIntegerLiteralForADoubleField) {
  gl::ConfigErrors errors;
  const DemoOptions o = load("[demo]\ngain_V_per_m = 2000\n", errors);
  EXPECT_TRUE(errors.empty()) << gl::join_errors(errors);
  EXPECT_DOUBLE_EQ(o.gain_V_per_m, 2000.0);
}

TEST(ConfigLoader, LeavesDefaultsWhenTheSectionIsAbsent) {
  gl::ConfigErrors errors;
  const DemoOptions o = load("[other]\nx = 1\n", errors);
  EXPECT_TRUE(errors.empty());
  EXPECT_DOUBLE_EQ(o.gain_V_per_m, DemoOptions{}.gain_V_per_m);
  EXPECT_EQ(o.count, DemoOptions{}.count);
}

TEST(ConfigLoader, ReportsAnUnknownKeyWithSectionPrefixAndTheValidKeys) {
  gl::ConfigErrors errors;
  load("[demo]\ngian = 3.0\n", errors);
  ASSERT_EQ(errors.size(), 1u);
  EXPECT_EQ(errors[0].key, "demo.gian");
  EXPECT_THAT(errors[0].message, HasSubstr("unknown key"));
  EXPECT_THAT(errors[0].message, HasSubstr("gain_V_per_m"));
  EXPECT_THAT(errors[0].message, HasSubstr("line 2"));
}

// A key renamed to end with its unit: a file that still uses its former name is read, and
// told the new name, at the line where it gives the old one.
TEST(ConfigLoader, ReadsAFormerKeyNameWithAWarningNamingTheNewKey) {
  gl::ConfigErrors errors, warnings;
  const DemoOptions o = load("[demo]\ncount = 5\ngain = 2.5e9\n", errors, warnings);
  EXPECT_TRUE(errors.empty()) << gl::join_errors(errors);
  EXPECT_DOUBLE_EQ(o.gain_V_per_m, 2.5e9);
  EXPECT_EQ(o.count, 5);
  ASSERT_EQ(warnings.size(), 1u);
  EXPECT_EQ(warnings[0].key, "demo.gain");
  EXPECT_THAT(warnings[0].message, HasSubstr("renamed demo.gain_V_per_m"));
  EXPECT_THAT(warnings[0].message, HasSubstr("line 3"));
}

// Under its former name a key is checked like any other: the error names the key as the file
// gives it.
TEST(ConfigLoader, ChecksAFormerKeyNameLikeTheNewOne) {
  gl::ConfigErrors errors, warnings;
  const DemoOptions o = load("[demo]\ngain = 0.5\n", errors, warnings);
  ASSERT_EQ(errors.size(), 1u);
  EXPECT_EQ(errors[0].key, "demo.gain");
  EXPECT_THAT(errors[0].message, HasSubstr("[1, 1e+12] V/m"));
  EXPECT_DOUBLE_EQ(o.gain_V_per_m, DemoOptions{}.gain_V_per_m);
}

// Both names in one section would leave which value wins to the order of the lines: refused,
// and nothing of the section applied.
TEST(ConfigLoader, RefusesAKeyGivenUnderBothItsNames) {
  gl::ConfigErrors errors, warnings;
  const DemoOptions o =
      load("[demo]\ncount = 9\ngain_V_per_m = 2e9\ngain = 3e9\n", errors, warnings);
  ASSERT_EQ(errors.size(), 1u);
  EXPECT_EQ(errors[0].key, "demo.gain");
  EXPECT_THAT(errors[0].message, HasSubstr("former name of demo.gain_V_per_m"));
  EXPECT_THAT(errors[0].message, HasSubstr("keep only gain_V_per_m"));
  EXPECT_EQ(o.count, DemoOptions{}.count);
  EXPECT_DOUBLE_EQ(o.gain_V_per_m, DemoOptions{}.gain_V_per_m);
}

TEST(ConfigLoader, ReportsAnOutOfRangeValueNamingTheRangeAndUnit) {
  gl::ConfigErrors errors;
  load("[demo]\ngain_V_per_m = 1e13\n", errors);
  ASSERT_EQ(errors.size(), 1u);
  EXPECT_EQ(errors[0].key, "demo.gain_V_per_m");
  EXPECT_THAT(errors[0].message, HasSubstr("[1, 1e+12] V/m"));
}

TEST(ConfigLoader, ReportsWrongTypesForEachKindOfField) {
  gl::ConfigErrors errors;
  load("[demo]\ngain_V_per_m = \"big\"\ncount = 2.5\nenabled = 1\n", errors);
  ASSERT_EQ(errors.size(), 3u) << gl::join_errors(errors);
  EXPECT_EQ(errors[0].key, "demo.gain_V_per_m");
  EXPECT_THAT(errors[0].message, HasSubstr("expected a number, got a string"));
  EXPECT_EQ(errors[1].key, "demo.count");
  EXPECT_THAT(errors[1].message, HasSubstr("expected an integer"));
  EXPECT_THAT(errors[1].message, HasSubstr("[1, 100]"));
  EXPECT_EQ(errors[2].key, "demo.enabled");
  EXPECT_THAT(errors[2].message, HasSubstr("boolean"));
}

TEST(ConfigLoader, AppliesNothingWhenAnyKeyOfTheSectionIsBad) {
  gl::ConfigErrors errors;
  const DemoOptions o = load("[demo]\ngain_V_per_m = 5.0\ncount = 1000\n", errors);
  ASSERT_EQ(errors.size(), 1u);
  EXPECT_DOUBLE_EQ(o.gain_V_per_m, DemoOptions{}.gain_V_per_m);
  EXPECT_EQ(o.count, DemoOptions{}.count);
}

TEST(ConfigLoader, ReportsASectionThatIsNotATable) {
  gl::ConfigErrors errors;
  load("demo = 3\n", errors);
  ASSERT_EQ(errors.size(), 1u);
  EXPECT_EQ(errors[0].key, "demo");
  EXPECT_THAT(errors[0].message, HasSubstr("must be a table"));
}

TEST(ConfigLoader, ErrorsOfOtherSectionsDoNotBlockThisOne) {
  gl::ConfigErrors errors{{"lock.x", "earlier problem"}};
  const DemoOptions o = load("[demo]\ncount = 9\n", errors);
  EXPECT_EQ(errors.size(), 1u);
  EXPECT_EQ(o.count, 9);
}

TEST(ConfigParser, ThrowsWithFileLineAndColumnOnASyntaxError) {
  const std::string path = ::testing::TempDir() + "/config_test_bad.toml";
  {
    std::ofstream f(path);
    f << "[demo]\ncount = = 3\n";
  }
  try {
    gl::params::parse_file(path);
    FAIL() << "no exception";
  } catch (const gl::ConfigException& e) {
    ASSERT_EQ(e.errors().size(), 1U);
    EXPECT_EQ(e.errors()[0].key, path);
    EXPECT_THAT(e.errors()[0].message, ::testing::StartsWith("line 2, column "));
  }
  std::remove(path.c_str());
}

TEST(ConfigParser, ThrowsNamingTheFileWhenItCannotBeOpened) {
  const std::string path = ::testing::TempDir() + "/does_not_exist_guidelock.toml";
  EXPECT_THROW(
      {
        try {
          gl::params::parse_file(path);
        } catch (const gl::ConfigException& e) {
          ASSERT_EQ(e.errors().size(), 1U);
          EXPECT_EQ(e.errors()[0].key, path);
          EXPECT_THAT(e.errors()[0].message, HasSubstr("cannot open configuration file"));
          throw;
        }
      },
      gl::ConfigException);
}

TEST(ConfigParser, ReadsAFileWithSeveralModuleSections) {
  const std::string path = ::testing::TempDir() + "/config_test_good.toml";
  {
    std::ofstream f(path);
    f << "[daemon]\nname = \"x\"\n\n[demo]\ncount = 4\n";
  }
  const toml::table root = gl::params::parse_file(path);
  gl::ConfigErrors errors;
  DemoOptions o;
  gl::ConfigErrors warnings;
  gl::params::load_section(root, "demo", o, demo_params(), errors, warnings);
  EXPECT_TRUE(errors.empty()) << gl::join_errors(errors);
  EXPECT_TRUE(warnings.empty()) << gl::join_errors(warnings);
  EXPECT_EQ(o.count, 4);
  std::remove(path.c_str());
}
