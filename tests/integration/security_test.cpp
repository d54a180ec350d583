// DDS Security on loopback (the project's loopback configuration plus the security QoS
// properties): PKIs made by tools/guidelock-pki in a temporary directory, guidelockd and
// guidelockctl run as processes, a participant created in-process.
//
// Covers: the daemon and guidelockctl refuse to start when a file is missing, a directory, not
// PEM, expired, signed by another CA, or another identity's (key, permissions), naming the key,
// the file and the reason, before anything runs (no RT loop, no participant); --check-config
// reports the same; with valid files the operator commands, the observer's Command writer is
// refused by security (exit 7, not a timeout) while its subscriptions work, and a participant
// without certificates finds no daemon. The two-host version (and the packet capture) is
// tests/integration/netns_test.sh.
#include <gtest/gtest.h>
#include <unistd.h>

#include <chrono>
#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <memory>
#include <string>
#include <string_view>
#include <vector>

#include "clients/client.hpp"
#include "support/process.hpp"
#include "tests/unit/support/temp_dir.hpp"

namespace {

using gl::testing::Process;
using gl::testing::run;
using namespace std::chrono_literals;
namespace fs = std::filesystem;

const std::string kDaemon = GL_GUIDELOCKD;
const std::string kCtl = GL_GUIDELOCKCTL;
const std::string kPki = GL_GUIDELOCK_PKI;

class Security : public ::testing::Test {
 protected:
  // The PKIs: "pki" (the one the daemon runs with), "other" (an unrelated one), "expired"
  // (valid only in 2020) and "domain7" (documents for domain 7), for cavity cavity_. ctest makes
  // them once for every test (fixture security_pki, in GL_SECURITY_PKI_DIR); a test run on its own
  // makes those it uses.
  static void SetUpTestSuite() {
    shared_ = fs::exists(fs::path(GL_SECURITY_PKI_DIR) / "expired" / "observer");
    if (!shared_) own_ = std::make_unique<gl::testing::TempDir>("sec");
    dir_ = shared_ ? fs::path(GL_SECURITY_PKI_DIR) : own_->path;
  }
  static void TearDownTestSuite() { own_.reset(); }
  void SetUp() override { ASSERT_NO_FATAL_FAILURE(make_pki("pki")); }

  static void make_pki(const std::string& name) {
    if (fs::exists(dir_ / name / "observer")) return;
    std::vector<std::string> args = {"--out", (dir_ / name).string(), "--cavities", cavity_,
                                     "--force"};
    if (name == "domain7") args.insert(args.end(), {"--domain", "7"});
    if (name == "expired") {
      args.insert(args.end(),
                  {"--not-before", "20200101000000Z", "--not-after", "20200102000000Z"});
    }
    const auto r = run(kPki, args);
    ASSERT_EQ(r.code, 0) << r.out << r.err;
  }
  // A path under the test's directory; "other/..." and "expired/..." make that PKI first.
  static std::string path(const std::string& rel) {
    for (const char* lazy : {"other", "expired", "domain7"}) {
      if (rel.rfind(std::string(lazy) + "/", 0) == 0) make_pki(lazy);
    }
    return (dir_ / rel).string();
  }

  // A daemon configuration with security on and the files of pki/daemon, some replaced.
  static std::string config(const std::string& name,
                            const std::vector<std::pair<std::string, std::string>>& files) {
    const std::string p = path(name + ".toml");
    std::ofstream f(p);
    // The snapshots in a directory of the test's (removed with it), not in /tmp's default.
    f << "[daemon]\ncavity = \"" << cavity_ << "\"\nsnapshot_dir = \""
      << path("snapshots-" + name + "-" + std::to_string(getpid()))
      << "\"\nsnapshot_pre_s = 0.05\nsnapshot_post_s = 0.02\n"
      << "[loop]\nmissed_block_limit = 1000000000\n"
      << "[dds]\nsecurity = true\nsecure_dir = \"pki/daemon\"\n";
    for (const auto& [k, v] : files) f << k << " = \"" << v << "\"\n";
    return p;
  }

