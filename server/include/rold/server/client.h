// The client library of the rold service: catalog, chunked fetch with resume, encode,
// latents (streamed), act, training status. Replies are filtered to this client's id on the reader side.
#pragma once

#include <cstdint>
#include <functional>
#include <memory>
#include <string>
#include <vector>

#include "rold/server/catalog.h"
#include "rold/server/dds.h"
#include "rold/shards/status.h"

namespace rold::server {

struct ClientOptions {
  DdsOptions dds;
  // empty = "<hostname>-<pid>"; under DDS Security "<identity>/<hostname>-<pid>". A secured
  // server serves only ids "<identity>" or "<identity>/..." of the sender's identity; the
  // client does not check (tests send others on purpose).
  std::string client_id;
  int64_t timeout_ms = 10000;  // for matching and for each reply
};

struct FetchOptions {
  uint32_t window = 64;            // chunks per request (1..256)
  uint32_t stop_after_chunks = 0;  // > 0: stop after this many chunks (tests an interrupted run)
  int retries = 3;                 // re-requests from the first missing chunk on a timeout
};

struct FetchResult {
  uint64_t bytes = 0;            // of the whole file
  uint32_t chunks_received = 0;  // in this call
  uint32_t resumed_from = 0;     // first chunk requested in this call
  bool complete = false;         // file verified against the catalog's sha256 and renamed
};

struct EncodeInput {
  uint32_t batch = 0;
  std::vector<float> actions, mask, img, state, lang;
};

struct EncodeOutput {
  uint32_t batch = 0, dz = 0;
  std::vector<float> mean, logvar;
};

// A latents query (server/PROTOCOL.md, "Latents"): n windows sampled with seed from the
// subsets of a shard set under the server's --shards root, or every window of the given
// episodes of each subset.
struct LatentsQuery {
  std::string shard_set;             // relative to the server's --shards root; "" = the root
  std::vector<std::string> subsets;  // empty = every subset not excluded
  uint32_t n = 0;                    // 1..1048576, or 0 with episodes
  std::vector<uint64_t> episodes;    // episode indices (in each subset), at most 4096
  uint64_t seed = 1;
};

struct LatentLabelView {
  std::string subset, instruction, skill;  // skill: episode_metadata/skill, "" when none
  uint64_t episode = 0;
  uint32_t step = 0;
};

struct LatentsBatchView {
  uint32_t seq = 0, dz = 0;
  bool end_of_stream = false;
  std::vector<float> z;  // [labels.size(), dz]
  std::vector<LatentLabelView> labels;
};

struct LatentsResult {
  uint32_t dz = 0, batches = 0;
  std::vector<float> z;  // [labels.size(), dz]
  std::vector<LatentLabelView> labels;
};

struct ActInput {
  std::string sampler = "ddim";  // ddpm | ddim | ode | dpm2m (trainer::kSamplerNames)
  uint32_t steps = 50;           // DDIM steps
  bool has_seed = false;         // false: the server draws a seed
  uint64_t seed = 0;
  std::vector<float> img, state, lang;  // [n_img, F], [S] or empty, [T] or empty
};

struct ActOutput {
  uint32_t h = 0, a = 0;
  std::vector<float> actions;  // [h, A]
};

struct TrainingStatusView {
  std::string run, phase, json;
  int64_t step = -1, updated_unix_ms = 0;
  double loss = 0;
};

// A service error as a Status: message "<ERR_NAME>: <server message>".
Status reply_status(int32_t code, const std::string& message);
const char* error_name(int32_t code);

class Client {
 public:
  static Result<std::unique_ptr<Client>> connect(const ClientOptions& options);
  ~Client();
  const std::string& id() const;

  // Every checkpoint the server publishes (late joiners get all of them); waits for the
  // server and then until no new entry arrived for settle_ms. An entry with a model kind
  // this client does not know is an error naming it.
  Result<std::vector<CheckpointMeta>> checkpoints(int64_t settle_ms = 300);
  // Fetches one file of a checkpoint to out_path; resumes from out_path + ".part" when it
  // holds whole chunks of an earlier try. Checks every chunk's CRC-32C and the file's SHA-256.
  Result<FetchResult> fetch(const std::string& checkpoint_id, const std::string& file, const std::string& out_path,
                            const FetchOptions& options = {});
  Result<EncodeOutput> encode(const std::string& checkpoint_id, const EncodeInput& input);
  // Every latent of a query, in stream order.
  Result<LatentsResult> latents(const std::string& checkpoint_id, const LatentsQuery& query);
  // The stream by parts: send, then receive calls on_batch for each batch in seq order until
  // end_of_stream (an error reply becomes the returned Status; so does on_batch's error,
  // which stops reading). The timeout applies to each batch.
  Result<uint64_t> send_latents(const std::string& checkpoint_id, const LatentsQuery& query);
  Status receive_latents(uint64_t request_id, const std::function<Status(const LatentsBatchView&)>& on_batch);
  // One action chunk for one observation.
  Result<ActOutput> act(const std::string& checkpoint_id, const ActInput& input);
  // The relayed training status, or not_found after the timeout.
  Result<TrainingStatusView> status();

  // Raw requests for tests of hostile input: the reply's code and message.
  Result<std::pair<int32_t, std::string>> raw_fetch(const std::string& checkpoint_id, const std::string& file,
                                                    uint32_t first, uint32_t max_chunks);
  // Sends an encode request without waiting; replies are counted by count_encode_replies.
  Status send_encode(uint64_t request_id, const std::string& checkpoint_id, const EncodeInput& in);
  Result<std::vector<std::pair<uint64_t, int32_t>>> collect_encode_replies(size_t n, int64_t timeout_ms);

 private:
  Client() = default;
  struct Impl;
  std::unique_ptr<Impl> impl_;
};

}  // namespace rold::server
