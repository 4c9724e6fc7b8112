// The client library: readers filtered to this client, requests, chunked fetch with resume.
#include "rold/server/client.h"

#include <unistd.h>

#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <cstring>
#include <filesystem>
#include <map>
#include <thread>

#include "rold/shards/crc32c.h"

namespace rold::server {
namespace fs = std::filesystem;
using shards::crc32c;

const char* error_name(int32_t code) {
  switch (code) {
    case rold_dds_ERR_OK:
      return "OK";
    case rold_dds_ERR_BAD_REQUEST:
      return "BAD_REQUEST";
    case rold_dds_ERR_UNKNOWN_CHECKPOINT:
      return "UNKNOWN_CHECKPOINT";
    case rold_dds_ERR_UNKNOWN_FILE:
      return "UNKNOWN_FILE";
    case rold_dds_ERR_OVERSIZE:
      return "OVERSIZE";
    case rold_dds_ERR_NOT_FINITE:
      return "NOT_FINITE";
    case rold_dds_ERR_BUSY:
      return "BUSY";
    case rold_dds_ERR_UNIMPLEMENTED:
      return "UNIMPLEMENTED";
    case rold_dds_ERR_IO:
      return "IO";
    case rold_dds_ERR_INTERNAL:
      return "INTERNAL";
  }
  return "UNKNOWN_ERROR";
}

Status reply_status(int32_t code, const std::string& message) {
  std::string m = std::string(error_name(code)) + ": " + message;
  switch (code) {
    case rold_dds_ERR_UNKNOWN_CHECKPOINT:
    case rold_dds_ERR_UNKNOWN_FILE:
      return not_found(m);
    case rold_dds_ERR_BAD_REQUEST:
    case rold_dds_ERR_OVERSIZE:
    case rold_dds_ERR_NOT_FINITE:
      return invalid_argument(m);
    case rold_dds_ERR_UNIMPLEMENTED:
      return Status(StatusCode::kUnimplemented, m);
    case rold_dds_ERR_IO:
    case rold_dds_ERR_BUSY:
      return io_error(m);
    default:
      return internal_error(m);
  }
}

namespace {

// Every reply type starts with `char* client_id` (rold.idl), so one filter serves them all.
bool own_reply(const void* sample, void* arg) {
  const char* id = *static_cast<char* const*>(sample);
  return id && std::strcmp(id, static_cast<const char*>(arg)) == 0;
}

int64_t now_ms() {
  return std::chrono::duration_cast<std::chrono::milliseconds>(std::chrono::steady_clock::now().time_since_epoch())
      .count();
}

std::string default_client_id() {
  char host[128] = {0};
  gethostname(host, sizeof host - 1);
  return std::string(host) + "-" + std::to_string(getpid());
}

dds_sequence_float seq_view(const std::vector<float>& v) {
  dds_sequence_float s{};
  s._maximum = s._length = static_cast<uint32_t>(v.size());
  s._buffer = const_cast<float*>(v.data());
  s._release = false;
  return s;
}

}  // namespace

struct Client::Impl {
  ClientOptions opt;
  std::string id;
  uint64_t next_request = 1;

  // The header every request carries: this client's id, the request id, the checkpoint.
  template <class Request>
  void address(Request* r, uint64_t rid, const std::string& checkpoint_id) const {
    r->client_id = const_cast<char*>(id.c_str());
    r->request_id = rid;
    r->checkpoint_id = const_cast<char*>(checkpoint_id.c_str());
  }
  dds_entity_t participant = 0, waitset = 0;
  dds_entity_t r_catalog = 0, r_status = 0, r_chunk = 0, r_encode = 0, r_latents = 0, r_act = 0;
  dds_entity_t w_fetch = 0, w_encode = 0, w_latents = 0, w_act = 0;

