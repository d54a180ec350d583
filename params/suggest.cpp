#include "params/suggest.hpp"

#include <algorithm>
#include <utility>

#include <fmt/format.h>

namespace gl::params {

std::size_t edit_distance(std::string_view a, std::string_view b) {
  const std::size_t m = b.size() + 1;
  std::vector<std::size_t> d((a.size() + 1) * m);
  for (std::size_t i = 0; i <= a.size(); ++i) d[i * m] = i;
  for (std::size_t j = 0; j <= b.size(); ++j) d[j] = j;
  for (std::size_t i = 1; i <= a.size(); ++i) {
    for (std::size_t j = 1; j <= b.size(); ++j) {
      const std::size_t cost = a[i - 1] == b[j - 1] ? 0 : 1;
      std::size_t v =
          std::min({d[(i - 1) * m + j] + 1, d[i * m + j - 1] + 1, d[(i - 1) * m + j - 1] + cost});
      if (i > 1 && j > 1 && a[i - 1] == b[j - 2] && a[i - 2] == b[j - 1]) {
        v = std::min(v, d[(i - 2) * m + j - 2] + 1);
      }
      d[i * m + j] = v;
    }
  }
  return d[a.size() * m + b.size()];
}

std::vector<std::string_view> nearest_names(std::string_view key,
                                            std::span<const std::string_view> names,
                                            std::size_t max_names) {
  std::vector<std::pair<std::size_t, std::string_view>> near;
  for (const std::string_view name : names) {
    const std::size_t d = edit_distance(key, name);
    if (d <= std::max<std::size_t>(1, key.size() / 3)) near.emplace_back(d, name);
  }
  std::sort(near.begin(), near.end());
  std::vector<std::string_view> out;
  for (std::size_t i = 0; i < near.size() && i < max_names; ++i) out.push_back(near[i].second);
  return out;
}

std::string did_you_mean(std::string_view key, std::span<const std::string_view> names) {
  const std::vector<std::string_view> near = nearest_names(key, names);
  std::string out;
  for (std::size_t i = 0; i < near.size(); ++i) {
    out += fmt::format("{}{}", i == 0 ? "; did you mean " : " or ", near[i]);
  }
  if (!near.empty()) out += "?";
  return out;
}

}  // namespace gl::params
