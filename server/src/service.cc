// The service: WaitSet loop, bounded worker pool, catalog, fetch, encode, status relay.
#include "rold/server/service.h"

#include <fcntl.h>
#include <unistd.h>

#include <algorithm>
#include <cmath>
#include <cstring>
#include <condition_variable>
#include <cstdio>
#include <deque>
#include <filesystem>
#include <functional>
#include <list>
#include <map>
#include <mutex>
#include <thread>
#include <vector>

#include <nlohmann/json.hpp>

#include "rold/server/catalog.h"
#include "rold/shards/crc32c.h"
#include "rold/shards/file_io.h"
#include "rold/trainer/checkpoint.h"

namespace rold::server {
namespace fs = std::filesystem;
using shards::read_file;
using shards::crc32c;

namespace {

constexpr size_t kMaxIdLength = 256;
constexpr size_t kMaxStatusBytes = 64 * 1024;
constexpr int kTakeBatch = 16;

// A fixed set of threads over a bounded queue; try_submit refuses when the queue is full.
class WorkerPool {
 public:
  WorkerPool(int n, size_t capacity) : capacity_(capacity) {
    for (int i = 0; i < n; ++i) threads_.emplace_back([this] { loop(); });
  }
  ~WorkerPool() { shutdown(); }
  bool try_submit(std::function<void()> task) {
    std::lock_guard<std::mutex> lock(mu_);
    if (closed_ || queue_.size() >= capacity_) return false;
    queue_.push_back(std::move(task));
    cv_.notify_one();
    return true;
  }
  // Runs what is queued, then joins.
  void shutdown() {
    {
      std::lock_guard<std::mutex> lock(mu_);
      closed_ = true;
      cv_.notify_all();
    }
    for (auto& t : threads_)
      if (t.joinable()) t.join();
  }

 private:
  void loop() {
    for (;;) {
      std::function<void()> task;
      {
        std::unique_lock<std::mutex> lock(mu_);
        cv_.wait(lock, [&] { return closed_ || !queue_.empty(); });
        if (queue_.empty()) return;
        task = std::move(queue_.front());
        queue_.pop_front();
      }
      task();
    }
  }
  size_t capacity_;
  std::mutex mu_;
  std::condition_variable cv_;
  std::deque<std::function<void()>> queue_;
  bool closed_ = false;
  std::vector<std::thread> threads_;
};

std::string str(const char* s) { return s ? std::string(s) : std::string(); }
std::vector<float> vec(const dds_sequence_float& s) {
  return std::vector<float>(s._buffer, s._buffer + s._length);
}
bool all_finite(const std::vector<float>& v) {
  for (float x : v)
    if (!std::isfinite(x)) return false;
  return true;
}
dds_sequence_float seq_view(std::vector<float>& v) {
  dds_sequence_float s{};
  s._maximum = s._length = static_cast<uint32_t>(v.size());
  s._buffer = v.data();
  s._release = false;
  return s;
}

struct FetchJob {
  std::string client_id, checkpoint_id, file;
  uint64_t request_id = 0;
  uint32_t first_chunk = 0, max_chunks = 0;
};

struct EncodeJob {
  std::string client_id, checkpoint_id;
  uint64_t request_id = 0;
  uint32_t batch = 0;
  std::vector<float> actions, mask, img, state, lang;
};

struct SimpleJob {  // latents and act: the reply header only
  std::string client_id, checkpoint_id;
  uint64_t request_id = 0;
};

struct LoadedModel {
  std::mutex mu;  // a Model's arena is not shared between concurrent calls
  std::unique_ptr<trainer::Model<float>> model;
  std::string sha256;
};

}  // namespace

struct Service::Impl {
  ServiceOptions opt;
  ServiceCounters counters;
  Catalog catalog;
  std::unique_ptr<WorkerPool> pool;

  dds_entity_t participant = 0, waitset = 0, stop_guard = 0;
  dds_entity_t w_catalog = 0, w_status = 0, w_chunk = 0, w_encode = 0, w_latents = 0, w_act = 0;
  dds_entity_t r_fetch = 0, r_encode = 0, r_latents = 0, r_act = 0;

  std::mutex inflight_mu;
  std::map<std::string, int> inflight;

