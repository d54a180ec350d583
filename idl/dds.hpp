// Thin RAII over Cyclone DDS's C API, and the project's QoS choices per topic.
//
// Every dds_* return code is checked: setup calls throw gl::dds::Error naming the call and
// dds_strretcode(); calls on running paths (write, take) return the code for the caller to count.
// None of this is real-time code: the RT thread never touches DDS.
#pragma once

#include <dds/dds.h>
#include <dds/ddsi/ddsi_serdata.h>

#include <chrono>
#include <cstddef>
#include <cstdint>
#include <memory>
#include <span>
#include <stdexcept>
#include <string>
#include <string_view>
#include <utility>
#include <vector>

#include "idl/guidelock.h"
#include "idl/security.hpp"

namespace gl::dds {

class Error : public std::runtime_error {
 public:
  Error(std::string what, dds_return_t code) : std::runtime_error(std::move(what)), code_(code) {}
  dds_return_t code() const noexcept { return code_; }

 private:
  dds_return_t code_;
};

// Throws Error("<what>: <dds_strretcode>") when rc < 0; returns rc otherwise.
dds_return_t check(dds_return_t rc, std::string_view what);

// The configuration a participant gets: $CYCLONEDDS_URI when set, else the project's embedded
// loopback-only configuration (config/cyclonedds-loopback.xml).
std::string effective_config_source();

// Whether `name` is a valid cavity name: 1 to 32 characters of a-z, 0-9, _ and - (the key of
// every topic, string<32>, and the partition named after the cavity).
bool valid_cavity_name(std::string_view name) noexcept;
inline constexpr const char* kValidCavityNames = "1 to 32 characters of a-z, 0-9, _ and -";
const char* embedded_loopback_config() noexcept;

// An owned DDS entity, deleted (with its children) on destruction.
class Entity {
 public:
  Entity() = default;
  explicit Entity(dds_entity_t h) : h_(h) {}
  Entity(Entity&& o) noexcept : h_(std::exchange(o.h_, 0)) {}
  Entity& operator=(Entity&& o) noexcept {
    if (this != &o) {
      reset();
      h_ = std::exchange(o.h_, 0);
    }
    return *this;
  }
  Entity(const Entity&) = delete;
  Entity& operator=(const Entity&) = delete;
  ~Entity() { reset(); }

  dds_entity_t get() const noexcept { return h_; }
  explicit operator bool() const noexcept { return h_ > 0; }
  void reset() noexcept {
    if (h_ > 0) dds_delete(h_);
    h_ = 0;
  }

 private:
  dds_entity_t h_ = 0;
};

// An owned QoS object.
class Qos {
 public:
  Qos() : q_(dds_create_qos()) {}
  Qos(Qos&& o) noexcept : q_(std::exchange(o.q_, nullptr)) {}
  Qos(const Qos&) = delete;
  Qos& operator=(const Qos&) = delete;
  Qos& operator=(Qos&&) = delete;
  ~Qos() {
    if (q_ != nullptr) dds_delete_qos(q_);
  }
  dds_qos_t* get() const noexcept { return q_; }

