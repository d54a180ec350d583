// Parameter tables: one description per tunable field of an Options struct.
//
// Every Options struct of the pure libraries publishes a table of Param<Options> rows:
// the snake_case key used in configuration files and in `set KEY=VALUE` commands, the unit,
// a one-line description, the member it maps to and the inclusive valid range. The same table
// drives range validation, configuration loading, the DDS parameter commands and the docs, so a
// field cannot be settable in one place and unchecked in another.
//
// Nothing here is real-time code: validation builds error strings.
#pragma once

#include <cmath>
#include <cstdint>
#include <optional>
#include <span>
#include <stdexcept>
#include <string>
#include <string_view>
#include <type_traits>
#include <utility>
#include <variant>
#include <vector>

#include <fmt/format.h>

namespace gl {

// One problem with one setting: the key it concerns and a sentence a person understands.
struct ConfigError {
  std::string key;
  std::string message;
};

using ConfigErrors = std::vector<ConfigError>;

// Joins errors as "key: message; key: message" for exception texts.
inline std::string join_errors(const ConfigErrors& errors) {
  std::string out;
  for (const auto& e : errors) {
    if (!out.empty()) out += "; ";
    out += e.key + ": " + e.message;
  }
  return out;
}

// Setup errors end to end: every problem found by a setup step (prepare, design_servo, the
// Loop, the Cavity, a backend, the configuration file), keyed "section.key" as in the
// configuration, in one exception. A caller that reports them lists errors(); one that only
// has room for a line uses what(), which joins them. Derives from std::invalid_argument: a bad
// setting is an invalid argument of the step that refuses it.
class ConfigException : public std::invalid_argument {
 public:
  explicit ConfigException(ConfigErrors errors)
      : std::invalid_argument(join_errors(errors)), errors_(std::move(errors)) {}
  ConfigException(std::string key, std::string message)
      : ConfigException(ConfigErrors{{std::move(key), std::move(message)}}) {}
  const ConfigErrors& errors() const noexcept { return errors_; }

 private:
  ConfigErrors errors_;
};

// `errors` with `prefix` before every key ("sim." + "finesse"), for a module's validate()
// errors leaving the module.
inline ConfigErrors prefixed(ConfigErrors errors, std::string_view prefix) {
  for (auto& e : errors) e.key = std::string(prefix) + e.key;
  return errors;
}

template <class Options>
struct Param {
  using Member = std::variant<double Options::*, int Options::*, bool Options::*>;
  std::string_view key;   // snake_case, unique within a table
  std::string_view unit;  // SI unit, "1" for dimensionless, "" for flags
  std::string_view doc;   // one line
  Member member;
  double min;  // inclusive
  double max;  // inclusive
};

template <class Options>
double get_param(const Options& o, const Param<Options>& p) {
  return std::visit([&](auto m) { return static_cast<double>(o.*m); }, p.member);
}

template <class Options>
bool is_integral(const Param<Options>& p) {
  return !std::holds_alternative<double Options::*>(p.member);
}

inline std::string format_range(double min, double max, std::string_view unit, bool integral) {
  const std::string u = unit.empty() || unit == "1" ? "" : fmt::format(" {}", unit);
  if (integral) return fmt::format("[{:.0f}, {:.0f}]{}", min, max, u);
  return fmt::format("[{:g}, {:g}]{}", min, max, u);
}

// Sets one field from a number, checking finiteness, integrality and range. Returns the error
// (and leaves `o` untouched) when the value is not valid for that field.
template <class Options>
std::optional<ConfigError> set_param(Options& o, const Param<Options>& p, double value) {
  const bool integral = is_integral(p);
  const std::string range = format_range(p.min, p.max, p.unit, integral);
  if (!std::isfinite(value)) {
    return ConfigError{std::string(p.key),
                       fmt::format("{} is not a finite number; valid range {}", value, range)};
  }
  if (integral && std::trunc(value) != value) {
    return ConfigError{std::string(p.key),
                       fmt::format("{:g} is not a whole number; valid range {}", value, range)};
  }
  if (value < p.min || value > p.max) {
    return ConfigError{std::string(p.key),
                       fmt::format("{:g} is out of range; valid range {}", value, range)};
  }
  std::visit(
      [&](auto m) {
        using T = std::remove_reference_t<decltype(o.*m)>;
        if constexpr (std::is_same_v<T, bool>) {
          o.*m = value != 0.0;
        } else {
          o.*m = static_cast<T>(value);
        }
      },
      p.member);
  return std::nullopt;
}

// Checks every field of `o` against its row; appends one error per bad field.
template <class Options>
void check_ranges(const Options& o, std::span<const Param<Options>> table, ConfigErrors& errors,
                  std::string_view prefix = {}) {
  for (const auto& p : table) {
    const double v = get_param(o, p);
    Options copy = o;
    if (auto e = set_param(copy, p, v)) {
      e->key = std::string(prefix) + e->key;
      errors.push_back(std::move(*e));
    }
  }
}

// String-valued keys: the generic Param table maps numbers only, so the few string settings
// have their own small table of the same shape (key, doc, valid values, accessor).
template <class O>
struct StringParam {
  std::string_view key;
  std::string_view doc;
  std::string_view valid;  // the valid values, for messages ("realtime or freerun")
  bool (*set)(O& o, std::string_view value);  // false (o untouched) when not valid
  std::string (*get)(const O& o);
};

template <class Options>
const Param<Options>* find_param(std::span<const Param<Options>> table, std::string_view key) {
  for (const auto& p : table) {
    if (p.key == key) return &p;
  }
  return nullptr;
}

}  // namespace gl
