// What bench/soak and bench/drift share: the run's length in minutes, the project's loopback
// configuration for every participant unless the caller set one, and the daemon's rest after a
// release set over DDS before the run starts.
#pragma once

#include <chrono>
#include <cstdio>
#include <cstdlib>
#include <optional>
#include <string>

#include "clients/client.hpp"

namespace gl::bench {

// MINUTES in (0, 1440], or nothing after saying what was wrong on stderr.
inline std::optional<double> parse_minutes(const char* bench, const std::string& text) {
  char* end = nullptr;
  const double minutes = std::strtod(text.c_str(), &end);
  if (end == text.c_str() || *end != '\0' || !(minutes > 0) || minutes > 24 * 60) {
    std::fprintf(stderr, "%s: '%s' is not a duration in minutes in (0, 1440]\n", bench,
                 text.c_str());
    return std::nullopt;
  }
  return minutes;
}

// CYCLONEDDS_URI to `loopback_xml` unless the caller set one.
inline void use_loopback(const char* loopback_xml) {
  if (std::getenv("CYCLONEDDS_URI") == nullptr) {
    setenv("CYCLONEDDS_URI", (std::string("file://") + loopback_xml).c_str(), 1);
  }
}

// Sets the daemon's rest_s; false after saying why on stderr.
inline bool set_rest(gl::client::Client& op, double rest_s, const char* bench) {
  gl::client::CommandSpec rest;
  rest.kind = gl_msg_SET_PARAMETERS;
  rest.settings = {{"rest_s", rest_s}};
  const auto out = op.send(rest, std::chrono::seconds(20));
  if (!out.final || out.final->status != gl_msg_COMPLETED) {
    std::fprintf(stderr, "%s: setting rest_s = %g failed: %s\n", bench, rest_s,
                 out.message.c_str());
    return false;
  }
  return true;
}

}  // namespace gl::bench
