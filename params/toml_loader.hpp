// The configuration file: one TOML file whose tables ([sim], [lock], [servo], [loop], [daemon])
// each configure one module's Options struct through that struct's Param table
// (params/param_table.hpp). The loader is generic: it knows nothing of any module.
//
// Rules, identical for every section:
//   - a key must name a row of the table ("unknown key" otherwise, listing the valid keys), or
//     be a row's former name: then it sets that row, with a warning naming the new key (an
//     error when the section gives the new key too);
//   - a double field takes a TOML integer or float, an int field an integer, a bool field a
//     boolean, a text field (a string or an enum) a string ("wrong type" otherwise);
//   - a number must be finite, whole for int fields, and inside the row's inclusive range; a
//     text one of the row's valid values;
//   - every problem becomes one ConfigError keyed "section.key" whose message names the valid
//     range; nothing is applied unless the whole section is clean.
// An absent section leaves the Options untouched (defaults); unknown *sections* are the caller's
// concern, since only the caller knows which modules exist. Cross-field checks stay in each
// module's validate(), which the caller runs after loading.
//
// Setup-time code: allocates and throws. Not for the real-time thread.
#pragma once

#include <algorithm>
#include <span>
#include <string>
#include <string_view>
#include <utility>
#include <variant>
#include <vector>

#include <fmt/format.h>
#include <toml++/toml.h>

#include "params/param_table.hpp"
#include "params/suggest.hpp"

namespace gl::params {

// Parses a TOML file. Throws ConfigException with one error keyed by the path: "line L, column
// C: parser message" on a syntax error, "cannot open configuration file: ..." when the file
// cannot be read.
toml::table parse_file(const std::string& path);

// Parses TOML text (tests, `set` commands). `source_name` stands in for the path in messages.
toml::table parse_string(std::string_view text, std::string_view source_name = "<string>");

namespace detail {

// "line 12" for messages, or empty when the node has no source position (built in code).
std::string where(const toml::node& node);

// " (line 12)" or empty, for appending to a message.
std::string at(const toml::node& node);

// The TOML type of a node with its article ("a string", "an array", ...), for wrong-type
// messages.
std::string_view type_name(const toml::node& node);

std::string valid_keys(std::span<const std::string_view> keys);

}  // namespace detail

// Applies the keys of table `section` of `root` to `o` via `table`; see the rules above.
// Appends one ConfigError per problem to `errors`, and one per key given under its former name
// to `warnings`; `o` is changed only when this section produced no error.
template <class O>
void load_section(const toml::table& root, std::string_view section, O& o,
                  std::span<const gl::Param<O>> table, gl::ConfigErrors& errors,
                  gl::ConfigErrors& warnings) {
  const toml::node* node = root.get(section);
  if (node == nullptr) return;
  const std::string prefix = std::string(section) + ".";
  const toml::table* tbl = node->as_table();
  if (tbl == nullptr) {
    errors.push_back(
        {std::string(section), fmt::format("must be a table ([{}]), not {}{}", section,
                                           detail::type_name(*node), detail::at(*node))});
    return;
  }

  // toml::table iterates in key order; report in file order, as a person reads the file.
  std::vector<std::pair<std::string_view, const toml::node*>> entries;
  entries.reserve(tbl->size());
  for (auto&& [k, v] : *tbl) entries.emplace_back(k.str(), &v);
  std::stable_sort(entries.begin(), entries.end(), [](const auto& a, const auto& b) {
    const auto& pa = a.second->source().begin;
    const auto& pb = b.second->source().begin;
    return pa.line != pb.line ? pa.line < pb.line : pa.column < pb.column;
  });

  O candidate = o;
  bool clean = true;
  for (const auto& [name, node_ptr] : entries) {
    const toml::node& v = *node_ptr;
    const std::string key = prefix + std::string(name);
    const gl::Param<O>* p = gl::find_row(table, name);
    if (p != nullptr && p->key != name) {  // a former name
      if (tbl->contains(p->key)) {
        errors.push_back(
            {key, fmt::format("is the former name of {}{}, which [{}] also sets; "
                              "keep only {}",
                              prefix + std::string(p->key), detail::at(v), section, p->key)});
        clean = false;
        continue;
      }
      warnings.push_back({key, fmt::format("renamed {0}{1}: keys with a unit end with it now; "
                                           "read as {0}, but rename it, as a later release "
                                           "will refuse the old name",
                                           prefix + std::string(p->key), detail::at(v))});
    }
    if (p == nullptr) {
      std::vector<std::string_view> keys;
      keys.reserve(table.size());
      for (const auto& row : table) keys.push_back(row.key);
      errors.push_back({key, fmt::format("unknown key{}{}; valid keys of [{}] (in alphabetical "
                                         "order): {}",
                                         detail::at(v), did_you_mean(name, keys), section,
                                         detail::valid_keys(keys))});
      clean = false;
      continue;
    }
    if (const auto* text = std::get_if<gl::TextField<O>>(&p->member)) {
      const auto* str = v.as_string();
      if (str == nullptr) {
        errors.push_back({key, fmt::format("wrong type{}: expected a string, got {}; valid "
                                           "values: {}",
                                           detail::at(v), detail::type_name(v), text->valid)});
        clean = false;
      } else if (auto e = gl::set_text(candidate, *p, str->get())) {
        errors.push_back({key, e->message + detail::at(v)});
        clean = false;
      }
      continue;
    }
    const bool is_bool = std::holds_alternative<bool O::*>(p->member);
    const bool is_int = std::holds_alternative<int O::*>(p->member);
    const std::string range = gl::format_range(p->min, p->max, p->unit, is_int);
    double value = 0.0;
    std::string_view expected;
    if (is_bool) {
      if (const auto* b = v.as_boolean()) {
        value = b->get() ? 1.0 : 0.0;
      } else {
        expected = "a boolean (true or false)";
      }
    } else if (is_int) {
      if (const auto* i = v.as_integer()) {
        value = static_cast<double>(i->get());
      } else {
        expected = "an integer";
      }
    } else {
      if (const auto* i = v.as_integer()) {
        value = static_cast<double>(i->get());
      } else if (const auto* f = v.as_floating_point()) {
        value = f->get();
      } else {
        expected = "a number";
      }
    }
    if (!expected.empty()) {
      errors.push_back(
          {key, fmt::format("wrong type{}: expected {}, got {}; valid {}", detail::at(v), expected,
                            detail::type_name(v),
                            is_bool ? std::string("values true or false") : "range " + range)});
      clean = false;
      continue;
    }
    if (auto e = gl::set_param(candidate, *p, value)) {
      errors.push_back({key, e->message + detail::at(v)});
      clean = false;
    }
  }
  if (clean) o = candidate;
}

}  // namespace gl::params