 private:
  dds_qos_t* q_;
};

// The topics, by the type that travels on them.
template <class T>
struct TopicTraits;
#define GL_DDS_TOPIC(T, NAME)                                               \
  template <>                                                               \
  struct TopicTraits<T> {                                                   \
    static constexpr const char* name = NAME;                               \
    static const dds_topic_descriptor_t* descriptor() { return &T##_desc; } \
  };
// The protocol version is part of every name (see the IDL): peers of another version never match.
static_assert(gl_msg_PROTOCOL_VERSION == 5, "rename the topics below with the new version");
#define GL_DDS_TOPIC_PREFIX "guidelock_v5_"
GL_DDS_TOPIC(gl_msg_Telemetry, GL_DDS_TOPIC_PREFIX "Telemetry")
GL_DDS_TOPIC(gl_msg_LockEvent, GL_DDS_TOPIC_PREFIX "LockEvent")
GL_DDS_TOPIC(gl_msg_Status, GL_DDS_TOPIC_PREFIX "Status")
GL_DDS_TOPIC(gl_msg_Parameters, GL_DDS_TOPIC_PREFIX "Parameters")
GL_DDS_TOPIC(gl_msg_Command, GL_DDS_TOPIC_PREFIX "Command")
GL_DDS_TOPIC(gl_msg_CommandAck, GL_DDS_TOPIC_PREFIX "CommandAck")
GL_DDS_TOPIC(gl_msg_SnapshotList, GL_DDS_TOPIC_PREFIX "SnapshotList")
GL_DDS_TOPIC(gl_msg_SnapshotData, GL_DDS_TOPIC_PREFIX "SnapshotData")
#undef GL_DDS_TOPIC

// QoS of each topic (writer and reader sides match these).
enum class Profile {
  kTelemetry,          // best-effort readers by default; the writer offers reliable, keep-last
  kTelemetryReliable,  // a reader that must see every batch
  kLockEvent,          // reliable, transient-local, keep-last kLockEventHistory
  kStatus,             // reliable, transient-local, keep-last 1, deadline + liveliness
  kParameters,         // reliable, transient-local, keep-last 1
  kCommand,            // reliable, keep-all (bounded blocking on the client)
  kCommandAck,         // reliable, transient-local, keep-last kAckHistory (one instance per cavity)
  kSnapshotList,       // reliable, transient-local, keep-last 1
  kSnapshotData,       // reliable, volatile, keep-all; the writer blocks (bounded) on a slow reader
};

inline constexpr int kLockEventHistory = 100;
inline constexpr int kAckHistory = 1024;
// Pieces of a fetch the writer may hold unacknowledged (its resource limit). Cyclone 0.10 bounds
// a reliable writer by bytes first (WhcHigh, about 500 kB: some 8 pieces), and that is the bound
// that makes write() wait or, with no blocking time, return TIMEOUT.
inline constexpr int kSnapshotDataInFlight = 64;
// How long a fetch may make no progress (its requester takes nothing) before it fails.
inline constexpr double kSnapshotDataBlockS = 5.0;
inline constexpr double kStatusDeadlineS = 1.0;   // published at >= 2 Hz
inline constexpr double kLivelinessLeaseS = 1.0;  // automatic liveliness

void apply_profile(dds_qos_t* q, Profile p, bool writer);

// The partition a fetch's SnapshotData travels in: the requesting client's own, so that no other
// reader of the topic (a stalled one) holds up its pieces or sees them. "CAVITY.fetch.HASH", the
// hash (FNV-1a, 64 bits, in hex) of the client id: no wildcard characters, bounded length.
std::string fetch_partition(const std::string& cavity, std::string_view client);

class Participant {
 public:
  // Domain from the effective configuration (see effective_config_source()). With
  // `security.enabled`, the files are checked first (SecurityError naming the file and the
  // reason) and the participant authenticates, is access-controlled and encrypts as the
  // governance says; nothing is created when a file is unusable.
  explicit Participant(dds_domainid_t domain = 0, const SecurityOptions& security = {});
  dds_entity_t get() const noexcept { return participant_.get(); }
  dds_domainid_t domain() const noexcept { return domain_; }

  // A publisher and subscriber in `partition` ("" = default partition, "*" = all: readers only).
  dds_entity_t publisher(const std::string& partition);
  dds_entity_t subscriber(const std::string& partition);

  template <class T>
  dds_entity_t topic() {
    const dds_entity_t t = dds_create_topic(participant_.get(), TopicTraits<T>::descriptor(),
                                            TopicTraits<T>::name, nullptr, nullptr);
    check(t, std::string("dds_create_topic(") + TopicTraits<T>::name + ")");
    return t;
  }

