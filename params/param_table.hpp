// Parameter tables: one description per tunable field of an Options struct.
//
// Every Options struct publishes one table of Param<Options> rows, numbers, booleans and texts
// (strings and enums) alike: the snake_case key used in configuration files and in `set
// KEY=VALUE` commands, the unit, a one-line description, the member it maps to and the
// inclusive valid range (or, for a text, its valid values). The same table
// drives range validation, configuration loading, the DDS parameter commands and the docs, so a
// field cannot be settable in one place and unchecked in another.
//
// Nothing here is real-time code: validation builds error strings.
#pragma once

#include <cmath>
#include <cstdint>
#include <cstring>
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

// A string-valued field: a name, a path, or one of a list (an enum): how it is read and set.
template <class Options>
struct TextField {
  std::string_view valid;                           // the valid values, for messages
  bool (*set)(Options& o, std::string_view value);  // false (o untouched) when not valid
  std::string (*get)(const Options& o);
};

// One tunable field of an Options struct: a number (double or int), a boolean, or a text
// (TextField: strings and enums). min and max are the inclusive range of a number (0 and 1 for
// a boolean, unused for a text).
template <class Options>
struct Param {
  using Member =
      std::variant<double Options::*, int Options::*, bool Options::*, TextField<Options>>;
  std::string_view key;   // snake_case, unique within a table
  std::string_view unit;  // SI unit, "1" for dimensionless, "" for flags and texts
  std::string_view doc;   // one line
  Member member;
  double min = 0.0;  // inclusive
  double max = 0.0;  // inclusive
  // The key's former name, when it was renamed to end with its unit (README, "Layout"): a
  // configuration file may still use it, with a warning naming `key`; a set command is told the
  // new name. Empty for a key that was never renamed.
  std::string_view former = {};
};

template <class Options>
bool is_text(const Param<Options>& p) {
  return std::holds_alternative<TextField<Options>>(p.member);
}

template <class Options>
bool is_bool(const Param<Options>& p) {
  return std::holds_alternative<bool Options::*>(p.member);
}

template <class Options>
bool is_integral(const Param<Options>& p) {
  return std::holds_alternative<int Options::*>(p.member) || is_bool(p);
}

// The value of a number or boolean row as a double (NaN for a text row).
template <class Options>
double get_param(const Options& o, const Param<Options>& p) {
  return std::visit(
      [&](const auto& m) -> double {
        if constexpr (std::is_same_v<std::decay_t<decltype(m)>, TextField<Options>>) {
          return std::nan("");
        } else {
          return static_cast<double>(o.*m);
        }
      },
      p.member);
}

// Whether two option sets hold the same value in a number or boolean row, bit for bit: a value
// set to the one in force changes nothing, and -0 is not 0.
template <class Options>
bool same_param(const Options& a, const Options& b, const Param<Options>& p) {
  const double x = get_param(a, p), y = get_param(b, p);
  return std::memcmp(&x, &y, sizeof x) == 0;
}

// The value of a text row (empty for a number or boolean row).
template <class Options>
std::string get_text(const Options& o, const Param<Options>& p) {
  if (const auto* t = std::get_if<TextField<Options>>(&p.member)) return t->get(o);
  return {};
}

inline std::string format_range(double min, double max, std::string_view unit, bool integral) {
  const std::string u = unit.empty() || unit == "1" ? "" : fmt::format(" {}", unit);
  if (integral) return fmt::format("[{:.0f}, {:.0f}]{}", min, max, u);
  return fmt::format("[{:g}, {:g}]{}", min, max, u);
}

// Sets one number or boolean field, checking finiteness, integrality and range. Returns the
// error (and leaves `o` untouched) when the value is not valid for that field, or the row is a
// text.
template <class Options>
std::optional<ConfigError> set_param(Options& o, const Param<Options>& p, double value) {
  if (const auto* t = std::get_if<TextField<Options>>(&p.member)) {
    return ConfigError{std::string(p.key),
                       fmt::format("takes a text, not a number; valid values: {}", t->valid)};
  }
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
      [&](const auto& m) {
        using M = std::decay_t<decltype(m)>;
        if constexpr (!std::is_same_v<M, TextField<Options>>) {
          using T = std::remove_reference_t<decltype(o.*m)>;
          if constexpr (std::is_same_v<T, bool>) {
            o.*m = value != 0.0;
          } else {
            o.*m = static_cast<T>(value);
          }
        }
      },
      p.member);
  return std::nullopt;
}

// Sets one text field. Returns the error (and leaves `o` untouched) when the value is not one
// of the field's valid values, or the row is a number or boolean.
template <class Options>
std::optional<ConfigError> set_text(Options& o, const Param<Options>& p, std::string_view value) {
  const auto* t = std::get_if<TextField<Options>>(&p.member);
  if (t == nullptr) {
    return ConfigError{
        std::string(p.key),
        fmt::format("takes a {}, not a text; valid {}", is_bool(p) ? "boolean" : "number",
                    is_bool(p) ? std::string("values true or false")
                               : "range " + format_range(p.min, p.max, p.unit, is_integral(p)))};
  }
  Options candidate = o;
  if (!t->set(candidate, value)) {
    return ConfigError{std::string(p.key),
                       fmt::format("\"{}\" is not valid; valid values: {}", value, t->valid)};
  }
  o = std::move(candidate);
  return std::nullopt;
}

// Checks every field of `o` against its row; appends one error per bad field.
template <class Options>
void check_ranges(const Options& o, std::span<const Param<Options>> table, ConfigErrors& errors,
                  std::string_view prefix = {}) {
  for (const auto& p : table) {
    Options copy = o;
    auto e = is_text(p) ? set_text(copy, p, get_text(o, p)) : set_param(copy, p, get_param(o, p));
    if (e) {
      e->key = std::string(prefix) + e->key;
      errors.push_back(std::move(*e));
    }
  }
}

template <class Options>
const Param<Options>* find_param(std::span<const Param<Options>> table, std::string_view key) {
  for (const auto& p : table) {
    if (p.key == key) return &p;
  }
  return nullptr;
}

// The row that `name` names, as its key or as its former name (then row->key != name), or
// nullptr: the one lookup of a name a person wrote, for the loader, the set command and the
// derivation.
template <class Options>
const Param<Options>* find_row(std::span<const Param<Options>> table, std::string_view name) {
  if (const Param<Options>* p = find_param(table, name)) return p;
  if (name.empty()) return nullptr;
  for (const auto& p : table) {
    if (p.former == name) return &p;
  }
  return nullptr;
}

}  // namespace gl
