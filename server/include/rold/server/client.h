// The client library of the rold service: catalog, chunked fetch with resume, encode,
// training status. Replies are filtered to this client's id on the reader side.
#pragma once

#include <cstdint>
#include <memory>
#include <string>
#include <vector>

#include "rold/server/catalog.h"
#include "rold/server/dds.h"
#include "rold/shards/status.h"

namespace rold::server {

struct ClientOptions {
  DdsOptions dds;
  std::string client_id;          // empty = "<hostname>-<pid>"
  int64_t timeout_ms = 10000;     // for matching and for each reply
};

struct FetchOptions {
  uint32_t window = 64;           // chunks per request (1..256)
  uint32_t stop_after_chunks = 0; // > 0: stop after this many chunks (tests an interrupted run)
  int retries = 3;                // re-requests from the first missing chunk on a timeout
};

struct FetchResult {
  uint64_t bytes = 0;             // of the whole file
  uint32_t chunks_received = 0;   // in this call
  uint32_t resumed_from = 0;      // first chunk requested in this call
  bool complete = false;          // file verified against the catalog's sha256 and renamed
};

struct EncodeInput {
  uint32_t batch = 0;
  std::vector<float> actions, mask, img, state, lang;
};

struct EncodeOutput {
  uint32_t batch = 0, dz = 0;
  std::vector<float> mean, logvar;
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
  // server and then until no new entry arrived for settle_ms.
  Result<std::vector<CheckpointMeta>> checkpoints(int64_t settle_ms = 300);
  // Fetches one file of a checkpoint to out_path; resumes from out_path + ".part" when it
  // holds whole chunks of an earlier try. Checks every chunk's CRC-32C and the file's SHA-256.
  Result<FetchResult> fetch(const std::string& checkpoint_id, const std::string& file,
                            const std::string& out_path, const FetchOptions& options = {});
  Result<EncodeOutput> encode(const std::string& checkpoint_id, const EncodeInput& input);
  // The relayed training status, or not_found after the timeout.
  Result<TrainingStatusView> status();

  // Raw requests for tests of hostile input: the reply's code and message.
  Result<std::pair<int32_t, std::string>> raw_fetch(const std::string& checkpoint_id,
                                                    const std::string& file, uint32_t first,
                                                    uint32_t max_chunks);
  Result<std::pair<int32_t, std::string>> raw_latents(const std::string& checkpoint_id);
  Result<std::pair<int32_t, std::string>> raw_act(const std::string& checkpoint_id);
  // Sends an encode request without waiting; replies are counted by count_encode_replies.
  Status send_encode(uint64_t request_id, const std::string& checkpoint_id, const EncodeInput& in);
  Result<std::vector<std::pair<uint64_t, int32_t>>> collect_encode_replies(size_t n, int64_t timeout_ms);

 private:
  Client() = default;
  struct Impl;
  std::unique_ptr<Impl> impl_;
};

}  // namespace rold::server