 private:
  // A use of the domain made from the embedded configuration (idl/dds.cpp).
  class DomainRef {
   public:
    explicit DomainRef(dds_domainid_t domain);
    DomainRef(const DomainRef&) = delete;
    DomainRef& operator=(const DomainRef&) = delete;
    ~DomainRef();

   private:
    dds_domainid_t domain_;
  };

  // Declared first, so released after the participant is deleted.
  std::unique_ptr<DomainRef> domain_ref_;
  Entity participant_;
  dds_domainid_t domain_;
};

template <class T>
class Writer {
 public:
  Writer(Participant& p, const std::string& partition, Profile profile) {
    Qos q;
    apply_profile(q.get(), profile, true);
    create(p, partition, q);
  }
  // With a QoS of the caller's (a profile with bounds of its own, e.g. the daemon's acks).
  Writer(Participant& p, const std::string& partition, const Qos& q) { create(p, partition, q); }

  // Returns the DDS code (DDS_RETCODE_OK, or e.g. TIMEOUT when reliable readers lag).
  dds_return_t write(const T& sample) noexcept { return dds_write(w_.get(), &sample); }
  dds_entity_t get() const noexcept { return w_.get(); }
  int matched_readers() const {
    dds_publication_matched_status_t st{};
    check(dds_get_publication_matched_status(w_.get(), &st), "dds_get_publication_matched_status");
    return static_cast<int>(st.current_count);
  }

 private:
  void create(Participant& p, const std::string& partition, const Qos& q) {
    topic_ = Entity(p.topic<T>());
    pub_ = Entity(p.publisher(partition));
    const dds_entity_t w = dds_create_writer(pub_.get(), topic_.get(), q.get(), nullptr);
    check(w, std::string("dds_create_writer(") + TopicTraits<T>::name + ")");
    w_ = Entity(w);
  }

  // Its own topic handle and publisher, deleted with it (after it: declared first), so that a
  // writer made and dropped per use (a snapshot fetch's) leaves nothing behind.
  Entity topic_;
  Entity pub_;
  Entity w_;
};

template <class T>
class Reader {
 public:
  Reader(Participant& p, const std::string& partition, Profile profile) {
    Qos q;
    apply_profile(q.get(), profile, false);
    create(p, partition, q);
  }
  Reader(Participant& p, const std::string& partition, const Qos& q) { create(p, partition, q); }

  // Takes up to `max` valid samples (dispose/unregister notifications are skipped) into `out`
  // (appended, copied out of the loan). Returns the number taken, or a negative DDS code.
  template <class Fn>
  int take_each(Fn&& fn, int max = 64) {
    std::vector<void*> ptrs(static_cast<std::size_t>(max), nullptr);
    std::vector<dds_sample_info_t> infos(static_cast<std::size_t>(max));
    const dds_return_t n = dds_take(r_.get(), ptrs.data(), infos.data(),
                                    static_cast<std::size_t>(max), static_cast<uint32_t>(max));
    if (n < 0) return n;
    int valid = 0;
    for (int i = 0; i < n; ++i) {
      if (!infos[static_cast<std::size_t>(i)].valid_data) continue;
      fn(*static_cast<const T*>(ptrs[static_cast<std::size_t>(i)]),
         infos[static_cast<std::size_t>(i)]);
      ++valid;
    }
    dds_return_loan(r_.get(), ptrs.data(), n);
    return valid;
  }