  std::mutex models_mu;
  std::list<std::pair<std::string, std::shared_ptr<LoadedModel>>> models;  // most recent first

  std::vector<std::string> published_ids;
  int64_t status_mtime = -1;

  explicit Impl(ServiceOptions o) : opt(std::move(o)), catalog(opt.checkpoints_dir) {}

  void log(const std::string& line) {
    if (opt.log) std::fprintf(stderr, "rold serve: %s\n", line.c_str());
  }

  // ---- admission: per-client in-flight limit ----
  bool admit(const std::string& client) {
    std::lock_guard<std::mutex> lock(inflight_mu);
    int& n = inflight[client];
    if (n >= opt.max_inflight_per_client) {
      if (n == 0) inflight.erase(client);
      return false;
    }
    ++n;
    return true;
  }
  void release(const std::string& client) {
    std::lock_guard<std::mutex> lock(inflight_mu);
    auto it = inflight.find(client);
    if (it != inflight.end() && --it->second <= 0) inflight.erase(it);
  }
  bool submit(const std::string& client, std::function<void()> task) {
    if (!admit(client)) return false;
    bool ok = pool->try_submit([this, client, task = std::move(task)] {
      task();
      release(client);
    });
    if (!ok) release(client);
    return ok;
  }

  // ---- replies ----
  void fetch_error(const FetchJob& j, int32_t code, const std::string& msg) {
    rold_dds_FetchChunk c{};
    c.client_id = const_cast<char*>(j.client_id.c_str());
    c.request_id = j.request_id;
    c.code = code;
    c.message = const_cast<char*>(msg.c_str());
    c.checkpoint_id = const_cast<char*>(j.checkpoint_id.c_str());
    c.file = const_cast<char*>(j.file.c_str());
    c.file_sha256 = const_cast<char*>("");
    c.last_in_reply = true;
    ++counters.replies_error;
    dds_write(w_chunk, &c);
  }
  void encode_reply(const std::string& client, uint64_t rid, int32_t code, const std::string& msg,
                    uint32_t batch = 0, uint32_t dz = 0, std::vector<float>* mean = nullptr,
                    std::vector<float>* logvar = nullptr) {
    rold_dds_EncodeReply r{};
    r.client_id = const_cast<char*>(client.c_str());
    r.request_id = rid;
    r.code = code;
    r.message = const_cast<char*>(msg.c_str());
    r.batch = batch;
    r.dz = dz;
    std::vector<float> empty;
    r.mean = seq_view(mean ? *mean : empty);
    r.logvar = seq_view(logvar ? *logvar : empty);
    if (code != rold_dds_ERR_OK) ++counters.replies_error;
    dds_write(w_encode, &r);
  }
  void latents_reply(const std::string& client, uint64_t rid, int32_t code, const std::string& msg) {
    rold_dds_LatentsBatch b{};
    b.client_id = const_cast<char*>(client.c_str());
    b.request_id = rid;
    b.code = code;
    b.message = const_cast<char*>(msg.c_str());
    b.end_of_stream = true;
    ++counters.replies_error;
    dds_write(w_latents, &b);
  }
  void act_reply(const std::string& client, uint64_t rid, int32_t code, const std::string& msg) {
    rold_dds_ActReply a{};
    a.client_id = const_cast<char*>(client.c_str());
    a.request_id = rid;
    a.code = code;
    a.message = const_cast<char*>(msg.c_str());
    ++counters.replies_error;
    dds_write(w_act, &a);
  }

