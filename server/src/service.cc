// The service: WaitSet loop, bounded worker pool, catalog, fetch, encode, latents (streamed
// one batch per pool task), act, status relay.
#include "rold/server/service.h"

#include <fcntl.h>
#include <unistd.h>

#include <algorithm>
#include <cmath>
#include <condition_variable>
#include <cstdio>
#include <cstring>
#include <deque>
#include <filesystem>
#include <functional>
#include <list>
#include <map>
#include <mutex>
#include <random>
#include <thread>
#include <vector>

#include <nlohmann/json.hpp>

#include "rold/server/catalog.h"
#include "rold/shards/crc32c.h"
#include "rold/shards/file_io.h"
#include "rold/trainer/checkpoint.h"
#include "rold/trainer/data.h"
#include "rold/trainer/policy.h"

namespace rold::server {
namespace fs = std::filesystem;
using shards::crc32c;
using shards::read_file;

namespace {

constexpr size_t kMaxIdLength = 256;
constexpr size_t kMaxStatusBytes = 64 * 1024;
constexpr int kTakeBatch = 16;
constexpr uint32_t kLatentsRows = kLatentsBatchRows;  // per LatentsBatch (and per pool task)
constexpr uint32_t kMaxLatents = 1u << 20;            // n per latents request
constexpr uint32_t kMaxLatentsEpisodes = 4096;        // episodes per latents request
constexpr uint32_t kMaxActSteps = 1000;               // DDIM steps (the schedule's length)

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

std::string str(const char* s) {
  return s ? std::string(s) : std::string();
}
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

struct LoadedModel {
  std::mutex mu;  // a Model's arena is not shared between concurrent calls
  std::unique_ptr<trainer::Model<float>> model;
  std::unique_ptr<trainer::Policy> policy;  // act: keeps the inference session between requests
  std::string sha256;
};

// A latents stream: the request, then the sampler and model once the first step opened them.
// One pool task encodes and sends one batch and re-queues the next, so a long stream shares
// the workers with every other request instead of holding one.
struct LatentsJob {
  std::string client_id, checkpoint_id, shard_set;
  uint64_t request_id = 0, seed = 0;
  std::vector<std::string> subsets;
  uint32_t n = 0;
  std::vector<uint64_t> episodes;  // non-empty: every window of these episodes of each subset
  std::shared_ptr<LoadedModel> model;
  std::unique_ptr<trainer::WindowSampler> sampler;
  uint32_t sent = 0, seq = 0;
  // Episodes mode: the (subset index, episode) still to read, and the windows of the current
  // episode not yet sent (rows pending_row.. of pending).
  std::vector<std::pair<int, uint64_t>> todo;
  size_t todo_next = 0;
  trainer::Batch pending;
  int pending_row = 0;
};

struct ActJob {
  std::string client_id, checkpoint_id, sampler;
  uint64_t request_id = 0, seed = 0;
  uint32_t steps = 0;
  bool has_seed = false;
  std::vector<float> img, state, lang;
};

}  // namespace

trainer::WindowOptions latents_window_options(const std::string& shard_set_path, const trainer::ModelConfig& cfg,
                                              const std::vector<std::string>& subsets, uint64_t seed) {
  trainer::WindowOptions wo;
  wo.shards = shard_set_path;
  wo.horizon = cfg.h;
  wo.subsets = subsets;
  wo.val_fraction = 0;  // latents of every episode, train and validation alike
  wo.use_state = !cfg.obs_agnostic && cfg.S > 0;
  wo.block_episodes = 64;  // 4 windows from each of 64 episodes per block: varied, bounded
  wo.windows_per_episode = 4;
  wo.seed = seed;
  return wo;
}

struct Service::Impl {
  ServiceOptions opt;
  ServiceCounters counters;
  Catalog catalog;
  std::unique_ptr<WorkerPool> pool;

  dds_entity_t participant = 0, waitset = 0, stop_guard = 0;
  dds_entity_t w_catalog = 0, w_status = 0, w_chunk = 0, w_encode = 0, w_latents = 0, w_act = 0;
  dds_entity_t r_fetch = 0, r_encode = 0, r_latents = 0, r_act = 0;
  dds_entity_t r_publications = 0;  // built-in topic: the writers discovery knows of

