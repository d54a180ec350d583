// DDS Security for a participant: the six files Cyclone's built-in plugins (dds_security_auth,
// dds_security_ac, dds_security_crypto) need, checked before a participant is created, and the
// participant QoS properties that enable them.
//
// The check exists because Cyclone refuses a bad file with a bare "Error" and a log line; here
// every problem names the file and the reason (missing, unreadable, not PEM/S-MIME, expired, not
// signed by its CA, key not the certificate's, permissions not for this identity). Setup code:
// throws, allocates, reads files; never on the RT thread.
#pragma once

#include <dds/dds.h>

#include <stdexcept>
#include <string>
#include <vector>

namespace gl::dds {

// Paths of the files (PEM certificates and keys, S/MIME-signed XML documents).
struct SecurityFiles {
  std::string identity_ca;     // certificate of the CA that signs every identity
  std::string certificate;     // this participant's identity, signed by identity_ca
  std::string private_key;     // the certificate's private key (unencrypted PEM)
  std::string permissions_ca;  // certificate of the CA that signs governance and permissions
  std::string governance;      // domain-wide rules (governance.p7s), signed by permissions_ca
  std::string permissions;     // this identity's grants (permissions.p7s), signed by it too
};

struct SecurityOptions {
  bool enabled = false;  // false: a plain participant (none of the files are looked at)
  SecurityFiles files;
};

// Each file's role: its name for messages and configuration keys, its file name in a role
// directory as tools/guidelock-pki writes it, and where SecurityFiles keeps its path.
struct SecurityFileRole {
  const char* key;
  const char* file_name;
  std::string SecurityFiles::*member;
};
inline constexpr SecurityFileRole kSecurityFileRoles[] = {
    {"identity_ca", "identity_ca.pem", &SecurityFiles::identity_ca},
    {"certificate", "cert.pem", &SecurityFiles::certificate},
    {"private_key", "key.pem", &SecurityFiles::private_key},
    {"permissions_ca", "permissions_ca.pem", &SecurityFiles::permissions_ca},
    {"governance", "governance.p7s", &SecurityFiles::governance},
    {"permissions", "permissions.p7s", &SecurityFiles::permissions},
};

// The files of one role's directory (kSecurityFileRoles' file names).
SecurityFiles security_files_in(const std::string& dir);

std::string* security_file(SecurityFiles& f, std::string_view key);  // nullptr: unknown key

// A file that cannot be used: which one (key and path) and why.
class SecurityError : public std::runtime_error {
 public:
  SecurityError(std::string key, std::string path, std::string reason);
  const std::string& key() const noexcept { return key_; }
  const std::string& path() const noexcept { return path_; }
  const std::string& reason() const noexcept { return reason_; }

 private:
  std::string key_, path_, reason_;
};

// Checks every file: present and readable; certificates parse and are valid now; the identity
// is signed by identity_ca and private_key is its key; governance and permissions are S/MIME
// documents signed by permissions_ca, of the right kind, for `domain`, and the permissions hold
// a grant for this identity's subject that is valid now. Throws SecurityError on the first
// problem.
void verify_security_files(const SecurityFiles& files, dds_domainid_t domain = 0);

// The same checks, every problem: at most one per file, in the order of kSecurityFileRoles; a
// check that needs another file (the certificate against identity_ca, the documents' signatures
// against permissions_ca) is skipped when that file already failed. Empty if all is well.
std::vector<SecurityError> security_file_problems(const SecurityFiles& files,
                                                  dds_domainid_t domain = 0);

// Adds the dds.sec.* properties (plugins, file: URIs of absolute paths) to `qos`.
void apply_security(dds_qos_t* qos, const SecurityFiles& files);

}  // namespace gl::dds