  // ---- fetch ----
  void do_fetch(const FetchJob& j) {
    auto meta = catalog.find(j.checkpoint_id);
    if (!meta) return fetch_error(j, rold_dds_ERR_UNKNOWN_CHECKPOINT, "unknown checkpoint '" + j.checkpoint_id + "'");
    const CheckpointFile* f = nullptr;
    for (const auto& cf : meta->files)
      if (cf.name == j.file) f = &cf;
    if (!f) return fetch_error(j, rold_dds_ERR_UNKNOWN_FILE, "checkpoint '" + j.checkpoint_id + "' has no file '" + j.file + "'");
    if (j.max_chunks == 0 || j.max_chunks > rold_dds_MAX_CHUNKS_PER_REQUEST)
      return fetch_error(j, rold_dds_ERR_OVERSIZE, "max_chunks must be 1.." + std::to_string(rold_dds_MAX_CHUNKS_PER_REQUEST));
    uint32_t count = std::max<uint32_t>(f->chunk_count, 1);  // an empty file is one empty chunk
    if (j.first_chunk >= count)
      return fetch_error(j, rold_dds_ERR_BAD_REQUEST, "first_chunk " + std::to_string(j.first_chunk) + " >= chunk_count " + std::to_string(count));
    int fd = ::open(f->path.c_str(), O_RDONLY | O_CLOEXEC);
    if (fd < 0) return fetch_error(j, rold_dds_ERR_IO, "cannot open " + f->name + ": " + std::strerror(errno));
    std::vector<uint8_t> buf(kChunkBytes);
    uint32_t end = std::min<uint64_t>(count, uint64_t(j.first_chunk) + j.max_chunks);
    for (uint32_t i = j.first_chunk; i < end; ++i) {
      uint64_t off = uint64_t(i) * kChunkBytes;
      size_t want = static_cast<size_t>(std::min<uint64_t>(kChunkBytes, f->size - std::min(f->size, off)));
      ssize_t got = want ? ::pread(fd, buf.data(), want, static_cast<off_t>(off)) : 0;
      if (got != static_cast<ssize_t>(want)) {
        ::close(fd);
        return fetch_error(j, rold_dds_ERR_IO, f->name + " changed or is unreadable at chunk " + std::to_string(i));
      }
      rold_dds_FetchChunk c{};
      c.client_id = const_cast<char*>(j.client_id.c_str());
      c.request_id = j.request_id;
      c.code = rold_dds_ERR_OK;
      c.message = const_cast<char*>("");
      c.checkpoint_id = const_cast<char*>(j.checkpoint_id.c_str());
      c.file = const_cast<char*>(f->name.c_str());
      c.index = i;
      c.chunk_count = count;
      c.file_size = f->size;
      c.file_sha256 = const_cast<char*>(f->sha256.c_str());
      c.crc32c = crc32c(buf.data(), want);
      c.last_in_reply = (i + 1 == end);
      c.data._maximum = c.data._length = static_cast<uint32_t>(want);
      c.data._buffer = buf.data();
      c.data._release = false;
      dds_return_t rc = dds_write(w_chunk, &c);
      if (rc < 0) {
        log("fetch " + j.checkpoint_id + "/" + j.file + " for " + j.client_id + ": write failed: " + dds_strretcode(rc));
        break;
      }
      ++counters.chunks_sent;
    }
    ::close(fd);
  }

  // ---- encode ----
  Result<std::shared_ptr<LoadedModel>> model_for(const CheckpointMeta& meta) {
    {
      std::lock_guard<std::mutex> lock(models_mu);
      for (auto it = models.begin(); it != models.end(); ++it)
        if (it->first == meta.id && it->second->sha256 == meta.sha256) {
          models.splice(models.begin(), models, it);
          return models.front().second;
        }
    }
    auto lm = std::make_shared<LoadedModel>();
    ROLD_ASSIGN_OR_RETURN(lm->model, trainer::load_model(meta.files[0].path));
    lm->sha256 = meta.sha256;
    std::lock_guard<std::mutex> lock(models_mu);
    models.remove_if([&](const auto& p) { return p.first == meta.id; });
    models.emplace_front(meta.id, lm);
    while (models.size() > opt.max_cached_models) models.pop_back();
    return lm;
  }

