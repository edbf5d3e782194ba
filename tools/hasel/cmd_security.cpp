// `hasel security init DIR`: the DDS Security material of one rig, made with the openssl CLI.
//
//   DIR/identity_ca.pem                         the identity CA (signs the identity certificates)
//   DIR/permissions_ca.pem                      the permissions CA (signs governance and
//                                               permissions; a CA of its own, since Cyclone 0.10
//                                               lacks the chain-of-trust fix)
//   CA/identity_ca.key, permissions_ca.key      the CAs' private keys, in a folder of their own
//                                               (--ca-dir, default DIR-ca beside DIR): DIR is
//                                               what the services are given (and compose mounts),
//                                               so a process that reads DIR cannot sign itself
//                                               a certificate or permissions
//   DIR/governance.xml, governance.p7s          the domain rules (below), S/MIME-signed
//   DIR/<identity>/cert.pem, key.pem            one identity per service and for the operator
//   DIR/<identity>/permissions.xml, .p7s        what that identity may publish, S/MIME-signed
//   DIR/<identity>/identity_ca.pem, permissions_ca.pem, governance.p7s
//                                               copies of the public files: the folder alone is
//                                               what a process of that identity is given
//                                               (HASEL_SECURITY_IDENTITY_DIR, `hasel launch`)
//
// Keys are EC prime256v1 (Cyclone accepts RSA-2048 or prime256v1), mode 0600, the folder 0700.
// Governance: unauthenticated participants refused, join access control on, the built-in
// discovery and liveliness traffic encrypted, every topic write-access-controlled with its data
// encrypted and its submessages signed. The topics' own endpoint announcements are not
// discovery-protected: Cyclone 0.10 then logs a refused remote writer as an error ("Access
// control does not allow remote writer ...", on each service's stderr) rather than in its
// trace only, and the topic names are no secret (they are in idl/ and common/dds). Permissions:
// every identity may subscribe to every hasel topic; each may publish only its own topics
// (security_publish_rules below: only the controller writes VoltageCommand, only amplifier_output
// DacCommand, only the plant / sensor side AdcFrame and Measurement, only the operator and the
// controller EStop, only the recorder the dashboard's Observation; the read-only tools' identity
// `observer` nothing), in any partition. Subject names are "CN=<identity>,O=hasel-rig". Domain ids
// 0..230 (Cyclone 0.10's limit).
#include <sys/stat.h>
#include <sys/wait.h>
#include <unistd.h>

#include <filesystem>
#include <fstream>
#include <iostream>
#include <map>
#include <stdexcept>
#include <string>
#include <vector>

#include "commands.hpp"
#include "hasel/dds/topics.hpp"

