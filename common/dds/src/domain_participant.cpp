#include "hasel/dds/domain_participant.hpp"

#include <dlfcn.h>
#include <sys/stat.h>

#include <chrono>
#include <cstdlib>
#include <filesystem>
#include <map>
#include <mutex>
#include <sstream>
#include <thread>

#include "hasel/dds/error.hpp"
#include "hasel/dds/security.hpp"

namespace hasel::dds {
namespace {

bool is_plain_token(const std::string& s) {
  for (char c : s) {
    bool ok = (c >= 'a' && c <= 'z') || (c >= 'A' && c <= 'Z') || (c >= '0' && c <= '9') ||
              c == '_' || c == '.' || c == '-';
    if (!ok) return false;
  }
  return true;
}

bool is_path_safe(const std::string& s) {
  for (char c : s) {
    if (c == '<' || c == '>' || c == '&' || c == '$' || c == '"' || c == '\'') return false;
  }
  return true;
}

std::mutex& registry_mutex() {
  static std::mutex m;
  return m;
}

std::map<dds_domainid_t, std::weak_ptr<Domain>>& registry() {
  static std::map<dds_domainid_t, std::weak_ptr<Domain>> r;
  return r;
}

// <Security>...</Security> of Cyclone 0.10 with the built-in plugins.
std::string security_section(const SecurityFiles& f) {
  for (const std::string* p : {&f.identity_ca, &f.identity_certificate, &f.private_key,
                               &f.permissions_ca, &f.governance, &f.permissions, &f.plugin_dir}) {
    if (!is_path_safe(*p) || (p != &f.plugin_dir && p->empty())) {
      throw Error(DDS_RETCODE_BAD_PARAMETER, "security_config_xml",
                  "bad security file path: '" + *p + "'");
    }
  }
  const std::string dir = f.plugin_dir.empty() ? default_security_plugin_dir() : f.plugin_dir;
  const auto lib = [&](const char* name, const char* init, const char* fini) {
    const std::string path = dir.empty() ? std::string(name) : dir + "/lib" + name + ".so";
    return "<Library path=\"" + path + "\" initFunction=\"" + init + "\" finalizeFunction=\"" +
           fini + "\"/>";
  };
  std::ostringstream x;
  x << "<Security><Authentication>"
    << lib("dds_security_auth", "init_authentication", "finalize_authentication")
    << "<IdentityCertificate>file:" << f.identity_certificate << "</IdentityCertificate>"
    << "<IdentityCA>file:" << f.identity_ca << "</IdentityCA>"
    << "<PrivateKey>file:" << f.private_key << "</PrivateKey>"
    << "</Authentication><AccessControl>"
    << lib("dds_security_ac", "init_access_control", "finalize_access_control")
    << "<PermissionsCA>file:" << f.permissions_ca << "</PermissionsCA>"
    << "<Governance>file:" << f.governance << "</Governance>"
    << "<Permissions>file:" << f.permissions << "</Permissions>"
    << "</AccessControl><Cryptographic>"
    << lib("dds_security_crypto", "init_crypto", "finalize_crypto")
    << "</Cryptographic></Security>";
  return x.str();
}

}  // namespace

std::string security_config_xml(const SecurityFiles& files) {
  return "<CycloneDDS><Domain Id=\"any\">" + security_section(files) + kSecurityMonitorTracing +
         "</Domain></CycloneDDS>";
}

std::string loopback_config_xml(const LoopbackOptions& o) {
  if (!is_plain_token(o.tag)) {
    throw Error(DDS_RETCODE_BAD_PARAMETER, "loopback_config_xml",
                "tag may only contain [A-Za-z0-9_.-]: '" + o.tag + "'");
  }
  // Index i uses ports base + 250*domain + 10/11 + 2*i; beyond ~119 it would run into the
  // ports of the next domain id.
  if (o.max_participant_index < 0 || o.max_participant_index > 119) {
    throw Error(DDS_RETCODE_BAD_PARAMETER, "loopback_config_xml",
                "max_participant_index must be in 0..119");
  }
  if (!is_path_safe(o.trace_file) || !is_plain_token(o.trace_verbosity)) {
    throw Error(DDS_RETCODE_BAD_PARAMETER, "loopback_config_xml", "bad trace file / verbosity");
  }
  std::ostringstream x;
  x << "<CycloneDDS><Domain Id=\"any\">"
    << "<General>"
    << "<Interfaces><NetworkInterface name=\"lo\"/></Interfaces>"
    << "<AllowMulticast>false</AllowMulticast>"
    << "<DontRoute>true</DontRoute>"
    << "</General>"
    << "<Discovery>"
    << "<ParticipantIndex>auto</ParticipantIndex>"
    << "<MaxAutoParticipantIndex>" << o.max_participant_index << "</MaxAutoParticipantIndex>"
    << "<Peers><Peer Address=\"127.0.0.1\"/></Peers>";
  if (!o.tag.empty()) x << "<Tag>" << o.tag << "</Tag>";
  if (o.external_domain_id)
    x << "<ExternalDomainId>" << *o.external_domain_id << "</ExternalDomainId>";
  x << "</Discovery>";
  if (!o.trace_file.empty()) {
    x << "<Tracing><Verbosity>" << o.trace_verbosity << "</Verbosity><OutputFile>" << o.trace_file
      << "</OutputFile></Tracing>";
  }
  if (o.security) {
    x << security_section(*o.security);
    if (o.trace_file.empty()) x << kSecurityMonitorTracing;
  }
  x << "</Domain></CycloneDDS>";
  return x.str();
}

std::string default_security_plugin_dir() {
  Dl_info info{};
  if (dladdr(reinterpret_cast<void*>(&dds_create_participant), &info) == 0 || !info.dli_fname)
    return {};
  const std::filesystem::path libdir = std::filesystem::path(info.dli_fname).parent_path();
  for (const auto& d : {libdir / "libddsc0debian", libdir}) {
    std::error_code ec;
    if (std::filesystem::exists(d / "libdds_security_auth.so", ec)) return d.string();
  }
  return {};
}

namespace {

// Throws naming the first of `f`'s files that is missing, or a private key (or its folder)
// that group or others may read.
void check_files(const SecurityFiles& f, const std::string& identity, const std::string& hint) {
  for (const std::string* p : {&f.identity_ca, &f.permissions_ca, &f.governance,
                               &f.identity_certificate, &f.private_key, &f.permissions}) {
    std::error_code ec;
    if (!std::filesystem::exists(*p, ec)) {
      throw Error(
          DDS_RETCODE_BAD_PARAMETER, "security_files",
          *p + ": missing (security material of identity '" + identity + "'; " + hint + ")");
    }
  }
  struct stat st {};
  if (stat(f.private_key.c_str(), &st) != 0 || (st.st_mode & 077) != 0) {
    throw Error(DDS_RETCODE_BAD_PARAMETER, "security_files",
                f.private_key + ": the private key of identity '" + identity +
                    "' may be read by group or others (chmod 600 it)");
  }
  const std::string folder = std::filesystem::path(f.private_key).parent_path().string();
  if (stat(folder.c_str(), &st) != 0 || (st.st_mode & 077) != 0) {
    throw Error(DDS_RETCODE_BAD_PARAMETER, "security_files",
                folder + ": the folder of identity '" + identity +
                    "' may be entered by group or others (chmod 700 it)");
  }
}

// The shared files (the two CAs, governance) in `shared`, the identity's own in `own`.
SecurityFiles files_in(const std::filesystem::path& shared, const std::filesystem::path& own) {
  SecurityFiles f;
  f.identity_ca = (shared / "identity_ca.pem").string();
  f.permissions_ca = (shared / "permissions_ca.pem").string();
  f.governance = (shared / "governance.p7s").string();
  f.identity_certificate = (own / "cert.pem").string();
  f.private_key = (own / "key.pem").string();
  f.permissions = (own / "permissions.p7s").string();
  return f;
}

}  // namespace

SecurityFiles security_files(const std::string& dir, const std::string& identity) {
  const std::filesystem::path d(dir);
  SecurityFiles f = files_in(d, d / identity);
  check_files(f, identity, "`hasel security init " + dir + "` creates it");
  return f;
}

SecurityFiles identity_folder_files(const std::string& folder, const std::string& identity) {
  SecurityFiles f = files_in(folder, folder);
  check_files(f, identity,
              "an identity folder DIR/<identity> of `hasel security init DIR` holds all six files");
  return f;
}

std::optional<SecurityFiles> security_from_env(const std::string& identity) {
  if (const char* own = std::getenv(kSecurityIdentityDirEnv); own != nullptr && *own != '\0')
    return identity_folder_files(own, identity);
  const char* dir = std::getenv(kSecurityDirEnv);
  if (dir == nullptr || *dir == '\0') return std::nullopt;
  return security_files(dir, identity);
}

namespace {
// A secured domain's configuration carries the monitor's tracing: its sink before the domain.
const std::string& with_monitor(dds_domainid_t id, const std::string& config_xml) {
  if (config_xml.find(kSecurityMonitorTracing) != std::string::npos) install_security_monitor(id);
  return config_xml;
}
}  // namespace

Domain::Domain(dds_domainid_t id, std::string config_xml)
    : Entity(check(dds_create_domain(id, with_monitor(id, config_xml).c_str()), "dds_create_domain",
                   "domain " + std::to_string(id)),
             nullptr),
      id_(id),
      config_xml_(std::move(config_xml)) {}

std::shared_ptr<Domain> Domain::acquire(dds_domainid_t id, const std::string& config_xml) {
  // A Domain released by another thread may still be inside dds_delete() when its weak_ptr
  // has already expired; Cyclone then reports PRECONDITION_NOT_MET for a short while.
  for (int attempt = 0;; ++attempt) {
    std::unique_lock<std::mutex> lock(registry_mutex());
    auto& slot = registry()[id];
    if (auto existing = slot.lock()) {
      if (existing->config_xml() != config_xml) {
        throw Error(DDS_RETCODE_PRECONDITION_NOT_MET, "Domain::acquire",
                    "domain " + std::to_string(id) +
                        " already exists in this process with a different configuration");
      }
      return existing;
    }
    try {
      auto created = std::make_shared<Domain>(id, config_xml);
      slot = created;
      return created;
    } catch (const Error& e) {
      if (e.code() != DDS_RETCODE_PRECONDITION_NOT_MET || attempt >= 50) throw;
    }
    lock.unlock();
    std::this_thread::sleep_for(std::chrono::milliseconds(2));
  }
}

DomainParticipant::DomainParticipant(dds_domainid_t id)
    : Entity(check(dds_create_participant(id, nullptr, nullptr), "dds_create_participant",
                   "domain " + std::to_string(id)),
             nullptr) {}

namespace {

const Domain& require(const std::shared_ptr<Domain>& d) {
  if (!d) throw Error(DDS_RETCODE_BAD_PARAMETER, "DomainParticipant", "null Domain");
  return *d;
}

}  // namespace

DomainParticipant::DomainParticipant(std::shared_ptr<Domain> domain)
    : Entity(check(dds_create_participant(require(domain).id(), nullptr, nullptr),
                   "dds_create_participant", "domain " + std::to_string(domain->id())),
             domain.get()),
      domain_(std::move(domain)) {}

DomainParticipant& DomainParticipant::operator=(DomainParticipant&& o) noexcept {
  if (this != &o) {
    reset();                             // before domain_ may go away, see destructor
    auto domain = std::move(o.domain_);  // o's own part, taken before o is moved from
    Entity::operator=(std::move(o));
    domain_ = std::move(domain);
  }
  return *this;
}

DomainParticipant::~DomainParticipant() {
  // Delete the participant while the domain it lives in is still held: members are destroyed
  // before the Entity base, and releasing domain_ first would delete the domain (and the
  // participant with it) and leave the base a stale handle.
  reset();
}

DomainParticipant make_loopback_participant(dds_domainid_t domain_id,
                                            const LoopbackOptions& options) {
  return DomainParticipant(Domain::acquire(domain_id, loopback_config_xml(options)));
}

DomainParticipant make_rig_participant(dds_domainid_t domain_id, const std::string& tag,
                                       const std::optional<SecurityFiles>& security,
                                       const std::string& extra_config_xml) {
  std::string config;
  if (const char* uri = std::getenv("CYCLONEDDS_URI"); uri != nullptr && *uri != '\0') {
    config = uri;
    if (!tag.empty()) {
      config += ",<CycloneDDS><Domain Id=\"any\"><Discovery><Tag>" + tag +
                "</Tag></Discovery></Domain></CycloneDDS>";
    }
    if (security) config += "," + security_config_xml(*security);
  } else {
    LoopbackOptions net;
    net.tag = tag;
    net.security = security;
    config = loopback_config_xml(net);
  }
  if (!extra_config_xml.empty()) config += "," + extra_config_xml;
  return DomainParticipant(Domain::acquire(domain_id, config));
}

Publisher::Publisher(const DomainParticipant& participant, const Qos& qos)
    : Entity(check(dds_create_publisher(participant.handle(), qos.to_c().get(), nullptr),
                   "dds_create_publisher"),
             &participant) {}

Subscriber::Subscriber(const DomainParticipant& participant, const Qos& qos)
    : Entity(check(dds_create_subscriber(participant.handle(), qos.to_c().get(), nullptr),
                   "dds_create_subscriber"),
             &participant) {}

}  // namespace hasel::dds
