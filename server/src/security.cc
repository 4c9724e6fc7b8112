// `rold security init` with the openssl CLI, and the participant's dds.sec.* properties.
#include "rold/server/security.h"

#include <fcntl.h>
#include <spawn.h>
#include <sys/wait.h>

#include <ctime>
#include <cstring>
#include <filesystem>

#include "rold/server/dds.h"
#include "rold/shards/clock.h"
#include "rold/shards/file_io.h"

extern char** environ;

namespace rold::server {
namespace fs = std::filesystem;
using shards::write_file_atomic;

namespace {

Status run(const std::vector<std::string>& argv) {
  std::vector<char*> args;
  for (const auto& a : argv) args.push_back(const_cast<char*>(a.c_str()));
  args.push_back(nullptr);
  posix_spawn_file_actions_t fa;
  posix_spawn_file_actions_init(&fa);
  posix_spawn_file_actions_addopen(&fa, 1, "/dev/null", O_WRONLY, 0);
  posix_spawn_file_actions_addopen(&fa, 2, "/dev/null", O_WRONLY, 0);
  pid_t pid = 0;
  int rc = posix_spawnp(&pid, args[0], &fa, nullptr, args.data(), environ);
  posix_spawn_file_actions_destroy(&fa);
  std::string cmd;
  for (const auto& a : argv) cmd += (cmd.empty() ? "" : " ") + a;
  if (rc != 0) return io_error("cannot run " + cmd + ": " + std::strerror(rc));
  int status = 0;
  if (waitpid(pid, &status, 0) < 0) return io_error("waitpid failed for " + cmd);
  if (!WIFEXITED(status) || WEXITSTATUS(status) != 0) return io_error("failed: " + cmd);
  return Status::ok_status();
}

std::string subject(const std::string& cn) { return "/C=NL/O=rold/CN=" + cn; }
std::string subject_dn(const std::string& cn) { return "C=NL,O=rold,CN=" + cn; }

std::string domains_xml(const SecurityInitOptions& o) {
  return "<domains><id_range><min>" + std::to_string(o.domain_min) + "</min><max>" +
         std::to_string(o.domain_max) + "</max></id_range></domains>";
}

std::string governance_xml(const SecurityInitOptions& o) {
  return R"(<?xml version="1.0" encoding="UTF-8"?>
<dds xmlns:xsi="http://www.w3.org/2001/XMLSchema-instance"
     xsi:noNamespaceSchemaLocation="http://www.omg.org/spec/DDS-SECURITY/20170901/omg_shared_ca_governance.xsd">
  <domain_access_rules>
    <domain_rule>
      )" + domains_xml(o) + R"(
      <allow_unauthenticated_participants>false</allow_unauthenticated_participants>
      <enable_join_access_control>true</enable_join_access_control>
      <discovery_protection_kind>ENCRYPT</discovery_protection_kind>
      <liveliness_protection_kind>ENCRYPT</liveliness_protection_kind>
      <rtps_protection_kind>NONE</rtps_protection_kind>
      <topic_access_rules>
        <topic_rule>
          <topic_expression>*</topic_expression>
          <enable_discovery_protection>true</enable_discovery_protection>
          <enable_liveliness_protection>true</enable_liveliness_protection>
          <enable_read_access_control>true</enable_read_access_control>
          <enable_write_access_control>true</enable_write_access_control>
          <metadata_protection_kind>ENCRYPT</metadata_protection_kind>
          <data_protection_kind>ENCRYPT</data_protection_kind>
        </topic_rule>
      </topic_access_rules>
    </domain_rule>
  </domain_access_rules>
</dds>
)";
}

// A permissions time: UTC, "YYYY-MM-DDThh:mm:ss" (Cyclone reads it as UTC).
std::string xml_time(std::time_t t) {
  std::string iso = shards::utc_iso8601(static_cast<int64_t>(t));
  return iso.substr(0, iso.size() - 1);  // without the 'Z'
}

// One <publish> or <subscribe>: the topics, in exactly one partition expression.
std::string rule_xml(const char* kind, const std::vector<std::string>& topics, const std::string& partition) {
  std::string s = std::string("<") + kind + "><topics>";
  for (const auto& t : topics) s += "<topic>" + t + "</topic>";
  return s + "</topics><partitions><partition>" + partition + "</partition></partitions></" + kind + ">";
}

const std::vector<std::string>& request_topics() {
  static const std::vector<std::string> t = {kFetchRequestTopic, kEncodeRequestTopic, kLatentsRequestTopic,
                                             kActRequestTopic};
  return t;
}
const std::vector<std::string>& reply_topics() {
  static const std::vector<std::string> t = {kFetchChunkTopic, kEncodeReplyTopic, kLatentsBatchTopic, kActReplyTopic};
  return t;
}
const std::vector<std::string>& public_topics() {
  static const std::vector<std::string> t = {kCatalogTopic, kStatusTopic};
  return t;
}

// The grants of docs/server.md, "Security": the server publishes the catalog and status in
// the base partition and the replies in every identity partition, and reads the requests
// there; client <cn> reads the catalog and status in the base partition and, only in its
// own partition <base>.id.<cn>, writes requests and reads replies.
std::string grant_xml(const SecurityInitOptions& o, const std::string& cn, std::time_t now) {
  const std::string& base = o.partition;
  const std::string own = cn == "server" ? base + kIdentityPartitionInfix + "*" : identity_partition(base, cn);
  std::string rules;
  if (cn == "server") {
    rules = rule_xml("publish", public_topics(), base) + rule_xml("publish", reply_topics(), own) +
            rule_xml("subscribe", request_topics(), own);
  } else {
    rules = rule_xml("subscribe", public_topics(), base) + rule_xml("subscribe", reply_topics(), own) +
            rule_xml("publish", request_topics(), own);
  }
  return "    <grant name=\"" + cn + "\">\n      <subject_name>" + subject_dn(cn) +
         "</subject_name>\n      <validity><not_before>" + xml_time(now - 60) + "</not_before><not_after>" +
         xml_time(now + std::time_t(o.days) * 86400) + "</not_after></validity>\n      <allow_rule>" +
         domains_xml(o) + rules + "</allow_rule>\n      <default>DENY</default>\n    </grant>\n";
}

std::string permissions_xml(const SecurityInitOptions& o, const std::vector<std::string>& identities) {
  std::string s = R"(<?xml version="1.0" encoding="UTF-8"?>
<dds xmlns:xsi="http://www.w3.org/2001/XMLSchema-instance"
     xsi:noNamespaceSchemaLocation="http://www.omg.org/spec/DDS-SECURITY/20170901/omg_shared_ca_permissions.xsd">
  <permissions>
)";
  const std::time_t now = std::time(nullptr);
  for (const auto& n : identities) s += grant_xml(o, n, now);
  return s + "  </permissions>\n</dds>\n";
}

