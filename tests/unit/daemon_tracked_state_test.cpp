// The tracked detector scale kept across restarts (daemon/tracked_state.hpp): written and read
// back whole; a file of another cavity, of another configuration, or of nothing measured is not
// started from; its sigmas widen by the tracking's walk over the file's age (closed form); a
// file that is not one is refused naming the file; the path follows [daemon] state_dir and
// systemd's $STATE_DIRECTORY; and the warning in words.
#include <gmock/gmock.h>
#include <gtest/gtest.h>

#include <cmath>
#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <stdexcept>
#include <string>

#include "daemon/tracked_state.hpp"
#include "tests/unit/support/temp_dir.hpp"

namespace gl::daemon {
namespace {

using ::testing::HasSubstr;
namespace fs = std::filesystem;

using gl::testing::TempDir;

lock::TrackedScale measured() {
  lock::TrackedScale s;
  s.tracking = true;
  s.trans_max_V = 4.25;
  s.trans_max_sigma = 2e-4;
  s.trans_offset_V = 0.012;
  s.trans_offset_sigma_V = 1e-3;
  s.pdh_offset_V = -0.003;
  s.pdh_offset_sigma_V = 1e-3;
  s.pdh_gain_V_per_m = 1.31e10;
  s.pdh_gain_sigma = 1e-3;
  s.actuator_ratio = 0.97;
  s.actuator_sigma = 2e-3;
  s.trans_max_source = lock::ScaleSource::kLock;
  s.offset_source = lock::ScaleSource::kPassages;
  s.pdh_gain_source = lock::ScaleSource::kPassages;
  s.actuator_source = lock::ScaleSource::kLine;
  return s;
}

TEST(TrackedState, WhatIsWrittenIsReadBackWithItsSigmasWidenedByTheWalk) {
  TempDir d;
  const std::string path = (d.path / "tracked-arm1.toml").string();
  const lock::ControllerOptions o;
  write_tracked(path, "arm1", measured(), o, 1000.0);
  std::string why;
  const auto r = read_tracked(path, "arm1", o, 1400.0, why);
  ASSERT_TRUE(r.has_value()) << why;
  EXPECT_EQ(r->age_s, 400.0);
  const lock::TrackedScale& s = r->scale;
  const lock::TrackedScale m = measured();
  EXPECT_EQ(s.trans_max_V, m.trans_max_V);
  EXPECT_EQ(s.trans_offset_V, m.trans_offset_V);
  EXPECT_EQ(s.pdh_offset_V, m.pdh_offset_V);
  EXPECT_EQ(s.pdh_gain_V_per_m, m.pdh_gain_V_per_m);
  EXPECT_EQ(s.actuator_ratio, m.actuator_ratio);
  EXPECT_EQ(s.trans_max_source, lock::ScaleSource::kLock);
  EXPECT_EQ(s.actuator_source, lock::ScaleSource::kLine);
  // sigma^2 + walk^2 age: relative for the scales, times offset_error_V for the offsets.
  const double walk2 = o.scale_walk * o.scale_walk * 400.0;
  EXPECT_DOUBLE_EQ(s.trans_max_sigma, std::sqrt(m.trans_max_sigma * m.trans_max_sigma + walk2));
  EXPECT_DOUBLE_EQ(s.pdh_gain_sigma, std::sqrt(m.pdh_gain_sigma * m.pdh_gain_sigma + walk2));
  const double e = o.offset_error_V;
  EXPECT_DOUBLE_EQ(s.trans_offset_sigma_V,
                   std::sqrt(m.trans_offset_sigma_V * m.trans_offset_sigma_V + walk2 * e * e));
}

TEST(TrackedState, AnotherCavityOrConfigurationIsNotStartedFrom) {
  TempDir d;
  const std::string path = (d.path / "t.toml").string();
  lock::ControllerOptions o;
  write_tracked(path, "arm1", measured(), o, 0.0);
  std::string why;
  EXPECT_FALSE(read_tracked(path, "arm2", o, 1.0, why));
  EXPECT_THAT(why, HasSubstr("cavity 'arm1', not 'arm2'"));
  o.trans_max_V = 5.5;  // a new configuration: a new statement about the plant
  EXPECT_FALSE(read_tracked(path, "arm1", o, 1.0, why));
  EXPECT_THAT(why, HasSubstr("lock.trans_max_V is configured 5.5"));
  EXPECT_FALSE(read_tracked((d.path / "none.toml").string(), "arm1", o, 1.0, why));
  EXPECT_THAT(why, HasSubstr("no tracked values"));
}

TEST(TrackedState, NothingMeasuredRemovesTheFile) {
  TempDir d;
  const std::string path = (d.path / "t.toml").string();
  const lock::ControllerOptions o;
  write_tracked(path, "arm1", measured(), o, 0.0);
  ASSERT_TRUE(fs::exists(path));
  lock::TrackedScale forgotten;  // every source configured: a forget
  forgotten.tracking = true;
  write_tracked(path, "arm1", forgotten, o, 1.0);
  EXPECT_FALSE(fs::exists(path));
}

TEST(TrackedState, AFileThatIsNotOneIsRefusedNamingIt) {
  TempDir d;
  const std::string path = (d.path / "t.toml").string();
  std::ofstream(path) << "cavity = 'arm1'\n[configured]\ntrans_max_V = 'six'\n";
  std::string why;
  try {
    (void)read_tracked(path, "arm1", lock::ControllerOptions{}, 0.0, why);
    FAIL() << "accepted";
  } catch (const std::runtime_error& e) {
    EXPECT_THAT(e.what(), HasSubstr(path));
    EXPECT_THAT(e.what(), HasSubstr("[configured] trans_max_V is missing or not a finite number"));
  }
  std::ofstream(path) << "this is = = not toml\n";
  EXPECT_THROW((void)read_tracked(path, "arm1", lock::ControllerOptions{}, 0.0, why),
               std::runtime_error);
}

TEST(TrackedState, ThePathFollowsStateDirOrSystemdsStateDirectory) {
  setup::DaemonOptions o;
  o.cavity = "arm7";
  ::unsetenv("STATE_DIRECTORY");
  EXPECT_EQ(tracked_state_path(o), "") << "outside systemd, without state_dir: not kept";
  ::setenv("STATE_DIRECTORY", "/var/lib/guidelock:/other", 1);
  EXPECT_EQ(tracked_state_path(o), "/var/lib/guidelock/tracked-arm7.toml");
  o.state_dir = "/srv/gl";
  EXPECT_EQ(tracked_state_path(o), "/srv/gl/tracked-arm7.toml");
  o.persist_tracked = false;
  EXPECT_EQ(tracked_state_path(o), "");
  ::unsetenv("STATE_DIRECTORY");
}

TEST(TrackedState, TheWarningSaysWhatDriftedAndByHowMuch) {
  lock::ControllerOptions o;
  lock::TrackedScale s = measured();
  s.trans_offset_V = 0.0;
  s.trans_max_V = 0.7 * o.trans_max_V;
  s.warnings = lock::scale_warning::kDrift;
  const std::string w = tracked_warning(s, o);
  EXPECT_THAT(w, HasSubstr("drift: T_max 4.2 V is -30 % from the configured 6 V"));
  EXPECT_THAT(w, HasSubstr("beyond scale_warn 25 %"));
  s.warnings = lock::scale_warning::kClipping;
  s.clip_V = 4.0;
  EXPECT_THAT(tracked_warning(s, o),
              HasSubstr("clipping: T_max 4.2 V reaches the ADC's full scale"));
  s.warnings = 0;
  EXPECT_EQ(tracked_warning(s, o), "");
}

}  // namespace
}  // namespace gl::daemon
