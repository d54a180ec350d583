// The simulator studies as a user runs them (tools/guidelock-sim, the built executable): the
// JSON each prints holds the documented keys over the documented ranges, --plot writes a PNG,
// and calibrate-velocity writes a [lock] snippet that guidelockd accepts as its configuration.
#include <gtest/gtest.h>
#include <unistd.h>
#include <nlohmann/json.hpp>

#include <cmath>
#include <filesystem>
#include <fstream>
#include <regex>
#include <string>
#include <vector>

#include "support/process.hpp"
#include "tests/unit/support/temp_dir.hpp"

namespace {

using gl::testing::run;
using json = nlohmann::json;
namespace fs = std::filesystem;

const std::string kSim = GL_GUIDELOCK_SIM;
const std::string kDaemon = GL_GUIDELOCKD;

// The files these tests write, in one directory removed at the end of the run.
std::string temp_path(const std::string& name) {
  static const gl::testing::TempDir dir("sim-cli");
  return dir / name;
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

// Speeds on the command line are in um/s for every subcommand (montecarlo's --v0 too).
TEST(GuidelockSimCli, SpeedsOnTheCommandLineAreInMicronsPerSecond) {
  const json j =
      run_json({"velocity-sweep", "--v-min", "1", "--v-max", "4", "--speeds", "3", "--json"});
  ASSERT_EQ(j["rows"].size(), 3U) << j.dump();
  EXPECT_NEAR(j["rows"].front()["v_true_m_s"].get<double>(), 1e-6, 1e-12);
  EXPECT_NEAR(j["rows"].back()["v_true_m_s"].get<double>(), 4e-6, 1e-12);
  const auto bad =
      run(kSim, {"velocity-sweep", "--v-min", "4", "--v-max", "1"}, std::chrono::seconds(30));
  EXPECT_EQ(bad.code, 2);
  EXPECT_NE(bad.err.find("--v-min 4 um/s must be below --v-max 1 um/s"), std::string::npos)
      << bad.err;
  const auto help = run(kSim, {"velocity-sweep", "--help"}, std::chrono::seconds(10));
  EXPECT_NE(help.out.find("slowest speed [um/s]"), std::string::npos) << help.out;
}

// Every problem of a configuration file on a line of its own, after how many there are.
TEST(GuidelockSimCli, AConfigurationsProblemsComeOnePerLine) {
  const std::string cfg = temp_path("bad.toml");
  std::ofstream(cfg) << "[sim]\nlength_m = -1\n[lock]\nratio = 7\n";
  const auto r = run(kSim, {"--config", cfg, "lock", "--locks", "1"}, std::chrono::seconds(60));
  EXPECT_NE(r.code, 0);
  EXPECT_NE(r.err.find(cfg + ": 2 problems\n"), std::string::npos) << r.err;
  EXPECT_NE(r.err.find("\n  lock.ratio: 7 is out of range; valid range [0, 1] (at line 4)"),
            std::string::npos)
      << r.err;
  EXPECT_NE(r.err.find("\n  sim.length_m: -1 is out of range"), std::string::npos) << r.err;
  fs::remove(cfg);
}

// The studies offer what they do: lock and decel list the model strategy and default to the
// daemon's; the table studies offer no --plot; residual prints a summary without --json; the JSON
// of a campaign has one shape however many strategies ran; a mistyped --plant key is told the
// nearest one.
TEST(GuidelockSimCli, TheStudiesOfferWhatTheyDoAndKeepOneShape) {
  for (const char* study : {"lock", "decel"}) {
    const auto help = run(kSim, {study, "--help"}, std::chrono::seconds(10));
    ASSERT_EQ(help.code, 0) << help.err;
    EXPECT_NE(help.out.find("--strategy TEXT=model"), std::string::npos) << study << help.out;
    EXPECT_NE(help.out.find("guided2, model"), std::string::npos) << study << help.out;
  }
  for (const char* study : {"robustness", "scale", "loop-gain"}) {
    const auto help = run(kSim, {study, "--help"}, std::chrono::seconds(10));
    EXPECT_EQ(help.out.find("--plot"), std::string::npos) << study << help.out;
  }
  const auto plot =
      run(kSim, {"robustness", "--plot", temp_path("r.png")}, std::chrono::seconds(10));
  EXPECT_EQ(plot.code, 2) << plot.err;

  const auto residual = run(kSim, {"residual", "--duration", "10"}, std::chrono::seconds(30));
  ASSERT_EQ(residual.code, 0) << residual.err;
  EXPECT_NE(residual.out.find("residual: 10 s of free motion"), std::string::npos) << residual.out;
  EXPECT_NE(residual.out.find("passages: mean speed"), std::string::npos) << residual.out;

  const auto one =
      run(kSim, {"lock", "--strategy", "guided2", "--locks", "1", "--json", "--no-progress"},
          std::chrono::seconds(60));
  ASSERT_EQ(one.code, 0) << one.err;
  const auto j = nlohmann::json::parse(one.out);
  ASSERT_TRUE(j.contains("campaigns")) << one.out.substr(0, 400);
  EXPECT_EQ(j["campaigns"].size(), 1u);
  EXPECT_EQ(j["campaigns"][0]["strategy"], "guided2");
  EXPECT_TRUE(j["campaigns"][0].contains("summary"));
  EXPECT_FALSE(j.contains("summary"));

  const auto bad = run(kSim, {"lock", "--strategy", "guided3"}, std::chrono::seconds(10));
  EXPECT_NE(bad.err.find("valid: none, guided1, guided2, model"), std::string::npos) << bad.err;
  const auto plant = run(kSim, {"lock", "--plant", "pendulum_z=3"}, std::chrono::seconds(10));
  EXPECT_NE(plant.err.find("did you mean pendulum_hz or pendulum_q?"), std::string::npos)
      << plant.err;
}

// plot-snapshot on a study's snapshot: the event named once (title and summary), names such as
// catch_failed as text (no enhanced-text subscripts), the transmission drawn from the dark
// level, a time window that the figure spans.
TEST(GuidelockSimCli, PlotSnapshotSaysTheEventOnceAndDrawsTheWindowAskedFor) {
  const std::string dir = temp_path("plot-snapshots");
  fs::remove_all(dir);
  const auto lock = run(
      kSim, {"lock", "--strategy", "model", "--locks", "1", "--snapshots", dir, "--no-progress"},
      std::chrono::seconds(60));
  ASSERT_EQ(lock.code, 0) << lock.err;
  std::string file;
  for (const auto& e : fs::directory_iterator(dir)) file = e.path().string();
  ASSERT_FALSE(file.empty());
  const auto count = [](const std::string& text, const std::string& what) {
    std::size_t n = 0;
    for (auto at = text.find(what); at != std::string::npos; at = text.find(what, at + 1)) ++n;
    return n;
  };
  const auto text = run(kSim, {"plot-snapshot", file}, std::chrono::seconds(30));
  ASSERT_EQ(text.code, 0) << text.err;
  EXPECT_EQ(count(text.out, "attempt 1 locked"), 1u) << text.out;

  const std::string png = dir + "/p.png", script = dir + "/p.gp";
  const auto plot =
      run(kSim,
          {"plot-snapshot", file, "--plot", png, "--script", script, "--from", "-30", "--to", "10"},
          std::chrono::seconds(60));
  ASSERT_EQ(plot.code, 0) << plot.err;
  EXPECT_TRUE(fs::exists(png));
  std::ifstream in(script);
  const std::string gp((std::istreambuf_iterator<char>(in)), std::istreambuf_iterator<char>());
  EXPECT_NE(gp.find("noenhanced"), std::string::npos);
  EXPECT_EQ(gp.find(" enhanced"), std::string::npos);
  EXPECT_NE(gp.find("set xrange [-30:10]"), std::string::npos) << gp.substr(0, 600);
  EXPECT_NE(gp.find("set yrange [*<0:*]"), std::string::npos);
  const std::string title = gp.substr(
      gp.find("set multiplot"), gp.find('\n', gp.find("set multiplot")) - gp.find("set multiplot"));
  EXPECT_EQ(count(title, "attempt 1"), 1u) << title;

  const auto empty =
      run(kSim, {"plot-snapshot", file, "--plot", png, "--from", "5000"}, std::chrono::seconds(30));
  EXPECT_NE(empty.code, 0);
  EXPECT_NE(empty.err.find("no sample in [5000, end] ms"), std::string::npos) << empty.err;
  const auto alone = run(kSim, {"plot-snapshot", file, "--from", "0"}, std::chrono::seconds(30));
  EXPECT_NE(alone.err.find("go with --plot"), std::string::npos) << alone.err;
  fs::remove_all(dir);
}

TEST(GuidelockSimCli, VersionNamesTheProgramTheReleaseAndTheRevision) {
  const auto r = run(kSim, {"--version"}, std::chrono::seconds(10));
  ASSERT_EQ(r.code, 0) << r.err;
  EXPECT_TRUE(std::regex_match(r.out, std::regex(R"(guidelock-sim \d+\.\d+\.\d+ \(git \S+\)\n)")))
      << r.out;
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
  // The model strategy's curves come whole (coefficients and the range they hold over) with
  // the accuracy the actuator's gain measurement weighs them by.
  for (const char* key : {"curve1_c7 = ", "curve1_t_lo = ", "curve2_t_hi = ", "velocity_error = "})
    EXPECT_NE(text.find(key), std::string::npos) << key << " in\n" << text;
  // The daemon reads it as a configuration file (the whole check, servo design included),
  // every key under its current name.
  const auto check = run(kDaemon, {"--check-config", snippet}, std::chrono::seconds(60));
  EXPECT_EQ(check.code, 0) << check.out << check.err;
  EXPECT_NE(check.out.find(": ok\n"), std::string::npos) << check.out;
  EXPECT_EQ(check.out.find("warning"), std::string::npos) << check.out;
  fs::remove(snippet);
}

}  // namespace

// The robustness study runs the same controller, configured for the nominal plant, on a plant
// changed by --plant; every cell holds the campaign's summary per strategy.
TEST(GuidelockSimCli, RobustnessRunsTheNominalControllerOnAChangedPlant) {
  const json j =
      run_json({"robustness", "--strategy", "guided2,model", "--locks", "3", "--plant",
                "pendulum_q=30", "--plant", "pendulum_hz*=1.1", "--no-progress", "--json"});
  ASSERT_TRUE(j.contains("cells"));
  ASSERT_EQ(j["cells"].size(), 2u);
  EXPECT_EQ(j["cells"][0]["plant"], "nominal");
  const json& changed = j["cells"][1];
  EXPECT_DOUBLE_EQ(changed["changes"]["pendulum_q"].get<double>(), 30.0);
  EXPECT_NEAR(changed["changes"]["pendulum_hz"].get<double>(), 1.1, 1e-12);
  // The controller keeps the nominal plant's model.
  EXPECT_DOUBLE_EQ(j["setup"]["controller"]["pendulum_q"].get<double>(), 10.0);
  EXPECT_DOUBLE_EQ(j["setup"]["controller"]["pendulum_hz"].get<double>(), 1.0);
  for (const json& cell : j["cells"]) {
    for (const char* s : {"guided2", "model"}) {
      const json& r = cell["strategies"][s];
      EXPECT_EQ(r["locks"].get<int>() + r["n_timeout"].get<int>(), 3) << cell["plant"] << s;
      EXPECT_GE(r["first_attempt_fraction"].get<double>(), 0.0);
      EXPECT_LE(r["first_attempt_fraction"].get<double>(), 1.0);
      EXPECT_GE(r["mean_attempts"].get<double>(), 1.0);
    }
  }
}

TEST(GuidelockSimCli, RobustnessRefusesABadPlantNamingWhatIsWrong) {
  const auto unknown =
      run(kSim, {"robustness", "--plant", "pendulum_z=3"}, std::chrono::seconds(30));
  EXPECT_NE(unknown.code, 0);
  EXPECT_NE(unknown.err.find("'pendulum_z' is not a [sim] key"), std::string::npos) << unknown.err;
  const auto nan = run(kSim, {"robustness", "--plant", "pendulum_q=abc"}, std::chrono::seconds(30));
  EXPECT_NE(nan.code, 0);
  EXPECT_NE(nan.err.find("'abc' is not a number"), std::string::npos) << nan.err;
  const auto range =
      run(kSim, {"robustness", "--plant", "pendulum_q=0.1"}, std::chrono::seconds(30));
  EXPECT_NE(range.code, 0);
  EXPECT_NE(range.err.find("pendulum_q"), std::string::npos) << range.err;
  EXPECT_NE(range.err.find("valid range [0.51, 1e+07]"), std::string::npos) << range.err;
}

// The tracked detector scale as `scale` and `loop-gain` study it (docs/method.md, Section 13):
// the passages' own estimates against the truth, a step followed within seconds, and the loop's
// unity gain frequency kept at the design's on a plant with another H, where as configured it
// moves with H.
TEST(GuidelockSimCli, ScaleAndLoopGainStudyTheTrackedScaleAgainstTheTruth) {
  const json s = run_json(
      {"scale", "--duration", "20", "--step", "laser_power_W*=0.8@10", "--seed", "2", "--json"});
  ASSERT_TRUE(s.contains("passage_errors_by_speed")) << s.dump();
  EXPECT_GT(s["passages"].get<int>(), 50);
  EXPECT_LT(s["tracked"]["trans_max_error"]["rms"].get<double>(), 1e-3);
  ASSERT_TRUE(s["settle_s"]["trans_max_1pc"].is_number()) << s.dump();
  EXPECT_LT(s["settle_s"]["trans_max_1pc"].get<double>(), 3.0);
  const json g = run_json({"loop-gain", "--factors", "0.75", "--json"});
  ASSERT_EQ(g["rows"].size(), 1u) << g.dump();
  const json& row = g["rows"][0];
  ASSERT_TRUE(row["tracked"]["locked"].get<bool>()) << row.dump();
  ASSERT_TRUE(row["as_configured"]["locked"].get<bool>()) << row.dump();
  EXPECT_NEAR(row["tracked"]["ugf_error"].get<double>(), 0.0, 0.05) << row.dump();
  EXPECT_LT(row["as_configured"]["ugf_error"].get<double>(), -0.15) << row.dump();
  EXPECT_NEAR(row["as_configured"]["loop_gain_at_line"].get<double>(), 0.75, 0.03) << row.dump();
  const auto bad = run(kSim, {"scale", "--step", "pendulum_hz*=0.9@5"}, std::chrono::seconds(30));
  EXPECT_NE(bad.code, 0) << bad.err;
  EXPECT_NE(bad.err.find("--step 'pendulum_hz*=0.9@5': 'pendulum_hz' cannot drift while the "
                         "cavity runs"),
            std::string::npos)
      << bad.err;
}

// The Monte Carlo's two error models side by side: the closed loop's sizes are measured on the
// cavity (the free motion's acceleration, the estimator's scatter, its systematic errors with
// and without the tau1 force); the paper's are Section 9's draws.
TEST(GuidelockSimCli, MontecarloUsesTheClosedLoopErrorsUnlessAskedForThePapers) {
  const json closed = run_json({"montecarlo", "--samples", "2000", "--json"});
  EXPECT_EQ(closed["errors"], "closed-loop");
  EXPECT_GT(closed["a0_sigma_m_s2"].get<double>(), 1e-6);
  EXPECT_LT(closed["a0_sigma_m_s2"].get<double>(), 36e-6);
  EXPECT_LT(closed["v_error_sigma"].get<double>(), 0.03);
  EXPECT_TRUE(closed.contains("v_systematic_second"));
  EXPECT_FALSE(closed.contains("a_error_sigma"));
  const json paper = run_json({"montecarlo", "--samples", "2000", "--errors", "paper", "--json"});
  EXPECT_EQ(paper["errors"], "paper");
  EXPECT_DOUBLE_EQ(paper["a0_sigma_m_s2"].get<double>(), 36e-6);
  EXPECT_DOUBLE_EQ(paper["v_error_sigma"].get<double>(), 0.03);
  EXPECT_DOUBLE_EQ(paper["a_error_sigma"].get<double>(), 0.042);
  // Given explicitly, a size is taken as given in either model.
  const json given = run_json(
      {"montecarlo", "--samples", "2000", "--a0-sigma", "20", "--v-error", "0.01", "--json"});
  EXPECT_DOUBLE_EQ(given["a0_sigma_m_s2"].get<double>(), 20e-6);
  EXPECT_DOUBLE_EQ(given["v_error_sigma"].get<double>(), 0.01);
  const auto bad = run(kSim, {"montecarlo", "--errors", "mine"}, std::chrono::seconds(30));
  EXPECT_NE(bad.code, 0);
  EXPECT_NE(bad.err.find("--errors"), std::string::npos) << bad.err;
}

// A --plot path that cannot be written is refused before the study runs (gnuplot would write
// the PNG to the terminal), and every usage error exits 2.
TEST(GuidelockSimCli, RefusesAPlotPathItCannotWriteAndExitsTwoOnUsageErrors) {
  const auto r =
      run(kSim, {"lock", "--locks", "1", "--plot", "/nonexistent/x.png"}, std::chrono::seconds(30));
  EXPECT_EQ(r.code, 2);
  EXPECT_TRUE(r.out.empty()) << r.out.size() << " bytes on stdout";
  EXPECT_NE(r.err.find("no directory /nonexistent"), std::string::npos) << r.err;
  const auto dir = run(kSim, {"residual", "--json", "--plot", "/tmp"}, std::chrono::seconds(30));
  EXPECT_EQ(dir.code, 2);
  EXPECT_NE(dir.err.find("it is a directory"), std::string::npos) << dir.err;
  EXPECT_EQ(run(kSim, {"lock", "--locks", "abc"}, std::chrono::seconds(30)).code, 2);
  EXPECT_EQ(run(kSim, {"no-such-study"}, std::chrono::seconds(30)).code, 2);
  EXPECT_EQ(run(kSim, {"lock", "--help"}, std::chrono::seconds(30)).code, 0);
}