// `openssl ca`'s configuration for revocations, with dir's absolute path (the openssl CLI
// resolves the configuration's paths against its working directory).
std::string ca_config(const std::string& abs_dir) {
  return "[ ca ]\ndefault_ca = rold\n[ rold ]\ndir = " + abs_dir +
         "\ndatabase = $dir/index.txt\nnew_certs_dir = $dir\ncertificate = $dir/ca.pem\n"
         "private_key = $dir/ca.key\nserial = $dir/serial.txt\ncrlnumber = $dir/crlnumber.txt\n"
         "default_md = sha256\ndefault_crl_days = 3650\npolicy = rold_policy\npreserve = yes\n"
         "[ rold_policy ]\ncountryName = optional\norganizationName = optional\ncommonName = supplied\n";
}

bool good_partition(const std::string& p) {
  return !p.empty() && p.find_first_of("*?[]\\") == std::string::npos;
}

}  // namespace

Status security_init(const std::string& dir, const SecurityInitOptions& o) {
  for (const auto& c : o.clients)
    if (c == "server" || c == "ca" || !valid_identity_name(c))
      return invalid_argument("bad client name '" + c + "' (1..64 lower-case letters, digits, _ -; not server or ca)");
  if (!good_partition(o.partition))
    return invalid_argument("bad partition '" + o.partition + "' (non-empty, no wildcard characters * ? [ ] \\)");
  if (o.days < 1) return invalid_argument("days must be >= 1, got " + std::to_string(o.days));
  std::error_code ec;
  if (fs::exists(dir) && !fs::is_empty(dir, ec))
    return Status(StatusCode::kAlreadyExists, dir + " exists and is not empty");
  fs::create_directories(dir, ec);
  if (ec) return io_error("cannot create " + dir + ": " + ec.message());
  const std::string d = dir + "/";
  const std::string& ossl = o.openssl;
  ROLD_RETURN_IF_ERROR(run({ossl, "req", "-x509", "-newkey", "ec", "-pkeyopt",
                            "ec_paramgen_curve:prime256v1", "-nodes", "-keyout", d + "ca.key",
                            "-out", d + "ca.pem", "-days", "3650", "-subj", subject("rold CA")}));
  std::vector<std::string> names = {"server"};
  names.insert(names.end(), o.clients.begin(), o.clients.end());
  int serial = 1;
  for (const auto& n : names) {
    ROLD_RETURN_IF_ERROR(run({ossl, "req", "-newkey", "ec", "-pkeyopt",
                              "ec_paramgen_curve:prime256v1", "-nodes", "-keyout", d + n + ".key",
                              "-out", d + n + ".csr", "-subj", subject(n)}));
    ROLD_RETURN_IF_ERROR(run({ossl, "x509", "-req", "-in", d + n + ".csr", "-CA", d + "ca.pem",
                              "-CAkey", d + "ca.key", "-set_serial", std::to_string(serial++),
                              "-days", std::to_string(o.days), "-out", d + n + ".pem"}));
    fs::remove(d + n + ".csr", ec);
  }
  ROLD_RETURN_IF_ERROR(write_file_atomic(d + "governance.xml", governance_xml(o)));
  ROLD_RETURN_IF_ERROR(write_file_atomic(d + "permissions.xml", permissions_xml(o, names)));
  for (const char* doc : {"governance", "permissions"}) {
    ROLD_RETURN_IF_ERROR(run({ossl, "smime", "-sign", "-text", "-in", d + doc + ".xml", "-out",
                              d + doc + ".p7s", "-signer", d + "ca.pem", "-inkey", d + "ca.key"}));
  }
  return Status::ok_status();
}

