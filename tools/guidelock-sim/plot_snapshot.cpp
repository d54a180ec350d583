// `guidelock-sim plot-snapshot FILE.h5 --plot FILE.png`: one snapshot (guidelockd's or a
// study's) drawn as the commissioner reads it: PDH, transmission and the actuator command on one
// time axis around the event, the controller's marks (force edges, passages, servo on) as
// vertical lines, and the attempt's numbers in the title. Without --plot it prints what the file
// holds (--json: as JSON).
#include <algorithm>
#include <cmath>
#include <fstream>
#include <iostream>
#include <memory>
#include <optional>
#include <sstream>
#include <stdexcept>

#include <fmt/format.h>
#include <nlohmann/json.hpp>

#include "snapshot/snapshot.hpp"
#include "tools/guidelock-sim/commands.hpp"
#include "tools/guidelock-sim/common.hpp"
#include "tools/guidelock-sim/output.hpp"

namespace gl::tools {
namespace {

struct PlotArgs {
  std::string file;
  std::string plot_path;
  std::string script_path;
  bool json = false;
  int columns = 1600;
  std::optional<double> from_ms, to_ms;  // the window drawn, in ms from the event
};

std::string num(double v, double scale, const char* spec) {
  return std::isfinite(v) ? fmt::format(fmt::runtime(spec), v * scale) : std::string("-");
}

// The attempt's strategy and measured numbers (what the event's note does not say).
std::string record_numbers(const lock::AttemptRecord& r) {
  return fmt::format("{} | v1 {} v2 {} um/s | tau1 {} tau2 {} tau3 {} ms | vd {} um/s",
                     lock::to_string(r.strategy), num(r.v1_m_s, 1e6, "{:+.2f}"),
                     num(r.v2_m_s, 1e6, "{:+.2f}"), num(r.tau1_s, 1e3, "{:.1f}"),
                     num(r.tau2_s, 1e3, "{:.2f}"), num(r.tau3_s, 1e3, "{:.2f}"),
                     num(r.vd_m_s, 1e6, "{:+.3f}"));
}

// The title's second line: the event once (the note: "attempt 28 aborted (catch_failed)", "fault
// overrun", ...), then the record's numbers where there is a record.
std::string record_line(const snapshot::Snapshot& s) {
  return s.record ? s.note + " | " + record_numbers(*s.record) : s.note;
}

// The samples drawn: [i0, i1) of the snapshot, the window --from/--to asks for (all by default).
struct Window {
  std::size_t i0 = 0, i1 = 0;
};
Window window(const snapshot::Snapshot& s, const PlotArgs& a) {
  const double ms_per_sample = 1e3 / s.sample_rate_hz;
  const double t_first = static_cast<double>(s.first_sample - s.trigger_sample) * ms_per_sample;
  for (const auto& [name, v] : {std::pair{"--from", a.from_ms}, std::pair{"--to", a.to_ms}}) {
    if (v && !std::isfinite(*v)) throw std::invalid_argument(std::string(name) + ": not a number");
  }
  // The first sample at or after `from`, and one past the last at or before `to`.
  const auto clamped = [&](double i) {
    return static_cast<std::size_t>(std::clamp(i, 0.0, static_cast<double>(s.size())));
  };
  Window w{
      a.from_ms ? clamped(std::ceil((*a.from_ms - t_first) / ms_per_sample - 1e-9)) : 0,
      a.to_ms ? clamped(std::floor((*a.to_ms - t_first) / ms_per_sample + 1e-9) + 1.0) : s.size()};
  if (w.i1 <= w.i0) {
    throw std::invalid_argument(fmt::format(
        "--from/--to: no sample in [{}, {}] ms; the snapshot spans {:.3f} to {:.3f} ms from the "
        "event",
        a.from_ms ? fmt::format("{:g}", *a.from_ms) : "start",
        a.to_ms ? fmt::format("{:g}", *a.to_ms) : "end", t_first,
        t_first + static_cast<double>(s.size() - 1) * ms_per_sample));
  }
  return w;
}

// The marks of one kind in the window, as times [ms from the event], those closer than
// `min_gap_ms` merged.
std::vector<double> mark_times(const snapshot::Snapshot& s, const Window& w, std::uint8_t bit,
                               double min_gap_ms) {
  std::vector<double> out;
  for (std::size_t i = w.i0; i < w.i1; ++i) {
    if ((snapshot::drawn_marks(s, i) & bit) == 0) continue;
    const double t = (static_cast<double>(s.first_sample + static_cast<std::int64_t>(i)) -
                      static_cast<double>(s.trigger_sample)) /
                     s.sample_rate_hz * 1e3;
    if (out.empty() || t - out.back() >= min_gap_ms) out.push_back(t);
  }
  return out;
}

std::string plot_script(const snapshot::Snapshot& s, const PlotArgs& a) {
  const Window w = window(s, a);
  const std::size_t n = w.i1 - w.i0;
  const std::size_t cols = std::max<std::size_t>(1, std::min<std::size_t>(n, a.columns));
  const double ms_per_sample = 1e3 / s.sample_rate_hz;
  const double t_first =
      static_cast<double>(s.first_sample + static_cast<std::int64_t>(w.i0) - s.trigger_sample) *
      ms_per_sample;
  const double span_ms = static_cast<double>(n) * ms_per_sample;
  const double gap = span_ms / static_cast<double>(cols);
  std::ostringstream o;
  // noenhanced: names such as catch_failed are text, not a subscript.
  o << "set terminal pngcairo size 1200,900 noenhanced font ',10'\n"
    << "set output '" << a.plot_path << "'\n"
    << "set multiplot layout 3,1 title \"" << s.id << "  (" << snapshot::to_string(s.trigger)
    << ")\\n"
    << record_line(s) << "\" font ',11'\n"
    << "set grid\nset lmargin 12\nset xrange [" << a.from_ms.value_or(t_first) << ":"
    << a.to_ms.value_or(t_first + span_ms)
    << "]\n"
    // Room above and below the traces: a locked transmission is not drawn on the frame.
    << "set offsets 0, 0, graph 0.08, graph 0.08\n";
  // The controller's marks, on every panel.
  const struct {
    std::uint8_t bit;
    const char* style;
  } kinds[] = {{lock::mark::kForceEdge, "lc rgb '#d62728' lw 1.5"},
               {lock::mark::kCrossing, "lc rgb '#1f77b4' dt 2"},
               {lock::mark::kServoOn, "lc rgb '#2ca02c' lw 2"},
               {lock::mark::kRecord, "lc rgb 'black' dt 3"}};
  int arrow = 1;
  for (const auto& k : kinds) {
    for (double t : mark_times(s, w, k.bit, gap)) {
      o << "set arrow " << arrow++ << " from " << t << ", graph 0 to " << t << ", graph 1 nohead "
        << k.style << "\n";
      if (arrow > 400) break;
    }
  }
  // Min/max envelopes over pixel columns: a one-sample pulse stays one column wide.
  const auto envelope = [&](const std::vector<float>& v) {
    std::ostringstream d;
    for (std::size_t c = 0; c < cols; ++c) {
      const std::size_t i0 = c * n / cols, i1 = std::max(i0 + 1, (c + 1) * n / cols);
      float lo = v[w.i0 + i0], hi = v[w.i0 + i0];
      for (std::size_t i = i0; i < i1 && i < n; ++i) {
        lo = std::min(lo, v[w.i0 + i]);
        hi = std::max(hi, v[w.i0 + i]);
      }
      d << t_first + static_cast<double>(i0) * ms_per_sample << ' ' << lo << ' ' << hi << '\n';
    }
    d << "e\n";
    return d.str();
  };
  const struct {
    const std::vector<float>* v;
    const char* label;
    const char* colour;
  } panels[] = {{&s.pdh_V, "PDH [V]", "#1f77b4"},
                {&s.trans_V, "transmission [V]", "#ff7f0e"},
                {&s.out_V, "actuator command [V]", "#d62728"}};
  for (std::size_t p = 0; p < 3; ++p) {
    o << "set ylabel '" << panels[p].label << "'\n";
    // The transmission from the dark level up: a held lock is a flat line near T_max, not the
    // converter's last bits magnified into what looks like a noisy lock.
    o << (p == 1 ? "set yrange [*<0:*]\n" : "set yrange [*:*]\n");
    if (p == 2) {
      o << "set xlabel 'time from the event [ms] (red: force edges, blue: PDH crossings, not "
           "drawn while locked; green: servo on; black: attempt ended)'\n";
    }
    o << "plot '-' using 1:2:3 with filledcurves lc rgb '" << panels[p].colour
      << "' notitle, '' using 1:2 with lines lc rgb '" << panels[p].colour
      << "' notitle, '' using 1:3 with lines lc rgb '" << panels[p].colour << "' notitle\n";
    const std::string d = envelope(*panels[p].v);
    o << d << d << d;
  }
  o << "unset multiplot\n";
  return o.str();
}

nlohmann::json summary_json(const snapshot::Snapshot& s) {
  std::size_t edges = 0, crossings = 0;
  for (const auto m : s.marks) {
    edges += (m & lock::mark::kForceEdge) != 0;
    crossings += (m & lock::mark::kCrossing) != 0;
  }
  nlohmann::json j{{"id", s.id},
                   {"trigger", std::string(snapshot::to_string(s.trigger))},
                   {"note", s.note},
                   {"cavity", s.context.cavity},
                   {"source", s.context.source},
                   {"version", s.context.version},
                   {"samples", s.size()},
                   {"sample_rate_hz", s.sample_rate_hz},
                   {"t0_s", s.t0_s()},
                   {"trigger_time_s", s.trigger_time_s()},
                   {"force_edges", edges},
                   {"crossings", crossings},
                   {"param_revision", s.context.param_revision}};
  if (s.record) {
    j["attempt"] = s.record->attempt;
    j["outcome"] = std::string(lock::to_string(s.record->outcome));
  }
  return j;
}

}  // namespace

Command add_plot_snapshot_command(CLI::App& app, const CommonOptions&) {
  auto args = std::make_shared<PlotArgs>();
  CLI::App* sub = app.add_subcommand(
      "plot-snapshot",
      "draw a full-rate snapshot (an HDF5 file of guidelockd or of decel/lock --snapshots)");
  sub->add_option("file", args->file, "the snapshot (.h5)")->required()->check(CLI::ExistingFile);
  sub->add_option("--plot", args->plot_path, "write the figure to this PNG (gnuplot)")
      ->check(writable_file());
  sub->add_option("--columns", args->columns,
                  "pixel columns the samples are reduced to (min and max of each)")
      ->check(CLI::Range(100, 20000))
      ->capture_default_str();
  sub->add_flag("--json", args->json, "print what the file holds as JSON");
  sub->add_option_function<double>(
      "--from", [args](double v) { args->from_ms = v; },
      "with --plot: draw from this time [ms from the event; negative: before it]");
  sub->add_option_function<double>(
      "--to", [args](double v) { args->to_ms = v; }, "with --plot: draw up to this time [ms]");
  sub->add_option("--script", args->script_path,
                  "with --plot: also write the gnuplot script here (to adjust the figure)")
      ->check(writable_file());
  auto run = [args]() {
    const snapshot::Snapshot s = snapshot::read_hdf5(args->file);
    if (s.size() == 0) throw std::runtime_error(args->file + ": the snapshot holds no samples");
    if ((args->from_ms || args->to_ms || !args->script_path.empty()) && args->plot_path.empty()) {
      throw std::invalid_argument("--from, --to and --script go with --plot");
    }
    if (!args->plot_path.empty()) {
      const std::string script = plot_script(s, *args);
      if (!args->script_path.empty()) {
        std::ofstream f(args->script_path);
        f << script;
        if (!f) throw std::runtime_error("--script: cannot write " + args->script_path);
      }
      run_gnuplot(script);
    }
    if (args->json) {
      std::cout << summary_json(s).dump(2) << '\n';
    } else {
      std::cout << fmt::format(
          "{}: {} ({}), {} samples at {:g} Hz, {:.4f} s to {:.4f} s, event "
          "at {:.4f} s{}{}\n",
          s.id, snapshot::to_string(s.trigger), s.note, s.size(), s.sample_rate_hz, s.t0_s(),
          s.t0_s() + static_cast<double>(s.size()) / s.sample_rate_hz, s.trigger_time_s(),
          // The record's numbers (the note above says what the event was).
          s.record ? "; " + record_numbers(*s.record) : std::string(),
          args->plot_path.empty() ? "" : "; plotted to " + args->plot_path);
    }
    return 0;
  };
  return Command{sub, run};
}

}  // namespace gl::tools
