// guidelockd (Cyclone DDS) and a client on eProsima Fast DDS 2.9, with types fastddsgen made
// from idl/guidelock.idl and nothing hand-written between them, over loopback only: the client
// reads every topic the daemon publishes and sends every command, and hostile commands (over
// its limits, NULs inside strings, an unknown kind, a truncated older Command, a client id that
// would forge a log line) are answered with a reason or refused in the daemon's log, never
// executed.
#include <fastdds/rtps/transport/UDPv4TransportDescriptor.h>
#include <fastrtps/utils/IPLocator.h>
#include <gtest/gtest.h>
#include <unistd.h>
#include <fastdds/dds/domain/DomainParticipant.hpp>
#include <fastdds/dds/domain/DomainParticipantFactory.hpp>
#include <fastdds/dds/publisher/DataWriter.hpp>
#include <fastdds/dds/publisher/Publisher.hpp>
#include <fastdds/dds/subscriber/DataReader.hpp>
#include <fastdds/dds/subscriber/SampleInfo.hpp>
#include <fastdds/dds/subscriber/Subscriber.hpp>
#include <fastdds/dds/topic/Topic.hpp>
#include <fastdds/dds/topic/TopicDataType.hpp>
#include <fastdds/dds/topic/TypeSupport.hpp>

#include <chrono>
#include <cmath>
#include <cstring>
#include <limits>
#include <memory>
#include <optional>
#include <sstream>
#include <string>
#include <thread>
#include <vector>

#include "guidelockPubSubTypes.h"
#include "support/process.hpp"

