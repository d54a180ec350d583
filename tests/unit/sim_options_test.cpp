// Options of the simulated cavity (sim/cavity_options.hpp): the defaults are valid and give the
// documented analytic signals, every table row is in range and unique, and the cross-field
// checks and the constructor name the offending key.
#include <set>
#include <stdexcept>
#include <string>

#include <gmock/gmock.h>
#include <gtest/gtest.h>

#include "sim/cavity.hpp"

namespace {

using gl::sim::Cavity;
using gl::sim::CavityOptions;
using ::testing::HasSubstr;

bool has_key(const gl::ConfigErrors& e, const std::string& key) {
  for (const auto& x : e) {
    if (x.key == key) return true;
  }
  return false;
}

}  // namespace

TEST(SimOptions, DefaultsAreValidAndKeysUnique) {
  const auto errors = gl::sim::validate(CavityOptions{});
  EXPECT_TRUE(errors.empty()) << gl::join_errors(errors);
  std::set<std::string_view> keys;
  for (const auto& p : gl::sim::cavity_params()) {
    EXPECT_TRUE(keys.insert(p.key).second) << p.key;
    EXPECT_FALSE(p.doc.empty()) << p.key;
    EXPECT_LE(p.min, p.max) << p.key;
  }
  EXPECT_GE(keys.size(), 30u);
}

TEST(SimOptions, OutOfRangeFieldIsReportedByKeyWithItsRange) {
  CavityOptions o;
  o.finesse = 0.5;
  const auto errors = gl::sim::validate(o);
  ASSERT_EQ(errors.size(), 1u);
  EXPECT_EQ(errors[0].key, "finesse");
  EXPECT_THAT(errors[0].message, HasSubstr("[2, 100000]"));
}

TEST(SimOptions, CrossFieldChecksNameTheKey) {
  {
    CavityOptions o;
    // A multiple of the FSR puts the sidebands on a carrier resonance.
    o.modulation_frequency_hz = 30.0 * 299792458.0 / (2.0 * o.length_m);
    EXPECT_TRUE(has_key(gl::sim::validate(o), "modulation_frequency_hz"));
  }
  {
    CavityOptions o;
    o.trans_gain_V_per_W = 100.0;
    EXPECT_TRUE(has_key(gl::sim::validate(o), "trans_gain_V_per_W"));
  }
  {
    CavityOptions o;
    o.pdh_gain_V_per_W = 5.0;
    EXPECT_TRUE(has_key(gl::sim::validate(o), "pdh_gain_V_per_W"));
  }
  {
    CavityOptions o;
    o.end_mirror_transmission = 0.2;  // finesse 500 needs r1 r2 = 0.9937
    EXPECT_TRUE(has_key(gl::sim::validate(o), "end_mirror_transmission"));
  }
  {
    CavityOptions o;
    o.demod_phase_rad = 1.55;
    EXPECT_TRUE(has_key(gl::sim::validate(o), "demod_phase_rad"));
  }
  {
    CavityOptions o;
    o.sample_rate_hz = 50e3;
    o.seismic_noise_rate_hz = 100e3;  // within its own range, above the sample rate
    EXPECT_TRUE(has_key(gl::sim::validate(o), "seismic_noise_rate_hz"));
    o.seismic_noise_rate_hz = 30e3;  // 5e4 / 3e4: not a whole number of samples
    EXPECT_TRUE(has_key(gl::sim::validate(o), "seismic_noise_rate_hz"));
    o.seismic_noise_rate_hz = 25e3;  // a hold of 2 samples
    EXPECT_FALSE(has_key(gl::sim::validate(o), "seismic_noise_rate_hz"));
  }
}

TEST(SimOptions, ConstructorThrowsNamingTheKey) {
  CavityOptions o;
  o.sample_rate_hz = 10.0;
  try {
    Cavity cav(o, 1);
    FAIL() << "no exception";
  } catch (const std::invalid_argument& e) {
    EXPECT_THAT(e.what(), HasSubstr("sample_rate_hz"));
  }
}

TEST(SimOptions, DefaultsGiveTheDocumentedAnalyticSignals) {
  const Cavity cav(CavityOptions{}, 1);
  EXPECT_NEAR(cav.analytic_trans_max_V(), 6.0, 0.1);  // 60 % of the ADC's range
  EXPECT_NEAR(cav.analytic_pdh_gain_V_per_m(), 1.9e10, 0.1e10);
  EXPECT_LT(cav.optics().pdh_static_peak_V, 6.0);
  EXPECT_NEAR(cav.storage_time_s(), 0.318e-3, 0.005e-3);
  EXPECT_NEAR(cav.round_trip_s(), 2.0014e-6, 1e-10);
}
