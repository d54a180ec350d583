// The command client's local checks (clients/client.hpp), which run before anything is sent:
// KEY=VALUE parsing, and that a command fits the Command topic's bounds (idl/guidelock.idl)
// rather than being truncated or refused by DDS.
#include <gtest/gtest.h>

#include <stdexcept>
#include <string>

#include "clients/client.hpp"

namespace {

using gl::client::command_fit_error;
using gl::client::CommandSpec;
using gl::client::parse_setting;

TEST(ClientParseSetting, AcceptsKeyEqualsAFiniteNumberOnly) {
  std::string error;
  const auto kv = parse_setting("a_act_m_s2=300e-6", error);
  ASSERT_TRUE(kv) << error;
  EXPECT_EQ(kv->first, "a_act_m_s2");
  EXPECT_DOUBLE_EQ(kv->second, 300e-6);
  for (const char* bad :
       {"a_act_m_s2", "=1", "a_act_m_s2=", "a_act_m_s2=1x", "a_act_m_s2=nan", "a_act_m_s2=inf"}) {
    EXPECT_FALSE(parse_setting(bad, error)) << bad;
    EXPECT_FALSE(error.empty()) << bad;
  }
  parse_setting("ratio=fast", error);
  EXPECT_EQ(error, "'fast' (for ratio) is not a finite number, true or false");
  // Booleans as the configuration file writes them.
  EXPECT_EQ(parse_setting("anti_windup=false", error)->second, 0.0);
  EXPECT_EQ(parse_setting("anti_windup=true", error)->second, 1.0);
}

TEST(ClientCommandFit, ACommandWithinTheTopicBoundsFits) {
  CommandSpec s;
  s.kind = gl_msg_SET_PARAMETERS;
  // As many settings as the topic holds, the last with a key of the longest length it holds.
  for (unsigned i = 1; i < gl_msg_MAX_SETTINGS; ++i) s.settings.emplace_back("ratio", 0.1);
  s.settings.emplace_back(std::string(40, 'k'), 1.0);
  EXPECT_EQ(command_fit_error(s), "");
  CommandSpec arm;
  arm.kind = gl_msg_ARM;
  arm.strategy = "guided2";
  arm.mode = "decel";
  EXPECT_EQ(command_fit_error(arm), "");
}

TEST(ClientCommandFit, TooManySettingsOrTooLongAKeyIsRefusedWithTheLimit) {
  CommandSpec s;
  s.kind = gl_msg_SET_PARAMETERS;
  for (unsigned i = 0; i <= gl_msg_MAX_SETTINGS; ++i) s.settings.emplace_back("ratio", 0.1);
  EXPECT_EQ(command_fit_error(s), "65 settings in one set; one command holds at most 64");

  CommandSpec k;
  k.kind = gl_msg_SET_PARAMETERS;
  // One character more than the key bound: truncated, it could name another parameter.
  const std::string key = std::string(41, 'k');
  k.settings.emplace_back(key, 1.0);
  EXPECT_EQ(command_fit_error(k),
            "'" + key + "' is not a parameter: keys are at most 40 characters");
}

TEST(ClientId, FitsTheTopicWhateverTheHostNameAndALongerGivenIdIsRefused) {
  const std::string host(100, 'h');
  const std::string id = gl::client::client_id_for(host);
  EXPECT_LE(id.size(), gl::dds::kMaxClientId);
  EXPECT_EQ(id.rfind("hhhh", 0), 0U) << id;
  const std::string short_id = gl::client::client_id_for("ctl");
  EXPECT_EQ(short_id.rfind("ctl-", 0), 0U) << short_id;
  EXPECT_THROW(gl::client::Client("x", std::string(65, 'c')), std::invalid_argument);
}

TEST(ClientCavityName, OnlyWhatTheDaemonAcceptsAndTheTopicKeyHolds) {
  for (const char* good : {"arm1", "x", "t123-tama_300", "abcdefghijklmnopqrstuvwxyz012345"}) {
    EXPECT_TRUE(gl::dds::valid_cavity_name(good)) << good;
  }
  for (const char* bad : {"", "Arm1", "arm 1", "arm/1", "abcdefghijklmnopqrstuvwxyz0123456"}) {
    EXPECT_FALSE(gl::dds::valid_cavity_name(bad)) << bad;
  }
}

}  // namespace

namespace {

// The deadline a command carries comes before the client stops waiting: by a fifth of the wait,
// at most a second, so an acceptance just before it still arrives in time.
TEST(ClientCommandDeadline, ComesBeforeTheClientStopsWaiting) {
  using namespace std::chrono_literals;
  const std::chrono::system_clock::time_point t0{std::chrono::seconds(1'000'000)};
  EXPECT_EQ(gl::client::command_deadline(t0, 5000ms), t0 + 4000ms);
  EXPECT_EQ(gl::client::command_deadline(t0, 1000ms), t0 + 800ms);
  EXPECT_EQ(gl::client::command_deadline(t0, 60000ms), t0 + 59000ms);
}

}  // namespace

namespace {

TEST(ClientSetting, AParameterGivenTwiceIsAnErrorNamingBoth) {
  using gl::client::duplicate_setting_error;
  EXPECT_EQ(duplicate_setting_error({{"ratio", 0.1}, {"a_act_m_s2", 3e-4}}), "");
  EXPECT_EQ(duplicate_setting_error({{"ratio", 0.1}, {"lock.ratio", 0.2}}),
            "'ratio' is given twice ('ratio' and 'lock.ratio'); give each parameter once");
}

}  // namespace
