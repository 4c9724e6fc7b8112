// Inside the service, shared by its files: service.cc (entities, the WaitSet loop, rival
// servers, admission, the model cache, catalog and status) and one file per request type,
// each with its intake, its work on the pool and its replies (fetch.cc, encode.cc,
// latents.cc, act.cc). Internal: nothing outside server/src includes it.
#pragma once

#include <atomic>
#include <cmath>
#include <condition_variable>
#include <cstdio>
#include <deque>
#include <functional>
#include <list>
#include <map>
#include <memory>
#include <mutex>
#include <string>
#include <thread>
#include <utility>
#include <vector>

#include "rold/server/catalog.h"
#include "rold/server/service.h"
#include "rold/shards/episode.h"
#include "rold/shards/example.h"
#include "rold/shards/reader.h"
#include "rold/trainer/data.h"
#include "rold/trainer/policy.h"

namespace rold::server {
namespace detail {

inline constexpr size_t kMaxIdLength = 256;  // client, checkpoint and file ids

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

// ---- DDS samples ----
inline std::string str(const char* s) {
  return s ? std::string(s) : std::string();
}
inline std::vector<float> vec(const dds_sequence_float& s) {
  return std::vector<float>(s._buffer, s._buffer + s._length);
}
inline bool all_finite(const std::vector<float>& v) {
  for (float x : v)
    if (!std::isfinite(x)) return false;
  return true;
}
// A view of v's floats for a sample to write; the sample does not own them.
inline dds_sequence_float seq_view(std::vector<float>& v) {
  dds_sequence_float s{};
  s._maximum = s._length = static_cast<uint32_t>(v.size());
  s._buffer = v.data();
  s._release = false;
  return s;
}

// ---- jobs: a request copied out of its sample, for the pool ----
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

// A served file as the catalog checked it: an error naming it when its size or mtime differ
// now (changed on disk since the scan; the next scan checks it again). Cheap: one stat.
Status still_as_catalogued(const CheckpointFile& f);

struct ActJob {
  std::string client_id, checkpoint_id, sampler;
  uint64_t request_id = 0, seed = 0;
  uint32_t steps = 0;
  bool has_seed = false;
  std::vector<float> img, state, lang;
};

}  // namespace detail

struct Service::Impl {
  ServiceOptions opt;
  ServiceCounters counters;
  Catalog catalog;
  std::unique_ptr<detail::WorkerPool> pool;

  dds_entity_t participant = 0, waitset = 0, stop_guard = 0;
  dds_entity_t w_catalog = 0, w_status = 0, w_chunk = 0, w_encode = 0, w_latents = 0, w_act = 0;
  dds_entity_t r_fetch = 0, r_encode = 0, r_latents = 0, r_act = 0;
  dds_entity_t r_publications = 0;  // built-in topic: the writers discovery knows of

  // ---- DDS Security: identities (service.cc; docs/server.md, "Security") ----
  // The reply writers of one identity, in its partition <base>.id.<identity>.
  struct IdentityWriters {
    dds_entity_t chunk = 0, encode = 0, latents = 0, act = 0;
  };
  dds_entity_t r_subscriptions = 0;  // built-in topic: the readers discovery knows of (secured)
  std::mutex identities_mu;          // identity_writers is read by the workers
  std::map<std::string, IdentityWriters> identity_writers;
  // (request reader, writer's instance handle) -> the writer's identity ("" = none); the
  // WaitSet thread's alone.
  std::map<std::pair<dds_entity_t, dds_instance_handle_t>, std::string> sender_identity;

  dds_guid_t own_guid{};
  std::map<dds_instance_handle_t, std::string> rivals;  // catalog writer -> its participant

  std::mutex inflight_mu;
  std::map<std::string, int> inflight;

  std::mutex models_mu;
  std::list<std::pair<std::string, std::shared_ptr<detail::LoadedModel>>> models;  // most recent first

  std::atomic<bool> stopping{false};  // run() left its loop: latents streams end early
  std::vector<std::string> published_ids;
  int64_t status_mtime = -1;

  explicit Impl(ServiceOptions o) : opt(std::move(o)), catalog(opt.checkpoints_dir) {}

  void log(const std::string& line) {
    if (opt.log) std::fprintf(stderr, "rold serve: %s\n", line.c_str());
  }
  void warn(const std::string& line) { std::fprintf(stderr, "rold serve: WARNING: %s\n", line.c_str()); }

  // ---- lifecycle (service.cc) ----
  // The participant (after the rival check), topics, readers, writers and the WaitSet.
  Status create_entities();
  // Disposes the published catalog and status and gives readers a moment to see it.
  void dispose_all();
  // Takes every sample of reader and hands each valid one to handle (the WaitSet thread).
  template <class T, class F>
  void take_all(dds_entity_t reader, F&& handle);

