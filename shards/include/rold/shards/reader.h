// Reads a shard set: the manifest, sequential streaming over its episodes, random access
// to episode k of a subset through the sidecar indexes. Only files named in the manifest
// are read. Every failure is a Status naming the file, the byte offset and what was wrong.
#pragma once

#include <cstdint>
#include <memory>
#include <string>
#include <string_view>
#include <vector>

#include "rold/shards/episode.h"
#include "rold/shards/index.h"
#include "rold/shards/manifest.h"
#include "rold/shards/status.h"

namespace rold::shards {

class ShardSet {
 public:
  // Reads and checks manifest.json under root (not the shards themselves).
  static Result<std::shared_ptr<ShardSet>> open(const std::string& root);
  ~ShardSet();

  const std::string& root() const;
  const Manifest& manifest() const;
  std::string path_of(const std::string& relative) const;  // root + "/" + relative

  // The checked index of shard `shard` of `subset` (loaded once, then cached).
  Result<const ShardIndex*> index(const std::string& subset, size_t shard) const;

  // Episode k (0-based, in shard order) of a subset, read with one positioned read and
  // checked (record checksums, index agreement, episode keys). Thread-safe.
  Status read_episode(const std::string& subset, uint64_t k, Episode* out) const;
  // The same, returning the serialized Example in *payload (scratch buffer reused).
  Status read_payload(const std::string& subset, uint64_t k, std::string* payload) const;

 private:
  struct Impl;
  explicit ShardSet(std::unique_ptr<Impl> impl);
  Status read_record(const std::string& subset, uint64_t k, std::string* payload, std::string* file,
                     uint64_t* record_offset) const;
  std::unique_ptr<Impl> impl_;
};

// Position of the episode an EpisodeStream returned last.
struct StreamPosition {
  std::string subset;
  size_t shard = 0;
  uint64_t episode_in_subset = 0;
  std::string file;
  uint64_t offset = 0;  // of its record
};

// Sequential reading, shard after shard, with large reads and one reused buffer.
class EpisodeStream {
 public:
  // Streams the given subsets (all, in name order, when empty) of a set.
  static Result<std::unique_ptr<EpisodeStream>> open(std::shared_ptr<const ShardSet> set,
                                                     std::vector<std::string> subsets = {});
  ~EpisodeStream();

  // Next episode's serialized Example (valid until the next call); false at the end.
  Result<bool> next_payload(std::string_view* payload);
  // Next episode, decoded into *out (buffers reused); false at the end.
  Result<bool> next(Episode* out);
  const StreamPosition& position() const;

 private:
  struct Impl;
  explicit EpisodeStream(std::unique_ptr<Impl> impl);
  std::unique_ptr<Impl> impl_;
};

}  // namespace rold::shards
