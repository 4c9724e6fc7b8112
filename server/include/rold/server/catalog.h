// The checkpoint catalog: every directory under the served root that holds both
// model.safetensors and state.json is a checkpoint, its id the path relative to the root.
#pragma once

#include <cstdint>
#include <map>
#include <mutex>
#include <optional>
#include <string>
#include <vector>

#include "rold/shards/status.h"

namespace rold::server {

struct CheckpointFile {
  std::string name;  // model.safetensors | state.json
  std::string path;  // absolute
  uint64_t size = 0;
  std::string sha256;  // hex
  uint32_t chunk_count = 0;
  int64_t mtime_ns = 0;
};

struct CheckpointMeta {
  std::string id;
  std::string model_kind = "unknown", preset = "unknown";
  int64_t step = -1;
  double val_loss = 0.0;  // NaN when unknown
  uint64_t size = 0;
  std::string sha256;  // over the files' sha256 in name order
  int64_t created_unix_ms = 0;
  std::vector<CheckpointFile> files;  // sorted by name
};

inline constexpr uint32_t kChunkBytes = 61440;  // rold_dds_CHUNK_BYTES

// Hex SHA-256 of a file's bytes.
Result<std::string> sha256_file(const std::string& path);
// Reads one checkpoint directory (files hashed; kind/preset from the safetensors config,
// step/val_loss from state.json).
Result<CheckpointMeta> read_checkpoint(const std::string& root, const std::string& dir);

// Thread-safe: scan() on the service loop, find() from workers.
class Catalog {
 public:
  explicit Catalog(std::string root) : root_(std::move(root)) {}
  // Rescans the root; returns the checkpoints that appeared or changed since the last scan
  // (unchanged files are not hashed again), and in *problems the directories that could not
  // be read (one line each).
  std::vector<CheckpointMeta> scan(std::vector<std::string>* problems);
  std::optional<CheckpointMeta> find(const std::string& id) const;
  size_t size() const;

 private:
  std::string root_;
  mutable std::mutex mu_;
  std::map<std::string, CheckpointMeta> entries_;
};

}  // namespace rold::server
