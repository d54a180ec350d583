// The suggestion for a mistyped key.
#include "params/suggest.hpp"

#include <gtest/gtest.h>

#include <array>
#include <string_view>

namespace gl::params {
namespace {

TEST(EditDistance, CountsInsertionsDeletionsSubstitutionsAndTranspositions) {
  EXPECT_EQ(edit_distance("ratio", "ratio"), 0U);
  EXPECT_EQ(edit_distance("ratoi", "ratio"), 1U);   // one transposition
  EXPECT_EQ(edit_distance("rati", "ratio"), 1U);    // one insertion
  EXPECT_EQ(edit_distance("ratios", "ratio"), 1U);  // one deletion
  EXPECT_EQ(edit_distance("rbtio", "ratio"), 1U);   // one substitution
  EXPECT_EQ(edit_distance("", "abc"), 3U);
  EXPECT_EQ(edit_distance("kitten", "sitting"), 3U);
}

TEST(DidYouMean, NamesTheNearestNamesWithinAThirdOfTheKeysLength) {
  constexpr std::array<std::string_view, 5> names = {"ratio", "a_act", "gain", "rate", "patio"};
  EXPECT_EQ(did_you_mean("ratoi", names), "; did you mean ratio?");
  // "ratio" and "patio" are both one edit from "batio": alphabetical among equals.
  EXPECT_EQ(did_you_mean("batio", names), "; did you mean patio or ratio?");
  EXPECT_EQ(did_you_mean("zzzzzz", names), "");
  // A short key still allows one edit.
  EXPECT_EQ(did_you_mean("gan", names), "; did you mean gain?");
  const std::array<std::string_view, 4> four = {"ab1", "ab2", "ab3", "ab4"};
  EXPECT_EQ(nearest_names("ab", four).size(), 3U);
}

}  // namespace
}  // namespace gl::params