namespace {

using namespace eprosima::fastdds::dds;
using eprosima::fastrtps::Duration_t;
using eprosima::fastrtps::rtps::IPLocator;
using eprosima::fastrtps::rtps::Locator_t;
using gl::testing::Process;
using namespace std::chrono_literals;
using Clock = std::chrono::steady_clock;

const std::string kPrefix = "guidelock_v" + std::to_string(gl::msg::PROTOCOL_VERSION) + "_";

Duration_t secs(double s) {
  return Duration_t(static_cast<int32_t>(s), static_cast<uint32_t>((s - std::floor(s)) * 1e9));
}

Locator_t loopback() {
  Locator_t l;  // UDPv4, port 0: Fast DDS fills in the well-known ports
  l.kind = LOCATOR_KIND_UDPv4;
  IPLocator::setIPv4(l, 127, 0, 0, 1);
  return l;
}

// Loopback only: UDPv4 whitelisted to 127.0.0.1 (no shared memory), no multicast locator,
// unicast discovery to 127.0.0.1 over as many participant indices as Cyclone's configuration.
DomainParticipantQos loopback_qos() {
  DomainParticipantQos q = PARTICIPANT_QOS_DEFAULT;
  q.name("guidelock-fastdds-interop-test");
  auto udp = std::make_shared<eprosima::fastdds::rtps::UDPv4TransportDescriptor>();
  udp->interfaceWhiteList.emplace_back("127.0.0.1");
  udp->maxInitialPeersRange = 60;
  q.transport().user_transports.push_back(udp);
  q.transport().use_builtin_transports = false;
  q.wire_protocol().builtin.metatrafficUnicastLocatorList.push_back(loopback());
  q.wire_protocol().builtin.metatrafficMulticastLocatorList.clear();
  q.wire_protocol().builtin.initialPeersList.push_back(loopback());
  q.wire_protocol().default_unicast_locator_list.push_back(loopback());
  q.wire_protocol().default_multicast_locator_list.clear();
  return q;
}

// The daemon's QoS profiles (idl/dds.cpp), as a Fast DDS user would set them from the README.
DataReaderQos reader_qos(bool reliable, bool transient, int depth) {
  DataReaderQos q = DATAREADER_QOS_DEFAULT;
  q.reliability().kind = reliable ? RELIABLE_RELIABILITY_QOS : BEST_EFFORT_RELIABILITY_QOS;
  q.durability().kind = transient ? TRANSIENT_LOCAL_DURABILITY_QOS : VOLATILE_DURABILITY_QOS;
  q.history().kind = KEEP_LAST_HISTORY_QOS;
  q.history().depth = depth;
  return q;
}

// A Command as raw bytes (encapsulation header included): what an older or broken peer puts on
// the wire under the Command's type name, whatever the IDL says.
class RawCommandType : public TopicDataType {
 public:
  RawCommandType() {
    setName("gl::msg::Command");
    m_typeSize = 4096;
    m_isGetKeyDefined = false;
    auto_fill_type_object(false);
    auto_fill_type_information(false);
  }
  bool serialize(void* data, eprosima::fastrtps::rtps::SerializedPayload_t* payload) override {
    const auto& bytes = *static_cast<std::vector<unsigned char>*>(data);
    if (bytes.size() > payload->max_size) return false;
    std::memcpy(payload->data, bytes.data(), bytes.size());
    payload->length = static_cast<uint32_t>(bytes.size());
    payload->encapsulation = CDR_LE;
    return true;
  }
  bool deserialize(eprosima::fastrtps::rtps::SerializedPayload_t*, void*) override { return false; }
  std::function<uint32_t()> getSerializedSizeProvider(void* data) override {
    return [data] {
      return static_cast<uint32_t>(static_cast<std::vector<unsigned char>*>(data)->size());
    };
  }
  void* createData() override { return new std::vector<unsigned char>(); }
  void deleteData(void* data) override { delete static_cast<std::vector<unsigned char>*>(data); }
  bool getKey(void*, eprosima::fastrtps::rtps::InstanceHandle_t*, bool) override { return false; }
};

// Little-endian XCDR1, aligned from after the 4-byte encapsulation header.
struct CdrLe {
  std::vector<unsigned char> b{0x00, 0x01, 0x00, 0x00};
  void align(std::size_t a) {
    while ((b.size() - 4) % a != 0) b.push_back(0);
  }
  void u32(uint32_t v) {
    align(4);
    for (int i = 0; i < 4; ++i) b.push_back(static_cast<unsigned char>(v >> (8 * i)));
  }
  void u64(uint64_t v) {
    align(8);
    for (int i = 0; i < 8; ++i) b.push_back(static_cast<unsigned char>(v >> (8 * i)));
  }
  void str(const std::string& s) {
    u32(static_cast<uint32_t>(s.size() + 1));
    b.insert(b.end(), s.begin(), s.end());
    b.push_back(0);
  }
  void f64(double v) {
    uint64_t bits = 0;
    std::memcpy(&bits, &v, sizeof bits);
    u64(bits);
  }
};

// A whole Command in raw bytes, strings as given (Fast CDR, like Cyclone, writes a C string:
// only raw bytes can carry a NUL inside one).
std::vector<unsigned char> raw_command(const std::string& cavity, const std::string& client,
                                       uint64_t correlation, uint32_t kind,
                                       const std::string& strategy,
                                       const std::vector<std::string>& setting_names = {}) {
  CdrLe b;
  b.str(cavity);
  b.str(client);
  b.u64(correlation);
  b.u32(kind);
  b.str(strategy);
  b.str("");  // mode
  b.f64(std::numeric_limits<double>::quiet_NaN());
  b.u32(static_cast<uint32_t>(setting_names.size()));
  for (const auto& n : setting_names) {
    b.str(n);
    b.f64(0.2);
  }
  b.u64(0);   // valid_until_ns
  b.str("");  // snapshot
  return b.b;
}

class Peer {
 public:
  explicit Peer(const std::string& cavity) : cavity_(cavity) {
    auto* f = DomainParticipantFactory::get_instance();
    p_ = f->create_participant(0, loopback_qos());
    if (p_ == nullptr) throw std::runtime_error("create_participant failed");
    SubscriberQos sq = SUBSCRIBER_QOS_DEFAULT;
    sq.partition().push_back(cavity.c_str());  // the daemon's partition is its cavity
    PublisherQos pq = PUBLISHER_QOS_DEFAULT;
    pq.partition().push_back(cavity.c_str());
    sub_ = p_->create_subscriber(sq);
    pub_ = p_->create_publisher(pq);
  }
  ~Peer() {
    p_->delete_contained_entities();
    DomainParticipantFactory::get_instance()->delete_participant(p_);
  }

