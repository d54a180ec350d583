#include "idl/dds.hpp"

#include <map>
#include <mutex>

#include <cstdio>
#include <cstdlib>

#include "idl/embedded_config.hpp"

namespace gl::dds {

dds_return_t check(dds_return_t rc, std::string_view what) {
  if (rc < 0) {
    throw Error(std::string(what) + ": " + dds_strretcode(rc), rc);
  }
  return rc;
}

const char* embedded_loopback_config() noexcept { return kEmbeddedLoopbackConfig; }

bool valid_cavity_name(std::string_view name) noexcept {
  if (name.empty() || name.size() > sizeof(gl_msg_Status{}.cavity) - 1) return false;
  for (const char c : name) {
    if (!((c >= 'a' && c <= 'z') || (c >= '0' && c <= '9') || c == '_' || c == '-')) return false;
  }
  return true;
}

std::string effective_config_source() {
  const char* uri = std::getenv("CYCLONEDDS_URI");
  if (uri != nullptr && *uri != '\0') return std::string("CYCLONEDDS_URI=") + uri;
  return "built-in loopback-only configuration (config/cyclonedds-loopback.xml)";
}

void apply_profile(dds_qos_t* q, Profile p, bool writer) {
  const auto seconds = [](double s) { return static_cast<dds_duration_t>(s * 1e9); };
  switch (p) {
    case Profile::kTelemetry:
    case Profile::kTelemetryReliable:
      // The writer offers reliable so a reliable reader can ask for it; a best-effort reader
      // matches too. Keep-last writers never block the publishing thread; the writer keeps 1 s
      // of batches (100 of ~4 KB) for retransmission, so a reliable reader on a busy machine
      // that falls behind for less than that still sees every batch.
      if (writer || p == Profile::kTelemetryReliable) {
        dds_qset_reliability(q, DDS_RELIABILITY_RELIABLE, seconds(0.01));
      } else {
        dds_qset_reliability(q, DDS_RELIABILITY_BEST_EFFORT, 0);
      }
      dds_qset_history(q, DDS_HISTORY_KEEP_LAST, writer ? 100 : 256);
      dds_qset_durability(q, DDS_DURABILITY_VOLATILE);
      break;
    case Profile::kLockEvent:
      dds_qset_reliability(q, DDS_RELIABILITY_RELIABLE, seconds(0.1));
      dds_qset_durability(q, DDS_DURABILITY_TRANSIENT_LOCAL);
      dds_qset_history(q, DDS_HISTORY_KEEP_LAST, kLockEventHistory);
      if (writer) {
        dds_qset_durability_service(q, 0, DDS_HISTORY_KEEP_LAST, kLockEventHistory,
                                    DDS_LENGTH_UNLIMITED, DDS_LENGTH_UNLIMITED,
                                    DDS_LENGTH_UNLIMITED);
      }
      break;
    case Profile::kStatus:
      dds_qset_reliability(q, DDS_RELIABILITY_RELIABLE, seconds(0.1));
      dds_qset_durability(q, DDS_DURABILITY_TRANSIENT_LOCAL);
      dds_qset_history(q, DDS_HISTORY_KEEP_LAST, 1);
      dds_qset_deadline(q, seconds(kStatusDeadlineS));
      dds_qset_liveliness(q, DDS_LIVELINESS_AUTOMATIC, seconds(kLivelinessLeaseS));
      break;
    case Profile::kParameters:
      dds_qset_reliability(q, DDS_RELIABILITY_RELIABLE, seconds(0.1));
      dds_qset_durability(q, DDS_DURABILITY_TRANSIENT_LOCAL);
      dds_qset_history(q, DDS_HISTORY_KEEP_LAST, 1);
      break;
    case Profile::kCommand:
      // Bounded blocking: a client whose daemon does not take commands gets TIMEOUT, never a
      // hang; the daemon's reader keeps everything until it takes it.
      dds_qset_reliability(q, DDS_RELIABILITY_RELIABLE, seconds(0.5));
      dds_qset_history(q, DDS_HISTORY_KEEP_ALL, 0);
      dds_qset_durability(q, DDS_DURABILITY_VOLATILE);
      break;
    case Profile::kCommandAck:
      dds_qset_reliability(q, DDS_RELIABILITY_RELIABLE, seconds(0.1));
      dds_qset_durability(q, DDS_DURABILITY_TRANSIENT_LOCAL);
      dds_qset_history(q, DDS_HISTORY_KEEP_LAST, kAckHistory);
      if (writer) {
        dds_qset_durability_service(q, 0, DDS_HISTORY_KEEP_LAST, kAckHistory, DDS_LENGTH_UNLIMITED,
                                    DDS_LENGTH_UNLIMITED, DDS_LENGTH_UNLIMITED);
      }
      break;
    case Profile::kSnapshotList:
      dds_qset_reliability(q, DDS_RELIABILITY_RELIABLE, seconds(0.1));
      dds_qset_durability(q, DDS_DURABILITY_TRANSIENT_LOCAL);
      dds_qset_history(q, DDS_HISTORY_KEEP_LAST, 1);
      break;
    case Profile::kSnapshotData:
      // Keep-all on both sides: a piece is never replaced by the next one. The writer's history
      // is bounded, so a reader that does not keep up makes write() wait, at most
      // kSnapshotDataBlockS, after which the fetch is abandoned (the daemon's fetch thread, never
      // the RT loop or the command thread).
      dds_qset_reliability(q, DDS_RELIABILITY_RELIABLE, seconds(kSnapshotDataBlockS));
      dds_qset_history(q, DDS_HISTORY_KEEP_ALL, 0);
      dds_qset_durability(q, DDS_DURABILITY_VOLATILE);
      if (writer) {
        dds_qset_resource_limits(q, kSnapshotDataInFlight, DDS_LENGTH_UNLIMITED,
                                 DDS_LENGTH_UNLIMITED);
      }
      break;
  }
}

std::string fetch_partition(const std::string& cavity, std::string_view client) {
  std::uint64_t h = 0xcbf29ce484222325ULL;
  for (const unsigned char c : client) {
    h ^= c;
    h *= 0x100000001b3ULL;
  }
  char hex[17];
  std::snprintf(hex, sizeof hex, "%016llx", static_cast<unsigned long long>(h));
  return cavity + ".fetch." + hex;
}

namespace {
// The domains created from the embedded configuration, each shared by every participant of it
// in the process and deleted with the last one. Kept for the process's life, a domain outlived
// main(): its threads (DDS Security's among them) still ran while exit() cleaned up OpenSSL, and
// a client crashed at exit. Owned by the first participant alone, it was deleted with it, and
// with it every other participant of the domain in the process. Creation and deletion happen
// under one mutex, so a participant never meets a domain being deleted.
struct EmbeddedDomain {
  dds_entity_t handle = 0;  // 0: made by someone else in this process, not ours to delete
  int users = 0;
};
std::mutex domains_mutex;
std::map<dds_domainid_t, EmbeddedDomain> domains;
}  // namespace

Participant::DomainRef::DomainRef(dds_domainid_t domain) : domain_(domain) {
  const std::lock_guard<std::mutex> g(domains_mutex);
  EmbeddedDomain& d = domains[domain];
  if (d.users == 0) {
    const dds_entity_t h = dds_create_domain(domain, embedded_loopback_config());
    // PRECONDITION_NOT_MET: the domain exists in this process already, not made here.
    if (h < 0 && h != DDS_RETCODE_PRECONDITION_NOT_MET) check(h, "dds_create_domain");
    d.handle = h > 0 ? h : 0;
  }
  ++d.users;
}

Participant::DomainRef::~DomainRef() {
  const std::lock_guard<std::mutex> g(domains_mutex);
  EmbeddedDomain& d = domains[domain_];
  if (--d.users == 0 && d.handle > 0) {
    dds_delete(d.handle);
    d.handle = 0;
  }
}

Participant::Participant(dds_domainid_t domain, const SecurityOptions& security) : domain_(domain) {
  if (security.enabled) verify_security_files(security.files, domain);
  const char* uri = std::getenv("CYCLONEDDS_URI");
  // Never let Cyclone pick an interface by itself: without an explicit configuration the domain
  // is created from the embedded loopback-only one. (With CYCLONEDDS_URI, Cyclone creates the
  // domain with the first participant and deletes it with the last.)
  if (uri == nullptr || *uri == '\0') domain_ref_ = std::make_unique<DomainRef>(domain);
  Qos qos;
  if (security.enabled) apply_security(qos.get(), security.files);
  const dds_entity_t p = dds_create_participant(domain, qos.get(), nullptr);
  check(p, std::string("dds_create_participant (") + (security.enabled ? "DDS Security on, " : "") +
               effective_config_source() + ")");
  participant_ = Entity(p);
}

namespace {
dds_qos_t* partition_qos(const std::string& partition) {
  dds_qos_t* q = dds_create_qos();
  if (!partition.empty()) dds_qset_partition1(q, partition.c_str());
  return q;
}
}  // namespace

dds_entity_t Participant::publisher(const std::string& partition) {
  dds_qos_t* q = partition_qos(partition);
  const dds_entity_t pub = dds_create_publisher(participant_.get(), q, nullptr);
  dds_delete_qos(q);
  return check(pub, "dds_create_publisher(partition " + partition + ")");
}

dds_entity_t Participant::subscriber(const std::string& partition) {
  dds_qos_t* q = partition_qos(partition);
  const dds_entity_t sub = dds_create_subscriber(participant_.get(), q, nullptr);
  dds_delete_qos(q);
  return check(sub, "dds_create_subscriber(partition " + partition + ")");
}

WaitSet::WaitSet(Participant& p) {
  ws_ = Entity(check(dds_create_waitset(p.get()), "dds_create_waitset"));
  guard_ = Entity(check(dds_create_guardcondition(p.get()), "dds_create_guardcondition"));
  check(dds_waitset_attach(ws_.get(), guard_.get(), 0), "dds_waitset_attach(guard)");
}

void WaitSet::attach_reader(dds_entity_t reader) {
  const dds_entity_t rc =
      check(dds_create_readcondition(reader, DDS_ANY_STATE), "dds_create_readcondition");
  check(dds_waitset_attach(ws_.get(), rc, reader), "dds_waitset_attach(reader)");
  conditions_.emplace_back(rc);
}

void WaitSet::wake() noexcept { dds_set_guardcondition(guard_.get(), true); }

int WaitSet::wait(std::chrono::nanoseconds timeout) {
  const dds_return_t n = dds_waitset_wait(ws_.get(), nullptr, 0, timeout.count());
  check(n, "dds_waitset_wait");
  dds_set_guardcondition(guard_.get(), false);
  return n;
}

}  // namespace gl::dds
