// guidelock-bridge-emu --print-lock-config as a user runs it: it prints every [lock] value
// guidelockd derives or calibrates on the sim backend (but the loop's rate and latency), read
// from the same table `guidelockctl params` takes its sources from (setup::build), so that it
// cannot leave a key out; and it follows the file's [sim].
#include <gtest/gtest.h>
#include <unistd.h>

#include <filesystem>
#include <fstream>
#include <map>
#include <regex>
#include <sstream>
#include <string>

#include "setup/pipeline.hpp"
#include "support/process.hpp"
#include "tests/unit/support/temp_dir.hpp"

namespace {

namespace fs = std::filesystem;
using gl::testing::run;

const std::string kEmu = GL_BRIDGE_EMU;

std::map<std::string, double> printed(const std::string& out) {
  std::map<std::string, double> keys;
  std::istringstream in(out);
  const std::regex line(R"(^([A-Za-z0-9_]+) = (\S+)  # (derived|calibrated)$)");
  for (std::string l; std::getline(in, l);) {
    std::smatch m;
    if (std::regex_match(l, m, line)) keys[m[1]] = std::stod(m[2]);
  }
  return keys;
}

TEST(BridgeEmuCli, PrintLockConfigPrintsEveryDerivedValueThePipelineHas) {
  const auto r = run(kEmu, {"--print-lock-config"}, std::chrono::seconds(120));
  ASSERT_EQ(r.code, 0) << r.err;
  const auto keys = printed(r.out);
  const gl::setup::Built b = gl::setup::build(gl::setup::Config{});
  std::size_t expected = 0;
  for (const auto& p : gl::lock::controller_params()) {
    const std::string& source = b.sources.at(std::string(p.key));
    const bool derived = source == "derived" || source == "calibrated";
    if (!derived || p.key == "sample_rate_hz" || p.key == "output_latency_samples") {
      EXPECT_FALSE(keys.contains(std::string(p.key))) << p.key;
      continue;
    }
    ++expected;
    ASSERT_TRUE(keys.contains(std::string(p.key))) << p.key << " is derived but not printed";
    EXPECT_DOUBLE_EQ(keys.at(std::string(p.key)), gl::get_param(b.config.lock, p)) << p.key;
  }
  EXPECT_EQ(keys.size(), expected);
  // What the model strategy plans on is among them.
  for (const char* k : {"pendulum_hz", "pendulum_q", "velocity_error", "curve1_c0", "curve2_t_hi"})
    EXPECT_TRUE(keys.contains(k)) << k;
}

TEST(BridgeEmuCli, PrintLockConfigFollowsTheFilesSim) {
  const gl::testing::TempDir dir("emu-cli");
  const std::string file = dir / "sim.toml";
  std::ofstream(file) << "[sim]\npendulum_q = 30.0\npendulum_hz = 0.8\n";
  const auto r = run(kEmu, {"--config", file, "--print-lock-config"}, std::chrono::seconds(120));
  ASSERT_EQ(r.code, 0) << r.err;
  const auto keys = printed(r.out);
  EXPECT_EQ(keys.at("pendulum_q"), 30.0);
  EXPECT_EQ(keys.at("pendulum_hz"), 0.8);
}

}  // namespace
