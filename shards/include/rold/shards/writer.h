// Writes a shard set (FORMAT.md): episodes go to <root>/<subset>/shard-NNNNN.tfrecord,
// rotated by size; each shard is written under a temporary name, fsynced, renamed, and
// gets its sidecar index; manifest.json is written last, atomically. Until finish()
// returns ok, readers see the set as it was before (or nothing).
#pragma once

#include <cstdint>
#include <map>
#include <memory>
#include <string>
#include <string_view>

#include <nlohmann/json.hpp>

#include "rold/shards/episode.h"
#include "rold/shards/manifest.h"
#include "rold/shards/status.h"

namespace rold::shards {

struct WriterOptions {
  uint64_t target_shard_bytes = 256ull << 20;  // a shard is closed once it reaches this size
  // Keep an existing set's shards and add to them (new shard numbers follow the old ones);
  // otherwise the root must not contain a manifest yet.
  bool append = false;
  std::string created_by;  // e.g. "rold 0.1.0 ingest"; defaults to "rold <version>"
};

// An episode already serialized (the CPU-heavy part, done on worker threads).
struct EncodedEpisode {
  std::string subset;
  Schema schema;
  int64_t num_steps = 0;
  std::string example;  // serialized tf.train.Example
};
EncodedEpisode encode_episode(const Episode& e, EpisodeEncoder* encoder);
// The same into *out, reusing its buffers.
void encode_episode(const Episode& e, EpisodeEncoder* encoder, EncodedEpisode* out);

class ShardSetWriter {
 public:
  static Result<std::unique_ptr<ShardSetWriter>> create(const std::string& root,
                                                        WriterOptions options = {});
  ~ShardSetWriter();  // without finish(): open shards are abandoned, nothing becomes visible

  // Appends an episode to its subset. Every episode of a subset must have the same schema
  // (the first one's); a different one is a DataError naming the key.
  Status add(const Episode& e);
  Status add(const EncodedEpisode& e);

  // Sets a free-form section ("normalization", "filter_report", ...) of a subset's manifest
  // entry. The subset need not have episodes (e.g. a fully filtered subset).
  void set_section(const std::string& subset, const std::string& name, nlohmann::json value);

  // Closes open shards and writes manifest.json.
  Status finish();

  const Manifest& manifest() const;  // as it will be written (so far)

 private:
  struct Impl;
  explicit ShardSetWriter(std::unique_ptr<Impl> impl);
  std::unique_ptr<Impl> impl_;
};

}  // namespace rold::shards