  template <class PubSub>
  DataReader* reader(const std::string& type, const DataReaderQos& q) {
    return sub_->create_datareader(topic<PubSub>(type), q);
  }
  template <class PubSub>
  DataWriter* writer(const std::string& type) {
    DataWriterQos q = DATAWRITER_QOS_DEFAULT;
    q.reliability().kind = RELIABLE_RELIABILITY_QOS;
    q.reliability().max_blocking_time = secs(0.5);
    q.durability().kind = VOLATILE_DURABILITY_QOS;
    q.history().kind = KEEP_ALL_HISTORY_QOS;
    return pub_->create_datawriter(topic<PubSub>(type), q);
  }

  const std::string& cavity() const { return cavity_; }

 private:
  template <class PubSub>
  Topic* topic(const std::string& type) {
    const std::string name = kPrefix + type;
    if (TopicDescription* t = p_->lookup_topicdescription(name)) return static_cast<Topic*>(t);
    TypeSupport ts(new PubSub());
    ts.register_type(p_);
    return p_->create_topic(name, ts.get_type_name(), TOPIC_QOS_DEFAULT);
  }

  std::string cavity_;
  DomainParticipant* p_ = nullptr;
  Subscriber* sub_ = nullptr;
  Publisher* pub_ = nullptr;
};

template <class T>
std::optional<T> take_one(DataReader* r, std::chrono::milliseconds timeout) {
  const auto end = Clock::now() + timeout;
  T out;
  SampleInfo info;
  while (Clock::now() < end) {
    if (!r->wait_for_unread_message(secs(0.1))) continue;
    while (r->take_next_sample(&out, &info) == ReturnCode_t::RETCODE_OK) {
      if (info.valid_data) return out;
    }
  }
  return std::nullopt;
}

int matched(DataWriter* w) {
  PublicationMatchedStatus s;
  w->get_publication_matched_status(s);
  return s.current_count;
}

// A guidelockd on the simulated backend.
struct Daemon {
  std::string cavity;
  std::unique_ptr<Process> p;
  explicit Daemon(const std::string& tag)
      : cavity("t" + std::to_string(getpid()) + "-fd-" + tag),
        p(std::make_unique<Process>(GL_GUIDELOCKD,
                                    std::vector<std::string>{"--cavity", cavity, "--seed", "1"})) {}
  ~Daemon() {
    p->signal(SIGTERM);
    p->wait_exit(10s);
  }
  // Waits (bounded) until the daemon's log has `text`.
  bool logged(const std::string& text, std::chrono::milliseconds timeout = 10s) {
    const auto end = Clock::now() + timeout;
    while (Clock::now() < end) {
      if (p->err().find(text) != std::string::npos) return true;
      std::this_thread::sleep_for(50ms);
    }
    return false;
  }
};

// The commands' side of a peer: a writer of generated Commands, a reader of acks.
class Commander {
 public:
  Commander(Peer& peer, std::string client) : client_(std::move(client)), cavity_(peer.cavity()) {
    w_ = peer.writer<gl::msg::CommandPubSubType>("Command");
    acks_ = peer.reader<gl::msg::CommandAckPubSubType>("CommandAck", reader_qos(true, true, 256));
  }
  // Until a command is answered: Fast DDS reports the daemon's reader matched before the
  // daemon has matched this writer, and a command written in between is never delivered
  // (the topic is volatile). An ABORT while idle is answered and does nothing.
  bool wait_matched(std::chrono::milliseconds timeout = 30s) {
    const auto end = Clock::now() + timeout;
    while (matched(w_) < 1 && Clock::now() < end) std::this_thread::sleep_for(20ms);
    while (Clock::now() < end) {
      if (send(base(gl::msg::ABORT), 1000ms)) return true;
    }
    return false;
  }
  gl::msg::Command base(gl::msg::CommandKind kind) {
    gl::msg::Command c;
    c.cavity(cavity_);
    c.client(client_);
    c.correlation(++correlation_);
    c.kind(kind);  // ratio_given false and ratio 0.0 as constructed: the daemon's default D
    c.valid_until_ns(0);
    return c;
  }
  // Sends `c` and returns its final ack (COMPLETED or REJECTED), if one comes within `timeout`.
  std::optional<gl::msg::CommandAck> send(gl::msg::Command c,
                                          std::chrono::milliseconds timeout = 10s) {
    if (!w_->write(&c)) return std::nullopt;
    return wait_final(c.client(), c.correlation(), timeout);
  }
  // The same for a raw Command written by `raw` (its client and correlation given here).
  std::optional<gl::msg::CommandAck> send_raw(DataWriter* raw, std::vector<unsigned char> bytes,
                                              const std::string& client, uint64_t correlation,
                                              std::chrono::milliseconds timeout = 10s) {
    if (!raw->write(&bytes)) return std::nullopt;
    return wait_final(client, correlation, timeout);
  }
  uint64_t next_correlation() { return ++correlation_; }

