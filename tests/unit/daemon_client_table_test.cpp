#include "daemon/client_table.hpp"

#include <gtest/gtest.h>

#include <string>

namespace gl::daemon {
namespace {

enum class Ack { kAccepted, kCompleted, kRejected };
using Table = ClientTable<Ack>;

TEST(ClientTable, RemembersTheLastAnswerToEachCommandOfAClient) {
  Table t(4, 8);
  EXPECT_EQ(t.find("a", 1), nullptr);
  EXPECT_FALSE(t.record("a", 1, Ack::kAccepted, ""));
  EXPECT_FALSE(t.record("a", 1, Ack::kCompleted, ""));
  EXPECT_FALSE(t.record("a", 2, Ack::kRejected, "why"));
  const auto* one = t.find("a", 1);
  ASSERT_NE(one, nullptr);
  EXPECT_EQ(one->status, Ack::kCompleted);
  const auto* two = t.find("a", 2);
  ASSERT_NE(two, nullptr);
  EXPECT_EQ(two->reason, "why");
  EXPECT_EQ(t.find("b", 1), nullptr) << "correlations are per client";
}

TEST(ClientTable, KeepsAtMostTheWindowOfCommandsPerClientOldestOut) {
  Table t(4, 3);
  for (std::uint64_t c = 1; c <= 5; ++c) t.record("a", c, Ack::kCompleted, "");
  EXPECT_EQ(t.find("a", 1), nullptr);
  EXPECT_EQ(t.find("a", 2), nullptr);
  for (std::uint64_t c = 3; c <= 5; ++c) EXPECT_NE(t.find("a", c), nullptr) << c;
}

TEST(ClientTable, ForgetsTheLeastRecentlyHeardFromClientAndSaysWhich) {
  Table t(3, 4);
  t.record("a", 1, Ack::kCompleted, "");
  t.record("b", 1, Ack::kCompleted, "");
  t.record("c", 1, Ack::kCompleted, "");
  ASSERT_NE(t.find("a", 1), nullptr);  // a is now the most recent: b is the oldest
  const auto evicted = t.record("d", 1, Ack::kCompleted, "");
  ASSERT_TRUE(evicted);
  EXPECT_EQ(*evicted, "b");
  EXPECT_EQ(t.clients(), 3U);
  EXPECT_EQ(t.find("b", 1), nullptr);
  EXPECT_NE(t.find("a", 1), nullptr);
  EXPECT_NE(t.find("c", 1), nullptr);
  EXPECT_NE(t.find("d", 1), nullptr);
}

TEST(ClientTable, StaysWithinItsBoundsWhateverTheNumberOfClients) {
  Table t(16, 2);
  for (int i = 0; i < 100000; ++i) {
    const auto evicted = t.record("client-" + std::to_string(i), 7, Ack::kCompleted, "");
    EXPECT_EQ(evicted.has_value(), i >= 16);
    if (evicted) {
      EXPECT_EQ(*evicted, "client-" + std::to_string(i - 16));
    }
  }
  EXPECT_EQ(t.clients(), 16U);
}

}  // namespace
}  // namespace gl::daemon
