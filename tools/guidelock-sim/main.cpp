// guidelock-sim: offline studies on the simulated cavity (residual study, and later the
// velocity-estimator sweeps). Each subcommand lives in its own file (commands.hpp).
#include <exception>
#include <iostream>
#include <vector>

#include <CLI/CLI.hpp>

#include "config/version.hpp"
#include "tools/guidelock-sim/commands.hpp"

int main(int argc, char** argv) {
  CLI::App app{"guidelock-sim: studies on the simulated suspended cavity"};
  app.set_version_flag("--version", gl::version_line("guidelock-sim"));
  gl::tools::CommonOptions common;
  app.add_option("--config", common.config_path,
                 "guidelockd configuration file (TOML), read and checked as guidelockd reads it; "
                 "the studies use its [sim], [lock], [servo] and [loop] sections")
      ->check(CLI::ExistingFile);
  app.require_subcommand(1);

  std::vector<gl::tools::Command> commands;
  commands.push_back(gl::tools::add_residual_command(app, common));
  commands.push_back(gl::tools::add_velocity_sweep_command(app, common));
  commands.push_back(gl::tools::add_calibrate_velocity_command(app, common));
  commands.push_back(gl::tools::add_decel_command(app, common));
  commands.push_back(gl::tools::add_lock_command(app, common));
  commands.push_back(gl::tools::add_montecarlo_command(app, common));
  commands.push_back(gl::tools::add_robustness_command(app, common));
  commands.push_back(gl::tools::add_scale_command(app, common));
  commands.push_back(gl::tools::add_loop_gain_command(app, common));
  commands.push_back(gl::tools::add_plot_snapshot_command(app, common));

  try {
    app.parse(argc, argv);
  } catch (const CLI::ParseError& e) {
    // --help and --version exit 0; every usage error exits 2, as documented (CLI11's own
    // codes are 105-114).
    return app.exit(e) == 0 ? 0 : 2;
  }
  try {
    for (const auto& c : commands) {
      if (c.app->parsed()) return c.run();
    }
  } catch (const std::exception& e) {
    std::cerr << "guidelock-sim: " << e.what() << "\n";
    return 1;
  }
  return 2;
}