  void do_encode(EncodeJob& j) {
    auto meta = catalog.find(j.checkpoint_id);
    if (!meta) return encode_reply(j.client_id, j.request_id, rold_dds_ERR_UNKNOWN_CHECKPOINT, "unknown checkpoint '" + j.checkpoint_id + "'");
    auto lm = model_for(*meta);
    if (!lm.ok()) return encode_reply(j.client_id, j.request_id, rold_dds_ERR_IO, "cannot load model: " + lm.status().to_string());
    const trainer::ModelConfig& cfg = lm.value()->model->config();
    if (cfg.kind == "dp")
      return encode_reply(j.client_id, j.request_id, rold_dds_ERR_UNIMPLEMENTED, "a '" + cfg.kind + "' checkpoint has no latent encoder");
    const size_t B = j.batch;
    auto shape_err = [&](const char* name, size_t got, size_t want) {
      return std::string(name) + " has " + std::to_string(got) + " floats, expected " + std::to_string(want);
    };
    size_t n_act = B * cfg.h * cfg.A;
    if (j.actions.size() != n_act) return encode_reply(j.client_id, j.request_id, rold_dds_ERR_BAD_REQUEST, shape_err("actions", j.actions.size(), n_act) + " (batch x h x A)");
    if (!j.mask.empty() && j.mask.size() != n_act) return encode_reply(j.client_id, j.request_id, rold_dds_ERR_BAD_REQUEST, shape_err("mask", j.mask.size(), n_act));
    bool need_img = !cfg.obs_agnostic && cfg.n_img > 0;
    bool need_state = !cfg.obs_agnostic && cfg.S > 0;
    size_t n_img = need_img ? B * cfg.n_img * cfg.F : 0, n_state = need_state ? B * cfg.S : 0;
    if (j.img.size() != n_img) return encode_reply(j.client_id, j.request_id, rold_dds_ERR_BAD_REQUEST, shape_err("img", j.img.size(), n_img) + " (batch x n_img x F)");
    if (j.state.size() != n_state) return encode_reply(j.client_id, j.request_id, rold_dds_ERR_BAD_REQUEST, shape_err("state", j.state.size(), n_state));
    if (!j.lang.empty() && j.lang.size() != B * cfg.T) return encode_reply(j.client_id, j.request_id, rold_dds_ERR_BAD_REQUEST, shape_err("lang", j.lang.size(), B * cfg.T));
    if (cfg.task_aware && j.lang.empty()) return encode_reply(j.client_id, j.request_id, rold_dds_ERR_BAD_REQUEST, "this model is task-aware: lang [batch x T] is required");
    for (auto* v : {&j.actions, &j.mask, &j.img, &j.state, &j.lang})
      if (!all_finite(*v)) return encode_reply(j.client_id, j.request_id, rold_dds_ERR_NOT_FINITE, "NaN or Inf in an input tensor");
    std::vector<float> lang_zero;
    if (j.lang.empty()) lang_zero.assign(B * cfg.T, 0.0f);  // the instruction is ignored
    trainer::Inputs<float> in;
    in.B = static_cast<int>(B);
    in.actions = j.actions.data();
    in.mask = j.mask.empty() ? nullptr : j.mask.data();
    in.img = need_img ? j.img.data() : nullptr;
    in.state = need_state ? j.state.data() : nullptr;
    in.lang = j.lang.empty() ? lang_zero.data() : j.lang.data();
    std::vector<float> mean(B * cfg.dz), logvar;
    {
      std::lock_guard<std::mutex> lock(lm.value()->mu);
      if (cfg.kind == "lpg" || cfg.kind == "lpg_regress") {
        lm.value()->model->lpg_encode(in, mean.data());
      } else {
        logvar.resize(B * cfg.dz);
        lm.value()->model->ata_encode(in, mean.data(), logvar.data());
      }
    }
    encode_reply(j.client_id, j.request_id, rold_dds_ERR_OK, "", static_cast<uint32_t>(B),
                 static_cast<uint32_t>(cfg.dz), &mean, &logvar);
  }

  // ---- catalog and status ----
  void publish_catalog(const CheckpointMeta& m) {
    std::vector<rold_dds_FileEntry> files(m.files.size());
    for (size_t i = 0; i < m.files.size(); ++i) {
      files[i].name = const_cast<char*>(m.files[i].name.c_str());
      files[i].size = m.files[i].size;
      files[i].sha256 = const_cast<char*>(m.files[i].sha256.c_str());
      files[i].chunk_count = m.files[i].chunk_count;
    }
    rold_dds_CheckpointInfo c{};
    c.id = const_cast<char*>(m.id.c_str());
    c.model_kind = const_cast<char*>(m.model_kind.c_str());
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
    if (std::find(published_ids.begin(), published_ids.end(), m.id) == published_ids.end())
      published_ids.push_back(m.id);
    log("catalog: " + m.id + " (" + m.model_kind + ", step " + std::to_string(m.step) + ", " + std::to_string(m.size) + " bytes)");
  }

