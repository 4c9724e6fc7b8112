// The checkpoint catalog: every checkpoint under the served root that passes the checks of
// docs/checkpoints.md ("The checkpoint directory"), its id the path relative to the root.
#pragma once

#include <cstdint>
#include <map>
#include <mutex>
#include <optional>
#include <string>
#include <vector>

#include "rold/shards/status.h"
#include "rold/trainer/model_kind.h"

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
  trainer::ModelKind model_kind = trainer::ModelKind::kAta;  // on the wire: model_kind_name
  std::string preset = "unknown";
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

// Thread-safe: scan() on the service loop, find() from workers.
class Catalog {
 public:
  explicit Catalog(std::string root) : root_(std::move(root)) {}
  // Rescans the root; returns the checkpoints that appeared or changed since the last scan
  // (unchanged files are neither checked nor hashed again), and in *problems one line per
  // candidate that failed in this scan, naming the file and why: a checkpoint rejected by its
  // checks is not served, nor looked at again until one of its two files changes; one that
  // could not be read is tried again at the next scan.
  std::vector<CheckpointMeta> scan(std::vector<std::string>* problems);
  std::optional<CheckpointMeta> find(const std::string& id) const;
  size_t size() const;

 private:
  std::string root_;
  mutable std::mutex mu_;
  std::map<std::string, CheckpointMeta> entries_;
  std::map<std::string, std::vector<CheckpointFile>> rejected_;  // id -> its files (unhashed)
};

}  // namespace rold::server
