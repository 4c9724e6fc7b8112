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
  // Shards are <subset>/<name_prefix>NNNNN.tfrecord (+ .index). Another prefix and no
  // manifest: a partitioned ingest's rank writes its units' shards under names no other
  // rank uses, and finish() makes them durable without a manifest (rank 0 adopts them).
  std::string name_prefix = "shard-";
  bool write_manifest = true;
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

  // Adds a shard of another set as it is: its .tfrecord and .index copied byte for byte from
  // src_root (src names them, relative to src_root) into this set's next shard of `subset`,
  // whose schema `schema` must match the subset's (as add() checks); the copies are checked
  // against src's sizes and checksums while they are written (a mismatch is a DataError
  // naming the source file). An open shard of the subset is closed first, so the order of
  // episodes is the order of the calls.
  Status add_shard_copy(const std::string& subset, const Schema& schema, const std::string& src_root,
                        const ShardInfo& src);

  // Takes a shard already in this root under another name (written with another
  // name_prefix) as the subset's next shard: the .tfrecord and .index named by `info` are
  // renamed to the next shard-NNNNN names and listed with info's sizes and checksums. A shard
  // no longer under its old name but under its new one with info's size (an adoption that a
  // crash interrupted, done again) is taken as it is.
  Status adopt_shard(const std::string& subset, const Schema& schema, const ShardInfo& info);

  // Sets a free-form section ("normalization", "filter_report", ...) of a subset's manifest
  // entry. The subset need not have episodes (e.g. a fully filtered subset).
  void set_section(const std::string& subset, const std::string& name, nlohmann::json value);

  // Closes open shards and writes manifest.json (without write_manifest: closes them only).
  Status finish();

  const Manifest& manifest() const;  // as it will be written (so far)

 private:
  struct Impl;
  explicit ShardSetWriter(std::unique_ptr<Impl> impl);
  std::unique_ptr<Impl> impl_;
};

}  // namespace rold::shards