  // guidelockd with `config` must exit 1 at once, naming `key`, `file` and `reason`, having
  // started nothing.
  static void expect_refused(const std::string& config, const std::string& key,
                             const std::string& file, const std::string& reason) {
    const auto r = run(kDaemon, {"--config", config}, 20s);
    EXPECT_EQ(r.code, 1) << r.err;
    EXPECT_NE(r.err.find("dds." + key), std::string::npos) << r.err;
    EXPECT_NE(r.err.find(file), std::string::npos) << r.err;
    EXPECT_NE(r.err.find(reason), std::string::npos) << r.err;
    // Refused before the RT loop and the DDS participant: nothing half-started.
    EXPECT_EQ(r.err.find("RT loop running"), std::string::npos) << r.err;
    EXPECT_EQ(r.err.find("dds: cavity"), std::string::npos) << r.err;
  }

  static gl::testing::Result ctl(std::vector<std::string> args, double timeout_s = 10.0) {
    std::vector<std::string> all = {"--cavity", cavity_, "--timeout", std::to_string(timeout_s)};
    all.insert(all.end(), args.begin(), args.end());
    return run(kCtl, all, std::chrono::milliseconds(static_cast<long>(timeout_s * 1000) + 20000));
  }

  static inline fs::path dir_;
  static inline bool shared_ = false;
  static inline std::unique_ptr<gl::testing::TempDir> own_;  // when not shared
  // The cavity of the PKIs. Fixed, so that ctest can make them once; another run's daemon of the
  // same name on this host does not meet these tests', as it has another identity CA.
  static inline const std::string cavity_ = "sectest";
};

TEST_F(Security, DaemonRefusesAMissingCertificateNamingIt) {
  expect_refused(config("missing", {{"certificate", path("nowhere/cert.pem")}}), "certificate",
                 path("nowhere/cert.pem"), "does not exist");
}

TEST_F(Security, DaemonRefusesADirectoryWhereAFileBelongs) {
  expect_refused(config("directory", {{"governance", path("pki")}}), "governance", path("pki"),
                 "is a directory");
}

TEST_F(Security, DaemonRefusesAFileThatIsNotACertificate) {
  expect_refused(config("notpem", {{"identity_ca", path("pki/daemon/governance.xml")}}),
                 "identity_ca", "governance.xml", "is not a PEM X.509 certificate");
}

TEST_F(Security, DaemonRefusesAnExpiredIdentity) {
  expect_refused(config("expired", {{"certificate", path("expired/daemon/cert.pem")},
                                    {"private_key", path("expired/daemon/key.pem")}}),
                 "certificate", path("expired/daemon/cert.pem"), "has expired");
}

TEST_F(Security, DaemonRefusesAnotherIdentitysKey) {
  expect_refused(config("key", {{"private_key", path("pki/operator/key.pem")}}), "private_key",
                 path("pki/operator/key.pem"), "does not match the certificate");
}

TEST_F(Security, DaemonRefusesACertificateOfAnotherIdentityCa) {
  expect_refused(config("ca", {{"certificate", path("other/daemon/cert.pem")},
                               {"private_key", path("other/daemon/key.pem")}}),
                 "certificate", path("other/daemon/cert.pem"), "is not signed by the identity CA");
}

TEST_F(Security, DaemonRefusesGovernanceNotSignedByItsPermissionsCa) {
  expect_refused(config("gov", {{"governance", path("other/daemon/governance.p7s")}}), "governance",
                 path("other/daemon/governance.p7s"), "is not signed by the permissions CA");
}

TEST_F(Security, DaemonRefusesPermissionsOfAnotherIdentity) {
  expect_refused(config("perm", {{"permissions", path("pki/observer/permissions.p7s")}}),
                 "permissions", path("pki/observer/permissions.p7s"),
                 "has no grant for this identity's subject CN=guidelockd");
}

TEST_F(Security, DaemonRefusesDocumentsForAnotherDomain) {
  const std::string p = path("domain7.toml");
  std::ofstream(p) << "[dds]\nsecurity = true\nsecure_dir = \"domain7/daemon\"\n";
  expect_refused(p, "governance", path("domain7/daemon/governance.p7s"),
                 "is for domain(s) 7, not domain 0");
}

TEST_F(Security, CheckConfigReportsTheSameProblemAndRequiredFiles) {
  auto r = run(kDaemon, {"--check-config", config("check", {{"private_key", path("x.pem")}})});
  EXPECT_EQ(r.code, 2);
  EXPECT_NE(r.out.find("dds.private_key: " + path("x.pem") + " does not exist"), std::string::npos)
      << r.out;
  const std::string p = path("required.toml");
  std::ofstream(p) << "[dds]\nsecurity = true\ncertificate = \"c.pem\"\n";
  r = run(kDaemon, {"--check-config", p});
  EXPECT_EQ(r.code, 2);
  EXPECT_NE(r.out.find("dds.identity_ca: required when dds.security = true"), std::string::npos)
      << r.out;
  EXPECT_EQ(r.out.find("dds.certificate"), std::string::npos) << r.out;
  r = run(kDaemon, {"--check-config", config("good", {})});
  EXPECT_EQ(r.code, 0) << r.out;
}

// Two unusable files: both are reported in one run, each with its own reason; the checks that
// need the missing certificate (the key's match, the grant) do not add errors of their own.
TEST_F(Security, CheckConfigReportsEveryUnusableFileAtOnce) {
  const auto r =
      run(kDaemon, {"--check-config", config("two", {{"certificate", path("nowhere/cert.pem")},
                                                     {"governance", path("pki")}})});
  EXPECT_EQ(r.code, 2);
  EXPECT_NE(r.out.find("dds.certificate: " + path("nowhere/cert.pem") + " does not exist"),
            std::string::npos)
      << r.out;
  EXPECT_NE(r.out.find("dds.governance: " + path("pki") + " is a directory"), std::string::npos)
      << r.out;
  EXPECT_NE(r.out.find("2 error(s)"), std::string::npos) << r.out;
}

TEST_F(Security, ClientRefusesAnExpiredIdentityBeforeSendingAnything) {
  const auto r = ctl({"--secure", path("expired/operator"), "arm"});
  EXPECT_EQ(r.code, gl::client::kUsage) << r.err;
  EXPECT_NE(r.err.find(path("expired/operator/cert.pem")), std::string::npos) << r.err;
  EXPECT_NE(r.err.find("has expired"), std::string::npos) << r.err;
  EXPECT_NE(r.err.find("nothing was sent"), std::string::npos) << r.err;
}

TEST_F(Security, ParticipantIsNotCreatedWithAnUnusableFile) {
  gl::dds::SecurityOptions s;
  s.enabled = true;
  s.files = gl::dds::security_files_in(path("pki/operator"));
  s.files.private_key = path("pki/daemon/key.pem");
  try {
    gl::dds::Participant p(0, s);
    FAIL() << "a participant was created with another identity's key";
  } catch (const gl::dds::SecurityError& e) {
    EXPECT_EQ(e.key(), "private_key");
    EXPECT_EQ(e.path(), path("pki/daemon/key.pem"));
  }
}

TEST_F(Security, OperatorCommandsObserverIsRefusedUnauthenticatedFindsNothing) {
  Process d(kDaemon, {"--config", config("run", {})});
  auto r = ctl({"--secure", path("pki/operator"), "status", "--json"}, 20.0);
  ASSERT_EQ(r.code, 0) << r.err << d.err();
  r = ctl({"--secure", path("pki/operator"), "disarm"});
  EXPECT_EQ(r.code, 0) << r.err;

  r = ctl({"--secure", path("pki/observer"), "disarm"});
  EXPECT_EQ(r.code, gl::client::kNotPermitted) << r.err;
  EXPECT_NE(r.err.find("not permitted by DDS Security"), std::string::npos) << r.err;
  EXPECT_NE(r.err.find("guidelock_v5_Command"), std::string::npos) << r.err;
  r = ctl({"--secure", path("pki/observer"), "params", "--json"});
  EXPECT_EQ(r.code, 0) << r.err;

  // Without --secure the secured daemon is invisible over DDS; on its host the client still
  // finds it there (exit 4, "there but not answering") and says what may be missing.
  r = ctl({"status"}, 2.0);
  EXPECT_EQ(r.code, gl::client::kTimeout) << r.out << r.err;
  EXPECT_NE(r.err.find("runs on this host"), std::string::npos) << r.err;
  EXPECT_NE(r.err.find("needs --secure DIR"), std::string::npos) << r.err;
  r = ctl({"disarm"}, 2.0);
  EXPECT_EQ(r.code, gl::client::kTimeout) << r.out << r.err;
  EXPECT_NE(r.err.find("needs --secure DIR"), std::string::npos) << r.err;
  d.signal(SIGTERM);
  EXPECT_EQ(d.wait_exit(10s), 0) << d.err();
}

// A fetch travels in the requesting client's own partition (CAVITY.fetch.HASH): the permissions
// guidelock-pki writes grant it, so a secure operator fetches a snapshot whole.
TEST_F(Security, ASecureClientFetchesASnapshotInItsOwnPartition) {
  Process d(kDaemon, {"--config", config("fetch", {})});
  ASSERT_EQ(ctl({"--secure", path("pki/operator"), "status", "--json"}, 20.0).code, 0) << d.err();
  const auto r = ctl({"--secure", path("pki/operator"), "snapshot"}, 20.0);
  ASSERT_EQ(r.code, 0) << r.out << r.err;
  const auto at = r.out.find(cavity_ + "-");
  ASSERT_NE(at, std::string::npos) << r.out;
  const std::string id = r.out.substr(at, r.out.find(' ', at) - at);
  const std::string out = path("fetched-" + std::to_string(getpid()) + ".h5");
  const auto g = ctl({"--secure", path("pki/operator"), "snapshot", "get", id, "--out", out}, 20.0);
  EXPECT_EQ(g.code, 0) << g.out << g.err << d.err();
  EXPECT_GT(fs::file_size(out), 10000u);
  fs::remove(out);
  d.signal(SIGTERM);
  EXPECT_EQ(d.wait_exit(10s), 0) << d.err();
  fs::remove_all(path("snapshots-fetch-" + std::to_string(getpid())));
}

// Without CYCLONEDDS_URI a client makes its domain from the embedded configuration. That domain
// outlived main(), and its DDS Security threads still ran while exit() cleaned up OpenSSL: the
// secure client crashed at exit (139) about one run in four, after doing its work. Each run
// must now exit 0.
TEST_F(Security, SecureClientExitsCleanlyRunAfterRun) {
  Process d(kDaemon, {"--config", config("exits", {})});
  ASSERT_EQ(ctl({"--secure", path("pki/operator"), "status", "--json"}, 20.0).code, 0) << d.err();
  const char* uri = std::getenv("CYCLONEDDS_URI");
  const std::string kept = uri != nullptr ? uri : "";
  unsetenv("CYCLONEDDS_URI");  // the clients below use the embedded loopback configuration
  int crashed = 0;
  for (int i = 0; i < 24; ++i) {
    const char* what = i % 3 == 0 ? "status" : i % 3 == 1 ? "params" : "disarm";
    const auto r = ctl({"--secure", path("pki/operator"), what}, 20.0);
    EXPECT_EQ(r.code, 0) << "run " << i << " (" << what << "): " << r.err;
    if (r.code != 0) ++crashed;
    if (std::string_view(what) == "status") {
      EXPECT_NE(r.out.find("strategy"), std::string::npos) << r.out;
    }
  }
  if (!kept.empty()) setenv("CYCLONEDDS_URI", kept.c_str(), 1);
  EXPECT_EQ(crashed, 0);
  d.signal(SIGTERM);
  EXPECT_EQ(d.wait_exit(10s), 0) << d.err();
}

}  // namespace
