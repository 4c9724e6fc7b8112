// The sidecar index of a shard file (FORMAT.md section 4): where each episode's record is.
#pragma once

#include <cstdint>
#include <string>
#include <string_view>
#include <vector>

#include "rold/shards/status.h"

namespace rold::shards {

struct IndexEntry {
  uint64_t offset = 0;          // of the record's length field in the .tfrecord file
  uint64_t length = 0;          // payload bytes
  uint32_t num_steps = 0;       // T of the episode
  uint32_t payload_crc = 0;     // masked CRC-32C of the payload (the record footer)
  bool operator==(const IndexEntry&) const = default;
};

struct ShardIndex {
  uint64_t shard_bytes = 0;  // size of the .tfrecord file described
  std::vector<IndexEntry> entries;
};

inline constexpr size_t kIndexHeaderSize = 32, kIndexEntrySize = 24, kIndexFooterSize = 8;

std::string encode_index(const ShardIndex& index);
// Parses and checks an index file's bytes (size, magic, version, checksum, contiguity);
// errors are DataLoss naming `path` and the offset inside the index file.
Result<ShardIndex> parse_index(std::string_view data, const std::string& path);

}  // namespace rold::shards