 private:
  std::optional<gl::msg::CommandAck> wait_final(const std::string& client, uint64_t correlation,
                                                std::chrono::milliseconds timeout) {
    const auto end = Clock::now() + timeout;
    while (Clock::now() < end) {
      const auto left = std::chrono::duration_cast<std::chrono::milliseconds>(end - Clock::now());
      auto a = take_one<gl::msg::CommandAck>(acks_, std::max(left, 1ms));
      if (!a) break;
      if (a->client().to_string() == client && a->correlation() == correlation &&
          a->result() != gl::msg::ACCEPTED) {
        return a;
      }
    }
    return std::nullopt;
  }

  std::string client_;
  std::string cavity_;
  uint64_t correlation_ = 0;
  DataWriter* w_ = nullptr;
  DataReader* acks_ = nullptr;
};

TEST(FastDds, ReadsStatusTelemetryParametersAndLockEvents) {
  Daemon d("read");
  Peer peer(d.cavity);
  DataReaderQos status_qos = reader_qos(true, true, 1);
  status_qos.deadline().period = secs(1.0);
  status_qos.liveliness().kind = AUTOMATIC_LIVELINESS_QOS;
  status_qos.liveliness().lease_duration = secs(1.0);
  auto* status = peer.reader<gl::msg::StatusPubSubType>("Status", status_qos);
  auto* telemetry =
      peer.reader<gl::msg::TelemetryPubSubType>("Telemetry", reader_qos(false, false, 256));
  auto* params =
      peer.reader<gl::msg::ParametersPubSubType>("Parameters", reader_qos(true, true, 1));
  auto* events =
      peer.reader<gl::msg::LockEventPubSubType>("LockEvent", reader_qos(true, true, 100));
  ASSERT_TRUE(status && telemetry && params && events);

  const auto s = take_one<gl::msg::Status>(status, 20s);
  ASSERT_TRUE(s) << d.p->err();
  EXPECT_EQ(s->cavity().to_string(), d.cavity);
  EXPECT_EQ(s->backend().to_string(), "sim");
  EXPECT_EQ(s->pid(), static_cast<uint32_t>(d.p->pid()));
  EXPECT_FALSE(s->version().to_string().empty());
  EXPECT_EQ(s->boot().to_string().size(), 16U);

  const auto t = take_one<gl::msg::Telemetry>(telemetry, 10s);
  ASSERT_TRUE(t);
  EXPECT_EQ(t->cavity().to_string(), d.cavity);
  EXPECT_GT(t->pdh_V().size(), 0U);
  EXPECT_EQ(t->pdh_V().size(), t->trans_V().size());
  EXPECT_EQ(t->pdh_V().size(), t->out_V().size());
  EXPECT_EQ(t->pdh_V().size(), t->state().size());
  EXPECT_DOUBLE_EQ(t->dt_s(), 1e-4);

  const auto p = take_one<gl::msg::Parameters>(params, 10s);
  ASSERT_TRUE(p);
  EXPECT_GT(p->items().size(), 50U);
  bool has_ratio = false;
  for (const auto& it : p->items())
    has_ratio |= it.name().to_string() == "ratio" && it.value() == 0.1;
  EXPECT_TRUE(has_ratio);

  // An attempt record after an arm from this client: every topic read.
  Commander cmd(peer, "fastdds-reader");
  ASSERT_TRUE(cmd.wait_matched());
  auto arm = cmd.base(gl::msg::ARM);
  arm.strategy("model");
  const auto a = cmd.send(arm);
  ASSERT_TRUE(a) << d.p->err();
  EXPECT_EQ(a->result(), gl::msg::COMPLETED) << a->reason().to_string();
  const auto e = take_one<gl::msg::LockEvent>(events, 60s);
  ASSERT_TRUE(e) << "no LockEvent within 60 s";
  EXPECT_EQ(e->cavity().to_string(), d.cavity);
  EXPECT_EQ(e->strategy().to_string(), "model");
  // The Command as Fast DDS constructs it (ratio 0.0, ratio_given false) asked for the
  // daemon's default D, not D = 0.
  EXPECT_EQ(e->ratio(), 0.1);
  EXPECT_EQ(e->boot().to_string(), s->boot().to_string());
  EXPECT_GE(e->attempt(), 1U);
}

TEST(FastDds, SendsEveryCommandAndGetsEachAnswered) {
  Daemon d("cmds");
  Peer peer(d.cavity);
  Commander cmd(peer, "fastdds-commander");
  ASSERT_TRUE(cmd.wait_matched());

  auto set = cmd.base(gl::msg::SET_PARAMETERS);
  gl::msg::Setting ratio;
  ratio.name("ratio");
  ratio.value(0.2);
  set.settings().push_back(ratio);
  auto a = cmd.send(set);
  ASSERT_TRUE(a) << d.p->err();
  EXPECT_EQ(a->result(), gl::msg::COMPLETED) << a->reason().to_string();
  EXPECT_EQ(a->param_revision(), 1U);

  auto arm = cmd.base(gl::msg::ARM);
  arm.strategy("guided2");
  arm.mode("lock");
  a = cmd.send(arm);
  ASSERT_TRUE(a);
  EXPECT_EQ(a->result(), gl::msg::COMPLETED) << a->reason().to_string();

  a = cmd.send(cmd.base(gl::msg::DISARM));
  ASSERT_TRUE(a);
  EXPECT_EQ(a->result(), gl::msg::COMPLETED) << a->reason().to_string();
  EXPECT_EQ(a->state().to_string(), "idle");

  // Not applicable when idle: answered with the reason, nothing done.
  for (const auto kind : {gl::msg::ABORT, gl::msg::RELEASE, gl::msg::RESET_FAULT}) {
    a = cmd.send(cmd.base(kind));
    ASSERT_TRUE(a) << static_cast<int>(kind);
    EXPECT_EQ(a->result(), gl::msg::REJECTED);
    EXPECT_FALSE(a->reason().to_string().empty());
    EXPECT_EQ(a->state().to_string(), "idle");
  }

  // A snapshot: COMPLETED once the file is written, naming it; fetching one that is not there
  // is answered with the reason.
  a = cmd.send(cmd.base(gl::msg::SNAPSHOT));
  ASSERT_TRUE(a);
  EXPECT_EQ(a->result(), gl::msg::COMPLETED) << a->reason().to_string();
  EXPECT_NE(a->reason().to_string().find("-request"), std::string::npos) << a->reason().to_string();
  auto fetch = cmd.base(gl::msg::FETCH_SNAPSHOT);
  fetch.snapshot("not-there");
  a = cmd.send(fetch);
  ASSERT_TRUE(a);
  EXPECT_EQ(a->result(), gl::msg::REJECTED);
  EXPECT_NE(a->reason().to_string().find("no snapshot not-there"), std::string::npos)
      << a->reason().to_string();
}

TEST(FastDds, CommandsOutsideTheLimitsAreRejectedWithTheReasonAndNothingIsDone) {
  Daemon d("limits");
  Peer peer(d.cavity);
  Commander cmd(peer, "fastdds-hostile");
  ASSERT_TRUE(cmd.wait_matched());
  const auto rejected = [&](gl::msg::Command c, const std::string& why) {
    const auto a = cmd.send(std::move(c));
    ASSERT_TRUE(a) << "no answer; expected a rejection with '" << why << "'\n" << d.p->err();
    EXPECT_EQ(a->result(), gl::msg::REJECTED);
    EXPECT_NE(a->reason().to_string().find(why), std::string::npos) << a->reason().to_string();
    EXPECT_EQ(a->state().to_string(), "idle");
    EXPECT_EQ(a->param_revision(), 0U);
  };
  auto c = cmd.base(gl::msg::ARM);
  c.strategy("guided2-and-more!");  // 17 characters: beyond any strategy name
  rejected(c, "strategy \"guided2-and-more!\" is not valid");
  c = cmd.base(gl::msg::ARM);
  c.mode(std::string(5000, 'm'));
  rejected(c, "mode \"mmmm");
  c = cmd.base(gl::msg::ARM);
  c.ratio_given(true);
  c.ratio(2.0);
  rejected(c, "ratio: 2 is out of range");

  auto s = cmd.base(gl::msg::SET_PARAMETERS);
  gl::msg::Setting one;
  one.name("ratio");
  one.value(0.3);
  for (int i = 0; i < 65; ++i) s.settings().push_back(one);
  rejected(s, "65 settings in one command; at most 64");
  s = cmd.base(gl::msg::SET_PARAMETERS);
  one.name(std::string(41, 'k'));
  s.settings().push_back(one);
  rejected(s, "names are at most 40 characters");
  s = cmd.base(gl::msg::SET_PARAMETERS);
  one.name("ratio");
  one.value(std::numeric_limits<double>::quiet_NaN());
  s.settings().push_back(one);
  rejected(s, "ratio");

  // NULs inside strings, in raw bytes from a second participant (the acks come to `cmd`).
  Peer raw_peer(d.cavity);
  DataWriter* raw = raw_peer.writer<RawCommandType>("Command");
  ASSERT_NE(raw, nullptr);
  const auto raw_rejected = [&](std::vector<unsigned char> bytes, uint64_t correlation,
                                const std::string& why) {
    std::optional<gl::msg::CommandAck> a;
    for (int i = 0; i < 20 && !a; ++i) {  // the first may go before the daemon matched raw
      a = cmd.send_raw(raw, bytes, "fastdds-hostile", correlation, 1000ms);
    }
    ASSERT_TRUE(a) << "no answer; expected a rejection with '" << why << "'\n" << d.p->err();
    EXPECT_EQ(a->result(), gl::msg::REJECTED);
    EXPECT_NE(a->reason().to_string().find(why), std::string::npos) << a->reason().to_string();
    EXPECT_EQ(a->state().to_string(), "idle");
  };
  uint64_t k = cmd.next_correlation();
  raw_rejected(raw_command(d.cavity, "fastdds-hostile", k, 0, std::string("guided2\0xyz", 11)), k,
               "strategy has a NUL byte inside it");
  k = cmd.next_correlation();
  raw_rejected(
      raw_command(d.cavity, "fastdds-hostile", k, 3, "", {"ratio", std::string("kp\0x", 4)}), k,
      "settings[1].name has a NUL byte inside it");
}

TEST(FastDds, UnanswerableCommandsAreRefusedInTheLogAndNeverExecuted) {
  Daemon d("unanswerable");
  Peer peer(d.cavity);
  Commander cmd(peer, "fastdds-probe");
  ASSERT_TRUE(cmd.wait_matched());
  // The link works both ways first (an answered command), so that silence below means refusal.
  ASSERT_TRUE(cmd.send(cmd.base(gl::msg::DISARM))) << d.p->err();

  Peer raw_peer(d.cavity);
  DataWriter* raw = raw_peer.writer<RawCommandType>("Command");
  ASSERT_NE(raw, nullptr);
  for (int i = 0; i < 20 && !d.logged("cavity has a NUL byte inside it", 1000ms); ++i) {
    const uint64_t k = cmd.next_correlation();
    EXPECT_FALSE(cmd.send_raw(
        raw, raw_command(d.cavity + std::string("\0evil", 5), "fastdds-probe", k, 0, "model"),
        "fastdds-probe", k, 200ms));
  }
  EXPECT_TRUE(d.logged("cannot be answered: cavity has a NUL byte inside it")) << d.p->err();

  auto c = cmd.base(gl::msg::ARM);
  c.client(std::string(65, 'c'));
  EXPECT_FALSE(cmd.send(c, 1500ms));
  EXPECT_TRUE(d.logged("a client id is 1 to 64 characters (it has 65)")) << d.p->err();

  // An unknown kind cannot even be read by Cyclone: its log says so, in the daemon's log.
  c = cmd.base(static_cast<gl::msg::CommandKind>(99));
  EXPECT_FALSE(cmd.send(c, 1500ms));
  EXPECT_TRUE(d.logged("deserialization guidelock_v5_Command/gl::msg::Command failed"))
      << d.p->err();

  // An older, shorter Command (nothing after kind), written as raw bytes under the Command's
  // type name: unreadable, so never an arm with D = 0.
  {
    DataWriter* w = raw;
    CdrLe b;
    b.str(d.cavity);
    b.str("fastdds-old");
    b.u64(1);
    b.u32(0);  // ARM
    ASSERT_TRUE(w->write(&b.b));
    // Cyclone's warning (one a second reaches the log at once, the rest in the next sum).
    const auto count = [&] {
      const std::string err = d.p->err();
      std::size_t n = 0;
      for (auto at = err.find("deserialization guidelock_v5_Command/gl::msg::Command failed");
           at != std::string::npos;
           at = err.find("deserialization guidelock_v5_Command/gl::msg::Command failed", at + 1)) {
        ++n;
      }
      return n;
    };
    const auto until = Clock::now() + 10s;
    while (count() < 2 && Clock::now() < until) std::this_thread::sleep_for(50ms);
    EXPECT_GE(count(), 2U) << d.p->err();
  }

  // Still idle, nothing changed.
  const auto a = cmd.send(cmd.base(gl::msg::ABORT));
  ASSERT_TRUE(a);
  EXPECT_EQ(a->state().to_string(), "idle");
  EXPECT_EQ(a->param_revision(), 0U);
}

TEST(FastDds, AClientIdCannotForgeALineInTheDaemonsLog) {
  Daemon d("forge");
  Peer peer(d.cavity);
  Commander cmd(peer, "evil\n[info] FORGED");
  ASSERT_TRUE(cmd.wait_matched());
  auto c = cmd.base(gl::msg::ARM);
  c.strategy("bogus");
  const auto a = cmd.send(c);
  ASSERT_TRUE(a) << d.p->err();
  EXPECT_EQ(a->result(), gl::msg::REJECTED);
  EXPECT_TRUE(d.logged("from evil\\x0a[info] FORGED rejected")) << d.p->err();
  std::istringstream lines(d.p->err());
  for (std::string line; std::getline(lines, line);) {
    EXPECT_NE(line.rfind("[info] FORGED", 0), 0U) << "a forged line: " << line;
  }
}

}  // namespace