  void rescan() {
    std::vector<std::string> problems;
    for (const auto& m : catalog.scan(&problems)) publish_catalog(m);
    for (const auto& p : problems) log("catalog: skipped: " + p);
    if (!opt.status_file.empty()) relay_status();
  }

  void relay_status() {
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
    st.updated_unix_ms = mt / 1000000;
    st.json = const_cast<char*>(s.c_str());
    dds_write(w_status, &st);
  }

  // ---- request intake (the WaitSet thread) ----
  template <class T, class F>
  void take_all(dds_entity_t reader, F&& handle) {
    void* samples[kTakeBatch] = {nullptr};
    dds_sample_info_t infos[kTakeBatch];
    for (;;) {
      dds_return_t n = dds_take(reader, samples, infos, kTakeBatch, kTakeBatch);
      if (n <= 0) break;
      for (dds_return_t i = 0; i < n; ++i)
        if (infos[i].valid_data) {
          ++counters.requests;
          handle(*static_cast<const T*>(samples[i]));
        }
      dds_return_loan(reader, samples, n);
      if (n < kTakeBatch) break;
    }
  }

  static bool bad_id(const std::string& s) { return s.empty() || s.size() > kMaxIdLength; }

  void on_fetch(const rold_dds_FetchRequest& r) {
    FetchJob j{str(r.client_id), str(r.checkpoint_id), str(r.file), r.request_id, r.first_chunk, r.max_chunks};
    if (bad_id(j.client_id)) return;  // nowhere to send a reply
    if (bad_id(j.checkpoint_id) || j.file.size() > kMaxIdLength)
      return fetch_error(j, rold_dds_ERR_BAD_REQUEST, "checkpoint_id and file must be 1..256 characters");
    if (!submit(j.client_id, [this, j] { do_fetch(j); })) {
      ++counters.busy;
      fetch_error(j, rold_dds_ERR_BUSY, "too many requests in flight; retry later");
    }
  }
  void on_encode(const rold_dds_EncodeRequest& r) {
    std::string client = str(r.client_id), ckpt = str(r.checkpoint_id);
    if (bad_id(client)) return;
    if (bad_id(ckpt)) return encode_reply(client, r.request_id, rold_dds_ERR_BAD_REQUEST, "checkpoint_id must be 1..256 characters");
    if (r.batch == 0 || r.batch > rold_dds_MAX_ENCODE_BATCH)
      return encode_reply(client, r.request_id, rold_dds_ERR_OVERSIZE, "batch must be 1.." + std::to_string(rold_dds_MAX_ENCODE_BATCH) + ", got " + std::to_string(r.batch));
    auto j = std::make_shared<EncodeJob>();
    j->client_id = client;
    j->checkpoint_id = ckpt;
    j->request_id = r.request_id;
    j->batch = r.batch;
    j->actions = vec(r.actions);
    j->mask = vec(r.mask);
    j->img = vec(r.img);
    j->state = vec(r.state);
    j->lang = vec(r.lang);
    if (!submit(client, [this, j] { do_encode(*j); })) {
      ++counters.busy;
      encode_reply(client, r.request_id, rold_dds_ERR_BUSY, "too many requests in flight; retry later");
    }
  }
  void on_latents(const rold_dds_LatentsRequest& r) {
    std::string client = str(r.client_id);
    if (bad_id(client)) return;
    latents_reply(client, r.request_id, rold_dds_ERR_UNIMPLEMENTED,
                  "latents streaming is not implemented in this server yet (needs the trainer's shard window sampler)");
  }
  void on_act(const rold_dds_ActRequest& r) {
    std::string client = str(r.client_id);
    if (bad_id(client)) return;
    act_reply(client, r.request_id, rold_dds_ERR_UNIMPLEMENTED, "act is not implemented in this server yet");
  }

