// The controller's states as the interface carries them (interface/states.hpp): the control
// core's enumeration is that list, its names are the list's, and an index beyond it reads as
// "unknown" (a newer daemon's state in an older client). The readers of an index are checked
// against the same list where they are tested: the snapshot file's enumeration
// (snapshot_files_test), the console's metrics (clients_console_test) and page
// (console_browser_test).
#include <gtest/gtest.h>

#include <set>
#include <string>

#include "interface/states.hpp"
#include "lock/types.hpp"

namespace gl {
namespace {

TEST(StateVocabulary, TheControlCoresStatesAreTheInterfacesByIndexAndName) {
  static_assert(std::is_same_v<lock::State, gl::State>);
  EXPECT_EQ(kStateCount, 13u);
  std::set<std::string_view> seen;
  for (std::size_t i = 0; i < kStateCount; ++i) {
    const auto s = static_cast<State>(i);
    EXPECT_EQ(lock::to_string(s), kStateNames[i]);
    EXPECT_EQ(state_name(i), kStateNames[i]);
    EXPECT_EQ(parse_state(kStateNames[i]), s);
    EXPECT_TRUE(seen.insert(kStateNames[i]).second) << kStateNames[i] << " twice";
  }
  EXPECT_EQ(state_name(State::kFirstPassage), "first_passage");
  EXPECT_EQ(state_name(State::kDamping), "damping");
  EXPECT_EQ(state_name(kStateCount), "unknown");
  EXPECT_EQ(state_name(std::size_t{255}), "unknown");
  EXPECT_FALSE(parse_state("unknown"));
}

}  // namespace
}  // namespace gl
