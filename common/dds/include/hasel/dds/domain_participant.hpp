// Domains, participants, publishers and subscribers.
//
// A Cyclone domain (one DDSI instance, its sockets and threads) exists once per process and
// domain id. Domain wraps an explicitly configured one (dds_create_domain), so the network
// configuration is set in code rather than by whatever CYCLONEDDS_URI happens to say; a
// process-wide registry shares it between all participants asking for the same id.
#pragma once

#include <dds/dds.h>

#include <cstdint>
#include <memory>
#include <optional>
#include <string>

#include "hasel/dds/entity.hpp"
#include "hasel/dds/qos.hpp"

namespace hasel::dds {

// Options of the loopback-only Cyclone configuration (see loopback_config_xml()).
// DDS Security with Cyclone's built-in plugins (authentication PKI-DH, access control with
// signed governance and permissions, AES-GCM crypto). Paths of PEM files and of S/MIME-signed
// XML documents; `hasel security init DIR` makes them (security_files() gives its layout).
struct SecurityFiles {
  std::string identity_ca, identity_certificate, private_key;
  std::string permissions_ca, governance, permissions;
  // Folder of libdds_security_{auth,ac,crypto}.so; empty: found next to libddsc (Debian puts
  // them in <libdir>/libddsc0debian), else the loader's search path.
  std::string plugin_dir;
};

// The files of `identity` (a service kind or "operator") in a `hasel security init` folder:
// DIR/identity_ca.pem, DIR/permissions_ca.pem, DIR/governance.p7s, DIR/<identity>/cert.pem,
// key.pem, permissions.p7s. Throws Error (BAD_PARAMETER) naming the first file missing, or a
// key (or its folder) group or others may read.
SecurityFiles security_files(const std::string& dir, const std::string& identity);

// Where the security plugins are (see SecurityFiles::plugin_dir); empty if not found.
std::string default_security_plugin_dir();

struct LoopbackOptions {
  // Discovery/Tag: participants discover only peers with the same tag. Tests use a per-test
  // (and per-process) tag so concurrent runs on one host never see each other. Allowed
  // characters: [A-Za-z0-9_.-] (Cyclone expands $VARS in config text, so nothing else).
  std::string tag;
  // Discovery/MaxAutoParticipantIndex. Without multicast, discovery is unicast to
  // 127.0.0.1 on the ports of participant indices 0..max; every process takes one index per
  // domain. Cyclone 0.10's default (9) would cap a host at 10 processes per domain.
  int max_participant_index = 64;
  // Discovery/ExternalDomainId: the domain id used on the wire (ports, discovery). Lets two
  // local domain ids in ONE process talk through the loopback network as if they were two
  // processes (used by tests); unset = same as the local id.
  std::optional<uint32_t> external_domain_id;
  // Non-empty: Cyclone tracing to this file, at `trace_verbosity` ("config", "fine", ...).
  std::string trace_file;
  std::string trace_verbosity = "config";
  // Set: DDS Security on for this domain (Domain/Security section).
  std::optional<SecurityFiles> security;
};

// Cyclone 0.10 XML that keeps all traffic on the loopback interface:
//   General/Interfaces/NetworkInterface name="lo"  the only interface Cyclone may use
//   General/AllowMulticast false                   no multicast at all (lo has no MULTICAST
//                                                  flag on Linux anyway), so nothing is ever
//                                                  sent to 239.255.0.1
//   General/DontRoute true                         SO_DONTROUTE: never via a gateway
//   Discovery/ParticipantIndex auto                unicast discovery needs port indices
//   Discovery/Peers/Peer 127.0.0.1                 where unicast discovery looks
//   Discovery/MaxAutoParticipantIndex, Tag, ExternalDomainId, Tracing from `options`;
//   Security/{Authentication, AccessControl, Cryptographic} when options.security is set, with
//   the security monitor's Tracing (security.hpp) unless trace_file is set.
// Throws Error (BAD_PARAMETER) on an invalid option.
std::string loopback_config_xml(const LoopbackOptions& options = {});

class Domain : public Entity {
 public:
  // Creates the domain `id` configured by `config_xml` (a Cyclone XML fragment). Throws if
  // the process already has domain `id` (Cyclone allows one instance per id).
  Domain(dds_domainid_t id, std::string config_xml);

  // The process-wide shared instance of domain `id`: created with `config_xml` on first use,
  // reused while any holder lives. Throws if it exists with a different configuration.
  static std::shared_ptr<Domain> acquire(dds_domainid_t id, const std::string& config_xml);

  dds_domainid_t id() const noexcept { return id_; }
  const std::string& config_xml() const noexcept { return config_xml_; }

 private:
  dds_domainid_t id_;
  std::string config_xml_;
};

class DomainParticipant : public Entity {
 public:
  // A participant in domain `id` configured by Cyclone's defaults / CYCLONEDDS_URI. Prefer
  // make_loopback_participant() (or a Domain) so the network setup is explicit.
  explicit DomainParticipant(dds_domainid_t id);
  // A participant in an explicitly configured domain, which it keeps alive.
  explicit DomainParticipant(std::shared_ptr<Domain> domain);

  DomainParticipant(DomainParticipant&&) noexcept = default;
  DomainParticipant& operator=(DomainParticipant&& o) noexcept;
  ~DomainParticipant();

  // nullptr for participants made by DomainParticipant(id).
  const std::shared_ptr<Domain>& domain() const noexcept { return domain_; }

 private:
  std::shared_ptr<Domain> domain_;
};

// A participant on `domain_id` whose traffic stays on the loopback interface. Participants
// of one process with the same id share the domain, so they must pass equal options.
DomainParticipant make_loopback_participant(dds_domainid_t domain_id,
                                            const LoopbackOptions& options = {});

// The participant of a rig process (a service, an observer): with CYCLONEDDS_URI set (the
// launcher, compose, a two-host deployment) Cyclone's configuration from there, e.g. another
// interface and unicast peers, plus the Discovery/Tag `tag` (non-empty) that still separates
// runs; unset, the loopback-only configuration (loopback_config_xml), nothing leaves
// 127.0.0.1. `security` set: DDS Security with those files. `extra_config_xml` (a Cyclone XML
// fragment, e.g. tracing) is appended last. Processes making participants of one domain with
// the same arguments get the same configuration text, so they can share it (hasel container).
DomainParticipant make_rig_participant(dds_domainid_t domain_id, const std::string& tag,
                                       const std::optional<SecurityFiles>& security,
                                       const std::string& extra_config_xml = {});

// Publisher / Subscriber: needed only to share a partition (or other group QoS) between
// several writers/readers; writers/readers created on a participant directly get an implicit
// one carrying the partition of their own Qos.
class Publisher : public Entity {
 public:
  explicit Publisher(const DomainParticipant& participant, const Qos& qos = {});
};

class Subscriber : public Entity {
 public:
  explicit Subscriber(const DomainParticipant& participant, const Qos& qos = {});
};

}  // namespace hasel::dds
