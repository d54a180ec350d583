// Parsing and message helpers of the configuration loader; see toml_loader.hpp.
#include "params/toml_loader.hpp"

#include <algorithm>

#include <cerrno>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <sstream>
#include <stdexcept>

namespace gl::params {

namespace {

[[noreturn]] void throw_parse_error(std::string_view source, const toml::parse_error& e) {
  const auto& b = e.source().begin;
  throw ConfigException(std::string(source),
                        fmt::format("line {}, column {}: {}", b.line, b.column, e.description()));
}

}  // namespace

toml::table parse_file(const std::string& path) {
  // Opened here rather than by toml::parse_file so that a missing file gives an errno-style
  // message instead of a parse error at 0:0. A directory opens as an empty stream on Linux
  // (and a FIFO or device would block or never end): only a regular file is a configuration.
  std::error_code ec;
  const auto st = std::filesystem::status(path, ec);
  if (ec) {
    throw ConfigException(path, fmt::format("cannot open configuration file: {}", ec.message()));
  }
  if (st.type() != std::filesystem::file_type::regular) {
    const char* what =
        st.type() == std::filesystem::file_type::directory ? "a directory" : "a special file";
    throw ConfigException(
        path, fmt::format("cannot open configuration file: {}, not a regular file", what));
  }
  errno = 0;
  std::ifstream in(path, std::ios::binary);
  if (!in) {
    throw ConfigException(path, fmt::format("cannot open configuration file: {}",
                                            errno != 0 ? std::strerror(errno) : "unknown error"));
  }
  std::ostringstream text;
  text << in.rdbuf();
  if (in.bad()) throw ConfigException(path, "read error");
  return parse_string(text.str(), path);
}

toml::table parse_string(std::string_view text, std::string_view source_name) {
  try {
    return toml::parse(text, source_name);
  } catch (const toml::parse_error& e) {
    throw_parse_error(source_name, e);
  }
}

namespace detail {

std::string where(const toml::node& node) {
  const auto& b = node.source().begin;
  if (b.line == 0) return {};
  return fmt::format("at line {}", b.line);
}

std::string at(const toml::node& node) {
  const std::string w = where(node);
  return w.empty() ? w : " (" + w + ")";
}

std::string_view type_name(const toml::node& node) {
  switch (node.type()) {
    case toml::node_type::table:
      return "a table";
    case toml::node_type::array:
      return "an array";
    case toml::node_type::string:
      return "a string";
    case toml::node_type::integer:
      return "an integer";
    case toml::node_type::floating_point:
      return "a float";
    case toml::node_type::boolean:
      return "a boolean";
    case toml::node_type::date:
      return "a date";
    case toml::node_type::time:
      return "a time";
    case toml::node_type::date_time:
      return "a date-time";
    case toml::node_type::none:
      break;
  }
  return "a value";
}

std::string valid_keys(std::span<const std::string_view> keys) {
  std::vector<std::string_view> sorted(keys.begin(), keys.end());
  std::sort(sorted.begin(), sorted.end());
  std::string out;
  for (auto k : sorted) {
    if (!out.empty()) out += ", ";
    out += k;
  }
  return out;
}

}  // namespace detail

}  // namespace gl::params
