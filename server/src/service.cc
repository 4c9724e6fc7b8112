// The service's lifecycle: entities, the WaitSet loop and its intake, rival servers,
// admission, the model cache, catalog publishing and rescans, status relay. The requests'
// own code is in fetch.cc, encode.cc, latents.cc and act.cc.
#include "rold/server/service.h"

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <cstring>
#include <filesystem>
#include <functional>
#include <thread>
#include <vector>

#include <nlohmann/json.hpp>

#include "rold/server/catalog.h"
#include "rold/shards/file_io.h"
#include "rold/trainer/checkpoint.h"

#include "service_impl.h"

namespace rold::server {
namespace fs = std::filesystem;
using namespace detail;
using shards::read_file;

namespace {

constexpr size_t kMaxStatusBytes = 64 * 1024;
// max_request_bytes' range: the limit applies to what the server writes too, whose largest
// samples are a status (64 KiB of JSON) and a fetch chunk (60 KiB); the top stays under
// Cyclone's own bound (2^31 - 1).
constexpr size_t kMinRequestBytes = size_t(1) << 20, kMaxRequestBytes = size_t(2047) << 20;
constexpr int kTakeBatch = 16;
constexpr size_t kMaxIdentities = 1024;        // identity partitions served (each: 4 writers)
constexpr size_t kMaxSenderCache = 4096;       // request writers whose identity is remembered

// The partitions of a writer's or reader's QoS.
std::vector<std::string> partitions_of(const dds_qos_t* q) {
  uint32_t n = 0;
  char** names = nullptr;
  std::vector<std::string> out;
  if (q && dds_qget_partition(q, &n, &names)) {
    for (uint32_t i = 0; i < n; ++i) {
      out.emplace_back(names[i]);
      dds_free(names[i]);
    }
    dds_free(names);
  }
  return out;
}

// The one partition of a writer's or reader's QoS; "" when it has none or several.
std::string single_partition(const dds_qos_t* q) {
  std::vector<std::string> p = partitions_of(q);
  return p.size() == 1 ? p[0] : "";
}

// Takes every sample of reader, in batches, and calls each(sample, info) on each.
template <class F>
void take_each(dds_entity_t reader, F&& each) {
  void* samples[kTakeBatch] = {nullptr};
  dds_sample_info_t infos[kTakeBatch];
  for (;;) {
    dds_return_t n = dds_take(reader, samples, infos, kTakeBatch, kTakeBatch);
    if (n <= 0) break;
    for (dds_return_t i = 0; i < n; ++i) each(samples[i], infos[i]);
    dds_return_loan(reader, samples, n);
    if (n < kTakeBatch) break;
  }
}

bool is_reply_topic(const char* t) {
  for (const char* r : {kFetchChunkTopic, kEncodeReplyTopic, kLatentsBatchTopic, kActReplyTopic})
    if (std::strcmp(t, r) == 0) return true;
  return false;
}

std::string guid_hex(const dds_guid_t& g) {
  char hex[2 * sizeof g.v + 1];
  for (size_t i = 0; i < sizeof g.v; ++i) std::snprintf(hex + 2 * i, 3, "%02x", g.v[i]);
  return hex;
}

}  // namespace

// ---- another server on our domain and partition ----
// Only servers write rold_catalog, so a catalog writer of another participant on our
// partition is another server: both would answer every request. Discovery's built-in
// DCPSPublication topic lists remote writers with their partitions; no access control
// applies to it. Returns the participant GUIDs of the rivals newly seen.
std::vector<std::string> Service::Impl::poll_rivals() {
  std::vector<std::string> fresh;
  take_each(r_publications, [&](const void* sample, const dds_sample_info_t& info) {
    const auto* w = static_cast<const dds_builtintopic_endpoint_t*>(sample);
    if (!info.valid_data || info.instance_state != DDS_IST_ALIVE) {
      rivals.erase(info.instance_handle);  // gone
      return;
    }
    if (std::strcmp(w->topic_name, kCatalogTopic) != 0 ||
        std::memcmp(&w->participant_key, &own_guid, sizeof own_guid) == 0 || !on_our_partition(w->qos))
      return;
    std::string guid = guid_hex(w->participant_key);
    if (rivals.emplace(info.instance_handle, guid).second) fresh.push_back(guid);
  });
  return fresh;
}

bool Service::Impl::on_our_partition(const dds_qos_t* q) const {
  std::vector<std::string> p = partitions_of(q);
  return std::find(p.begin(), p.end(), opt.dds.partition) != p.end();
}

std::string Service::Impl::where() const {
  return "domain " + std::to_string(opt.dds.domain_id) + ", partition '" + opt.dds.partition + "'";
}

// Before our own catalog writer exists: an earlier server is told apart from a later one.
Status Service::Impl::refuse_if_rival() {
  dds_return_t rc = dds_get_guid(participant, &own_guid);
  if (rc < 0) return dds_status(rc, "dds_get_guid");
  r_publications = dds_create_reader(participant, DDS_BUILTIN_TOPIC_DCPSPUBLICATION, nullptr, nullptr);
  if (r_publications < 0) return dds_status(r_publications, "dds_create_reader DCPSPublication");
  auto deadline = std::chrono::steady_clock::now() + std::chrono::milliseconds(opt.rival_check_ms);
  while (opt.rival_check_ms > 0) {
    std::vector<std::string> found = poll_rivals();
    if (!found.empty())
      return Status(StatusCode::kAlreadyExists, "another rold server (participant " + found[0] + ") already serves " +
                                                    where() +
                                                    ": stop it, or give this one another --partition or --domain");
    if (std::chrono::steady_clock::now() >= deadline) break;
    std::this_thread::sleep_for(std::chrono::milliseconds(20));
  }
  return Status::ok_status();
}

// ---- DDS Security: identities ----
// A secured client's reply readers are in its identity partition, which only that identity
// may read (the permissions). Their discovery (DCPSSubscription, like the rival check's
// DCPSPublication) makes the server's reply writers there, so the client's wait for its
// readers' match ends once the server can answer it. Writers stay until the server stops.
void Service::Impl::poll_identity_readers() {
  take_each(r_subscriptions, [&](const void* sample, const dds_sample_info_t& info) {
    const auto* r = static_cast<const dds_builtintopic_endpoint_t*>(sample);
    if (!info.valid_data || info.instance_state != DDS_IST_ALIVE || !is_reply_topic(r->topic_name)) return;
    std::string identity = partition_identity(opt.dds.partition, single_partition(r->qos));
    if (identity.empty()) return;
    {
      std::lock_guard<std::mutex> lock(identities_mu);
      if (identity_writers.count(identity)) return;
      if (identity_writers.size() >= kMaxIdentities) {
        warn("identity '" + identity + "' not served: already " + std::to_string(kMaxIdentities) + " identities");
        return;
      }
    }
    if (Status st = make_identity_writers(identity); !st.ok()) warn("identity '" + identity + "': " + st.to_string());
  });
}

Status Service::Impl::make_identity_writers(const std::string& identity) {
  const std::string partition = identity_partition(opt.dds.partition, identity);
  dds_qos_t* pq = partition_qos(partition);
  dds_entity_t pub = dds_create_publisher(participant, pq, nullptr);
  dds_delete_qos(pq);
  if (pub < 0) return dds_status(pub, "dds_create_publisher " + partition);
  IdentityWriters w;
  auto make = [&](const dds_topic_descriptor_t* d, const char* name, dds_entity_t* out) -> Status {
    ROLD_ASSIGN_OR_RETURN(dds_entity_t t, create_topic(participant, d, name));
    dds_qos_t* q = reply_qos();
    *out = dds_create_writer(pub, t, q, nullptr);
    dds_delete_qos(q);
    return *out < 0 ? dds_status(*out, std::string("dds_create_writer ") + name + " in " + partition)
                    : Status::ok_status();
  };
  Status st = make(&rold_dds_FetchChunk_desc, kFetchChunkTopic, &w.chunk);
  if (st.ok()) st = make(&rold_dds_EncodeReply_desc, kEncodeReplyTopic, &w.encode);
  if (st.ok()) st = make(&rold_dds_LatentsBatch_desc, kLatentsBatchTopic, &w.latents);
  if (st.ok()) st = make(&rold_dds_ActReply_desc, kActReplyTopic, &w.act);
  if (!st.ok()) {
    dds_delete(pub);
    return st;
  }
  std::lock_guard<std::mutex> lock(identities_mu);
  identity_writers[identity] = w;
  log("identity '" + identity + "': replies in partition '" + partition + "'");
  return st;
}

// Access control lets only identity <cn> write in <base>.id.<cn>, so the partition of a
// request's writer is its sender's authenticated identity, whatever the payload says.
const std::string& Service::Impl::identity_of_sender(dds_entity_t reader, dds_instance_handle_t writer) {
  auto key = std::make_pair(reader, writer);
  auto it = sender_identity.find(key);
  if (it != sender_identity.end()) return it->second;
  if (sender_identity.size() >= kMaxSenderCache) sender_identity.clear();
  std::string identity;
  if (dds_builtintopic_endpoint_t* w = dds_get_matched_publication_data(reader, writer)) {
    identity = partition_identity(opt.dds.partition, single_partition(w->qos));
    dds_builtintopic_free_endpoint(w);
  }
  return sender_identity.emplace(key, identity).first->second;
}

bool Service::Impl::client_id_is_senders(dds_entity_t reader, const dds_sample_info_t& info,
                                         const std::string& client_id) {
  const std::string& sender = identity_of_sender(reader, info.publication_handle);
  if (!sender.empty() && client_id_identity(client_id) == sender) return true;
  // Dropped, not answered: an error reply would go to the identity the client_id names (a
  // reply to a request id it may have pending) or tell the sender nothing it needs.
  const uint64_t n = ++counters.refused_identity;
  if (n == 1 || n == 10 || n == 100 || n % 1000 == 0)
    warn("refused " + std::to_string(n) + " request(s) so far whose client_id is not the sender's identity; last: '" +
         client_id.substr(0, kMaxIdLength) + "' from identity '" + (sender.empty() ? "(none)" : sender) + "'");
  return false;
}

dds_entity_t Service::Impl::reply_writer(dds_entity_t shared, dds_entity_t IdentityWriters::*own,
                                         const std::string& client_id) {
  if (!secured()) return shared;
  std::lock_guard<std::mutex> lock(identities_mu);
  auto it = identity_writers.find(client_id_identity(client_id));
  if (it == identity_writers.end()) return 0;  // no reply readers of that identity seen
  return it->second.*own;
}

// ---- admission: per-client in-flight limit ----
bool Service::Impl::admit(const std::string& client) {
  std::lock_guard<std::mutex> lock(inflight_mu);
  int& n = inflight[client];
  if (n >= opt.max_inflight_per_client) {
    if (n == 0) inflight.erase(client);
    return false;
  }
  ++n;
  return true;
}

void Service::Impl::release(const std::string& client) {
  std::lock_guard<std::mutex> lock(inflight_mu);
  auto it = inflight.find(client);
  if (it != inflight.end() && --it->second <= 0) inflight.erase(it);
}

bool Service::Impl::submit(const std::string& client, std::function<void()> task) {
  if (!admit(client)) return false;
  bool ok = pool->try_submit([this, client, task = std::move(task)] {
    task();
    release(client);
  });
  if (!ok) release(client);
  return ok;
}

namespace detail {
Status still_as_catalogued(const CheckpointFile& f) {
  std::error_code ec;
  const uint64_t size = fs::file_size(f.path, ec);
  if (ec) return io_error(f.path + ": gone since it was catalogued (" + ec.message() + "); not served");
  if (size != f.size || shards::mtime_ns(f.path) != f.mtime_ns)
    return data_error(f.path + ": changed since it was catalogued (" + std::to_string(size) + " bytes, catalogued " +
                      std::to_string(f.size) + "); not served until the catalog has checked it again");
  return {};
}
}  // namespace detail

// ---- models ----
Result<std::shared_ptr<LoadedModel>> Service::Impl::model_for(const CheckpointMeta& meta) {
  {
    std::lock_guard<std::mutex> lock(models_mu);
    for (auto it = models.begin(); it != models.end(); ++it)
      if (it->first == meta.id && it->second->sha256 == meta.sha256) {
        models.splice(models.begin(), models, it);
        return models.front().second;
      }
  }
  // The model loaded is the file catalogued: its size, mtime and content as the scan checked
  // them, before and after the load (a file changed since is not served: issue 17).
  const CheckpointFile& mf = meta.files[0];  // model.safetensors (the files are in name order)
  ROLD_RETURN_IF_ERROR(still_as_catalogued(mf));
  ROLD_ASSIGN_OR_RETURN(std::string sha, sha256_file(mf.path));
  if (sha != mf.sha256)
    return data_error(mf.path + ": changed since it was catalogued (sha256 " + sha.substr(0, 16) + ", catalogued " +
                      mf.sha256.substr(0, 16) + "); not served until the catalog has checked it again");
  auto lm = std::make_shared<LoadedModel>();
  ROLD_ASSIGN_OR_RETURN(lm->model, trainer::load_model(mf.path));
  ROLD_RETURN_IF_ERROR(still_as_catalogued(mf));
  lm->sha256 = meta.sha256;
  std::lock_guard<std::mutex> lock(models_mu);
  models.remove_if([&](const auto& p) { return p.first == meta.id; });
  models.emplace_front(meta.id, lm);
  while (models.size() > opt.max_cached_models) models.pop_back();
  return lm;
}

// ---- catalog and status ----
void Service::Impl::publish_catalog(const CheckpointMeta& m) {
  std::vector<rold_dds_FileEntry> files(m.files.size());
  for (size_t i = 0; i < m.files.size(); ++i) {
    files[i].name = const_cast<char*>(m.files[i].name.c_str());
    files[i].size = m.files[i].size;
    files[i].sha256 = const_cast<char*>(m.files[i].sha256.c_str());
    files[i].chunk_count = m.files[i].chunk_count;
  }
  rold_dds_CheckpointInfo c{};
  c.id = const_cast<char*>(m.id.c_str());
  c.model_kind = const_cast<char*>(trainer::model_kind_name(m.model_kind));
  c.preset = const_cast<char*>(m.preset.c_str());
  c.step = m.step;
  c.val_loss = m.val_loss;
  c.size = m.size;
  c.sha256 = const_cast<char*>(m.sha256.c_str());
  c.created_unix_ms = m.created_unix_ms;
  c.files._maximum = c.files._length = static_cast<uint32_t>(files.size());
  c.files._buffer = files.data();
  c.files._release = false;
  dds_return_t rc = dds_write(w_catalog, &c);
  if (rc < 0) {
    log("catalog write failed for " + m.id + ": " + dds_strretcode(rc));
    return;
  }
  ++counters.catalog_published;
  if (std::find(published_ids.begin(), published_ids.end(), m.id) == published_ids.end()) published_ids.push_back(m.id);
  log("catalog: " + m.id + " (" + trainer::model_kind_name(m.model_kind) + ", step " + std::to_string(m.step) + ", " +
      std::to_string(m.size) + " bytes)");
}

void Service::Impl::rescan() {
  std::vector<std::string> problems;
  for (const auto& m : catalog.scan(&problems)) publish_catalog(m);
  for (const auto& p : problems) log("catalog: skipped: " + p);
  if (!opt.status_file.empty()) relay_status();
}

void Service::Impl::relay_status() {
  std::error_code ec;
  auto t = fs::last_write_time(opt.status_file, ec);
  if (ec) return;
  int64_t mt = std::chrono::duration_cast<std::chrono::nanoseconds>(t.time_since_epoch()).count();
  if (mt == status_mtime) return;
  auto text = read_file(opt.status_file);
  if (!text.ok()) return;
  status_mtime = mt;
  std::string s = text.value().substr(0, kMaxStatusBytes);
  rold_dds_TrainingStatus st{};
  std::string phase;
  st.step = -1;
  st.loss = std::nan("");
  auto j = nlohmann::json::parse(s, nullptr, false);
  if (j.is_object()) {
    if (j.contains("step") && j["step"].is_number_integer()) st.step = j["step"].get<int64_t>();
    if (j.contains("loss") && j["loss"].is_number()) st.loss = j["loss"].get<double>();
    if (j.contains("phase") && j["phase"].is_string()) phase = j["phase"];
  }
  st.run = const_cast<char*>(opt.status_file.c_str());
  st.phase = const_cast<char*>(phase.c_str());
  st.updated_unix_ms =
      std::chrono::duration_cast<std::chrono::milliseconds>(std::chrono::file_clock::to_sys(t).time_since_epoch())
          .count();  // file_clock's epoch is not the Unix epoch
  st.json = const_cast<char*>(s.c_str());
  dds_write(w_status, &st);
}

// ---- request intake (the WaitSet thread) ----
template <class T, class F>
void Service::Impl::take_all(dds_entity_t reader, F&& handle) {
  take_each(reader, [&](const void* sample, const dds_sample_info_t& info) {
    if (!info.valid_data) return;
    ++counters.requests;
    const T& r = *static_cast<const T*>(sample);
    if (secured() && !client_id_is_senders(reader, info, str(r.client_id))) return;
    handle(r);
  });
}

// ---- entities ----
Status Service::Impl::create_entities() {
  ROLD_ASSIGN_OR_RETURN(participant, create_participant(opt.dds));
  ROLD_RETURN_IF_ERROR(refuse_if_rival());
  // Requests are read in the served partition, or under DDS Security in every identity
  // partition (a wildcard: one reader for all identities); replies go back per identity.
  dds_qos_t* pq = partition_qos(opt.dds.partition);
  dds_qos_t* rq = partition_qos(secured() ? opt.dds.partition + kIdentityPartitionInfix + "*" : opt.dds.partition);
  dds_entity_t pub = dds_create_publisher(participant, pq, nullptr);
  dds_entity_t sub = dds_create_subscriber(participant, rq, nullptr);
  dds_delete_qos(pq);
  dds_delete_qos(rq);
  if (pub < 0) return dds_status(pub, "dds_create_publisher");
  if (sub < 0) return dds_status(sub, "dds_create_subscriber");
  auto writer = [&](const dds_topic_descriptor_t* d, const char* name, dds_qos_t* q, dds_entity_t* out) -> Status {
    auto t = create_topic(participant, d, name);
    if (!t.ok()) {
      dds_delete_qos(q);
      return t.status();
    }
    *out = dds_create_writer(pub, t.value(), q, nullptr);
    dds_delete_qos(q);
    if (*out == DDS_RETCODE_NOT_ALLOWED_BY_SECURITY)
      return dds_status(*out, std::string("dds_create_writer ") + name + " in partition '" + opt.dds.partition +
                                  "' (the permissions grant other partitions: was " + opt.dds.security_dir +
                                  " made by `rold security init --partition " + opt.dds.partition + "`?)");
    return *out < 0 ? dds_status(*out, std::string("dds_create_writer ") + name) : Status::ok_status();
  };
  auto reader = [&](const dds_topic_descriptor_t* d, const char* name, dds_entity_t* out) -> Status {
    auto t = create_topic(participant, d, name);
    if (!t.ok()) return t.status();
    dds_qos_t* q = request_qos();
    // Bounded memory under floods: at most 256 unread requests per topic; reliable
    // writers beyond that wait (back-pressure on the flooding client).
    dds_qset_resource_limits(q, 256, DDS_LENGTH_UNLIMITED, DDS_LENGTH_UNLIMITED);
    *out = dds_create_reader(sub, t.value(), q, nullptr);
    dds_delete_qos(q);
    return *out < 0 ? dds_status(*out, std::string("dds_create_reader ") + name) : Status::ok_status();
  };
  ROLD_RETURN_IF_ERROR(writer(&rold_dds_CheckpointInfo_desc, kCatalogTopic, catalog_qos(), &w_catalog));
  ROLD_RETURN_IF_ERROR(writer(&rold_dds_TrainingStatus_desc, kStatusTopic, status_qos(), &w_status));
  if (!secured()) {
    ROLD_RETURN_IF_ERROR(writer(&rold_dds_FetchChunk_desc, kFetchChunkTopic, reply_qos(), &w_chunk));
    ROLD_RETURN_IF_ERROR(writer(&rold_dds_EncodeReply_desc, kEncodeReplyTopic, reply_qos(), &w_encode));
    ROLD_RETURN_IF_ERROR(writer(&rold_dds_LatentsBatch_desc, kLatentsBatchTopic, reply_qos(), &w_latents));
    ROLD_RETURN_IF_ERROR(writer(&rold_dds_ActReply_desc, kActReplyTopic, reply_qos(), &w_act));
  } else {
    r_subscriptions = dds_create_reader(participant, DDS_BUILTIN_TOPIC_DCPSSUBSCRIPTION, nullptr, nullptr);
    if (r_subscriptions < 0) return dds_status(r_subscriptions, "dds_create_reader DCPSSubscription");
  }
  ROLD_RETURN_IF_ERROR(reader(&rold_dds_FetchRequest_desc, kFetchRequestTopic, &r_fetch));
  ROLD_RETURN_IF_ERROR(reader(&rold_dds_EncodeRequest_desc, kEncodeRequestTopic, &r_encode));
  ROLD_RETURN_IF_ERROR(reader(&rold_dds_LatentsRequest_desc, kLatentsRequestTopic, &r_latents));
  ROLD_RETURN_IF_ERROR(reader(&rold_dds_ActRequest_desc, kActRequestTopic, &r_act));
  waitset = dds_create_waitset(participant);
  stop_guard = dds_create_guardcondition(participant);
  if (waitset < 0 || stop_guard < 0) return io_error("cannot create waitset");
  dds_waitset_attach(waitset, stop_guard, 0);
  for (dds_entity_t r : {r_fetch, r_encode, r_latents, r_act, r_publications, r_subscriptions}) {
    if (r == 0) continue;  // DCPSSubscription: secured only
    dds_entity_t rc = dds_create_readcondition(r, DDS_ANY_STATE);
    if (rc < 0) return dds_status(rc, "dds_create_readcondition");
    dds_waitset_attach(waitset, rc, r);
  }
  return Status::ok_status();
}

void Service::Impl::dispose_all() {
  for (const auto& id : published_ids) {
    rold_dds_CheckpointInfo key{};
    key.id = const_cast<char*>(id.c_str());
    key.model_kind = key.preset = key.sha256 = const_cast<char*>("");
    dds_dispose(w_catalog, &key);
  }
  if (!opt.status_file.empty() && status_mtime >= 0) {
    rold_dds_TrainingStatus key{};
    key.run = const_cast<char*>(opt.status_file.c_str());
    key.phase = key.json = const_cast<char*>("");
    dds_dispose(w_status, &key);
  }
  // Give the disposes a moment to reach matched readers before the writers go.
  for (dds_entity_t w : {w_catalog, w_status}) dds_wait_for_acks(w, DDS_MSECS(500));
}

// ---- Service ----

Service::Service(ServiceOptions options) : impl_(std::make_unique<Impl>(std::move(options))) {}

Service::~Service() {
  if (impl_->pool) impl_->pool->shutdown();
  if (impl_->participant > 0) dds_delete(impl_->participant);
}

Status Service::start() {
  Impl& m = *impl_;
  std::error_code ec;
  if (!fs::is_directory(m.opt.checkpoints_dir, ec))
    return not_found("checkpoints directory " + m.opt.checkpoints_dir + " does not exist");
  if (m.opt.workers < 1 || m.opt.queue_capacity < 1 || m.opt.max_inflight_per_client < 1)
    return invalid_argument("workers, queue capacity and in-flight limit must be >= 1");
  if (m.opt.max_request_bytes < kMinRequestBytes || m.opt.max_request_bytes > kMaxRequestBytes)
    return invalid_argument("max_request_bytes must be " + std::to_string(kMinRequestBytes) + ".." +
                            std::to_string(kMaxRequestBytes) + ", got " + std::to_string(m.opt.max_request_bytes));
  // Before the user's Cyclone XML, which may set it otherwise.
  m.opt.dds.config_xml = "<Domain id=\"any\"><Internal><MaxSampleSize>" + std::to_string(m.opt.max_request_bytes) +
                         " B</MaxSampleSize></Internal></Domain>" + m.opt.dds.config_xml;
  ROLD_RETURN_IF_ERROR(m.create_entities());
  m.pool = std::make_unique<detail::WorkerPool>(m.opt.workers, m.opt.queue_capacity);
  m.rescan();
  m.log("serving " + m.opt.checkpoints_dir + " on domain " + std::to_string(m.opt.dds.domain_id) + ", partition '" +
        m.opt.dds.partition + "'" + (m.opt.dds.loopback_only ? ", loopback only" : "") +
        (m.secured() ? ", DDS Security on (requests and replies per identity in '" + m.opt.dds.partition +
                             kIdentityPartitionInfix + "<identity>')"
                       : std::string()));
  return Status::ok_status();
}

Status Service::run() {
  Impl& m = *impl_;
  if (m.waitset <= 0) return internal_error("Service::run before start");
  std::vector<dds_attach_t> triggered(8);
  auto next_scan = std::chrono::steady_clock::now() + std::chrono::milliseconds(m.opt.rescan_ms);
  for (;;) {
    auto now = std::chrono::steady_clock::now();
    if (now >= next_scan) {
      m.rescan();
      next_scan = now + std::chrono::milliseconds(m.opt.rescan_ms);
    }
    auto wait = std::chrono::duration_cast<std::chrono::nanoseconds>(next_scan - now).count();
    dds_return_t n = dds_waitset_wait(m.waitset, triggered.data(), triggered.size(), std::max<int64_t>(wait, 0));
    if (n < 0) return dds_status(n, "dds_waitset_wait");
    bool stop = false;
    dds_read_guardcondition(m.stop_guard, &stop);
    if (stop) break;
    for (dds_return_t i = 0; i < n; ++i) {
      dds_entity_t r = static_cast<dds_entity_t>(triggered[i]);
      if (r == m.r_fetch)
        m.take_all<rold_dds_FetchRequest>(r, [&](const auto& s) { m.on_fetch(s); });
      else if (r == m.r_encode)
        m.take_all<rold_dds_EncodeRequest>(r, [&](const auto& s) { m.on_encode(s); });
      else if (r == m.r_latents)
        m.take_all<rold_dds_LatentsRequest>(r, [&](const auto& s) { m.on_latents(s); });
      else if (r == m.r_act)
        m.take_all<rold_dds_ActRequest>(r, [&](const auto& s) { m.on_act(s); });
      else if (r == m.r_subscriptions)
        m.poll_identity_readers();
      else if (r == m.r_publications)
        for (const auto& guid : m.poll_rivals()) {
          ++m.counters.rival_servers_seen;
          m.warn("another rold server (participant " + guid + ") appeared on " + m.where() +
                 ": both answer every request and clients get each reply twice; stop one of them");
        }
    }
  }
  m.log("stopping: finishing queued requests, disposing the catalog");
  if (m.counters.refused_identity > 0)
    m.warn("refused " + std::to_string(m.counters.refused_identity.load()) +
           " request(s) whose client_id was not the sender's identity");
  m.stopping = true;
  m.pool->shutdown();
  m.dispose_all();
  m.log("stopped");
  return Status::ok_status();
}

void Service::stop() {
  if (impl_->stop_guard > 0) dds_set_guardcondition(impl_->stop_guard, true);
}

const ServiceCounters& Service::counters() const {
  return impl_->counters;
}

size_t Service::catalog_size() const {
  return impl_->catalog.size();
}

}  // namespace rold::server
