// A plant set apart from [sim] (sim/plant.hpp) and a light level that drifts while the cavity runs
// (sim::Cavity::set_light_level): the --plant syntax and its refusals, ramps in closed form
// (piecewise linear, chained per key, relative to the nominal value), the checks along the drift,
// and the simulated signals, which scale with the laser power and the detector gains exactly as
// the analytic responses say, offsets added.
#include <gmock/gmock.h>
#include <gtest/gtest.h>

#include <cmath>
#include <stdexcept>
#include <string>

#include "sim/cavity.hpp"
#include "sim/plant.hpp"

namespace gl::sim {
namespace {

using ::testing::HasSubstr;

constexpr std::uint64_t kSeed = 5;

std::string refusal(const std::string& text) {
  try {
    (void)parse_plant_change(text);
  } catch (const std::invalid_argument& e) {
    return e.what();
  }
  return "";
}

TEST(PlantChange, ParsesValuesFactorsAndRamps) {
  const PlantChange a = parse_plant_change("pendulum_q=30");
  EXPECT_EQ(a.key, "pendulum_q");
  EXPECT_EQ(a.value, 30.0);
  EXPECT_FALSE(a.relative);
  EXPECT_EQ(a.ramp_s, 0.0);
  const PlantChange b = parse_plant_change("laser_power_W*=0.7@600");
  EXPECT_EQ(b.key, "laser_power_W");
  EXPECT_EQ(b.value, 0.7);
  EXPECT_TRUE(b.relative);
  EXPECT_EQ(b.ramp_s, 600.0);
  EXPECT_EQ(b.text, "laser_power_W*=0.7@600");
}

TEST(PlantChange, RefusesWhatIsNotAChangeNamingWhatIsValid) {
  EXPECT_THAT(refusal("laser_power_W"), HasSubstr("expected KEY=VALUE or KEY*=FACTOR"));
  EXPECT_THAT(refusal("lazer_power_W*=0.7"), HasSubstr("did you mean laser_power_W"));
  EXPECT_THAT(refusal("nothing_like_it=1"), HasSubstr("valid: sample_rate_hz"));
  EXPECT_THAT(refusal("laser_power_W*=abc"), HasSubstr("'abc' is not a number"));
  EXPECT_THAT(refusal("laser_power_W*=0.7@0"), HasSubstr("above 0"));
  EXPECT_THAT(refusal("laser_power_W*=0.7@soon"), HasSubstr("not a ramp duration"));
  // Only the light level and the detectors drift while the cavity runs.
  EXPECT_THAT(refusal("pendulum_hz*=0.9@60"),
              HasSubstr("cannot drift while the cavity runs; the keys that can (@SECONDS): "
                        "laser_power_W, trans_gain_V_per_W"));
}

TEST(PlantDrift, RampsChainPerKeyLinearlyRelativeToTheNominal) {
  CavityOptions nominal;
  const Plant p = make_plant(
      nominal,
      {parse_plant_change("laser_power_W*=0.7@600"), parse_plant_change("laser_power_W*=1.2@300"),
       parse_plant_change("trans_offset_V=0.1@100"), parse_plant_change("pendulum_q=20")});
  EXPECT_EQ(p.options.pendulum_q, 20.0);  // a change without @ is the plant
  // A ramp starts from the start's value.
  EXPECT_EQ(p.options.laser_power_W, nominal.laser_power_W);
  const double P = nominal.laser_power_W;
  EXPECT_DOUBLE_EQ(p.drift.at(0.0).laser_power_W, P);
  EXPECT_DOUBLE_EQ(p.drift.at(300.0).laser_power_W, P * (1.0 + 0.5 * (0.7 - 1.0)));
  EXPECT_DOUBLE_EQ(p.drift.at(600.0).laser_power_W, 0.7 * P);
  EXPECT_DOUBLE_EQ(p.drift.at(750.0).laser_power_W, P * (0.7 + 0.5 * (1.2 - 0.7)));
  EXPECT_DOUBLE_EQ(p.drift.at(900.0).laser_power_W, 1.2 * P);
  EXPECT_DOUBLE_EQ(p.drift.at(1e6).laser_power_W, 1.2 * P);  // and holds there
  EXPECT_DOUBLE_EQ(p.drift.at(50.0).trans_offset_V, 0.05);   // its own clock, from 0 V
  EXPECT_DOUBLE_EQ(p.drift.at(50.0).trans_gain_V_per_W, nominal.trans_gain_V_per_W);
  EXPECT_EQ(p.drift.end_s(), 900.0);
}

TEST(PlantDrift, APlantMustPassTheChecksAllAlongItsDrift) {
  CavityOptions nominal;
  try {
    (void)make_plant(nominal, {parse_plant_change("laser_power_W*=2@60")});
    FAIL() << "a transmission beyond the ADC's range was accepted";
  } catch (const std::invalid_argument& e) {
    EXPECT_THAT(e.what(), HasSubstr("at 60 s of its drift"));
    EXPECT_THAT(e.what(), HasSubstr("exceeds the ADC range"));
  }
}

// Held on resonance, the ADC reads the analytic T_max; at another light level it reads the new
// analytic value, which is the old one times the power and gain ratios, plus the offset.
TEST(LightLevel, TheSignalsScaleWithPowerAndGainsAndCarryTheOffsets) {
  CavityOptions o;
  o.seismic_enabled = false;
  o.shot_noise = false;
  o.trans_noise_V_rtHz = 0.0;
  o.pdh_noise_V_rtHz = 0.0;
  Cavity cav(o, kSeed);
  const double t0 = cav.analytic_trans_max_V();
  const double h0 = cav.analytic_pdh_gain_V_per_m();
  LightLevel l = light_level_of(o);
  l.laser_power_W *= 0.8;
  l.trans_gain_V_per_W *= 1.1;
  l.pdh_gain_V_per_W *= 0.9;
  l.trans_offset_V = 0.05;
  l.pdh_offset_V = -0.02;
  cav.set_light_level(l);
  EXPECT_NEAR(cav.analytic_trans_max_V(), t0 * 0.8 * 1.1 + 0.05, 1e-12 * t0);
  EXPECT_NEAR(cav.analytic_pdh_gain_V_per_m(), h0 * 0.8 * 0.9, 1e-9 * h0);
  // The field follows the new power within its storage time (0.3 ms): 20 ms later it is there.
  AdcFrame f{};
  for (int i = 0; i < 4000; ++i) f = cav.step(0);
  EXPECT_NEAR(f.trans * cav.adc_volts_per_code(), cav.analytic_trans_max_V(),
              cav.adc_volts_per_code());
  EXPECT_NEAR(f.pdh * cav.adc_volts_per_code(), -0.02, cav.adc_volts_per_code());
}

// The nominal light level set again changes no bit of what the cavity produces.
TEST(LightLevel, SettingTheOptionsOwnLevelChangesNothing) {
  const CavityOptions o;
  Cavity a(o, kSeed), b(o, kSeed);
  b.set_light_level(light_level_of(o));
  for (int i = 0; i < 20000; ++i) {
    const AdcFrame fa = a.step(static_cast<std::int16_t>(i % 7));
    const AdcFrame fb = b.step(static_cast<std::int16_t>(i % 7));
    ASSERT_EQ(fa.trans, fb.trans) << "sample " << i;
    ASSERT_EQ(fa.pdh, fb.pdh) << "sample " << i;
  }
}

}  // namespace
}  // namespace gl::sim
