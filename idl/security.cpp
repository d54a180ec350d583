#include "idl/security.hpp"

#include <openssl/bio.h>
#include <openssl/err.h>
#include <openssl/pem.h>
#include <openssl/pkcs7.h>
#include <openssl/x509.h>
#include <openssl/x509_vfy.h>
#include <openssl/x509v3.h>

#include <algorithm>
#include <cctype>
#include <cerrno>
#include <cstdio>
#include <cstring>
#include <ctime>
#include <filesystem>
#include <fstream>
#include <memory>
#include <optional>
#include <sstream>
#include <string_view>
#include <vector>

namespace gl::dds {
namespace {

namespace fs = std::filesystem;

// OpenSSL objects owned by unique_ptr.
struct Free {
  void operator()(BIO* p) const { BIO_free_all(p); }
  void operator()(X509* p) const { X509_free(p); }
  void operator()(EVP_PKEY* p) const { EVP_PKEY_free(p); }
  void operator()(X509_STORE* p) const { X509_STORE_free(p); }
  void operator()(X509_STORE_CTX* p) const { X509_STORE_CTX_free(p); }
  void operator()(PKCS7* p) const { PKCS7_free(p); }
};
template <class T>
using Own = std::unique_ptr<T, Free>;

// The first queued OpenSSL error in words (and the queue cleared), or `fallback`.
std::string openssl_error(const char* fallback) {
  const unsigned long e = ERR_get_error();
  ERR_clear_error();
  if (e == 0) return fallback;
  char buf[256];
  ERR_error_string_n(e, buf, sizeof buf);
  return buf;
}

std::string read_all(const std::string& key, const std::string& path) {
  if (path.empty()) throw SecurityError(key, "(not set)", "no file given");
  std::error_code ec;
  const fs::file_status st = fs::status(path, ec);
  if (ec || !fs::exists(st)) throw SecurityError(key, path, "does not exist");
  if (fs::is_directory(st)) throw SecurityError(key, path, "is a directory, not a file");
  errno = 0;
  std::ifstream in(path, std::ios::binary);
  if (!in) {
    throw SecurityError(key, path,
                        std::string("cannot be read: ") + (errno ? std::strerror(errno) : "error"));
  }
  std::stringstream ss;
  ss << in.rdbuf();
  if (in.bad()) throw SecurityError(key, path, "cannot be read");
  return ss.str();
}

Own<BIO> memory_bio(const std::string& data) {
  return Own<BIO>(BIO_new_mem_buf(data.data(), static_cast<int>(data.size())));
}

std::string asn1_time(const ASN1_TIME* t) {
  Own<BIO> b(BIO_new(BIO_s_mem()));
  ASN1_TIME_print(b.get(), t);
  char* p = nullptr;
  const long n = BIO_get_mem_data(b.get(), &p);
  return std::string(p, static_cast<std::size_t>(n));
}

// A PEM certificate that is valid now.
Own<X509> load_certificate(const std::string& key, const std::string& path) {
  const std::string pem = read_all(key, path);
  Own<BIO> b = memory_bio(pem);
  Own<X509> x(PEM_read_bio_X509(b.get(), nullptr, nullptr, nullptr));
  if (!x) {
    throw SecurityError(key, path,
                        "is not a PEM X.509 certificate (" + openssl_error("no certificate") + ")");
  }
  if (X509_cmp_current_time(X509_get0_notBefore(x.get())) >= 0) {
    throw SecurityError(key, path,
                        "is not valid yet: valid from " + asn1_time(X509_get0_notBefore(x.get())));
  }
  if (X509_cmp_current_time(X509_get0_notAfter(x.get())) <= 0) {
    throw SecurityError(key, path, "has expired on " + asn1_time(X509_get0_notAfter(x.get())));
  }
  return x;
}

Own<X509_STORE> store_of(X509* ca) {
  Own<X509_STORE> s(X509_STORE_new());
  X509_STORE_add_cert(s.get(), ca);
  // As Cyclone's plugins: the CA certificates are trusted for any purpose.
  X509_STORE_set_purpose(s.get(), X509_PURPOSE_ANY);
  return s;
}

// "CN=a, O=b" and "O=b,CN=a" compare equal: components trimmed, attribute names upper-cased,
// sorted (Cyclone's access control compares subject names component-wise as well).
std::string normalised_subject(std::string_view s) {
  std::vector<std::string> parts;
  std::string cur;
  const auto flush = [&] {
    std::string p;
    const auto eq = cur.find('=');
    const auto trim = [](std::string t) {
      const auto b = t.find_first_not_of(" \t\r\n");
      const auto e = t.find_last_not_of(" \t\r\n");
      return b == std::string::npos ? std::string() : t.substr(b, e - b + 1);
    };
    if (eq == std::string::npos) {
      p = trim(cur);
    } else {
      std::string k = trim(cur.substr(0, eq));
      std::transform(k.begin(), k.end(), k.begin(),
                     [](unsigned char c) { return std::toupper(c); });
      p = k + "=" + trim(cur.substr(eq + 1));
    }
    if (!p.empty()) parts.push_back(p);
    cur.clear();
  };
  for (char c : s) {
    if (c == ',') {
      flush();
    } else {
      cur += c;
    }
  }
  flush();
  std::sort(parts.begin(), parts.end());
  std::string out;
  for (const auto& p : parts) out += (out.empty() ? "" : ",") + p;
  return out;
}

std::string subject_of(X509* x) {
  Own<BIO> b(BIO_new(BIO_s_mem()));
  X509_NAME_print_ex(b.get(), X509_get_subject_name(x), 0, XN_FLAG_RFC2253);
  char* p = nullptr;
  const long n = BIO_get_mem_data(b.get(), &p);
  return std::string(p, static_cast<std::size_t>(n));
}

// The signed content of an S/MIME document, verified against `ca`.
std::string signed_content(const std::string& key, const std::string& path, X509* ca,
                           const std::string& ca_path) {
  const std::string text = read_all(key, path);
  Own<BIO> in = memory_bio(text);
  BIO* content_raw = nullptr;
  Own<PKCS7> p7(SMIME_read_PKCS7(in.get(), &content_raw));
  Own<BIO> content(content_raw);
  if (!p7) {
    throw SecurityError(key, path,
                        "is not an S/MIME signed document (" + openssl_error("unreadable") + ")");
  }
  Own<X509_STORE> store = store_of(ca);
  Own<BIO> out(BIO_new(BIO_s_mem()));
  if (PKCS7_verify(p7.get(), nullptr, store.get(), content.get(), out.get(), PKCS7_TEXT) != 1) {
    throw SecurityError(key, path,
                        "is not signed by the permissions CA " + ca_path + " (" +
                            openssl_error("signature does not verify") + ")");
  }
  char* p = nullptr;
  const long n = BIO_get_mem_data(out.get(), &p);
  return std::string(p, static_cast<std::size_t>(n));
}

// The text between <tag> and </tag> at or after `from`, and where it ends; npos when absent.
std::pair<std::string, std::size_t> element(const std::string& xml, const std::string& tag,
                                            std::size_t from, std::size_t until) {
  const std::string open = "<" + tag + ">", close = "</" + tag + ">";
  const std::size_t b = xml.find(open, from);
  if (b == std::string::npos || b >= until) return {"", std::string::npos};
  const std::size_t e = xml.find(close, b);
  if (e == std::string::npos || e > until) return {"", std::string::npos};
  return {xml.substr(b + open.size(), e - b - open.size()), e + close.size()};
}

// "2024-01-31T12:00:00" (optionally with a trailing Z) as seconds since the epoch, UTC.
bool parse_iso_utc(std::string s, std::time_t& out) {
  s.erase(std::remove_if(s.begin(), s.end(), [](unsigned char c) { return std::isspace(c); }),
          s.end());
  std::tm tm{};
  if (std::sscanf(s.c_str(), "%4d-%2d-%2dT%2d:%2d:%2d", &tm.tm_year, &tm.tm_mon, &tm.tm_mday,
                  &tm.tm_hour, &tm.tm_min, &tm.tm_sec) != 6) {
    return false;
  }
  tm.tm_year -= 1900;
  tm.tm_mon -= 1;
  out = timegm(&tm);
  return true;
}

// Whether the <domains> lists of `xml` (between from and until) include `domain`: <id>N</id> or
// <id_range><min>A</min><max>B</max></id_range> (either bound may be absent).
bool covers_domain(const std::string& xml, std::size_t from, std::size_t until,
                   dds_domainid_t domain, std::string& listed) {
  const auto number = [](const std::string& t, long long& v) {
    return std::sscanf(t.c_str(), " %lld", &v) == 1;
  };
  const long long d = static_cast<long long>(domain);
  for (std::size_t pos = from;;) {
    const auto [domains, after] = element(xml, "domains", pos, until);
    if (after == std::string::npos) return false;
    pos = after;
    for (std::size_t i = 0;;) {
      const auto [id, a] = element(domains, "id", i, domains.size());
      if (a == std::string::npos) break;
      i = a;
      long long v = 0;
      if (number(id, v) && v == d) return true;
      listed += (listed.empty() ? "" : ", ") + id;
    }
    for (std::size_t i = 0;;) {
      const auto [range, a] = element(domains, "id_range", i, domains.size());
      if (a == std::string::npos) break;
      i = a;
      const auto [lo, a1] = element(range, "min", 0, range.size());
      const auto [hi, a2] = element(range, "max", 0, range.size());
      long long vlo = 0, vhi = 0;
      const bool has_lo = a1 != std::string::npos && number(lo, vlo);
      const bool has_hi = a2 != std::string::npos && number(hi, vhi);
      if ((!has_lo || vlo <= d) && (!has_hi || d <= vhi)) return true;
      listed += (listed.empty() ? "" : ", ") + (has_lo ? lo : "") + ".." + (has_hi ? hi : "");
    }
  }
}

void check_domain(const std::string& key, const std::string& path, const std::string& xml,
                  std::size_t from, std::size_t until, dds_domainid_t domain) {
  std::string listed;
  if (!covers_domain(xml, from, until, domain, listed)) {
    throw SecurityError(key, path,
                        "is for domain(s) " + (listed.empty() ? std::string("(none)") : listed) +
                            ", not domain " + std::to_string(domain));
  }
}

// The permissions must hold a grant for `subject` that is valid now.
void check_grant(const std::string& key, const std::string& path, const std::string& xml,
                 const std::string& subject, dds_domainid_t domain) {
  const std::string want = normalised_subject(subject);
  std::vector<std::string> others;
  std::size_t pos = 0;
  while (true) {
    const std::size_t g = xml.find("<grant", pos);
    if (g == std::string::npos) break;
    const std::size_t end = xml.find("</grant>", g);
    if (end == std::string::npos) break;
    pos = end + 8;
    const auto [name, after] = element(xml, "subject_name", g, end);
    if (after == std::string::npos) continue;
    if (normalised_subject(name) != want) {
      others.push_back(name);
      continue;
    }
    const auto [nb, a1] = element(xml, "not_before", g, end);
    const auto [na, a2] = element(xml, "not_after", g, end);
    std::time_t t_nb = 0, t_na = 0;
    if (a1 == std::string::npos || a2 == std::string::npos || !parse_iso_utc(nb, t_nb) ||
        !parse_iso_utc(na, t_na)) {
      throw SecurityError(key, path,
                          "the grant for " + subject +
                              " has no readable <validity> (not_before, not_after as "
                              "YYYY-MM-DDTHH:MM:SS)");
    }
    const std::time_t now = std::time(nullptr);
    if (now < t_nb) throw SecurityError(key, path, "the grant for " + subject + " starts " + nb);
    if (now > t_na) {
      throw SecurityError(key, path, "the grant for " + subject + " has expired on " + na);
    }
    check_domain(key, path, xml, g, end, domain);
    return;
  }
  std::string listed;
  for (const auto& o : others) listed += (listed.empty() ? "" : "; ") + o;
  throw SecurityError(
      key, path,
      "has no grant for this identity's subject " + subject +
          (listed.empty() ? std::string(" (no grants)") : " (it grants: " + listed + ")") +
          "; it does not match the certificate");
}

}  // namespace

SecurityError::SecurityError(std::string key, std::string path, std::string reason)
    : std::runtime_error("DDS Security " + key + " file " + path + ": " + reason),
      key_(std::move(key)),
      path_(std::move(path)),
      reason_(std::move(reason)) {}

SecurityFiles security_files_in(const std::string& dir) {
  SecurityFiles f;
  for (const auto& r : kSecurityFileRoles) f.*r.member = (fs::path(dir) / r.file_name).string();
  return f;
}

std::string* security_file(SecurityFiles& f, std::string_view key) {
  for (const auto& r : kSecurityFileRoles) {
    if (key == r.key) return &(f.*r.member);
  }
  return nullptr;
}

std::vector<SecurityError> security_file_problems(const SecurityFiles& f, dds_domainid_t domain) {
  std::vector<SecurityError> problems;
  // One check of one file: its first problem is recorded and the others go on.
  const auto attempt = [&problems](auto&& check) {
    try {
      check();
      return true;
    } catch (const SecurityError& e) {
      problems.push_back(e);
      return false;
    }
  };
  ERR_clear_error();
  Own<X509> identity_ca, cert, permissions_ca;
  attempt([&] { identity_ca = load_certificate("identity_ca", f.identity_ca); });
  const bool cert_ok = attempt([&] {
    cert = load_certificate("certificate", f.certificate);
    if (identity_ca == nullptr) return;  // reported as identity_ca's problem
    Own<X509_STORE> store = store_of(identity_ca.get());
    Own<X509_STORE_CTX> ctx(X509_STORE_CTX_new());
    X509_STORE_CTX_init(ctx.get(), store.get(), cert.get(), nullptr);
    if (X509_verify_cert(ctx.get()) != 1) {
      throw SecurityError("certificate", f.certificate,
                          std::string("is not signed by the identity CA ") + f.identity_ca + " (" +
                              X509_verify_cert_error_string(X509_STORE_CTX_get_error(ctx.get())) +
                              ")");
    }
  });
  attempt([&] {
    const std::string pem = read_all("private_key", f.private_key);
    Own<BIO> b = memory_bio(pem);
    // An empty passphrase: an encrypted key fails here instead of prompting.
    char empty[1] = {0};
    Own<EVP_PKEY> key(PEM_read_bio_PrivateKey(b.get(), nullptr, nullptr, empty));
    if (!key) {
      throw SecurityError(
          "private_key", f.private_key,
          "is not an unencrypted PEM private key (" + openssl_error("no key") + ")");
    }
    if (cert != nullptr && X509_check_private_key(cert.get(), key.get()) != 1) {
      ERR_clear_error();
      throw SecurityError(
          "private_key", f.private_key,
          "does not match the certificate " + f.certificate + " (it is another identity's key)");
    }
  });
  attempt([&] { permissions_ca = load_certificate("permissions_ca", f.permissions_ca); });
  // A signed document's content, of the kind its root element names; without a usable
  // permissions CA only its presence can be checked (std::nullopt then).
  const auto document = [&](const char* key, const std::string& path, std::string_view root,
                            std::string_view kind) -> std::optional<std::string> {
    if (permissions_ca == nullptr) {
      (void)read_all(key, path);
      return std::nullopt;
    }
    std::string text = signed_content(key, path, permissions_ca.get(), f.permissions_ca);
    if (text.find(root) == std::string::npos) {
      throw SecurityError(key, path,
                          "is signed but is not a " + std::string(kind) + " document (no " +
                              std::string(root) + ")");
    }
    return text;
  };
  attempt([&] {
    if (auto g = document("governance", f.governance, "<domain_access_rules>", "governance")) {
      check_domain("governance", f.governance, *g, 0, g->size(), domain);
    }
  });
  attempt([&] {
    const auto p = document("permissions", f.permissions, "<permissions>", "permissions");
    if (p && cert_ok && cert != nullptr) {
      check_grant("permissions", f.permissions, *p, subject_of(cert.get()), domain);
    }
  });
  return problems;
}

void verify_security_files(const SecurityFiles& f, dds_domainid_t domain) {
  const std::vector<SecurityError> problems = security_file_problems(f, domain);
  if (!problems.empty()) throw problems.front();
}

void apply_security(dds_qos_t* qos, const SecurityFiles& f) {
  const auto uri = [](const std::string& path) {
    return "file:" + fs::absolute(path).lexically_normal().string();
  };
  dds_qset_prop(qos, "dds.sec.auth.library.path", "dds_security_auth");
  dds_qset_prop(qos, "dds.sec.auth.library.init", "init_authentication");
  dds_qset_prop(qos, "dds.sec.auth.library.finalize", "finalize_authentication");
  dds_qset_prop(qos, "dds.sec.crypto.library.path", "dds_security_crypto");
  dds_qset_prop(qos, "dds.sec.crypto.library.init", "init_crypto");
  dds_qset_prop(qos, "dds.sec.crypto.library.finalize", "finalize_crypto");
  dds_qset_prop(qos, "dds.sec.access.library.path", "dds_security_ac");
  dds_qset_prop(qos, "dds.sec.access.library.init", "init_access_control");
  dds_qset_prop(qos, "dds.sec.access.library.finalize", "finalize_access_control");
  dds_qset_prop(qos, "dds.sec.auth.identity_ca", uri(f.identity_ca).c_str());
  dds_qset_prop(qos, "dds.sec.auth.identity_certificate", uri(f.certificate).c_str());
  dds_qset_prop(qos, "dds.sec.auth.private_key", uri(f.private_key).c_str());
  dds_qset_prop(qos, "dds.sec.access.permissions_ca", uri(f.permissions_ca).c_str());
  dds_qset_prop(qos, "dds.sec.access.governance", uri(f.governance).c_str());
  dds_qset_prop(qos, "dds.sec.access.permissions", uri(f.permissions).c_str());
}

}  // namespace gl::dds