  Status create() {
    ROLD_ASSIGN_OR_RETURN(participant, create_participant(opt.dds));
    // The catalog and status are in the served partition; requests and replies too, or, under
    // DDS Security, in this identity's own partition (docs/server.md, "Security").
    const std::string own = own_partition();
    dds_qos_t* pq = partition_qos(opt.dds.partition);
    dds_qos_t* oq = partition_qos(own);
    dds_entity_t sub_public = dds_create_subscriber(participant, pq, nullptr);
    dds_entity_t pub = dds_create_publisher(participant, oq, nullptr);
    dds_entity_t sub = dds_create_subscriber(participant, oq, nullptr);
    dds_delete_qos(pq);
    dds_delete_qos(oq);
    if (pub < 0 || sub < 0 || sub_public < 0) return io_error("cannot create publisher/subscriber in partition " + own);
    auto reader = [&](const dds_topic_descriptor_t* d, const char* name, dds_qos_t* q, bool filtered,
                      dds_entity_t* out) -> Status {
      auto t = create_topic(participant, d, name);
      if (!t.ok()) {
        dds_delete_qos(q);
        return t.status();
      }
      if (filtered) dds_set_topic_filter_and_arg(t.value(), own_reply, const_cast<char*>(id.c_str()));
      *out = dds_create_reader(filtered ? sub : sub_public, t.value(), q, nullptr);
      dds_delete_qos(q);
      return *out < 0 ? dds_status(*out, std::string("dds_create_reader ") + name) : Status::ok_status();
    };
    auto writer = [&](const dds_topic_descriptor_t* d, const char* name, dds_entity_t* out) -> Status {
      auto t = create_topic(participant, d, name);
      if (!t.ok()) return t.status();
      dds_qos_t* q = request_qos();
      *out = dds_create_writer(pub, t.value(), q, nullptr);
      dds_delete_qos(q);
      return *out < 0 ? dds_status(*out, std::string("dds_create_writer ") + name) : Status::ok_status();
    };
    ROLD_RETURN_IF_ERROR(reader(&rold_dds_CheckpointInfo_desc, kCatalogTopic, catalog_qos(), false, &r_catalog));
    ROLD_RETURN_IF_ERROR(reader(&rold_dds_TrainingStatus_desc, kStatusTopic, status_qos(), false, &r_status));
    ROLD_RETURN_IF_ERROR(reader(&rold_dds_FetchChunk_desc, kFetchChunkTopic, reply_qos(), true, &r_chunk));
    ROLD_RETURN_IF_ERROR(reader(&rold_dds_EncodeReply_desc, kEncodeReplyTopic, reply_qos(), true, &r_encode));
    ROLD_RETURN_IF_ERROR(reader(&rold_dds_LatentsBatch_desc, kLatentsBatchTopic, reply_qos(), true, &r_latents));
    ROLD_RETURN_IF_ERROR(reader(&rold_dds_ActReply_desc, kActReplyTopic, reply_qos(), true, &r_act));
    ROLD_RETURN_IF_ERROR(writer(&rold_dds_FetchRequest_desc, kFetchRequestTopic, &w_fetch));
    ROLD_RETURN_IF_ERROR(writer(&rold_dds_EncodeRequest_desc, kEncodeRequestTopic, &w_encode));
    ROLD_RETURN_IF_ERROR(writer(&rold_dds_LatentsRequest_desc, kLatentsRequestTopic, &w_latents));
    ROLD_RETURN_IF_ERROR(writer(&rold_dds_ActRequest_desc, kActRequestTopic, &w_act));
    return Status::ok_status();
  }

  std::string own_partition() const {
    return opt.dds.security_dir.empty() ? opt.dds.partition : identity_partition(opt.dds.partition, opt.dds.identity);
  }

