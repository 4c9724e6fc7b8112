// The rold DDS service: publishes the checkpoint catalog and the training status, answers
// fetch, encode, latents and act requests (server/PROTOCOL.md). One WaitSet loop takes
// requests and hands them to a bounded worker pool; every request gets a reply, errors
// included (code + message).
#pragma once

#include <atomic>
#include <cstdint>
#include <memory>
#include <string>
#include <vector>

#include "rold/server/dds.h"
#include "rold/shards/status.h"
#include "rold/trainer/data.h"

namespace rold::server {

// The sampler a latents request reads (server/PROTOCOL.md, "Latents"): horizon and state from
// the model, every episode (no validation split), 4 windows from each of 64 episodes per
// block, the request's subsets and seed. The stream is WindowSampler::next in batches of 128.
trainer::WindowOptions latents_window_options(const std::string& shard_set_path,
                                              const trainer::ModelConfig& model,
                                              const std::vector<std::string>& subsets,
                                              uint64_t seed);
inline constexpr uint32_t kLatentsBatchRows = 128;

struct ServiceOptions {
  std::string checkpoints_dir;  // scanned for <...>/{model.safetensors,state.json}
  std::string status_file;      // training status JSON to relay; empty = none
  std::string shards_dir;       // root of shard sets for latents; empty = none
  DdsOptions dds;
  int workers = 2;
  size_t queue_capacity = 64;          // queued requests beyond this are answered ERR_BUSY
  int max_inflight_per_client = 8;     // queued + running per client id, then ERR_BUSY
  // A request sample whose serialized size exceeds this is dropped by DDS as it arrives
  // (Cyclone's Internal/MaxSampleSize, logged, no reply): what a flood of huge payloads can
  // make the server hold is bounded by it. The largest request rold sends, an encode of 1024
  // windows of a paper-preset model, is about 6 MiB.
  size_t max_request_bytes = size_t(16) << 20;
  int rescan_ms = 1000;                // catalog and status file poll period
  size_t max_cached_models = 4;
  // start() watches discovery this long for another server's catalog writer on the domain and
  // partition, and refuses to start when it sees one (0: no wait, the check at run time only).
  int rival_check_ms = 1000;
  bool log = true;  // one line per event on stderr (warnings always)
};

struct ServiceCounters {
  std::atomic<uint64_t> requests{0}, replies_error{0}, busy{0}, chunks_sent{0}, catalog_published{0},
      latents_batches_sent{0}, rival_servers_seen{0},
      // DDS Security: requests dropped because their client_id names another identity than
      // the sender's (docs/server.md, "Security").
      refused_identity{0};
};

class Service {
 public:
  explicit Service(ServiceOptions options);
  ~Service();
  Service(const Service&) = delete;
  Service& operator=(const Service&) = delete;

  // Creates the participant; already_exists when another server writes the catalog on the same
  // domain and partition (seen within rival_check_ms); then the topics, readers and writers,
  // scans the catalog once and publishes it.
  Status start();
  // The WaitSet loop; returns after stop(), once the catalog and status are disposed and the
  // workers have finished. Warns on stderr when another server appears on the partition.
  Status run();
  // Thread-safe (not async-signal-safe: call it from a signal-waiting thread).
  void stop();

  const ServiceCounters& counters() const;
  size_t catalog_size() const;

 private:
  struct Impl;
  // White-box access to Impl (server/src/service_impl.h) for tests/fuzz/server_requests_fuzz.cc,
  // which calls the request handlers without DDS transport.
  friend struct ServiceInternals;
  std::unique_ptr<Impl> impl_;
};

}  // namespace rold::server
