// The local presence socket (idl/presence.hpp): a listening daemon is found with its pid and
// process state; one that accepts nothing (stopped) is still told apart from none once its
// queue is full; none is none.
#include "idl/presence.hpp"

#include <gtest/gtest.h>
#include <unistd.h>

#include <string>

namespace gl::presence {
namespace {

std::string cavity(const char* tag) { return "presence-" + std::to_string(::getpid()) + tag; }

TEST(Presence, FindsTheListenerWithItsPidAndTellsNoneApart) {
  EXPECT_FALSE(find_local(cavity("none")).has_value());
  Listener l(cavity("one"));
  const auto found = find_local(cavity("one"));
  ASSERT_TRUE(found.has_value());
  EXPECT_EQ(found->pid, ::getpid());
  EXPECT_FALSE(found->stopped);  // this very process, running
  EXPECT_FALSE(found->queue_full);
  EXPECT_NE(describe(cavity("one"), *found).find("runs on this host"), std::string::npos);
  l.drain();
  // A second listener of the name is refused, saying why.
  try {
    Listener again(cavity("one"));
    FAIL() << "a second listener was allowed";
  } catch (const Taken& e) {  // (the daemon then asks who holds it: find_local)
    EXPECT_NE(std::string(e.what()).find("held by another process"), std::string::npos) << e.what();
  }
  EXPECT_EQ(process_name(::getpid()), "idl_tests");
}

TEST(Presence, AListenerThatAcceptsNothingIsStillFoundWhenItsQueueIsFull) {
  Listener l(cavity("stopped"));  // never drained: as a stopped daemon
  std::optional<Local> last;
  for (int i = 0; i < 600 && !(last && last->queue_full); ++i) last = find_local(cavity("stopped"));
  ASSERT_TRUE(last.has_value());
  EXPECT_TRUE(last->queue_full);
  EXPECT_TRUE(last->stopped);
  EXPECT_NE(describe(cavity("stopped"), *last).find("queue is full"), std::string::npos);
  l.drain();  // (64 per call) the queue empties as a running daemon's does
  for (int i = 0; i < 10; ++i) l.drain();
  const auto after = find_local(cavity("stopped"));
  ASSERT_TRUE(after.has_value());
  EXPECT_FALSE(after->queue_full);
  EXPECT_EQ(after->pid, ::getpid());
}

TEST(Presence, ReadsTheStateLetterOfAProcess) {
  const char s = process_state(::getpid());
  EXPECT_TRUE(s == 'R' || s == 'S') << s;
  EXPECT_EQ(process_state(0x7ffffff0), '?');
}

}  // namespace
}  // namespace gl::presence