  // As take_each, with the sample's serialized bytes (encapsulation header first) beside the
  // sample: fn(const T&, std::span<const unsigned char>, const dds_sample_info_t&). For what
  // the C mapping loses (see idl/wire.hpp). The sample is freed after fn returns.
  template <class Fn>
  int take_each_with_bytes(Fn&& fn, int max = 64) {
    std::vector<ddsi_serdata*> data(static_cast<std::size_t>(max), nullptr);
    std::vector<dds_sample_info_t> infos(static_cast<std::size_t>(max));
    const dds_return_t n =
        dds_takecdr(r_.get(), data.data(), static_cast<uint32_t>(max), infos.data(), DDS_ANY_STATE);
    if (n < 0) return n;
    // Every reference taken is released, and every sample's contents freed, even when fn
    // throws (the rest of the batch is then released unread).
    struct Refs {
      std::vector<ddsi_serdata*>& d;
      int n;
      ~Refs() {
        for (int i = 0; i < n; ++i) {
          if (d[static_cast<std::size_t>(i)] != nullptr)
            ddsi_serdata_unref(d[static_cast<std::size_t>(i)]);
        }
      }
    } refs{data, n};
    struct Contents {
      T sample{};
      ~Contents() { dds_sample_free(&sample, TopicTraits<T>::descriptor(), DDS_FREE_CONTENTS); }
    };
    int valid = 0;
    for (int i = 0; i < n; ++i) {
      ddsi_serdata* d = data[static_cast<std::size_t>(i)];
      const dds_sample_info_t& info = infos[static_cast<std::size_t>(i)];
      if (info.valid_data) {
        const std::uint32_t size = ddsi_serdata_size(d);
        bytes_.resize(size);
        ddsi_serdata_to_ser(d, 0, size, bytes_.data());
        Contents c;
        if (ddsi_serdata_to_sample(d, &c.sample, nullptr, nullptr)) {
          fn(static_cast<const T&>(c.sample), std::span<const unsigned char>(bytes_), info);
          ++valid;
        } else {
          ++unreadable_;
        }
      }
    }
    return valid;
  }

  dds_entity_t get() const noexcept { return r_.get(); }
  int matched_writers() const {
    dds_subscription_matched_status_t st{};
    check(dds_get_subscription_matched_status(r_.get(), &st),
          "dds_get_subscription_matched_status");
    return static_cast<int>(st.current_count);
  }

 private:
  void create(Participant& p, const std::string& partition, const Qos& q) {
    const dds_entity_t r =
        dds_create_reader(p.subscriber(partition), p.topic<T>(), q.get(), nullptr);
    check(r, std::string("dds_create_reader(") + TopicTraits<T>::name + ")");
    r_ = Entity(r);
  }

  Entity r_;
  std::vector<unsigned char> bytes_;
  std::uint64_t unreadable_ = 0;

 public:
  // Samples take_each_with_bytes() could not turn into a T (not expected: Cyclone checked them).
  std::uint64_t unreadable() const noexcept { return unreadable_; }
};

// Waits on a set of entities' read conditions (and a guard to wake it); not real-time code.
class WaitSet {
 public:
  explicit WaitSet(Participant& p);
  void attach_reader(dds_entity_t reader);  // triggers when data is available
  void wake() noexcept;                     // from any thread
  // Returns the number of triggered conditions (0 on timeout).
  int wait(std::chrono::nanoseconds timeout);

 private:
  Entity ws_;
  Entity guard_;
  std::vector<Entity> conditions_;
};

// The daemon's limits on a Command's unbounded strings (see the IDL): the bounds of the topics
// the values end up in.
inline constexpr std::size_t kMaxCavityName = sizeof(gl_msg_Status{}.cavity) - 1;
inline constexpr std::size_t kMaxClientId = sizeof(gl_msg_CommandAck{}.client) - 1;
inline constexpr std::size_t kMaxSettingName = sizeof(gl_msg_Parameter{}.name) - 1;

// Copies a string into a bounded IDL string member (char[N]), truncating.
template <std::size_t N>
void set_string(char (&dst)[N], std::string_view src) noexcept {
  const std::size_t n = src.size() < N - 1 ? src.size() : N - 1;
  for (std::size_t i = 0; i < n; ++i) dst[i] = src[i];
  dst[n] = '\0';
}

}  // namespace gl::dds