namespace hasel::cli {

namespace fs = std::filesystem;

namespace {

namespace tn = dds::topic_names;

// Publish grants per identity (the subscribe grant is every topic for all).
const std::map<std::string, std::vector<std::string_view>>& publish_rules() {
  static const std::map<std::string, std::vector<std::string_view>> r = {
      // Every service publishes its configuration once at start (RunConfig, common/service).
      {"reference_generator", {tn::kReference, tn::kCycleDone, tn::kHeartbeat, tn::kRunConfig}},
      {"sensor_acquisition",
       {tn::kMeasurement, tn::kAdcFrame, tn::kCycleDone, tn::kHeartbeat, tn::kRunConfig}},
      {"controller",
       {tn::kVoltageCommand, tn::kControllerStatus, tn::kCycleDone, tn::kHeartbeat, tn::kEStop,
        tn::kRunConfig}},
      {"amplifier_output",
       {tn::kDacCommand, tn::kAmplifierStatus, tn::kCycleDone, tn::kHeartbeat, tn::kRunConfig}},
      {"plant_simulator",
       {tn::kAdcFrame, tn::kSimTruth, tn::kClockTick, tn::kLoadEvent, tn::kHeartbeat,
        tn::kRunConfig}},
      {"recorder", {tn::kHeartbeat, tn::kObservation}},
      {"operator", {tn::kEStop, tn::kHeartbeat}},
      // The read-only tools (dashboard, foxglove, topics, echo, hz): no publish grant at all.
      {"observer", {}},
  };
  return r;
}

std::string quote(const std::string& s) {
  std::string o = "'";
  for (char c : s) o += c == '\'' ? std::string("'\\''") : std::string(1, c);
  return o + "'";
}

// Runs `openssl args...` (output to a log in DIR); throws naming the step on failure.
void openssl(const fs::path& dir, const std::string& what, const std::vector<std::string>& args) {
  std::string cmd = "openssl";
  for (const auto& a : args) cmd += " " + quote(a);
  const fs::path log = dir / "openssl.log";
  cmd += " >>" + quote(log.string()) + " 2>&1";
  const int rc = std::system(cmd.c_str());
  if (rc != 0) {
    throw std::runtime_error("hasel security init: openssl failed to " + what + " (exit " +
                             std::to_string(WIFEXITED(rc) ? WEXITSTATUS(rc) : rc) + "); see " +
                             log.string());
  }
}

void write_file(const fs::path& p, const std::string& text, mode_t mode = 0644) {
  std::ofstream f(p);
  f << text;
  if (!f) throw std::runtime_error(p.string() + ": cannot write");
  f.close();
  if (chmod(p.c_str(), mode) != 0) throw std::runtime_error(p.string() + ": cannot chmod");
}

std::string subject(const std::string& identity) { return "CN=" + identity + ",O=hasel-rig"; }

// Cyclone 0.10's access-control parser refuses any domain id above 230 in governance and
// permissions ("Can not parse governance file", code 137): the range the documents cover is
// 0..230, and a secured deployment must use a domain id in it.
constexpr int kMaxSecuredDomain = 230;
const std::string kDomains = "<domains><id_range><min>0</min><max>" +
                             std::to_string(kMaxSecuredDomain) + "</max></id_range></domains>";

std::string governance_xml() {
  return std::string(
             "<?xml version=\"1.0\" encoding=\"UTF-8\"?>\n"
             "<dds xmlns:xsi=\"http://www.w3.org/2001/XMLSchema-instance\" "
             "xsi:noNamespaceSchemaLocation=\"http://www.omg.org/spec/DDS-Security/20170801/"
             "omg_shared_ca_governance.xsd\">\n"
             " <domain_access_rules>\n  <domain_rule>\n   ") +
         kDomains +
         "\n   <allow_unauthenticated_participants>false</allow_unauthenticated_participants>\n"
         "   <enable_join_access_control>true</enable_join_access_control>\n"
         "   <discovery_protection_kind>ENCRYPT</discovery_protection_kind>\n"
         "   <liveliness_protection_kind>ENCRYPT</liveliness_protection_kind>\n"
         "   <rtps_protection_kind>NONE</rtps_protection_kind>\n"
         "   <topic_access_rules>\n    <topic_rule>\n"
         "     <topic_expression>*</topic_expression>\n"
         "     <enable_discovery_protection>false</enable_discovery_protection>\n"
         "     <enable_liveliness_protection>true</enable_liveliness_protection>\n"
         "     <enable_read_access_control>false</enable_read_access_control>\n"
         "     <enable_write_access_control>true</enable_write_access_control>\n"
         "     <metadata_protection_kind>SIGN</metadata_protection_kind>\n"
         "     <data_protection_kind>ENCRYPT</data_protection_kind>\n"
         "    </topic_rule>\n   </topic_access_rules>\n  </domain_rule>\n "
         "</domain_access_rules>\n</dds>\n";
}

std::string permissions_xml(const std::string& identity,
                            const std::vector<std::string_view>& publish) {
  std::string x =
      "<?xml version=\"1.0\" encoding=\"UTF-8\"?>\n"
      "<dds xmlns:xsi=\"http://www.w3.org/2001/XMLSchema-instance\" "
      "xsi:noNamespaceSchemaLocation=\"http://www.omg.org/spec/DDS-Security/20170801/"
      "omg_shared_ca_permissions.xsd\">\n"
      " <permissions>\n  <grant name=\"" +
      identity +
      "\">\n"
      "   <subject_name>" +
      subject(identity) +
      "</subject_name>\n"
      "   "
      "<validity><not_before>2020-01-01T00:00:00</not_before><not_after>2046-01-01T00:00:00</"
      "not_after></validity>\n"
      "   <allow_rule>\n    " +
      kDomains + "\n";
  if (!publish.empty()) {
    x += "    <publish>\n     <topics>";
    for (auto t : publish) x += "<topic>" + std::string(t) + "</topic>";
    x += "</topics>\n     <partitions><partition>*</partition></partitions>\n    </publish>\n";
  }
  x += "    <subscribe>\n     <topics><topic>hasel/*</topic></topics>\n"
       "     <partitions><partition>*</partition></partitions>\n    </subscribe>\n"
       "   </allow_rule>\n   <default>DENY</default>\n  </grant>\n </permissions>\n</dds>\n";
  return x;
}

// A CA: self-signed EC certificate and its key.
void make_ca(const fs::path& dir, const fs::path& ca, const std::string& name,
             const std::string& cn) {
  openssl(dir, "create the " + name,
          {"req", "-x509", "-newkey", "ec", "-pkeyopt", "ec_paramgen_curve:prime256v1", "-nodes",
           "-sha256", "-days", "3650", "-subj", "/O=hasel-rig/CN=" + cn, "-keyout",
           (ca / (name + ".key")).string(), "-out", (dir / (name + ".pem")).string()});
  chmod((ca / (name + ".key")).c_str(), 0600);
}

void sign(const fs::path& dir, const fs::path& ca, const fs::path& in, const fs::path& out) {
  openssl(dir, "sign " + in.string(),
          {"smime", "-sign", "-in", in.string(), "-text", "-out", out.string(), "-signer",
           (dir / "permissions_ca.pem").string(), "-inkey", (ca / "permissions_ca.key").string()});
}

// An identity: key, certificate signed by the identity CA, its permissions (given grants, or
// none but subscribe when `publish` is empty), signed by the permissions CA.
void make_identity(const fs::path& dir, const fs::path& ca, const std::string& id,
                   const std::vector<std::string_view>& publish) {
  const fs::path d = dir / id;
  fs::create_directories(d);
  chmod(d.c_str(), 0700);
  openssl(dir, "create the key of " + id,
          {"req", "-new", "-newkey", "ec", "-pkeyopt", "ec_paramgen_curve:prime256v1", "-nodes",
           "-sha256", "-subj", "/O=hasel-rig/CN=" + id, "-keyout", (d / "key.pem").string(), "-out",
           (d / "cert.csr").string()});
  chmod((d / "key.pem").c_str(), 0600);
  openssl(dir, "sign the certificate of " + id,
          {"x509", "-req", "-in", (d / "cert.csr").string(), "-CA",
           (dir / "identity_ca.pem").string(), "-CAkey", (ca / "identity_ca.key").string(),
           "-CAcreateserial", "-sha256", "-days", "3650", "-out", (d / "cert.pem").string()});
  fs::remove(d / "cert.csr");
  write_file(d / "permissions.xml", permissions_xml(id, publish));
  sign(dir, ca, d / "permissions.xml", d / "permissions.p7s");
  // The public files too: DIR/<id> alone is all a process of this identity is given
  // (dds::identity_folder_files; `hasel launch` passes each service only its own folder).
  for (const char* pub : {"identity_ca.pem", "permissions_ca.pem", "governance.p7s"}) {
    fs::copy_file(dir / pub, d / pub, fs::copy_options::overwrite_existing);
    chmod((d / pub).c_str(), 0644);
  }
}

void init(const fs::path& dir, fs::path ca, bool force, const std::vector<std::string>& extra) {
  if (ca.empty()) ca = fs::path(dir.lexically_normal().string() + "-ca");
  if (fs::absolute(ca).lexically_normal() == fs::absolute(dir).lexically_normal())
    throw std::runtime_error("--ca-dir " + ca.string() +
                             ": the CA keys must not be in DIR (the rig's processes can read it)");
  if (fs::exists(dir / "identity_ca.pem") && !force) {
    throw std::runtime_error(
        dir.string() + ": already holds security material (identity_ca.pem); --force replaces it");
  }
  fs::create_directories(dir);
  chmod(dir.c_str(), 0700);
  fs::create_directories(ca);
  chmod(ca.c_str(), 0700);
  fs::remove(dir / "openssl.log");
  make_ca(dir, ca, "identity_ca", "hasel identity CA");
  make_ca(dir, ca, "permissions_ca", "hasel permissions CA");
  write_file(dir / "governance.xml", governance_xml());
  sign(dir, ca, dir / "governance.xml", dir / "governance.p7s");
  for (const auto& [id, topics] : publish_rules()) make_identity(dir, ca, id, topics);
  // Extra identities with a valid certificate and no publish grant (e.g. a monitor).
  for (const auto& id : extra) {
    if (publish_rules().count(id))
      throw std::runtime_error("--identity " + id + ": already a service identity");
    make_identity(dir, ca, id, {});
  }
  fs::remove(dir / "identity_ca.srl");
  std::cout << "security material in " << dir.string()
            << ": identity and permissions CAs, governance, "
            << publish_rules().size() + extra.size() << " identities; the CAs' private keys in "
            << ca.string() << " (keep them off the rig)\n";
}

}  // namespace

void register_security(CLI::App& app) {
  auto* sec = app.add_subcommand("security", "DDS Security material (Cyclone's built-in plugins).");
  sec->require_subcommand(1);
  auto* in = sec->add_subcommand(
      "init", "Create CAs, one identity per service, signed governance and permissions.");
  auto dir = std::make_shared<std::string>();
  auto force = std::make_shared<bool>(false);
  auto extra = std::make_shared<std::vector<std::string>>();
  auto ca = std::make_shared<std::string>();
  in->add_option("DIR", *dir, "folder for the material (created, mode 0700)")->required();
  in->add_flag("--force", *force, "replace existing material");
  in->add_option(
      "--ca-dir", *ca,
      "folder for the CAs' private keys (created, mode 0700; default DIR-ca, beside DIR)");
  in->add_option("--identity", *extra, "an extra identity with a certificate but no publish grant");
  in->callback([=] { init(fs::path(*dir), fs::path(*ca), *force, *extra); });
}

}  // namespace hasel::cli
