// The Command walk of idl/wire.hpp against Cyclone's own serializer, in both encodings: a
// change of the type that the walk does not follow fails here.
#include "idl/wire.hpp"

#include <gtest/gtest.h>

#include <chrono>
#include <cmath>
#include <cstdlib>
#include <cstring>
#include <memory>
#include <string>
#include <thread>
#include <vector>

#include "idl/dds.hpp"

namespace gl::dds {
namespace {

using namespace std::chrono_literals;

// The bytes of `c` as a reader receives them, written with data representation `rep`.
std::vector<unsigned char> serialized(const gl_msg_Command& c, dds_data_representation_id_t rep) {
  Participant p;
  Qos wq;
  apply_profile(wq.get(), Profile::kCommand, true);
  dds_qset_data_representation(wq.get(), 1, &rep);
  Qos rq;
  apply_profile(rq.get(), Profile::kCommand, false);
  const dds_data_representation_id_t both[] = {DDS_DATA_REPRESENTATION_XCDR1,
                                               DDS_DATA_REPRESENTATION_XCDR2};
  dds_qset_data_representation(rq.get(), 2, both);
  const std::string partition = "wire-test-" + std::to_string(::getpid());
  Writer<gl_msg_Command> w(p, partition, wq);
  Reader<gl_msg_Command> r(p, partition, rq);
  for (int i = 0; i < 500 && w.matched_readers() < 1; ++i) std::this_thread::sleep_for(10ms);
  EXPECT_GE(w.matched_readers(), 1);
  EXPECT_EQ(w.write(c), DDS_RETCODE_OK);
  std::vector<unsigned char> out;
  for (int i = 0; i < 500 && out.empty(); ++i) {
    r.take_each_with_bytes([&](const gl_msg_Command& got, std::span<const unsigned char> bytes,
                               const dds_sample_info_t&) {
      EXPECT_STREQ(got.strategy, c.strategy);
      out.assign(bytes.begin(), bytes.end());
    });
    if (out.empty()) std::this_thread::sleep_for(10ms);
  }
  return out;
}

// Replaces the first occurrence of `from` in the bytes by `to` (same length).
void patch(std::vector<unsigned char>& bytes, std::string_view from, std::string_view to) {
  ASSERT_EQ(from.size(), to.size());
  for (std::size_t i = 0; i + from.size() <= bytes.size(); ++i) {
    if (std::memcmp(bytes.data() + i, from.data(), from.size()) == 0) {
      std::memcpy(bytes.data() + i, to.data(), to.size());
      return;
    }
  }
  FAIL() << "'" << from << "' not in the bytes";
}

class CommandWire : public ::testing::TestWithParam<dds_data_representation_id_t> {
 protected:
  std::vector<unsigned char> bytes() {
    gl_msg_Command c{};
    c.cavity = const_cast<char*>("arm1xyz");
    c.client = const_cast<char*>("op-console-1");
    c.correlation = 0x0102030405060708ULL;
    c.kind = gl_msg_SET_PARAMETERS;
    c.strategy = const_cast<char*>("guided2xyz");
    c.mode = const_cast<char*>("decel");
    c.ratio = NAN;
    gl_msg_Setting s[3] = {{const_cast<char*>("ratio"), 0.1},
                           {const_cast<char*>("a_act_m_s2"), 1e-4},
                           {const_cast<char*>("kp_gainQ"), 2.0}};
    c.settings = {3, 3, s, false};
    c.valid_until_ns = 123456789;
    c.snapshot = const_cast<char*>("arm1-snapQ");
    return serialized(c, GetParam());
  }
};

TEST_P(CommandWire, ACleanCommandWalksCleanToItsLastByte) {
  const auto b = bytes();
  ASSERT_FALSE(b.empty());
  EXPECT_EQ(b[1] & 0x06, GetParam() == DDS_DATA_REPRESENTATION_XCDR2 ? 0x06 : 0x00);
  EXPECT_EQ(check_command_strings(b).check, WireCheck::kClean);
  // Cut short anywhere before the last member's end, it no longer walks.
  for (std::size_t n = 4; n + 8 <= b.size(); n += 3) {
    EXPECT_EQ(check_command_strings(std::span(b).first(n)).check, WireCheck::kMalformed) << n;
  }
}

TEST_P(CommandWire, ANulInsideAnyStringIsFoundAndNamed) {
  const struct {
    std::string_view from, to, member;
  } cases[] = {{"m1xyz", std::string_view("m1\0yz", 5), "cavity"},
               {"console", std::string_view("con\0ole", 7), "client"},
               {"d2xyz", std::string_view("d2\0yz", 5), "strategy"},
               {"decel", std::string_view("de\0el", 5), "mode"},
               {"kp_gainQ", std::string_view("kp_gain\0", 8), "settings[2].name"},
               {"snapQ", std::string_view("sn\0pQ", 5), "snapshot"}};
  for (const auto& k : cases) {
    auto b = bytes();
    patch(b, k.from, k.to);
    const WireFinding f = check_command_strings(b);
    EXPECT_EQ(f.check, WireCheck::kNul) << k.member;
    EXPECT_EQ(f.member, k.member);
  }
}

INSTANTIATE_TEST_SUITE_P(Encodings, CommandWire,
                         ::testing::Values(DDS_DATA_REPRESENTATION_XCDR1,
                                           DDS_DATA_REPRESENTATION_XCDR2),
                         [](const auto& p) {
                           return p.param == DDS_DATA_REPRESENTATION_XCDR2 ? "Xcdr2" : "Xcdr1";
                         });

TEST(CommandWire, AnUnknownEncodingIsNotWalked) {
  const unsigned char pl_cdr[] = {0x00, 0x03, 0, 0, 1, 0, 0, 0};
  EXPECT_EQ(check_command_strings(pl_cdr).check, WireCheck::kMalformed);
}

}  // namespace
}  // namespace gl::dds

namespace gl::dds {
namespace {

// Without CYCLONEDDS_URI the domain comes from the embedded configuration, created once for the
// process: the participant that happened to be first no longer takes it (and every other
// participant of the process) with it when it goes.
TEST(Participant, OutlivesTheParticipantThatWasFirst) {
  unsetenv("CYCLONEDDS_URI");
  auto first = std::make_unique<Participant>();
  Participant second;
  first.reset();
  Writer<gl_msg_Status> w(second, "wire-test", Profile::kStatus);
  gl_msg_Status s{};
  set_string(s.cavity, "wire-test");
  EXPECT_EQ(w.write(s), DDS_RETCODE_OK);
  Participant third;  // and the domain is still there for a new one
  EXPECT_GT(third.get(), 0);
}

}  // namespace
}  // namespace gl::dds
