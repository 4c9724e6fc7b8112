#include "rold/shards/index.h"

#include <cstring>

#include "rold/shards/crc32c.h"
#include "rold/shards/record.h"

namespace rold::shards {
namespace {

constexpr char kMagic[8] = {'R', 'O', 'L', 'D', 'I', 'D', 'X', '\0'};
constexpr char kFooterMagic[4] = {'I', 'D', 'X', '1'};
constexpr uint32_t kVersion = 1;

template <typename T>
void put(std::string* out, T v) {
  out->append(reinterpret_cast<const char*>(&v), sizeof v);
}
template <typename T>
T get(const char* p) {
  T v;
  std::memcpy(&v, p, sizeof v);
  return v;
}

}  // namespace

std::string encode_index(const ShardIndex& index) {
  std::string out;
  out.reserve(kIndexHeaderSize + kIndexEntrySize * index.entries.size() + kIndexFooterSize);
  out.append(kMagic, 8);
  put<uint32_t>(&out, kVersion);
  put<uint32_t>(&out, kIndexEntrySize);
  put<uint64_t>(&out, index.entries.size());
  put<uint64_t>(&out, index.shard_bytes);
  for (const IndexEntry& e : index.entries) {
    put<uint64_t>(&out, e.offset);
    put<uint64_t>(&out, e.length);
    put<uint32_t>(&out, e.num_steps);
    put<uint32_t>(&out, e.payload_crc);
  }
  put<uint32_t>(&out, crc32c_mask(crc32c(out)));
  out.append(kFooterMagic, 4);
  return out;
}

Result<ShardIndex> parse_index(std::string_view data, const std::string& path) {
  auto bad = [&](const std::string& what, uint64_t offset) {
    return data_loss("index mismatch: " + what).at_file(path).at_offset(offset);
  };
  if (data.size() < kIndexHeaderSize + kIndexFooterSize)
    return bad("file has " + std::to_string(data.size()) + " bytes, an index has at least " +
                   std::to_string(kIndexHeaderSize + kIndexFooterSize),
               0);
  const char* p = data.data();
  if (std::memcmp(p, kMagic, 8) != 0) return bad("bad magic, expected \"ROLDIDX\\0\"", 0);
  if (get<uint32_t>(p + 8) != kVersion)
    return bad("version " + std::to_string(get<uint32_t>(p + 8)) + ", this reader knows 1", 8);
  if (get<uint32_t>(p + 12) != kIndexEntrySize)
    return bad("entry size " + std::to_string(get<uint32_t>(p + 12)) + ", expected 24", 12);
  uint64_t count = get<uint64_t>(p + 16);
  uint64_t body = data.size() - kIndexHeaderSize - kIndexFooterSize;
  if (body % kIndexEntrySize != 0 || body / kIndexEntrySize != count)
    return bad("header says " + std::to_string(count) + " entries but the file has room for " +
                   std::to_string(body / kIndexEntrySize) + (body % kIndexEntrySize ? " and a partial one" : ""),
               16);
  size_t footer = data.size() - kIndexFooterSize;
  if (std::memcmp(p + footer + 4, kFooterMagic, 4) != 0) return bad("bad footer magic, expected \"IDX1\"", footer + 4);
  if (crc32c_unmask(get<uint32_t>(p + footer)) != crc32c(p, footer)) return bad("index checksum mismatch", footer);

  ShardIndex index;
  index.shard_bytes = get<uint64_t>(p + 24);
  index.entries.resize(count);
  uint64_t expect = 0;
  for (uint64_t i = 0; i < count; ++i) {
    const char* e = p + kIndexHeaderSize + i * kIndexEntrySize;
    IndexEntry& entry = index.entries[i];
    entry.offset = get<uint64_t>(e);
    entry.length = get<uint64_t>(e + 8);
    entry.num_steps = get<uint32_t>(e + 16);
    entry.payload_crc = get<uint32_t>(e + 20);
    uint64_t at = kIndexHeaderSize + i * kIndexEntrySize;
    if (entry.offset != expect)
      return bad("entry " + std::to_string(i) + " points at offset " + std::to_string(entry.offset) +
                     ", the previous record ends at " + std::to_string(expect),
                 at);
    if (entry.length > index.shard_bytes - entry.offset)
      return bad("entry " + std::to_string(i) + " runs past the shard's " +
                     std::to_string(index.shard_bytes) + " bytes",
                 at + 8);
    expect = entry.offset + entry.length + kRecordOverhead;
  }
  if (expect != index.shard_bytes)
    return bad("records end at " + std::to_string(expect) + " but the shard has " +
                   std::to_string(index.shard_bytes) + " bytes",
               24);
  return index;
}

}  // namespace rold::shards