  dds_guid_t own_guid{};
  std::map<dds_instance_handle_t, std::string> rivals;  // catalog writer -> its participant

  std::mutex inflight_mu;
  std::map<std::string, int> inflight;

  std::mutex models_mu;
  std::list<std::pair<std::string, std::shared_ptr<LoadedModel>>> models;  // most recent first

  std::atomic<bool> stopping{false};  // run() left its loop: latents streams end early
  std::vector<std::string> published_ids;
  int64_t status_mtime = -1;

  explicit Impl(ServiceOptions o) : opt(std::move(o)), catalog(opt.checkpoints_dir) {}

  void log(const std::string& line) {
    if (opt.log) std::fprintf(stderr, "rold serve: %s\n", line.c_str());
  }
  void warn(const std::string& line) { std::fprintf(stderr, "rold serve: WARNING: %s\n", line.c_str()); }

  // ---- another server on our domain and partition ----
  // Only servers write rold_catalog, so a catalog writer of another participant on our
  // partition is another server: both would answer every request. Discovery's built-in
  // DCPSPublication topic lists remote writers with their partitions; no access control
  // applies to it. Returns the participant GUIDs of the rivals newly seen.
  std::vector<std::string> poll_rivals() {
    std::vector<std::string> fresh;
    void* samples[kTakeBatch] = {nullptr};
    dds_sample_info_t infos[kTakeBatch];
    for (;;) {
      dds_return_t n = dds_take(r_publications, samples, infos, kTakeBatch, kTakeBatch);
      if (n <= 0) break;
      for (dds_return_t i = 0; i < n; ++i) {
        const auto* w = static_cast<const dds_builtintopic_endpoint_t*>(samples[i]);
        if (!infos[i].valid_data || infos[i].instance_state != DDS_IST_ALIVE) {
          rivals.erase(infos[i].instance_handle);  // gone
          continue;
        }
        if (std::strcmp(w->topic_name, kCatalogTopic) != 0 ||
            std::memcmp(&w->participant_key, &own_guid, sizeof own_guid) == 0 || !on_our_partition(w->qos))
          continue;
        std::string guid = guid_hex(w->participant_key);
        if (rivals.emplace(infos[i].instance_handle, guid).second) fresh.push_back(guid);
      }
      dds_return_loan(r_publications, samples, n);
      if (n < kTakeBatch) break;
    }
    return fresh;
  }
  bool on_our_partition(const dds_qos_t* q) const {
    uint32_t n = 0;
    char** names = nullptr;
    bool ours = false;
    if (q && dds_qget_partition(q, &n, &names)) {
      for (uint32_t i = 0; i < n; ++i) {
        ours = ours || opt.dds.partition == names[i];
        dds_free(names[i]);
      }
      dds_free(names);
    }
    return ours;
  }
  static std::string guid_hex(const dds_guid_t& g) {
    char hex[2 * sizeof g.v + 1];
    for (size_t i = 0; i < sizeof g.v; ++i) std::snprintf(hex + 2 * i, 3, "%02x", g.v[i]);
    return hex;
  }
  std::string where() const {
    return "domain " + std::to_string(opt.dds.domain_id) + ", partition '" + opt.dds.partition + "'";
  }
  // Before our own catalog writer exists: an earlier server is told apart from a later one.
  Status refuse_if_rival() {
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
  void encode_reply(const std::string& client, uint64_t rid, int32_t code, const std::string& msg, uint32_t batch = 0,
                    uint32_t dz = 0, std::vector<float>* mean = nullptr, std::vector<float>* logvar = nullptr) {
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
  // An error ends the stream: one batch with the code, no rows, end_of_stream.
  void latents_error(const std::string& client, uint64_t rid, uint32_t seq, int32_t code, const std::string& msg) {
    rold_dds_LatentsBatch b{};
    b.client_id = const_cast<char*>(client.c_str());
    b.request_id = rid;
    b.code = code;
    b.message = const_cast<char*>(msg.c_str());
    b.seq = seq;
    b.end_of_stream = true;
    ++counters.replies_error;
    dds_write(w_latents, &b);
  }
  void act_reply(const std::string& client, uint64_t rid, int32_t code, const std::string& msg, uint32_t h = 0,
                 uint32_t a = 0, std::vector<float>* actions = nullptr) {
    rold_dds_ActReply r{};
    r.client_id = const_cast<char*>(client.c_str());
    r.request_id = rid;
    r.code = code;
    r.message = const_cast<char*>(msg.c_str());
    r.h = h;
    r.a = a;
    std::vector<float> empty;
    r.actions = seq_view(actions ? *actions : empty);
    if (code != rold_dds_ERR_OK) ++counters.replies_error;
    dds_write(w_act, &r);
  }

  // ---- fetch ----
  void do_fetch(const FetchJob& j) {
    auto meta = catalog.find(j.checkpoint_id);
    if (!meta) return fetch_error(j, rold_dds_ERR_UNKNOWN_CHECKPOINT, "unknown checkpoint '" + j.checkpoint_id + "'");
    const CheckpointFile* f = nullptr;
    for (const auto& cf : meta->files)
      if (cf.name == j.file) f = &cf;
    if (!f)
      return fetch_error(j, rold_dds_ERR_UNKNOWN_FILE,
                         "checkpoint '" + j.checkpoint_id + "' has no file '" + j.file + "'");
    if (j.max_chunks == 0 || j.max_chunks > rold_dds_MAX_CHUNKS_PER_REQUEST)
      return fetch_error(j, rold_dds_ERR_OVERSIZE,
                         "max_chunks must be 1.." + std::to_string(rold_dds_MAX_CHUNKS_PER_REQUEST));
    uint32_t count = std::max<uint32_t>(f->chunk_count, 1);  // an empty file is one empty chunk
    if (j.first_chunk >= count)
      return fetch_error(j, rold_dds_ERR_BAD_REQUEST,
                         "first_chunk " + std::to_string(j.first_chunk) + " >= chunk_count " + std::to_string(count));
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
        log("fetch " + j.checkpoint_id + "/" + j.file + " for " + j.client_id +
            ": write failed: " + dds_strretcode(rc));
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
    if (!meta)
      return encode_reply(j.client_id, j.request_id, rold_dds_ERR_UNKNOWN_CHECKPOINT,
                          "unknown checkpoint '" + j.checkpoint_id + "'");
    auto lm = model_for(*meta);
    if (!lm.ok())
      return encode_reply(j.client_id, j.request_id, rold_dds_ERR_IO, "cannot load model: " + lm.status().to_string());
    const trainer::ModelConfig& cfg = lm.value()->model->config();
    if (cfg.kind == trainer::ModelKind::kDp)
      return encode_reply(
          j.client_id, j.request_id, rold_dds_ERR_UNIMPLEMENTED,
          std::string("a '") + trainer::model_kind_name(cfg.kind) + "' checkpoint has no latent encoder");
    const size_t B = j.batch;
    auto shape_err = [&](const char* name, size_t got, size_t want) {
      return std::string(name) + " has " + std::to_string(got) + " floats, expected " + std::to_string(want);
    };
    size_t n_act = B * cfg.h * cfg.A;
    if (j.actions.size() != n_act)
      return encode_reply(j.client_id, j.request_id, rold_dds_ERR_BAD_REQUEST,
                          shape_err("actions", j.actions.size(), n_act) + " (batch x h x A)");
    if (!j.mask.empty() && j.mask.size() != n_act)
      return encode_reply(j.client_id, j.request_id, rold_dds_ERR_BAD_REQUEST, shape_err("mask", j.mask.size(), n_act));
    bool need_img = !cfg.obs_agnostic && cfg.n_img > 0;
    bool need_state = !cfg.obs_agnostic && cfg.S > 0;
    size_t n_img = need_img ? B * cfg.n_img * cfg.F : 0, n_state = need_state ? B * cfg.S : 0;
    if (j.img.size() != n_img)
      return encode_reply(j.client_id, j.request_id, rold_dds_ERR_BAD_REQUEST,
                          shape_err("img", j.img.size(), n_img) + " (batch x n_img x F)");
    if (j.state.size() != n_state)
      return encode_reply(j.client_id, j.request_id, rold_dds_ERR_BAD_REQUEST,
                          shape_err("state", j.state.size(), n_state));
    if (!j.lang.empty() && j.lang.size() != B * cfg.T)
      return encode_reply(j.client_id, j.request_id, rold_dds_ERR_BAD_REQUEST,
                          shape_err("lang", j.lang.size(), B * cfg.T));
    if (cfg.task_aware && j.lang.empty())
      return encode_reply(j.client_id, j.request_id, rold_dds_ERR_BAD_REQUEST,
                          "this model is task-aware: lang [batch x T] is required");
    for (auto* v : {&j.actions, &j.mask, &j.img, &j.state, &j.lang})
      if (!all_finite(*v))
        return encode_reply(j.client_id, j.request_id, rold_dds_ERR_NOT_FINITE, "NaN or Inf in an input tensor");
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
      if (trainer::is_lpg(cfg.kind)) {
        lm.value()->model->lpg_encode(in, mean.data());
      } else {
        logvar.resize(B * cfg.dz);
        lm.value()->model->ata_encode(in, mean.data(), logvar.data());
      }
    }
    encode_reply(j.client_id, j.request_id, rold_dds_ERR_OK, "", static_cast<uint32_t>(B),
                 static_cast<uint32_t>(cfg.dz), &mean, &logvar);
  }

  // ---- latents ----
  // The shard set a request names: a relative path under --shards without "..", that
  // resolves (symlinks too) inside the root; "" is the root itself.
  Result<std::string> shard_set_path(const std::string& name) const {
    if (opt.shards_dir.empty()) return invalid_argument("this server has no --shards root");
    fs::path rel(name);
    if (rel.is_absolute()) return invalid_argument("shard_set must be relative to the --shards root");
    for (const auto& part : rel)
      if (part == "..") return invalid_argument("shard_set must not contain '..'");
    std::error_code ec;
    fs::path root = fs::weakly_canonical(opt.shards_dir, ec);
    fs::path p = fs::weakly_canonical(fs::path(opt.shards_dir) / rel, ec);
    if (ec || !fs::is_directory(p, ec)) return invalid_argument("no shard set '" + name + "' under the --shards root");
    auto r = std::mismatch(root.begin(), root.end(), p.begin(), p.end());
    if (r.first != root.end()) return invalid_argument("shard_set '" + name + "' leaves the --shards root");
    return p.string();
  }

  // Opens the model and the sampler, checking that the model reads what the shard set holds.
  // Returns a reply code (ERR_OK when the stream can start) and sets *msg otherwise.
  int32_t open_latents(LatentsJob& j, std::string* msg) {
    auto fail = [&](int32_t code, std::string m) {
      *msg = std::move(m);
      return code;
    };
    auto meta = catalog.find(j.checkpoint_id);
    if (!meta) return fail(rold_dds_ERR_UNKNOWN_CHECKPOINT, "unknown checkpoint '" + j.checkpoint_id + "'");
    auto lm = model_for(*meta);
    if (!lm.ok()) return fail(rold_dds_ERR_IO, "cannot load model: " + lm.status().to_string());
    j.model = lm.value();
    const trainer::ModelConfig& cfg = j.model->model->config();
    if (cfg.kind == trainer::ModelKind::kDp)
      return fail(rold_dds_ERR_UNIMPLEMENTED, "a 'dp' checkpoint has no latent encoder");
    auto root = shard_set_path(j.shard_set);
    if (!root.ok()) return fail(rold_dds_ERR_BAD_REQUEST, root.status().message());
    trainer::WindowOptions wo = latents_window_options(root.value(), cfg, j.subsets, j.seed);
    auto sampler = trainer::WindowSampler::open(wo);
    if (!sampler.ok()) {
      StatusCode c = sampler.status().code();
      *msg = "shard set '" + j.shard_set + "': " + sampler.status().message();
      return c == StatusCode::kNotFound || c == StatusCode::kInvalidArgument ? rold_dds_ERR_BAD_REQUEST
                                                                             : rold_dds_ERR_IO;
    }
    j.sampler = std::move(sampler).value();
    const auto& s = *j.sampler;
    auto dim_err = [&](const std::string& what, int got, int want) {
      return fail(rold_dds_ERR_BAD_REQUEST, "shard set '" + j.shard_set + "' has " + what + " " + std::to_string(got) +
                                                ", the model expects " + std::to_string(want));
    };
    if (!cfg.obs_agnostic && cfg.n_img != 1) return dim_err("one image feature per window: n_img", 1, cfg.n_img);
    if (!cfg.obs_agnostic && s.feature_dim() != cfg.F) return dim_err("feature dimension", s.feature_dim(), cfg.F);
    if (s.lang_dim() > 0 && s.lang_dim() != cfg.T) return dim_err("language embedding dimension", s.lang_dim(), cfg.T);
    if (s.lang_dim() == 0 && cfg.task_aware)
      return fail(rold_dds_ERR_BAD_REQUEST,
                  "the model is task-aware and shard set '" + j.shard_set + "' has no instruction embeddings");
    if (wo.use_state && s.state_dim() != cfg.S) return dim_err("state dimension", s.state_dim(), cfg.S);
    for (int si = 0; si < static_cast<int>(s.subsets().size()); ++si) {
      const auto& st = s.subsets()[si];
      for (uint64_t k : j.episodes) {
        if (k >= st.train_episodes + st.val_episodes)
          return fail(rold_dds_ERR_BAD_REQUEST, "subset '" + st.name + "' has no episode " + std::to_string(k) + " (" +
                                                    std::to_string(st.train_episodes + st.val_episodes) + " episodes)");
        j.todo.emplace_back(si, k);
      }
    }
    return rold_dds_ERR_OK;
  }

  // Episodes mode: makes `pending` hold unsent windows, reading episodes as needed; false when
  // every episode has been sent.
  Status next_episode_rows(LatentsJob& j, bool* more) {
    while (j.pending_row >= j.pending.B && j.todo_next < j.todo.size()) {
      auto [si, k] = j.todo[j.todo_next++];
      ROLD_RETURN_IF_ERROR(j.sampler->episode_windows(si, k, &j.pending));
      j.pending_row = 0;
    }
    *more = j.pending_row < j.pending.B;
    return Status::ok_status();
  }

  // One batch of the stream; returns true when the stream is over (sent or failed).
  bool latents_step(LatentsJob& j) {
    std::string msg;
    if (!j.sampler) {
      int32_t code = open_latents(j, &msg);
      if (code != rold_dds_ERR_OK) {
        latents_error(j.client_id, j.request_id, 0, code, msg);
        return true;
      }
    }
    if (stopping) {  // bounded shutdown: streams end here instead of running to n
      latents_error(j.client_id, j.request_id, j.seq, rold_dds_ERR_BUSY, "the server is shutting down");
      return true;
    }
    const trainer::ModelConfig& cfg = j.model->model->config();
    // This step's windows: sampled, or the next rows of the current episode.
    uint32_t rows = 0;
    bool last = false;
    trainer::Batch b;
    auto read_error = [&](const Status& st) {
      latents_error(j.client_id, j.request_id, j.seq, rold_dds_ERR_IO, "reading windows: " + st.to_string());
      return true;
    };
    if (j.episodes.empty()) {
      rows = std::min(kLatentsRows, j.n - j.sent);
      Status st = j.sampler->next(static_cast<int>(rows), &b);
      if (!st.ok()) return read_error(st);
      last = j.sent + rows == j.n;
    } else {
      bool more = false;
      Status st = next_episode_rows(j, &more);
      if (!st.ok()) return read_error(st);
      // Copy this step's rows out: reading the next episode below reuses `pending`.
      rows = more ? std::min<uint32_t>(kLatentsRows, static_cast<uint32_t>(j.pending.B - j.pending_row)) : 0;
      copy_rows(j.pending, j.pending_row, static_cast<int>(rows), &b);
      j.pending_row += static_cast<int>(rows);
      st = next_episode_rows(j, &more);  // look ahead: is this the last batch?
      if (!st.ok()) return read_error(st);
      last = !more;
    }
    trainer::Inputs<float> in = b.inputs();
    std::vector<float> lang_zero;
    if (b.T == 0) {
      lang_zero.assign(size_t(rows) * cfg.T, 0.0f);  // no embedding: as encode without lang
      in.lang = lang_zero.data();
    }
    if (cfg.obs_agnostic) in.img = in.state = nullptr;
    std::vector<float> z(size_t(rows) * cfg.dz), logvar(size_t(rows) * cfg.dz);
    if (rows > 0) {
      std::lock_guard<std::mutex> lock(j.model->mu);
      if (trainer::is_lpg(cfg.kind))
        j.model->model->lpg_encode(in, z.data());
      else
        j.model->model->ata_encode(in, z.data(), logvar.data());
    }
    const auto& subsets = j.sampler->subsets();
    std::vector<rold_dds_LatentLabel> labels(rows);
    for (uint32_t r = 0; r < rows; ++r) {
      labels[r].subset = const_cast<char*>(subsets[b.subset[r]].name.c_str());
      labels[r].episode = b.episode[r];
      labels[r].step = static_cast<uint32_t>(b.start[r]);
      labels[r].instruction = const_cast<char*>(b.instruction[r].c_str());
    }
    rold_dds_LatentsBatch out{};
    out.client_id = const_cast<char*>(j.client_id.c_str());
    out.request_id = j.request_id;
    out.code = rold_dds_ERR_OK;
    out.message = const_cast<char*>("");
    out.seq = j.seq;
    out.end_of_stream = last;
    out.dz = static_cast<uint32_t>(cfg.dz);
    out.z = seq_view(z);
    out.labels._maximum = out.labels._length = rows;
    out.labels._buffer = labels.data();
    out.labels._release = false;
    dds_return_t rc = dds_write(w_latents, &out);
    if (rc < 0) {  // the client is gone or stopped reading for the writer's blocking time
      log("latents for " + j.client_id + ": write failed after " + std::to_string(j.sent) +
          " latents: " + dds_strretcode(rc));
      return true;
    }
    ++counters.latents_batches_sent;
    j.sent += rows;
    ++j.seq;
    return out.end_of_stream;
  }

  // Rows [first, first + n) of `from` as a batch of their own.
  static void copy_rows(const trainer::Batch& from, int first, int n, trainer::Batch* to) {
    *to = trainer::Batch{};
    to->B = n;
    to->h = from.h;
    to->A = from.A;
    to->F = from.F;
    to->T = from.T;
    to->S = from.S;
    auto slice = [&](const auto& v, size_t per_row) {
      using V = std::decay_t<decltype(v)>;
      return V(v.begin() + size_t(first) * per_row, v.begin() + size_t(first + n) * per_row);
    };
    const size_t w = size_t(from.h) * from.A;
    to->actions = slice(from.actions, w);
    to->mask = slice(from.mask, w);
    to->img = slice(from.img, size_t(from.F));
    to->state = slice(from.state, size_t(from.S));
    to->lang = slice(from.lang, size_t(from.T));
    to->subset = slice(from.subset, 1);
    to->episode = slice(from.episode, 1);
    to->start = slice(from.start, 1);
    to->instruction = slice(from.instruction, 1);
  }

  // Runs one step and queues the next; when the queue refuses (full, or shutting down) the
  // next step runs here, so an admitted stream always ends with end_of_stream.
  void run_latents(std::shared_ptr<LatentsJob> j) {
    for (;;) {
      if (latents_step(*j)) {
        j->sampler.reset();
        release(j->client_id);
        return;
      }
      if (pool->try_submit([this, j] { run_latents(j); })) return;
    }
  }

  // ---- act ----
  void do_act(ActJob& j) {
    auto reply = [&](int32_t code, const std::string& msg) { act_reply(j.client_id, j.request_id, code, msg); };
    auto meta = catalog.find(j.checkpoint_id);
    if (!meta) return reply(rold_dds_ERR_UNKNOWN_CHECKPOINT, "unknown checkpoint '" + j.checkpoint_id + "'");
    auto lm = model_for(*meta);
    if (!lm.ok()) return reply(rold_dds_ERR_IO, "cannot load model: " + lm.status().to_string());
    const trainer::ModelConfig& cfg = lm.value()->model->config();
    if (cfg.kind == trainer::ModelKind::kAta)
      return reply(rold_dds_ERR_UNIMPLEMENTED, "an 'ata' checkpoint is not a policy (act, lpg, lpg_regress or dp)");
    trainer::SampleOptions so;
    auto sampler = trainer::parse_sampler(j.sampler);
    if (!sampler.ok()) return reply(rold_dds_ERR_BAD_REQUEST, sampler.status().message());
    so.sampler = *sampler;
    const bool stepped = so.sampler == trainer::Sampler::kDdim || so.sampler == trainer::Sampler::kDpm2m;
    if (stepped && (j.steps < 1 || j.steps > kMaxActSteps))
      return reply(rold_dds_ERR_BAD_REQUEST, j.sampler + " steps must be 1.." + std::to_string(kMaxActSteps) +
                                                 ", got " + std::to_string(j.steps));
    so.steps = static_cast<int>(j.steps);
    so.seed = j.has_seed ? j.seed : (uint64_t(std::random_device{}()) << 32) ^ std::random_device{}();
    auto shape_err = [&](const char* name, size_t got, size_t want, const char* shape) {
      return reply(rold_dds_ERR_BAD_REQUEST, std::string(name) + " has " + std::to_string(got) + " floats, expected " +
                                                 std::to_string(want) + " (" + shape + ")");
    };
    bool need_img = !cfg.obs_agnostic && cfg.n_img > 0;
    bool need_state = !cfg.obs_agnostic && cfg.S > 0;
    size_t n_img = need_img ? size_t(cfg.n_img) * cfg.F : 0, n_state = need_state ? size_t(cfg.S) : 0;
    if (j.img.size() != n_img) return shape_err("img", j.img.size(), n_img, "n_img x F");
    if (j.state.size() != n_state) return shape_err("state", j.state.size(), n_state, "S");
    if (!j.lang.empty() && j.lang.size() != size_t(cfg.T)) return shape_err("lang", j.lang.size(), cfg.T, "T");
    if (cfg.task_aware && j.lang.empty())
      return reply(rold_dds_ERR_BAD_REQUEST, "this model is task-aware: lang [T] is required");
    for (auto* v : {&j.img, &j.state, &j.lang})
      if (!all_finite(*v)) return reply(rold_dds_ERR_NOT_FINITE, "NaN or Inf in an input tensor");
    if (j.lang.empty()) j.lang.assign(cfg.T, 0.0f);  // the instruction is ignored
    trainer::Inputs<float> in;
    in.B = 1;
    in.img = need_img ? j.img.data() : nullptr;
    in.state = need_state ? j.state.data() : nullptr;
    in.lang = j.lang.data();
    std::vector<float> actions(size_t(cfg.h) * cfg.A);
    Result<trainer::SampleStats> r = trainer::SampleStats{};
    {
      std::lock_guard<std::mutex> lock(lm.value()->mu);
      LoadedModel& m = *lm.value();
      if (!m.policy) m.policy = std::make_unique<trainer::Policy>(*m.model);
      r = m.policy->predict(in, so, actions.data());
    }
    if (!r.ok()) {
      bool bad = r.status().code() == StatusCode::kInvalidArgument;
      return reply(bad ? rold_dds_ERR_BAD_REQUEST : rold_dds_ERR_INTERNAL, r.status().message());
    }
    if (!all_finite(actions)) return reply(rold_dds_ERR_INTERNAL, "the sampler produced NaN or Inf");
    act_reply(j.client_id, j.request_id, rold_dds_ERR_OK, "", static_cast<uint32_t>(cfg.h),
              static_cast<uint32_t>(cfg.A), &actions);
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
    if (std::find(published_ids.begin(), published_ids.end(), m.id) == published_ids.end())
      published_ids.push_back(m.id);
    log("catalog: " + m.id + " (" + trainer::model_kind_name(m.model_kind) + ", step " + std::to_string(m.step) + ", " +
        std::to_string(m.size) + " bytes)");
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
    st.updated_unix_ms =
        std::chrono::duration_cast<std::chrono::milliseconds>(std::chrono::file_clock::to_sys(t).time_since_epoch())
            .count();  // file_clock's epoch is not the Unix epoch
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
    if (bad_id(ckpt))
      return encode_reply(client, r.request_id, rold_dds_ERR_BAD_REQUEST, "checkpoint_id must be 1..256 characters");
    if (r.batch == 0 || r.batch > rold_dds_MAX_ENCODE_BATCH)
      return encode_reply(
          client, r.request_id, rold_dds_ERR_OVERSIZE,
          "batch must be 1.." + std::to_string(rold_dds_MAX_ENCODE_BATCH) + ", got " + std::to_string(r.batch));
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
    auto err = [&](int32_t code, const std::string& msg) { latents_error(client, r.request_id, 0, code, msg); };
    auto j = std::make_shared<LatentsJob>();
    j->client_id = client;
    j->checkpoint_id = str(r.checkpoint_id);
    j->shard_set = str(r.shard_set);
    j->request_id = r.request_id;
    j->seed = r.seed;
    j->n = r.n;
    if (bad_id(j->checkpoint_id)) return err(rold_dds_ERR_BAD_REQUEST, "checkpoint_id must be 1..256 characters");
    if (j->shard_set.size() > 4096) return err(rold_dds_ERR_BAD_REQUEST, "shard_set is longer than 4096 characters");
    for (uint32_t i = 0; i < r.subsets._length; ++i) j->subsets.push_back(str(r.subsets._buffer[i]));
    j->episodes.assign(r.episodes._buffer, r.episodes._buffer + r.episodes._length);
    if (!j->episodes.empty()) {
      if (j->n != 0) return err(rold_dds_ERR_BAD_REQUEST, "give n or episodes, not both");
      if (j->episodes.size() > kMaxLatentsEpisodes)
        return err(rold_dds_ERR_OVERSIZE, "at most " + std::to_string(kMaxLatentsEpisodes) + " episodes, got " +
                                              std::to_string(j->episodes.size()));
    } else if (j->n == 0 || j->n > kMaxLatents) {
      return err(rold_dds_ERR_OVERSIZE,
                 "n must be 1.." + std::to_string(kMaxLatents) + ", got " + std::to_string(j->n));
    }
    // Admitted once for the whole stream; run_latents releases it after the last batch.
    if (!admit(client)) {
      ++counters.busy;
      return err(rold_dds_ERR_BUSY, "too many requests in flight; retry later");
    }
    if (!pool->try_submit([this, j] { run_latents(j); })) {
      release(client);
      ++counters.busy;
      err(rold_dds_ERR_BUSY, "too many requests in flight; retry later");
    }
  }
  void on_act(const rold_dds_ActRequest& r) {
    std::string client = str(r.client_id);
    if (bad_id(client)) return;
    auto j = std::make_shared<ActJob>();
    j->client_id = client;
    j->checkpoint_id = str(r.checkpoint_id);
    j->sampler = str(r.sampler);
    j->request_id = r.request_id;
    j->steps = r.steps;
    j->has_seed = r.has_seed;
    j->seed = r.seed;
    if (bad_id(j->checkpoint_id))
      return act_reply(client, r.request_id, rold_dds_ERR_BAD_REQUEST, "checkpoint_id must be 1..256 characters");
    j->img = vec(r.img);
    j->state = vec(r.state);
    j->lang = vec(r.lang);
    if (!submit(client, [this, j] { do_act(*j); })) {
      ++counters.busy;
      act_reply(client, r.request_id, rold_dds_ERR_BUSY, "too many requests in flight; retry later");
    }
  }

  Status create_entities() {
    ROLD_ASSIGN_OR_RETURN(participant, create_participant(opt.dds));
    ROLD_RETURN_IF_ERROR(refuse_if_rival());
    dds_qos_t* pq = partition_qos(opt.dds.partition);
    dds_entity_t pub = dds_create_publisher(participant, pq, nullptr);
    dds_entity_t sub = dds_create_subscriber(participant, pq, nullptr);
    dds_delete_qos(pq);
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
    dds_entity_t rs[] = {r_fetch, r_encode, r_latents, r_act, r_publications};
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
  m.log("serving " + m.opt.checkpoints_dir + " on domain " + std::to_string(m.opt.dds.domain_id) + ", partition '" +
        m.opt.dds.partition + "'" + (m.opt.dds.loopback_only ? ", loopback only" : "") +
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
      if (r == m.r_fetch)
        m.take_all<rold_dds_FetchRequest>(r, [&](const auto& s) { m.on_fetch(s); });
      else if (r == m.r_encode)
        m.take_all<rold_dds_EncodeRequest>(r, [&](const auto& s) { m.on_encode(s); });
      else if (r == m.r_latents)
        m.take_all<rold_dds_LatentsRequest>(r, [&](const auto& s) { m.on_latents(s); });
      else if (r == m.r_act)
        m.take_all<rold_dds_ActRequest>(r, [&](const auto& s) { m.on_act(s); });
      else if (r == m.r_publications)
        for (const auto& guid : m.poll_rivals()) {
          ++m.counters.rival_servers_seen;
          m.warn("another rold server (participant " + guid + ") appeared on " + m.where() +
                 ": both answer every request and clients get each reply twice; stop one of them");
        }
    }
  }
  m.log("stopping: finishing queued requests, disposing the catalog");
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
