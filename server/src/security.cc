// `rold security init` with the openssl CLI, and the participant's dds.sec.* properties.
#include "rold/server/security.h"

#include <fcntl.h>
#include <spawn.h>
#include <sys/wait.h>

#include <cstring>
#include <filesystem>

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

std::string topics_xml(const std::vector<std::string>& names) {
  std::string s = "<topics>";
  for (const auto& n : names) s += "<topic>" + n + "</topic>";
  return s + "</topics><partitions><partition>*</partition></partitions>";
}

std::string grant_xml(const SecurityInitOptions& o, const std::string& cn,
                      const std::vector<std::string>& pub, const std::vector<std::string>& sub) {
  return "    <grant name=\"" + cn + "\">\n      <subject_name>" + subject_dn(cn) +
         "</subject_name>\n      <validity><not_before>2020-01-01T00:00:00</not_before>"
         "<not_after>2099-01-01T00:00:00</not_after></validity>\n      <allow_rule>" +
         domains_xml(o) + "<publish>" + topics_xml(pub) + "</publish><subscribe>" +
         topics_xml(sub) + "</subscribe></allow_rule>\n      <default>DENY</default>\n    </grant>\n";
}

std::string permissions_xml(const SecurityInitOptions& o) {
  const std::vector<std::string> requests = {"rold_*_request"};
  const std::vector<std::string> replies = {"rold_catalog", "rold_training_status",
                                            "rold_fetch_chunk", "rold_encode_reply",
                                            "rold_latents_batch", "rold_act_reply"};
  std::string s = R"(<?xml version="1.0" encoding="UTF-8"?>
<dds xmlns:xsi="http://www.w3.org/2001/XMLSchema-instance"
     xsi:noNamespaceSchemaLocation="http://www.omg.org/spec/DDS-SECURITY/20170901/omg_shared_ca_permissions.xsd">
  <permissions>
)";
  s += grant_xml(o, "server", replies, requests);
  for (const auto& c : o.clients) s += grant_xml(o, c, requests, replies);
  return s + "  </permissions>\n</dds>\n";
}

}  // namespace

Status security_init(const std::string& dir, const SecurityInitOptions& o) {
  std::error_code ec;
  if (fs::exists(dir) && !fs::is_empty(dir, ec))
    return Status(StatusCode::kAlreadyExists, dir + " exists and is not empty");
  fs::create_directories(dir, ec);
  if (ec) return io_error("cannot create " + dir + ": " + ec.message());
  for (const auto& c : o.clients)
    if (c.empty() || c == "server" || c == "ca" ||
        c.find_first_not_of("abcdefghijklmnopqrstuvwxyz0123456789_-") != std::string::npos)
      return invalid_argument("bad client name '" + c + "' (lower-case letters, digits, _ -)");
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
                              "-days", "3650", "-out", d + n + ".pem"}));
    fs::remove(d + n + ".csr", ec);
  }
  ROLD_RETURN_IF_ERROR(write_file_atomic(d + "governance.xml", governance_xml(o)));
  ROLD_RETURN_IF_ERROR(write_file_atomic(d + "permissions.xml", permissions_xml(o)));
  for (const char* doc : {"governance", "permissions"}) {
    ROLD_RETURN_IF_ERROR(run({ossl, "smime", "-sign", "-text", "-in", d + doc + ".xml", "-out",
                              d + doc + ".p7s", "-signer", d + "ca.pem", "-inkey", d + "ca.key"}));
  }
  return Status::ok_status();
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
