// DDS Security for rold: a directory made by `rold security init` holds a CA, identities
// (certificate + key) for the server and clients, and the governance and permissions
// documents signed (S/MIME) by the CA. Participants load Cyclone's plugins from Debian's
// libddsc0debian by full path.
#pragma once

#include <string>
#include <vector>

#include <dds/dds.h>

#include "rold/shards/status.h"

namespace rold::server {

// Directory of the Debian-shipped plugins (libdds_security_{auth,ac,crypto}.so).
inline constexpr const char* kSecurityPluginDir = "/usr/lib/x86_64-linux-gnu/libddsc0debian";

struct SecurityInitOptions {
  std::vector<std::string> clients = {"client1", "client2"};
  std::string partition = "rold";  // the served partition the grants name (no wildcards)
  int days = 3650;                 // certificates' and grants' validity from now
  uint32_t domain_min = 0, domain_max = 230;
  std::string openssl = "openssl";  // the CLI used to make keys, certificates, signatures
};

// Creates dir (must be empty or absent) with ca.pem/ca.key, server.pem/.key, one .pem/.key
// per client, governance.xml/.p7s and permissions.xml/.p7s. The grants (docs/server.md,
// "Security"): the server publishes the catalog and status in `partition` and the replies in
// every identity partition `<partition>.id.*`, and reads the requests there; client <cn>
// reads the catalog and status in `partition`, and writes requests and reads replies only
// in `<partition>.id.<cn>`.
Status security_init(const std::string& dir, const SecurityInitOptions& options = {});

// Revokes identity `name` of dir: adds its certificate to dir/crl.pem (with `openssl ca` and
// dir/ca.key). Participants made from dir afterwards refuse it in the handshake; a running
// server keeps the list it started with (restart it).
Status security_revoke(const std::string& dir, const std::string& name, const std::string& openssl = "openssl");

// Adds the dds.sec.* properties for identity `identity` under dir to a participant QoS, and
// the revocation list dir/crl.pem when there is one. Fails when a file is missing.
Status add_security_properties(dds_qos_t* qos, const std::string& dir, const std::string& identity);

}  // namespace rold::server
