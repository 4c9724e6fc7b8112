// manifest.json (FORMAT.md section 5): the list of a shard set's files and what they hold.
#pragma once

#include <cstdint>
#include <map>
#include <string>
#include <vector>

#include <nlohmann/json.hpp>

#include "rold/shards/episode.h"
#include "rold/shards/status.h"

namespace rold::shards {

inline constexpr int kFormatVersion = 1;
inline constexpr const char* kManifestName = "manifest.json";

struct ShardInfo {
  std::string file;   // relative to the root, e.g. "bridge/shard-00000.tfrecord"
  uint64_t bytes = 0;
  uint64_t episodes = 0;
  uint64_t steps = 0;
  uint32_t crc32c = 0;  // of the whole file, unmasked
  std::string index;    // relative path of the sidecar index
  uint64_t index_bytes = 0;
  uint32_t index_crc32c = 0;
};

struct SubsetInfo {
  uint64_t episodes = 0, steps = 0, bytes = 0;
  Schema schema;
  std::vector<ShardInfo> shards;
  nlohmann::json sections = nlohmann::json::object();  // free-form, owned by higher layers
};

struct Manifest {
  int format_version = kFormatVersion;
  std::string created_by;
  std::string created_at;
  std::map<std::string, SubsetInfo> subsets;

  uint64_t total_episodes() const;
  uint64_t total_bytes() const;
};

// A shard's entry as the manifest writes it (FORMAT.md 5), and back (a data error saying
// what is missing; paths must stay inside the set).
nlohmann::json shard_info_to_json(const ShardInfo& shard);
Result<ShardInfo> shard_info_from_json(const nlohmann::json& j);

// Serializes with the manifest_crc32c seal (FORMAT.md 5).
std::string manifest_to_string(const Manifest& m);
// Parses and checks structure, seal and count sums; errors name `path`.
Result<Manifest> parse_manifest(std::string_view text, const std::string& path);

}  // namespace rold::shards
