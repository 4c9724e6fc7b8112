#include "rold/shards/index.h"

#include <gtest/gtest.h>

#include <cstring>

#include "rold/shards/crc32c.h"

namespace rold::shards {
namespace {

ShardIndex sample() {
  ShardIndex idx;
  uint64_t at = 0;
  for (uint32_t i = 0; i < 5; ++i) {
    IndexEntry e{at, 100u + i, 10u + i, 0xabc00000u + i};
    idx.entries.push_back(e);
    at += e.length + 16;
  }
  idx.shard_bytes = at;
  return idx;
}

TEST(Index, RoundTrip) {
  ShardIndex idx = sample();
  std::string bytes = encode_index(idx);
  EXPECT_EQ(bytes.size(), kIndexHeaderSize + 5 * kIndexEntrySize + kIndexFooterSize);
  EXPECT_EQ(bytes.substr(0, 8), std::string("ROLDIDX\0", 8));
  EXPECT_EQ(bytes.substr(bytes.size() - 4), "IDX1");
  auto back = parse_index(bytes, "x.index");
  ASSERT_TRUE(back.ok()) << back.status().to_string();
  EXPECT_EQ(back->entries, idx.entries);
  EXPECT_EQ(back->shard_bytes, idx.shard_bytes);
}

TEST(Index, EmptyIndexIsValid) {
  ShardIndex idx;
  auto back = parse_index(encode_index(idx), "x.index");
  ASSERT_TRUE(back.ok());
  EXPECT_TRUE(back->entries.empty());
}

TEST(Index, EveryBitFlipIsDetected) {
  std::string bytes = encode_index(sample());
  for (size_t i = 0; i < bytes.size(); ++i)
    for (int bit = 0; bit < 8; ++bit) {
      std::string bad = bytes;
      bad[i] = static_cast<char>(bad[i] ^ (1 << bit));
      auto r = parse_index(bad, "x.index");
      ASSERT_FALSE(r.ok()) << i << ":" << bit;
      EXPECT_EQ(r.status().file(), "x.index");
      EXPECT_TRUE(r.status().message().starts_with("index mismatch")) << r.status().to_string();
    }
}

TEST(Index, EveryTruncationIsDetected) {
  std::string bytes = encode_index(sample());
  for (size_t n = 0; n < bytes.size(); ++n) EXPECT_FALSE(parse_index(bytes.substr(0, n), "x").ok()) << n;
}

// An index whose checksum holds but whose entries do not describe contiguous records.
TEST(Index, NonContiguousEntriesAreRejectedWithTheirOffset) {
  ShardIndex idx = sample();
  idx.entries[2].offset += 1;
  auto r = parse_index(encode_index(idx), "x.index");
  ASSERT_FALSE(r.ok());
  EXPECT_EQ(*r.status().offset(), kIndexHeaderSize + 2 * kIndexEntrySize);
  EXPECT_NE(r.status().message().find("entry 2 points at offset"), std::string::npos) << r.status().to_string();

  idx = sample();
  idx.shard_bytes += 5;
  r = parse_index(encode_index(idx), "x.index");
  ASSERT_FALSE(r.ok());
  EXPECT_NE(r.status().message().find("records end at"), std::string::npos);
}

}  // namespace
}  // namespace rold::shards
