// The DDS side of the contract shared by the service and its clients: the Cyclone
// configuration (loopback only unless told otherwise), the participant (optionally with DDS
// Security), the QoS of every topic and the topic names (server/PROTOCOL.md).
#pragma once

#include <cstdint>
#include <string>

#include <dds/dds.h>

#include "rold.h"  // generated from server/idl/rold.idl
#include "rold/shards/status.h"

namespace rold::server {

// ---- topic names -------------------------------------------------------------------------
inline constexpr const char* kCatalogTopic = "rold_catalog";
inline constexpr const char* kFetchRequestTopic = "rold_fetch_request";
inline constexpr const char* kFetchChunkTopic = "rold_fetch_chunk";
inline constexpr const char* kEncodeRequestTopic = "rold_encode_request";
inline constexpr const char* kEncodeReplyTopic = "rold_encode_reply";
inline constexpr const char* kLatentsRequestTopic = "rold_latents_request";
inline constexpr const char* kLatentsBatchTopic = "rold_latents_batch";
inline constexpr const char* kActRequestTopic = "rold_act_request";
inline constexpr const char* kActReplyTopic = "rold_act_reply";
inline constexpr const char* kStatusTopic = "rold_training_status";

// ---- participant -------------------------------------------------------------------------
struct DdsOptions {
  uint32_t domain_id = 0;
  std::string partition = "rold";
  bool loopback_only = true;      // interface lo, no multicast, unicast peer 127.0.0.1
  std::string config_xml;         // extra Cyclone XML (--config), merged after ours
  std::string security_dir;       // made by `rold security init`; empty = no DDS Security
  std::string identity = "server";  // identity under security_dir: server, client1, ...
};

// ---- identities under DDS Security (docs/server.md, "Security") ----------------------------
// A secured client writes its requests and reads its replies in the partition
// "<base>.id.<identity>", which the permissions grant to that identity alone; the server
// learns a request's sender from the partition its writer is in.
inline constexpr const char* kIdentityPartitionInfix = ".id.";
std::string identity_partition(const std::string& base, const std::string& identity);
// The identity in an identity partition of base, or "" when partition is not one.
std::string partition_identity(const std::string& base, const std::string& partition);
// The identity a client_id names: the part before its first '/' (all of it without one).
std::string client_id_identity(const std::string& client_id);
// Identity names: 1..64 lower-case letters, digits, '_' and '-'.
bool valid_identity_name(const std::string& name);

// The Cyclone XML the domain is created with.
std::string cyclone_config_xml(const DdsOptions& options);
// Creates (or joins, when this process already made it) the domain with our configuration and
// a participant in it, with the DDS Security properties when options.security_dir is set.
Result<dds_entity_t> create_participant(const DdsOptions& options);

// Deletes every DDS entity of this process, domains included, which stops Cyclone's threads.
// A program calls it once before it exits: otherwise a secured domain's threads may still
// encrypt a message to a peer after exit() has run OpenSSL's cleanup (a segfault at exit).
void shutdown_dds();

// ---- QoS (caller deletes with dds_delete_qos) --------------------------------------------
dds_qos_t* catalog_qos();        // reliable, transient-local, keep-all
dds_qos_t* status_qos();         // reliable, transient-local, keep-last 1 per run
dds_qos_t* request_qos();        // reliable, volatile, keep-all
dds_qos_t* reply_qos();          // reliable, volatile, keep-all (writers block, never drop)
dds_qos_t* partition_qos(const std::string& partition);  // publisher/subscriber

// A topic of the contract; the descriptor is one of rold_dds_*_desc.
Result<dds_entity_t> create_topic(dds_entity_t participant, const dds_topic_descriptor_t* desc,
                                  const char* name);

// "dds_write: <message>" as an io_error Status.
Status dds_status(dds_return_t rc, const std::string& what);
// Milliseconds since the Unix epoch.
int64_t unix_ms_now();

}  // namespace rold::server