Status security_revoke(const std::string& dir, const std::string& name, const std::string& openssl) {
  std::error_code ec;
  const std::string abs = fs::absolute(dir, ec).string();
  if (ec) return io_error("bad security dir " + dir);
  const std::string d = abs + "/";
  if (!fs::exists(d + name + ".pem")) return not_found("no certificate " + d + name + ".pem to revoke");
  if (!fs::exists(d + "ca.key")) return not_found("revoking needs the CA's key: " + d + "ca.key is missing");
  ROLD_RETURN_IF_ERROR(write_file_atomic(d + "ca.cnf", ca_config(abs)));
  if (!fs::exists(d + "index.txt")) ROLD_RETURN_IF_ERROR(write_file_atomic(d + "index.txt", ""));
  if (!fs::exists(d + "serial.txt")) ROLD_RETURN_IF_ERROR(write_file_atomic(d + "serial.txt", "1000\n"));
  if (!fs::exists(d + "crlnumber.txt")) ROLD_RETURN_IF_ERROR(write_file_atomic(d + "crlnumber.txt", "01\n"));
  // index.txt: one line per revoked certificate, "R<TAB>...<TAB><subject>".
  auto index = shards::read_file(d + "index.txt");
  if (index.ok() && index.value().find("\t" + subject(name) + "\n") != std::string::npos)
    return Status(StatusCode::kAlreadyExists, name + " is already revoked in " + d + "crl.pem");
  ROLD_RETURN_IF_ERROR(run({openssl, "ca", "-batch", "-config", d + "ca.cnf", "-revoke", d + name + ".pem"}));
  return run({openssl, "ca", "-batch", "-config", d + "ca.cnf", "-gencrl", "-out", d + "crl.pem"});
}

Status add_security_properties(dds_qos_t* qos, const std::string& dir, const std::string& id) {
  std::error_code ec;
  std::string abs = fs::absolute(dir, ec).string();
  if (ec) return io_error("bad security dir " + dir);
  for (const std::string& f : std::vector<std::string>{"ca.pem", "governance.p7s", "permissions.p7s", id + ".pem", id + ".key"})
    if (!fs::exists(abs + "/" + f)) return not_found("security file missing: " + abs + "/" + f);
  const std::string plugins = kSecurityPluginDir;
  auto file = [&](const std::string& f) { return "file:" + abs + "/" + f; };
  dds_qset_prop(qos, "dds.sec.auth.library.path", (plugins + "/libdds_security_auth.so").c_str());
  dds_qset_prop(qos, "dds.sec.auth.library.init", "init_authentication");
  dds_qset_prop(qos, "dds.sec.auth.library.finalize", "finalize_authentication");
  dds_qset_prop(qos, "dds.sec.auth.identity_ca", file("ca.pem").c_str());
  dds_qset_prop(qos, "dds.sec.auth.identity_certificate", file(id + ".pem").c_str());
  dds_qset_prop(qos, "dds.sec.auth.private_key", file(id + ".key").c_str());
  // Revoked identities (`rold security revoke`): refused in the handshake. Read when the
  // participant is made: a running process keeps the list it started with.
  if (fs::exists(abs + "/crl.pem")) dds_qset_prop(qos, "org.eclipse.cyclonedds.sec.auth.crl", file("crl.pem").c_str());
  dds_qset_prop(qos, "dds.sec.access.library.path", (plugins + "/libdds_security_ac.so").c_str());
  dds_qset_prop(qos, "dds.sec.access.library.init", "init_access_control");
  dds_qset_prop(qos, "dds.sec.access.library.finalize", "finalize_access_control");
  dds_qset_prop(qos, "dds.sec.access.permissions_ca", file("ca.pem").c_str());
  dds_qset_prop(qos, "dds.sec.access.governance", file("governance.p7s").c_str());
  dds_qset_prop(qos, "dds.sec.access.permissions", file("permissions.p7s").c_str());
  dds_qset_prop(qos, "dds.sec.crypto.library.path", (plugins + "/libdds_security_crypto.so").c_str());
  dds_qset_prop(qos, "dds.sec.crypto.library.init", "init_crypto");
  dds_qset_prop(qos, "dds.sec.crypto.library.finalize", "finalize_crypto");
  return Status::ok_status();
}

}  // namespace rold::server
