// The simulator studies as a user runs them (tools/guidelock-sim, the built executable): the
// JSON each prints holds the documented keys over the documented ranges, --plot writes a PNG,
// and calibrate-velocity writes a [lock] snippet that guidelockd accepts as its configuration.
#include <gtest/gtest.h>
#include <unistd.h>
#include <nlohmann/json.hpp>

#include <cmath>
#include <filesystem>
#include <fstream>
#include <string>
#include <vector>

#include "support/process.hpp"

namespace {

using gl::testing::run;
using json = nlohmann::json;
namespace fs = std::filesystem;

const std::string kSim = GL_GUIDELOCK_SIM;
const std::string kDaemon = GL_GUIDELOCKD;

std::string temp_path(const std::string& name) {
  return (fs::temp_directory_path() / ("gl-sim-cli-" + std::to_string(getpid()) + "-" + name))
      .string();
}

json run_json(const std::vector<std::string>& args) {
  const auto r = run(kSim, args, std::chrono::seconds(120));
  EXPECT_EQ(r.code, 0) << r.err;
  return r.code == 0 ? json::parse(r.out) : json();
}

bool is_png(const std::string& path) {
  std::ifstream in(path, std::ios::binary);
  char magic[8] = {};
  in.read(magic, sizeof magic);
  return in && std::string(magic, 8) == "\x89PNG\r\n\x1a\n";
}

TEST(GuidelockSimCli, ResidualPrintsR1AndR2FromOneMillisecondToOneSecondAndPlotsThem) {
  const std::string png = temp_path("residual.png");
  const json j = run_json({"residual", "--duration", "20", "--seed", "3", "--json", "--plot", png});
  ASSERT_TRUE(j.contains("dt_s") && j.contains("r1") && j.contains("r2")) << j.dump();
  const auto dt = j["dt_s"].get<std::vector<double>>();
  const auto r1 = j["r1"].get<std::vector<double>>();
  const auto r2 = j["r2"].get<std::vector<double>>();
  ASSERT_GE(dt.size(), 50U);
  EXPECT_EQ(r1.size(), dt.size());
  EXPECT_EQ(r2.size(), dt.size());
  EXPECT_LE(dt.front(), 1e-3 * (1 + 1e-12));
  EXPECT_GE(dt.back(), 1.0 * (1 - 1e-12));
  for (std::size_t i = 0; i < dt.size(); ++i) {
    if (i > 0) {
      EXPECT_GT(dt[i], dt[i - 1]) << i;
    }
    EXPECT_TRUE(std::isfinite(r1[i]) && r1[i] >= 0.0) << i;
    EXPECT_TRUE(std::isfinite(r2[i]) && r2[i] >= 0.0) << i;
  }
  // Constant acceleration extrapolates better than constant velocity at short intervals.
  EXPECT_LT(r2.front(), r1.front());
  EXPECT_GT(j["v_rms_m_s"].get<double>(), 0.0);
  EXPECT_GT(j["a_rms_m_s2"].get<double>(), 0.0);
  EXPECT_TRUE(is_png(png)) << png;
  fs::remove(png);
}

TEST(GuidelockSimCli, VelocitySweepCoversPointTwoToTwelveMicronsPerSecond) {
  const json j = run_json({"velocity-sweep", "--json"});
  ASSERT_TRUE(j.contains("rows")) << j.dump();
  const json& rows = j["rows"];
  ASSERT_GE(rows.size(), 10U);
  for (const auto& r : rows) {
    for (const char* key : {"v_true_m_s", "v_slope_m_s", "v_corrected_m_s", "t_peak_ratio"}) {
      ASSERT_TRUE(r.contains(key) && r[key].is_number()) << key << " in " << r.dump();
    }
  }
  EXPECT_NEAR(rows.front()["v_true_m_s"].get<double>(), 0.2e-6, 1e-12);
  EXPECT_NEAR(rows.back()["v_true_m_s"].get<double>(), 12e-6, 1e-12);
  // The raw PDH slope saturates at high speed; the correction recovers much of it.
  const auto& fast = rows.back();
  const double v = fast["v_true_m_s"].get<double>();
  EXPECT_LT(std::fabs(fast["v_corrected_m_s"].get<double>() - v),
            std::fabs(fast["v_slope_m_s"].get<double>() - v));
  EXPECT_LT(fast["t_peak_ratio"].get<double>(), rows.front()["t_peak_ratio"].get<double>());
}

TEST(GuidelockSimCli, CalibrateVelocityWritesALockSnippetGuidelockdAccepts) {
  const std::string snippet = temp_path("calibration.toml");
  const auto r = run(kSim, {"calibrate-velocity", "--speeds", "8", "--output", snippet},
                     std::chrono::seconds(120));
  ASSERT_EQ(r.code, 0) << r.err;
  ASSERT_TRUE(fs::exists(snippet));
  const json fit = run_json({"calibrate-velocity", "--speeds", "8", "--json"});
  std::ifstream in(snippet);
  const std::string text((std::istreambuf_iterator<char>(in)), std::istreambuf_iterator<char>());
  EXPECT_NE(text.find("[lock]"), std::string::npos) << text;
  char gamma[32];
  std::snprintf(gamma, sizeof gamma, "gamma = %.4f", fit["gamma"].get<double>());
  EXPECT_NE(text.find(gamma), std::string::npos) << text;
  // The daemon reads it as a configuration file (the whole check, servo design included).
  const auto check = run(kDaemon, {"--check-config", snippet}, std::chrono::seconds(60));
  EXPECT_EQ(check.code, 0) << check.out << check.err;
  EXPECT_NE(check.out.find(": ok"), std::string::npos) << check.out;
  fs::remove(snippet);
}

}  // namespace
