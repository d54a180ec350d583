// The subcommands of guidelock-sim. Each add_*_command() creates its CLI11 subcommand on `app`
// and returns the function that runs it after parsing (exit status).
#pragma once

#include <functional>

#include <CLI/CLI.hpp>

namespace gl::tools {

struct Command {
  CLI::App* app;
  std::function<int()> run;
};

// Options every subcommand shares (set on the top-level app).
struct CommonOptions {
  std::string config_path;  // guidelockd configuration file; empty: defaults
};

Command add_residual_command(CLI::App& app, const CommonOptions& common);
Command add_velocity_sweep_command(CLI::App& app, const CommonOptions& common);
Command add_calibrate_velocity_command(CLI::App& app, const CommonOptions& common);
Command add_decel_command(CLI::App& app, const CommonOptions& common);
Command add_lock_command(CLI::App& app, const CommonOptions& common);
Command add_montecarlo_command(CLI::App& app, const CommonOptions& common);
Command add_robustness_command(CLI::App& app, const CommonOptions& common);
Command add_scale_command(CLI::App& app, const CommonOptions& common);
Command add_loop_gain_command(CLI::App& app, const CommonOptions& common);
Command add_plot_snapshot_command(CLI::App& app, const CommonOptions& common);

}  // namespace gl::tools
