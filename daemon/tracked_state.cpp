// See tracked_state.hpp.
#include "daemon/tracked_state.hpp"

#include <unistd.h>

#include <cmath>
#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <stdexcept>
#include <string_view>

#include <fmt/format.h>
#include <toml++/toml.h>

#include "config/version.hpp"

namespace gl::daemon {
namespace {

namespace fs = std::filesystem;

std::optional<lock::ScaleSource> parse_source(std::string_view s) {
  for (const auto src :
       {lock::ScaleSource::kConfigured, lock::ScaleSource::kRestored, lock::ScaleSource::kPassages,
        lock::ScaleSource::kLock, lock::ScaleSource::kLine}) {
    if (lock::to_string(src) == s) return src;
  }
  return std::nullopt;
}

bool measured(const lock::TrackedScale& s) {
  for (const auto src :
       {s.trans_max_source, s.pdh_gain_source, s.actuator_source, s.offset_source}) {
    if (src != lock::ScaleSource::kConfigured) return true;
  }
  return false;
}

// The configured values a tracked set was tracked from, as the file keeps them.
struct Configured {
  const char* key;
  double lock::ControllerOptions::*field;
};
constexpr Configured kConfigured[] = {
    {"trans_max_V", &lock::ControllerOptions::trans_max_V},
    {"trans_offset_V", &lock::ControllerOptions::trans_offset_V},
    {"pdh_offset_V", &lock::ControllerOptions::pdh_offset_V},
    {"pdh_gain_V_per_m", &lock::ControllerOptions::pdh_gain_V_per_m},
    {"actuator_gain_m_s2_per_V", &lock::ControllerOptions::actuator_gain_m_s2_per_V},
};

}  // namespace

std::string tracked_state_path(const setup::DaemonOptions& o) {
  if (!o.persist_tracked) return {};
  fs::path dir = o.state_dir;
  if (dir.empty()) {
    // systemd's StateDirectory= is passed as $STATE_DIRECTORY (several separated by ':').
    const char* state = std::getenv("STATE_DIRECTORY");
    if (state == nullptr || *state == '\0') return {};
    std::string first(state);
    dir = first.substr(0, first.find(':'));
  }
  return (dir / fmt::format("tracked-{}.toml", o.cavity)).string();
}

std::optional<RestoredScale> read_tracked(const std::string& path, const std::string& cavity,
                                          const lock::ControllerOptions& o, double now_unix_s,
                                          std::string& why) {
  std::error_code ec;
  if (!fs::exists(path, ec)) {
    if (ec) throw std::runtime_error(fmt::format("{}: {}", path, ec.message()));
    why = "no tracked values kept yet";
    return std::nullopt;
  }
  toml::table t;
  try {
    t = toml::parse_file(path);
  } catch (const toml::parse_error& e) {
    throw std::runtime_error(
        fmt::format("{}: not a tracked-values file: {}", path, std::string(e.description())));
  }
  const auto number = [&](const char* section, const char* key) {
    const auto v = t[section][key].value<double>();
    if (!v || !std::isfinite(*v)) {
      throw std::runtime_error(
          fmt::format("{}: [{}] {} is missing or not a finite number", path, section, key));
    }
    return *v;
  };
  const auto source = [&](const char* key) {
    const auto v = t["tracked"][key].value<std::string>();
    const auto s = v ? parse_source(*v) : std::nullopt;
    if (!s) {
      throw std::runtime_error(fmt::format(
          "{}: [tracked] {} is missing or not one of configured, restored, passages, lock, line",
          path, key));
    }
    return *s;
  };
  if (t["cavity"].value_or(std::string()) != cavity) {
    why = fmt::format("{} holds the tracked values of cavity '{}', not '{}'", path,
                      t["cavity"].value_or(std::string("?")), cavity);
    return std::nullopt;
  }
  for (const auto& c : kConfigured) {
    const double then = number("configured", c.key);
    if (then != o.*c.field) {
      why = fmt::format(
          "lock.{} is configured {:g}, the kept values were tracked from {:g}: starting from the "
          "configuration",
          c.key, o.*c.field, then);
      return std::nullopt;
    }
  }
  RestoredScale r;
  lock::TrackedScale& s = r.scale;
  s.trans_max_V = number("tracked", "trans_max_V");
  s.trans_max_sigma = number("tracked", "trans_max_sigma");
  s.trans_offset_V = number("tracked", "trans_offset_V");
  s.trans_offset_sigma_V = number("tracked", "trans_offset_sigma_V");
  s.pdh_offset_V = number("tracked", "pdh_offset_V");
  s.pdh_offset_sigma_V = number("tracked", "pdh_offset_sigma_V");
  s.pdh_gain_V_per_m = number("tracked", "pdh_gain_V_per_m");
  s.pdh_gain_sigma = number("tracked", "pdh_gain_sigma");
  s.actuator_ratio = number("tracked", "actuator_ratio");
  s.actuator_sigma = number("tracked", "actuator_sigma");
  s.trans_max_source = source("trans_max_source");
  s.offset_source = source("offset_source");
  s.pdh_gain_source = source("pdh_gain_source");
  s.actuator_source = source("actuator_source");
  if (!measured(s)) {
    why = "the kept values were never measured";
    return std::nullopt;
  }
  r.age_s = std::max(0.0, now_unix_s - number("file", "written_unix_s"));
  // The walk the tracking assumes, over the time the values lay in the file: relative for the
  // scales, times offset_error_V for the offsets (lock/scale_tracker.hpp).
  const double walk2 = o.scale_walk * o.scale_walk * r.age_s;
  const auto widen = [&](double sigma, double scale) {
    return std::sqrt(sigma * sigma + walk2 * scale * scale);
  };
  s.trans_max_sigma = widen(s.trans_max_sigma, 1.0);
  s.pdh_gain_sigma = widen(s.pdh_gain_sigma, 1.0);
  s.actuator_sigma = widen(s.actuator_sigma, 1.0);
  s.trans_offset_sigma_V = widen(s.trans_offset_sigma_V, o.offset_error_V);
  s.pdh_offset_sigma_V = widen(s.pdh_offset_sigma_V, o.offset_error_V);
  return r;
}

void write_tracked(const std::string& path, const std::string& cavity, const lock::TrackedScale& s,
                   const lock::ControllerOptions& o, double now_unix_s) {
  std::error_code ec;
  if (!measured(s)) {
    fs::remove(path, ec);
    if (ec) throw std::runtime_error(fmt::format("{}: cannot remove: {}", path, ec.message()));
    return;
  }
  const fs::path p(path);
  if (p.has_parent_path()) {
    fs::create_directories(p.parent_path(), ec);
    if (ec) {
      throw std::runtime_error(
          fmt::format("{}: cannot create its directory: {}", path, ec.message()));
    }
  }
  toml::table configured;
  for (const auto& c : kConfigured) configured.insert(c.key, o.*c.field);
  toml::table tracked{
      {"trans_max_V", s.trans_max_V},
      {"trans_max_sigma", s.trans_max_sigma},
      {"trans_max_source", std::string(lock::to_string(s.trans_max_source))},
      {"trans_offset_V", s.trans_offset_V},
      {"trans_offset_sigma_V", s.trans_offset_sigma_V},
      {"pdh_offset_V", s.pdh_offset_V},
      {"pdh_offset_sigma_V", s.pdh_offset_sigma_V},
      {"offset_source", std::string(lock::to_string(s.offset_source))},
      {"pdh_gain_V_per_m", s.pdh_gain_V_per_m},
      {"pdh_gain_sigma", s.pdh_gain_sigma},
      {"pdh_gain_source", std::string(lock::to_string(s.pdh_gain_source))},
      {"actuator_ratio", s.actuator_ratio},
      {"actuator_sigma", s.actuator_sigma},
      {"actuator_source", std::string(lock::to_string(s.actuator_source))},
  };
  toml::table file{{"cavity", cavity},
                   {"file", toml::table{{"written_unix_s", now_unix_s},
                                        {"written_by", version_line("guidelockd")}}},
                   {"configured", configured},
                   {"tracked", tracked}};
  const std::string tmp = fmt::format("{}.{}.tmp", path, ::getpid());
  {
    std::ofstream out(tmp, std::ios::trunc);
    out << "# guidelockd's tracked detector scale (docs/method.md, Section 13); rewritten while "
           "it runs.\n"
        << file << "\n";
    out.flush();
    if (!out) {
      fs::remove(tmp, ec);
      throw std::runtime_error(fmt::format("{}: cannot write", tmp));
    }
  }
  fs::rename(tmp, path, ec);
  if (ec) {
    std::error_code ignore;
    fs::remove(tmp, ignore);
    throw std::runtime_error(fmt::format("{}: cannot replace: {}", path, ec.message()));
  }
}

std::string tracked_warning(const lock::TrackedScale& s, const lock::ControllerOptions& o) {
  std::string out;
  const auto add = [&](const std::string& w) { out += (out.empty() ? "" : "; ") + w; };
  if (s.warnings & lock::scale_warning::kDrift) {
    std::string what;
    const auto part = [&](const char* name, double tracked, double configured, const char* unit) {
      const double d = tracked / configured - 1.0;
      if (std::fabs(d) <= o.scale_warn) return;
      what +=
          fmt::format("{}{} {:.4g}{} is {:+.0f} % from the configured {:.4g}{}",
                      what.empty() ? "" : ", ", name, tracked, unit, 100.0 * d, configured, unit);
    };
    part("T_max", s.trans_max_V - s.trans_offset_V, o.trans_max_V - o.trans_offset_V, " V");
    part("H", std::fabs(s.pdh_gain_V_per_m), std::fabs(o.pdh_gain_V_per_m), " V/m");
    part("the actuator", s.actuator_ratio, 1.0, "");
    add(fmt::format(
        "drift: {} (beyond scale_warn {:.0f} %, the range the curves, thresholds and servo were "
        "checked over; configure the new value, or find what moved)",
        what, 100.0 * o.scale_warn));
  }
  if (s.warnings & lock::scale_warning::kClipping) {
    add(fmt::format(
        "clipping: T_max {:.4g} V reaches the ADC's full scale ({:.4g} V): the lock and the "
        "slowest passages clip (lower the transmission detector's gain)",
        s.trans_max_V, s.clip_V));
  }
  return out;
}

}  // namespace gl::daemon
