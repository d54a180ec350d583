// What a mistyped key is told: the names it is nearest to ("ratoi": did you mean ratio?).
//
// Setup-time code: allocates. Not for the real-time thread.
#pragma once

#include <cstddef>
#include <span>
#include <string>
#include <string_view>
#include <vector>

namespace gl::params {

// Edit distance with adjacent transpositions (optimal string alignment): "ratoi" is one edit
// from "ratio".
std::size_t edit_distance(std::string_view a, std::string_view b);

// The names within a third of the key's length in edits (at least one edit), nearest first
// (alphabetical among equals), at most `max_names`.
std::vector<std::string_view> nearest_names(std::string_view key,
                                            std::span<const std::string_view> names,
                                            std::size_t max_names = 3);

// "; did you mean a or b?" for the nearest names, or empty when none is near.
std::string did_you_mean(std::string_view key, std::span<const std::string_view> names);

}  // namespace gl::params