  // ---- another server on our domain and partition (service.cc) ----
  // The participant GUIDs of the rival servers newly seen.
  std::vector<std::string> poll_rivals();
  bool on_our_partition(const dds_qos_t* q) const;  // a writer's QoS names our partition
  std::string where() const;                        // "domain D, partition 'P'" for messages
  // already_exists when another server's catalog writer shows within rival_check_ms.
  Status refuse_if_rival();

  // ---- DDS Security: identities (service.cc) ----
  bool secured() const { return !opt.dds.security_dir.empty(); }
  // Makes the reply writers of every identity whose reply readers discovery newly shows.
  void poll_identity_readers();
  Status make_identity_writers(const std::string& identity);
  // The identity of the writer of a request taken from reader: the one of its partition.
  const std::string& identity_of_sender(dds_entity_t reader, dds_instance_handle_t writer);
  // True when client_id names the sender's identity; otherwise counts and (sparsely) logs it.
  bool client_id_is_senders(dds_entity_t reader, const dds_sample_info_t& info, const std::string& client_id);
  // Where a reply to client_id goes: `shared` without security, else the writer of that
  // topic in client_id's identity partition (0 when that identity has no reply readers).
  dds_entity_t reply_writer(dds_entity_t shared, dds_entity_t IdentityWriters::*own, const std::string& client_id);

  // ---- admission: per-client in-flight limit (service.cc) ----
  bool admit(const std::string& client);
  void release(const std::string& client);
  // Admits and queues task; false (nothing queued) when the client or the queue is full.
  bool submit(const std::string& client, std::function<void()> task);

  // ---- models and catalog (service.cc) ----
  // The loaded model of a checkpoint, from the cache of the max_cached_models most recent.
  Result<std::shared_ptr<detail::LoadedModel>> model_for(const CheckpointMeta& meta);
  void publish_catalog(const CheckpointMeta& m);
  // Publishes the checkpoints that appeared or changed, then relays the status file.
  void rescan();
  void relay_status();

  // ---- requests ----
  // on_*, on the WaitSet thread: check ids and bounds, answer what fails at once, queue the
  // work on the pool (or answer ERR_BUSY). do_*, on the pool: the work and its one reply.
  // *_error, *_reply: write one reply sample, counting errors.
  static bool bad_id(const std::string& s) { return s.empty() || s.size() > detail::kMaxIdLength; }

  // fetch.cc
  void on_fetch(const rold_dds_FetchRequest& r);
  void do_fetch(const detail::FetchJob& j);
  void fetch_error(const detail::FetchJob& j, int32_t code, const std::string& msg);

  // encode.cc
  void on_encode(const rold_dds_EncodeRequest& r);
  void do_encode(detail::EncodeJob& j);
  void encode_reply(const std::string& client, uint64_t rid, int32_t code, const std::string& msg, uint32_t batch = 0,
                    uint32_t dz = 0, std::vector<float>* mean = nullptr, std::vector<float>* logvar = nullptr);

  // latents.cc
  void on_latents(const rold_dds_LatentsRequest& r);
  // The shard set a request names: a relative path under --shards without "..", that
  // resolves (symlinks too) inside the root; "" is the root itself.
  Result<std::string> shard_set_path(const std::string& name) const;
  // Opens the model and the sampler, checking that the model reads what the shard set holds.
  // Returns a reply code (ERR_OK when the stream can start) and sets *msg otherwise.
  int32_t open_latents(detail::LatentsJob& j, std::string* msg);
  // Episodes mode: makes `pending` hold unsent windows, reading episodes as needed; false when
  // every episode has been sent.
  Status next_episode_rows(detail::LatentsJob& j, bool* more);
  // One batch of the stream; returns true when the stream is over (sent or failed).
  bool latents_step(detail::LatentsJob& j);
  // Runs one step and queues the next; when the queue refuses (full, or shutting down) the
  // next step runs here, so an admitted stream always ends with end_of_stream.
  void run_latents(std::shared_ptr<detail::LatentsJob> j);
  // An error ends the stream: one batch with the code, no rows, end_of_stream.
  void latents_error(const std::string& client, uint64_t rid, uint32_t seq, int32_t code, const std::string& msg);

  // act.cc
  void on_act(const rold_dds_ActRequest& r);
  void do_act(detail::ActJob& j);
  void act_reply(const std::string& client, uint64_t rid, int32_t code, const std::string& msg, uint32_t h = 0,
                 uint32_t a = 0, std::vector<float>* actions = nullptr);
};

}  // namespace rold::server