  // Waits until the server matched every request writer and every reply reader, so that no
  // request or reply is sent into the void (volatile topics).
  Status wait_for_server() {
    int64_t deadline = now_ms() + opt.timeout_ms;
    for (;;) {
      bool all = true;
      for (dds_entity_t w : {w_fetch, w_encode, w_latents, w_act}) {
        dds_publication_matched_status_t s;
        if (dds_get_publication_matched_status(w, &s) < 0 || s.current_count == 0) all = false;
      }
      for (dds_entity_t r : {r_catalog, r_chunk, r_encode, r_latents, r_act}) {
        dds_subscription_matched_status_t s;
        if (dds_get_subscription_matched_status(r, &s) < 0 || s.current_count == 0) all = false;
      }
      if (all) return Status::ok_status();
      if (now_ms() > deadline)
        return not_found("no rold server on domain " + std::to_string(opt.dds.domain_id) + ", partition '" +
                         opt.dds.partition + "'" +
                         (opt.dds.security_dir.empty() ? std::string() : " (requests in '" + own_partition() + "')") +
                         " within " + std::to_string(opt.timeout_ms) + " ms");
      std::this_thread::sleep_for(std::chrono::milliseconds(10));
    }
  }

  // Takes samples of T from reader until handle returns true (done) or the timeout passes
  // without a matching sample. Returns false on timeout.
  template <class T, class F>
  bool take_until(dds_entity_t reader, int64_t timeout_ms, F&& handle) {
    dds_entity_t ws = dds_create_waitset(participant);
    dds_entity_t rc = dds_create_readcondition(reader, DDS_ANY_STATE);
    dds_waitset_attach(ws, rc, 0);
    int64_t deadline = now_ms() + timeout_ms;
    bool done = false;
    while (!done) {
      void* samples[16] = {nullptr};
      dds_sample_info_t infos[16];
      dds_return_t n = dds_take(reader, samples, infos, 16, 16);
      if (n > 0) {
        for (dds_return_t i = 0; i < n && !done; ++i)
          if (infos[i].valid_data && handle(*static_cast<const T*>(samples[i]))) done = true;
        dds_return_loan(reader, samples, n);
        if (done) break;
        deadline = now_ms() + timeout_ms;  // progress: the timeout is per reply
        continue;
      }
      int64_t left = deadline - now_ms();
      if (left <= 0) break;
      dds_waitset_wait(ws, nullptr, 0, DDS_MSECS(left));
    }
    dds_delete(rc);
    dds_delete(ws);
    return done;
  }

