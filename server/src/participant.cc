// Cyclone configuration, participant creation (with DDS Security properties) and QoS.
#include <chrono>
#include <filesystem>

#include "rold/server/dds.h"
#include "rold/server/security.h"

namespace rold::server {

std::string identity_partition(const std::string& base, const std::string& identity) {
  return base + kIdentityPartitionInfix + identity;
}

std::string partition_identity(const std::string& base, const std::string& partition) {
  const std::string prefix = base + kIdentityPartitionInfix;
  if (partition.compare(0, prefix.size(), prefix) != 0) return "";
  std::string id = partition.substr(prefix.size());
  return valid_identity_name(id) ? id : "";
}

std::string client_id_identity(const std::string& client_id) {
  return client_id.substr(0, client_id.find('/'));
}

bool valid_identity_name(const std::string& name) {
  return !name.empty() && name.size() <= 64 &&
         name.find_first_not_of("abcdefghijklmnopqrstuvwxyz0123456789_-") == std::string::npos;
}

std::string cyclone_config_xml(const DdsOptions& o) {
  std::string xml = "<CycloneDDS><Domain id=\"any\">";
  if (o.loopback_only) {
    // No traffic off the machine: the loopback interface only, no multicast, discovery by
    // unicast to the well-known ports of participant indices on 127.0.0.1.
    xml +=
        "<General><Interfaces><NetworkInterface name=\"lo\"/></Interfaces>"
        "<AllowMulticast>false</AllowMulticast></General>"
        "<Discovery><ParticipantIndex>auto</ParticipantIndex>"
        "<MaxAutoParticipantIndex>60</MaxAutoParticipantIndex>"
        "<Peers><Peer address=\"127.0.0.1\"/></Peers></Discovery>";
  }
  xml += "</Domain>";
  xml += o.config_xml;  // a later Domain element overrides or extends ours
  xml += "</CycloneDDS>";
  return xml;
}

Status dds_status(dds_return_t rc, const std::string& what) {
  return io_error(what + ": " + dds_strretcode(rc));
}

int64_t unix_ms_now() {
  return std::chrono::duration_cast<std::chrono::milliseconds>(std::chrono::system_clock::now().time_since_epoch())
      .count();
}

Result<dds_entity_t> create_participant(const DdsOptions& o) {
  std::string xml = cyclone_config_xml(o);
  dds_entity_t domain = dds_create_domain(o.domain_id, xml.c_str());
  // PRECONDITION_NOT_MET: this process made the domain already (with the same options).
  if (domain < 0 && domain != DDS_RETCODE_PRECONDITION_NOT_MET)
    return dds_status(domain, "dds_create_domain " + std::to_string(o.domain_id));
  dds_qos_t* qos = dds_create_qos();
  if (!o.security_dir.empty()) {
    Status st = add_security_properties(qos, o.security_dir, o.identity);
    if (!st.ok()) {
      dds_delete_qos(qos);
      return st;
    }
  }
  dds_entity_t p = dds_create_participant(o.domain_id, qos, nullptr);
  dds_delete_qos(qos);
  if (p < 0)
    return dds_status(
        p, "dds_create_participant (security: " + (o.security_dir.empty() ? std::string("off") : o.security_dir) + ")");
  return p;
}

void shutdown_dds() {
  dds_delete(DDS_CYCLONEDDS_HANDLE);
}

static dds_qos_t* reliable_base() {
  dds_qos_t* q = dds_create_qos();
  dds_qset_reliability(q, DDS_RELIABILITY_RELIABLE, DDS_SECS(10));
  return q;
}

// Reliable and transient-local: late joiners get the history kept (kind, depth), also from
// the durability service.
static dds_qos_t* transient_local(dds_history_kind_t history, int32_t depth) {
  dds_qos_t* q = reliable_base();
  dds_qset_durability(q, DDS_DURABILITY_TRANSIENT_LOCAL);
  dds_qset_history(q, history, depth);
  dds_qset_durability_service(q, 0, history, depth, DDS_LENGTH_UNLIMITED, DDS_LENGTH_UNLIMITED, DDS_LENGTH_UNLIMITED);
  return q;
}

dds_qos_t* catalog_qos() {
  return transient_local(DDS_HISTORY_KEEP_ALL, 0);
}

dds_qos_t* status_qos() {
  return transient_local(DDS_HISTORY_KEEP_LAST, 1);
}

dds_qos_t* request_qos() {
  dds_qos_t* q = reliable_base();
  dds_qset_durability(q, DDS_DURABILITY_VOLATILE);
  dds_qset_history(q, DDS_HISTORY_KEEP_ALL, 0);
  return q;
}

dds_qos_t* reply_qos() {
  return request_qos();
}

dds_qos_t* partition_qos(const std::string& partition) {
  dds_qos_t* q = dds_create_qos();
  dds_qset_partition1(q, partition.c_str());
  return q;
}

Result<dds_entity_t> create_topic(dds_entity_t participant, const dds_topic_descriptor_t* desc, const char* name) {
  // Topic QoS stays default: readers and writers carry the QoS (PROTOCOL.md).
  dds_entity_t t = dds_create_topic(participant, desc, name, nullptr, nullptr);
  if (t < 0) return dds_status(t, std::string("dds_create_topic ") + name);
  return t;
}

}  // namespace rold::server