  Status create_entities() {
    ROLD_ASSIGN_OR_RETURN(participant, create_participant(opt.dds));
    dds_qos_t* pq = partition_qos(opt.dds.partition);
    dds_entity_t pub = dds_create_publisher(participant, pq, nullptr);
    dds_entity_t sub = dds_create_subscriber(participant, pq, nullptr);
    dds_delete_qos(pq);
    if (pub < 0) return dds_status(pub, "dds_create_publisher");
    if (sub < 0) return dds_status(sub, "dds_create_subscriber");
    auto writer = [&](const dds_topic_descriptor_t* d, const char* name, dds_qos_t* q, dds_entity_t* out) -> Status {
      auto t = create_topic(participant, d, name);
      if (!t.ok()) { dds_delete_qos(q); return t.status(); }
      *out = dds_create_writer(pub, t.value(), q, nullptr);
      dds_delete_qos(q);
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
    ROLD_RETURN_IF_ERROR(writer(&rold_dds_FetchChunk_desc, kFetchChunkTopic, reply_qos(), &w_chunk));
    ROLD_RETURN_IF_ERROR(writer(&rold_dds_EncodeReply_desc, kEncodeReplyTopic, reply_qos(), &w_encode));
    ROLD_RETURN_IF_ERROR(writer(&rold_dds_LatentsBatch_desc, kLatentsBatchTopic, reply_qos(), &w_latents));
    ROLD_RETURN_IF_ERROR(writer(&rold_dds_ActReply_desc, kActReplyTopic, reply_qos(), &w_act));
    ROLD_RETURN_IF_ERROR(reader(&rold_dds_FetchRequest_desc, kFetchRequestTopic, &r_fetch));
    ROLD_RETURN_IF_ERROR(reader(&rold_dds_EncodeRequest_desc, kEncodeRequestTopic, &r_encode));
    ROLD_RETURN_IF_ERROR(reader(&rold_dds_LatentsRequest_desc, kLatentsRequestTopic, &r_latents));
    ROLD_RETURN_IF_ERROR(reader(&rold_dds_ActRequest_desc, kActRequestTopic, &r_act));
    waitset = dds_create_waitset(participant);
    stop_guard = dds_create_guardcondition(participant);
    if (waitset < 0 || stop_guard < 0) return io_error("cannot create waitset");
    dds_waitset_attach(waitset, stop_guard, 0);
    dds_entity_t rs[] = {r_fetch, r_encode, r_latents, r_act};
    for (dds_entity_t r : rs) {
      dds_entity_t rc = dds_create_readcondition(r, DDS_ANY_STATE);
      if (rc < 0) return dds_status(rc, "dds_create_readcondition");
      dds_waitset_attach(waitset, rc, r);
    }
    return Status::ok_status();
  }

  void dispose_all() {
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
};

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
  ROLD_RETURN_IF_ERROR(m.create_entities());
  m.pool = std::make_unique<WorkerPool>(m.opt.workers, m.opt.queue_capacity);
  m.rescan();
  m.log("serving " + m.opt.checkpoints_dir + " on domain " + std::to_string(m.opt.dds.domain_id) +
        ", partition '" + m.opt.dds.partition + "'" + (m.opt.dds.loopback_only ? ", loopback only" : "") +
        (m.opt.dds.security_dir.empty() ? "" : ", DDS Security on"));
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
      if (r == m.r_fetch) m.take_all<rold_dds_FetchRequest>(r, [&](const auto& s) { m.on_fetch(s); });
      else if (r == m.r_encode) m.take_all<rold_dds_EncodeRequest>(r, [&](const auto& s) { m.on_encode(s); });
      else if (r == m.r_latents) m.take_all<rold_dds_LatentsRequest>(r, [&](const auto& s) { m.on_latents(s); });
      else if (r == m.r_act) m.take_all<rold_dds_ActRequest>(r, [&](const auto& s) { m.on_act(s); });
    }
  }
  m.log("stopping: finishing queued requests, disposing the catalog");
  m.pool->shutdown();
  m.dispose_all();
  m.log("stopped");
  return Status::ok_status();
}

void Service::stop() {
  if (impl_->stop_guard > 0) dds_set_guardcondition(impl_->stop_guard, true);
}

const ServiceCounters& Service::counters() const { return impl_->counters; }
size_t Service::catalog_size() const { return impl_->catalog.size(); }

}  // namespace rold::server