  // Waits for the one reply T to request rid: an error code becomes the Status, otherwise
  // on_ok(reply) takes what it needs.
  template <class T, class F>
  Status await_reply(dds_entity_t reader, uint64_t rid, const char* what, F&& on_ok) {
    Status error;
    bool done = take_until<T>(reader, opt.timeout_ms, [&](const T& r) {
      if (r.request_id != rid) return false;
      if (r.code != rold_dds_ERR_OK)
        error = reply_status(r.code, r.message);
      else
        on_ok(r);
      return true;
    });
    if (!done) return io_error(std::string(what) + ": no reply within " + std::to_string(opt.timeout_ms) + " ms");
    return error;
  }
};

Result<std::unique_ptr<Client>> Client::connect(const ClientOptions& options) {
  std::unique_ptr<Client> c(new Client());
  c->impl_ = std::make_unique<Impl>();
  c->impl_->opt = options;
  // Under DDS Security a client_id names its identity before a '/': the server drops a
  // request whose client_id names another identity than its sender's.
  const bool secured = !options.dds.security_dir.empty();
  c->impl_->id = !options.client_id.empty() ? options.client_id
                 : secured                  ? options.dds.identity + "/" + default_client_id()
                                            : default_client_id();
  ROLD_RETURN_IF_ERROR(c->impl_->create());
  ROLD_RETURN_IF_ERROR(c->impl_->wait_for_server());
  return c;
}

Client::~Client() {
  if (impl_ && impl_->participant > 0) dds_delete(impl_->participant);
}

const std::string& Client::id() const {
  return impl_->id;
}

Result<std::vector<CheckpointMeta>> Client::checkpoints(int64_t settle_ms) {
  std::map<std::string, CheckpointMeta> seen;
  Status unknown_kind;
  int64_t deadline = now_ms() + impl_->opt.timeout_ms;
  int64_t last_new = now_ms();
  while (now_ms() - last_new < settle_ms && now_ms() < deadline) {
    void* samples[16] = {nullptr};
    dds_sample_info_t infos[16];
    dds_return_t n = dds_read(impl_->r_catalog, samples, infos, 16, 16);
    // read (not take) keeps the reader's cache: a second call sees the same catalog.
    if (n > 0) {
      for (dds_return_t i = 0; i < n; ++i) {
        const auto& c = *static_cast<const rold_dds_CheckpointInfo*>(samples[i]);
        if (!infos[i].valid_data) continue;
        if (infos[i].instance_state != DDS_IST_ALIVE) {
          seen.erase(c.id);
          continue;
        }
        auto kind = trainer::parse_model_kind(c.model_kind);
        if (!kind.ok()) {  // not a server of this version (ours publishes checked checkpoints only)
          unknown_kind = data_error("catalog entry '" + std::string(c.id) + "': " + kind.status().message());
          continue;
        }
        CheckpointMeta m;
        m.id = c.id;
        m.model_kind = *kind;
        m.preset = c.preset;
        m.step = c.step;
        m.val_loss = c.val_loss;
        m.size = c.size;
        m.sha256 = c.sha256;
        m.created_unix_ms = c.created_unix_ms;
        for (uint32_t k = 0; k < c.files._length; ++k) {
          CheckpointFile f;
          f.name = c.files._buffer[k].name;
          f.size = c.files._buffer[k].size;
          f.sha256 = c.files._buffer[k].sha256;
          f.chunk_count = c.files._buffer[k].chunk_count;
          m.files.push_back(f);
        }
        auto it = seen.find(m.id);
        if (it == seen.end() || it->second.sha256 != m.sha256) last_new = now_ms();
        seen[m.id] = std::move(m);
      }
      dds_return_loan(impl_->r_catalog, samples, n);
      if (n == 16) continue;
    }
    std::this_thread::sleep_for(std::chrono::milliseconds(20));
  }
  if (!unknown_kind.ok()) return unknown_kind;
  std::vector<CheckpointMeta> out;
  for (auto& [k, v] : seen) out.push_back(std::move(v));
  return out;
}

Result<FetchResult> Client::fetch(const std::string& checkpoint_id, const std::string& file,
                                  const std::string& out_path, const FetchOptions& fo) {
  if (fo.window == 0 || fo.window > rold_dds_MAX_CHUNKS_PER_REQUEST)
    return invalid_argument("fetch window must be 1..256");
  ROLD_ASSIGN_OR_RETURN(auto list, checkpoints());
  const CheckpointFile* entry = nullptr;
  for (const auto& m : list)
    if (m.id == checkpoint_id)
      for (const auto& f : m.files)
        if (f.name == file) entry = &f;
  if (!entry) return not_found("checkpoint '" + checkpoint_id + "' with file '" + file + "' is not in the catalog");
  const uint64_t size = entry->size;
  const uint32_t count = std::max<uint32_t>(entry->chunk_count, 1);
  const std::string part = out_path + ".part", meta_path = out_path + ".part.sha256";
  std::error_code ec;
  // A partial file belongs to this version of the file only if its sidecar names the same
  // sha256; otherwise start over.
  uint64_t have = 0;
  if (fs::exists(part, ec)) {
    FILE* m = std::fopen(meta_path.c_str(), "rb");
    char buf[65] = {0};
    bool same = m && std::fread(buf, 1, 64, m) == 64 && entry->sha256 == buf;
    if (m) std::fclose(m);
    if (same) have = fs::file_size(part, ec);
    if (ec || !same) have = 0;
  }
  // A write that fails (disk full, read-only) is an I/O error naming the file and why.
  auto cannot = [](const char* what, const std::string& path) {
    return io_error(std::string(what) + ": " + std::strerror(errno)).at_file(path);
  };
  FILE* m = std::fopen(meta_path.c_str(), "wb");
  if (!m) return cannot("cannot write", meta_path);
  const bool meta_ok = std::fwrite(entry->sha256.data(), 1, entry->sha256.size(), m) == entry->sha256.size();
  if (std::fclose(m) != 0 || !meta_ok) return cannot("cannot write", meta_path);
  FetchResult res;
  res.bytes = size;
  uint32_t next = static_cast<uint32_t>(have / kChunkBytes);  // whole chunks only
  if (have == size && size > 0) next = count;
  res.resumed_from = next;
  FILE* out = std::fopen(part.c_str(), have ? "r+b" : "wb");
  if (!out) return cannot("cannot open", part);
  int retries = fo.retries;
  Status error;
  while (next < count && error.ok()) {
    if (fo.stop_after_chunks && res.chunks_received >= fo.stop_after_chunks) break;
    rold_dds_FetchRequest r{};
    uint64_t rid = impl_->next_request++;
    impl_->address(&r, rid, checkpoint_id);
    r.file = const_cast<char*>(file.c_str());
    r.first_chunk = next;
    r.max_chunks = fo.window;
    dds_return_t rc = dds_write(impl_->w_fetch, &r);
    if (rc < 0) {
      error = dds_status(rc, "dds_write fetch request");
      break;
    }
    bool got_last = impl_->take_until<rold_dds_FetchChunk>(
        impl_->r_chunk, impl_->opt.timeout_ms, [&](const rold_dds_FetchChunk& c) {
          if (c.request_id != rid) return false;  // a late chunk of an earlier request
          if (c.code != rold_dds_ERR_OK) {
            error = reply_status(c.code, c.message);
            return true;
          }
          if (c.index != next || c.file_size != size || std::string(c.file_sha256) != entry->sha256) {
            error = data_error("fetch: chunk " + std::to_string(c.index) + " does not match (expected chunk " +
                               std::to_string(next) + " of " + entry->sha256.substr(0, 12) + ")");
            return true;
          }
          if (crc32c(c.data._buffer, c.data._length) != c.crc32c) {
            error = data_error("fetch: CRC-32C mismatch in chunk " + std::to_string(c.index));
            return true;
          }
          uint64_t off = uint64_t(c.index) * kChunkBytes;
          if (std::fseek(out, static_cast<long>(off), SEEK_SET) != 0 ||
              std::fwrite(c.data._buffer, 1, c.data._length, out) != c.data._length) {
            error = cannot("cannot write", part);
            return true;
          }
          ++next;
          ++res.chunks_received;
          if (fo.stop_after_chunks && res.chunks_received >= fo.stop_after_chunks) return true;
          return static_cast<bool>(c.last_in_reply);
        });
    if (!got_last && error.ok()) {
      if (retries-- <= 0) error = io_error("fetch: no reply from the server for chunk " + std::to_string(next));
    }
  }
  // The buffered tail: its failure too is the error (the chunks before it stay resumable).
  if ((std::fflush(out) != 0 || std::ferror(out)) && error.ok()) error = cannot("cannot write", part);
  if (std::fclose(out) != 0 && error.ok()) error = cannot("cannot write", part);
  ROLD_RETURN_IF_ERROR(error);
  if (next < count) return res;  // stopped early on purpose: resumable
  fs::resize_file(part, size, ec);
  ROLD_ASSIGN_OR_RETURN(std::string sha, sha256_file(part));
  if (sha != entry->sha256) {
    fs::remove(part, ec);
    return data_error("fetch: sha256 of " + file + " is " + sha + ", catalog says " + entry->sha256);
  }
  fs::rename(part, out_path, ec);
  if (ec) return io_error("cannot rename " + part + " to " + out_path + ": " + ec.message());
  fs::remove(meta_path, ec);
  res.complete = true;
  return res;
}

Status Client::send_encode(uint64_t rid, const std::string& checkpoint_id, const EncodeInput& in) {
  rold_dds_EncodeRequest r{};
  impl_->address(&r, rid, checkpoint_id);
  r.batch = in.batch;
  r.actions = seq_view(in.actions);
  r.mask = seq_view(in.mask);
  r.img = seq_view(in.img);
  r.state = seq_view(in.state);
  r.lang = seq_view(in.lang);
  dds_return_t rc = dds_write(impl_->w_encode, &r);
  return rc < 0 ? dds_status(rc, "dds_write encode request") : Status::ok_status();
}

Result<std::vector<std::pair<uint64_t, int32_t>>> Client::collect_encode_replies(size_t n, int64_t timeout_ms) {
  std::vector<std::pair<uint64_t, int32_t>> got;
  impl_->take_until<rold_dds_EncodeReply>(impl_->r_encode, timeout_ms, [&](const rold_dds_EncodeReply& r) {
    got.emplace_back(r.request_id, r.code);
    return got.size() >= n;
  });
  return got;
}

Result<EncodeOutput> Client::encode(const std::string& checkpoint_id, const EncodeInput& in) {
  uint64_t rid = impl_->next_request++;
  ROLD_RETURN_IF_ERROR(send_encode(rid, checkpoint_id, in));
  EncodeOutput out;
  ROLD_RETURN_IF_ERROR(
      impl_->await_reply<rold_dds_EncodeReply>(impl_->r_encode, rid, "encode", [&](const rold_dds_EncodeReply& r) {
        out.batch = r.batch;
        out.dz = r.dz;
        out.mean.assign(r.mean._buffer, r.mean._buffer + r.mean._length);
        out.logvar.assign(r.logvar._buffer, r.logvar._buffer + r.logvar._length);
      }));
  return out;
}

Result<TrainingStatusView> Client::status() {
  TrainingStatusView v;
  bool done = impl_->take_until<rold_dds_TrainingStatus>(impl_->r_status, impl_->opt.timeout_ms,
                                                         [&](const rold_dds_TrainingStatus& s) {
                                                           v.run = s.run;
                                                           v.phase = s.phase;
                                                           v.json = s.json;
                                                           v.step = s.step;
                                                           v.loss = s.loss;
                                                           v.updated_unix_ms = s.updated_unix_ms;
                                                           return true;
                                                         });
  if (!done) return not_found("no training status published within " + std::to_string(impl_->opt.timeout_ms) + " ms");
  return v;
}

Result<std::pair<int32_t, std::string>> Client::raw_fetch(const std::string& checkpoint_id, const std::string& file,
                                                          uint32_t first, uint32_t max_chunks) {
  rold_dds_FetchRequest r{};
  uint64_t rid = impl_->next_request++;
  impl_->address(&r, rid, checkpoint_id);
  r.file = const_cast<char*>(file.c_str());
  r.first_chunk = first;
  r.max_chunks = max_chunks;
  dds_return_t rc = dds_write(impl_->w_fetch, &r);
  if (rc < 0) return dds_status(rc, "dds_write");
  std::pair<int32_t, std::string> out{-1, ""};
  bool done =
      impl_->take_until<rold_dds_FetchChunk>(impl_->r_chunk, impl_->opt.timeout_ms, [&](const rold_dds_FetchChunk& c) {
        if (c.request_id != rid) return false;
        out = {c.code, c.message};
        return c.code != rold_dds_ERR_OK || c.last_in_reply;
      });
  if (!done) return io_error("no reply");
  return out;
}

Result<uint64_t> Client::send_latents(const std::string& checkpoint_id, const LatentsQuery& q) {
  rold_dds_LatentsRequest r{};
  uint64_t rid = impl_->next_request++;
  impl_->address(&r, rid, checkpoint_id);
  r.shard_set = const_cast<char*>(q.shard_set.c_str());
  std::vector<char*> subsets;
  for (const auto& name : q.subsets) subsets.push_back(const_cast<char*>(name.c_str()));
  r.subsets._maximum = r.subsets._length = static_cast<uint32_t>(subsets.size());
  r.subsets._buffer = subsets.data();
  r.subsets._release = false;
  r.n = q.n;
  r.episodes._maximum = r.episodes._length = static_cast<uint32_t>(q.episodes.size());
  r.episodes._buffer = const_cast<uint64_t*>(q.episodes.data());
  r.episodes._release = false;
  r.seed = q.seed;
  dds_return_t rc = dds_write(impl_->w_latents, &r);
  if (rc < 0) return dds_status(rc, "dds_write latents request");
  return rid;
}

Status Client::receive_latents(uint64_t rid, const std::function<Status(const LatentsBatchView&)>& on_batch) {
  Status error;
  uint32_t next_seq = 0;
  LatentsBatchView v;
  bool done = impl_->take_until<rold_dds_LatentsBatch>(
      impl_->r_latents, impl_->opt.timeout_ms, [&](const rold_dds_LatentsBatch& b) {
        if (b.request_id != rid) return false;  // a late batch of an abandoned stream
        if (b.code != rold_dds_ERR_OK) {
          error = reply_status(b.code, b.message);
          return true;
        }
        if (b.seq != next_seq) {
          error =
              data_error("latents: batch " + std::to_string(b.seq) + " arrived, expected " + std::to_string(next_seq));
          return true;
        }
        ++next_seq;
        v.seq = b.seq;
        v.dz = b.dz;
        v.end_of_stream = b.end_of_stream;
        if (size_t(b.labels._length) * b.dz != b.z._length) {
          error =
              data_error("latents: batch " + std::to_string(b.seq) + " has " + std::to_string(b.z._length) +
                         " floats for " + std::to_string(b.labels._length) + " labels of dz " + std::to_string(b.dz));
          return true;
        }
        v.z.assign(b.z._buffer, b.z._buffer + b.z._length);
        v.labels.resize(b.labels._length);
        for (uint32_t i = 0; i < b.labels._length; ++i) {
          const auto& l = b.labels._buffer[i];
          v.labels[i].subset = l.subset ? l.subset : "";
          v.labels[i].instruction = l.instruction ? l.instruction : "";
          v.labels[i].skill = l.skill ? l.skill : "";
          v.labels[i].episode = l.episode;
          v.labels[i].step = l.step;
        }
        error = on_batch(v);
        return !error.ok() || v.end_of_stream;
      });
  ROLD_RETURN_IF_ERROR(error);
  if (!done)
    return io_error("latents: no batch within " + std::to_string(impl_->opt.timeout_ms) + " ms (after " +
                    std::to_string(next_seq) + " batches)");
  return Status::ok_status();
}

Result<LatentsResult> Client::latents(const std::string& checkpoint_id, const LatentsQuery& q) {
  ROLD_ASSIGN_OR_RETURN(uint64_t rid, send_latents(checkpoint_id, q));
  LatentsResult out;
  ROLD_RETURN_IF_ERROR(receive_latents(rid, [&](const LatentsBatchView& b) {
    out.dz = b.dz;
    ++out.batches;
    out.z.insert(out.z.end(), b.z.begin(), b.z.end());
    out.labels.insert(out.labels.end(), b.labels.begin(), b.labels.end());
    return Status::ok_status();
  }));
  return out;
}

Result<ActOutput> Client::act(const std::string& checkpoint_id, const ActInput& in) {
  rold_dds_ActRequest r{};
  uint64_t rid = impl_->next_request++;
  impl_->address(&r, rid, checkpoint_id);
  r.sampler = const_cast<char*>(in.sampler.c_str());
  r.steps = in.steps;
  r.has_seed = in.has_seed;
  r.seed = in.seed;
  r.img = seq_view(in.img);
  r.state = seq_view(in.state);
  r.lang = seq_view(in.lang);
  dds_return_t rc = dds_write(impl_->w_act, &r);
  if (rc < 0) return dds_status(rc, "dds_write act request");
  ActOutput out;
  ROLD_RETURN_IF_ERROR(impl_->await_reply<rold_dds_ActReply>(impl_->r_act, rid, "act", [&](const rold_dds_ActReply& a) {
    out.h = a.h;
    out.a = a.a;
    out.actions.assign(a.actions._buffer, a.actions._buffer + a.actions._length);
  }));
  if (out.actions.size() != size_t(out.h) * out.a) return data_error("act: reply has a wrong number of actions");
  return out;
}

}  // namespace rold::server
