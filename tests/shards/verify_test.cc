// The corpus of bad shard sets, made by code: each case damages a sound set in one way and
// states the exact problem verify must report (kind, file, byte offset).
#include "rold/shards/verify.h"

#include <gtest/gtest.h>

#include <filesystem>

#include "rold/shards/index.h"
#include "rold/shards/manifest.h"
#include "rold/shards/record.h"
#include "testing.h"

namespace rold::shards {
namespace {

namespace fs = std::filesystem;

constexpr const char* kShard = "s/shard-00000.tfrecord";
constexpr const char* kIndex = "s/shard-00000.index";

class VerifyTest : public ::testing::Test {
 protected:
  void SetUp() override {
    ASSERT_TRUE(testing::write_set(dir_.path(), {"s", "t"}, 12, 4500).ok());
    auto m = parse_manifest(testing::slurp(dir_ / "manifest.json"), "m");
    ASSERT_TRUE(m.ok());
    manifest_ = *m;
    ASSERT_GE(manifest_.subsets.at("s").shards.size(), 2u);
    auto idx = parse_index(testing::slurp(dir_ / kIndex), kIndex);
    ASSERT_TRUE(idx.ok());
    entries_ = idx->entries;
    ASSERT_GE(entries_.size(), 3u);
    ASSERT_TRUE(verify_shard_set(dir_.path()).ok());
  }

  void flip(const std::string& rel, uint64_t offset, int bit = 0) {
    std::string b = testing::slurp(dir_ / rel);
    ASSERT_LT(offset, b.size());
    b[offset] = static_cast<char>(b[offset] ^ (1 << bit));
    testing::spit(dir_ / rel, b);
  }
  void truncate(const std::string& rel, uint64_t size) { fs::resize_file(dir_ / rel, size); }
  void reseal(const std::function<void(Manifest&)>& edit) {
    edit(manifest_);
    testing::spit(dir_ / "manifest.json", manifest_to_string(manifest_));
  }
  // Replaces record k of shard 0 by a record holding `payload` (framing valid).
  void replace_record(size_t k, const std::string& payload) {
    std::string b = testing::slurp(dir_ / kShard);
    std::string rec;
    append_record(payload, &rec);
    b.replace(entries_[k].offset, entries_[k].length + kRecordOverhead, rec);
    testing::spit(dir_ / kShard, b);
  }

  void expect_first(const std::string& kind, const std::string& rel, std::optional<uint64_t> offset,
                    const std::string& text = "") {
    VerifyReport r = verify_shard_set(dir_.path());
    ASSERT_EQ(r.problems.size(), 1u) << "stops at the first problem";
    const Problem& p = r.problems[0];
    EXPECT_EQ(p.kind, kind) << p.to_string();
    EXPECT_EQ(p.file, dir_ / rel) << p.to_string();
    EXPECT_EQ(p.offset, offset) << p.to_string();
    if (!text.empty()) {
      EXPECT_NE(p.message.find(text), std::string::npos) << p.to_string();
    }
  }

  testing::ScratchDir dir_;
  Manifest manifest_;
  std::vector<IndexEntry> entries_;
};

TEST_F(VerifyTest, BitFlipInLength) {
  flip(kShard, entries_[2].offset + 3);
  expect_first("corrupted_length", kShard, entries_[2].offset, "header checksum mismatch");
}

TEST_F(VerifyTest, BitFlipInHeaderChecksum) {
  flip(kShard, entries_[2].offset + 9, 7);
  expect_first("corrupted_length", kShard, entries_[2].offset);
}

TEST_F(VerifyTest, BitFlipInPayload) {
  flip(kShard, entries_[1].offset + 12 + entries_[1].length / 2, 4);
  expect_first("corrupted_payload", kShard, entries_[1].offset + 12, "payload checksum mismatch");
}

TEST_F(VerifyTest, BitFlipInFooterChecksum) {
  flip(kShard, entries_[0].offset + 12 + entries_[0].length + 2);
  expect_first("corrupted_payload", kShard, entries_[0].offset + 12);
}

TEST_F(VerifyTest, TruncationAtEveryRecordBoundary) {
  const std::string full = testing::slurp(dir_ / kShard);
  for (size_t k = 0; k < entries_.size(); ++k) {
    testing::spit(dir_ / kShard, full.substr(0, entries_[k].offset));
    SCOPED_TRACE(k);
    expect_first("manifest_mismatch", kShard, entries_[k].offset, "file has " + std::to_string(entries_[k].offset) + " bytes");
  }
}

TEST_F(VerifyTest, TruncationInsideEveryPartOfARecord) {
  const std::string full = testing::slurp(dir_ / kShard);
  const IndexEntry& e = entries_[1];
  for (uint64_t cut : {e.offset + 1, e.offset + 11})  {
    testing::spit(dir_ / kShard, full.substr(0, cut));
    expect_first("truncated_header", kShard, e.offset);
  }
  for (uint64_t cut : {e.offset + 12, e.offset + 12 + e.length / 2, e.offset + 12 + e.length + 3}) {
    testing::spit(dir_ / kShard, full.substr(0, cut));
    expect_first("truncated_payload", kShard, e.offset + 12);
  }
}

TEST_F(VerifyTest, TrailingGarbage) {
  std::string b = testing::slurp(dir_ / kShard);
  testing::spit(dir_ / kShard, b + std::string(20, '\x07'));
  expect_first("corrupted_length", kShard, b.size());
}

TEST_F(VerifyTest, ValidRecordThatIsNotAnExample) {
  replace_record(1, "\x0b not protobuf");
  expect_first("bad_example", kShard, entries_[1].offset, "malformed tf.train.Example");
}

TEST_F(VerifyTest, ValidExampleThatIsNotAnEpisode) {
  ExampleBuilder b;
  const float x[] = {1, 2, 3};
  b.add_floats("steps/action", x);
  std::string payload;
  b.serialize(&payload);
  replace_record(2, payload);
  expect_first("bad_example", kShard, entries_[2].offset, "key 'episode_metadata/subset': required key is missing");
}

TEST_F(VerifyTest, EpisodeWithAnotherSchema) {
  SyntheticOptions o = testing::small_options("s");
  o.views = 1;
  Episode e;
  make_synthetic_episode(1, o, &e);
  EpisodeEncoder enc;
  std::string payload;
  enc.encode(e, &payload);
  replace_record(1, payload);
  expect_first("schema_mismatch", kShard, entries_[1].offset, "key 'steps/observation/wrist_image/feature' is missing");
}

TEST_F(VerifyTest, SwappedRecordsChangeTheWholeFileChecksum) {
  std::string b = testing::slurp(dir_ / kShard);
  std::string r0 = b.substr(entries_[0].offset, entries_[0].length + 16);
  std::string r1 = b.substr(entries_[1].offset, entries_[1].length + 16);
  b.replace(0, r0.size() + r1.size(), r1 + r0);
  testing::spit(dir_ / kShard, b);
  expect_first("manifest_mismatch", kShard, 0, "whole-file crc32c");
}

TEST_F(VerifyTest, IndexBitFlip) {
  flip(kIndex, kIndexHeaderSize + 5);
  expect_first("index_mismatch", kIndex, testing::slurp(dir_ / kIndex).size() - kIndexFooterSize, "index checksum mismatch");
}

TEST_F(VerifyTest, IndexOfAnotherShard) {
  fs::copy_file(dir_ / "s/shard-00001.index", dir_ / kIndex, fs::copy_options::overwrite_existing);
  VerifyReport r = verify_shard_set(dir_.path());
  ASSERT_EQ(r.problems.size(), 1u);
  EXPECT_EQ(r.problems[0].kind, "index_mismatch") << r.problems[0].to_string();
  EXPECT_EQ(r.problems[0].file, dir_ / kIndex);
}

TEST_F(VerifyTest, IndexEntryDisagreesWithItsRecord) {
  // A well-formed, re-sealed index whose entry 1 claims another step count.
  ShardIndex idx = *parse_index(testing::slurp(dir_ / kIndex), kIndex);
  idx.entries[1].num_steps += 1;
  std::string bytes = encode_index(idx);
  testing::spit(dir_ / kIndex, bytes);
  expect_first("index_mismatch", kIndex, kIndexHeaderSize + 1 * kIndexEntrySize, "entry 1");
}

TEST_F(VerifyTest, MissingIndex) {
  fs::remove(dir_ / kIndex);
  expect_first("missing_file", kIndex, std::nullopt, "does not exist");
}

TEST_F(VerifyTest, MissingShard) {
  fs::remove(dir_ / "s/shard-00001.tfrecord");
  expect_first("missing_file", "s/shard-00001.tfrecord", std::nullopt, "listed in the manifest but does not exist");
}

TEST_F(VerifyTest, ExtraShard) {
  fs::copy_file(dir_ / kShard, dir_ / "s/shard-00077.tfrecord");
  expect_first("unlisted_file", "s/shard-00077.tfrecord", std::nullopt, "not named in manifest.json");
}

TEST_F(VerifyTest, LeftoverTemporaryFile) {
  testing::spit(dir_ / "t/shard-00009.tfrecord.tmp", "partial");
  expect_first("unlisted_file", "t/shard-00009.tfrecord.tmp", std::nullopt);
}

TEST_F(VerifyTest, ManifestNamingAMissingFile) {
  reseal([](Manifest& m) {
    SubsetInfo& s = m.subsets.at("t");
    ShardInfo extra = s.shards.back();
    extra.file = "t/shard-00042.tfrecord";
    s.shards.push_back(extra);
    s.episodes += extra.episodes;
    s.steps += extra.steps;
    s.bytes += extra.bytes;
  });
  expect_first("missing_file", "t/shard-00042.tfrecord", std::nullopt);
}

TEST_F(VerifyTest, ManifestEditedByHand) {
  std::string text = testing::slurp(dir_ / "manifest.json");
  size_t at = text.find("\"episodes\": 12");
  ASSERT_NE(at, std::string::npos);
  text.replace(at, 14, "\"episodes\": 13");
  testing::spit(dir_ / "manifest.json", text);
  expect_first("manifest_mismatch", "manifest.json", std::nullopt, "was edited or damaged");
}

TEST_F(VerifyTest, ManifestWithAWrongChecksumForAShard) {
  reseal([](Manifest& m) { m.subsets.at("s").shards[0].crc32c ^= 1; });
  expect_first("manifest_mismatch", kShard, 0, "whole-file crc32c");
}

TEST_F(VerifyTest, ManifestWithAWrongEpisodeCount) {
  reseal([](Manifest& m) {
    m.subsets.at("s").shards[0].episodes += 1;
    m.subsets.at("s").episodes += 1;
  });
  expect_first("manifest_mismatch", kShard, std::nullopt, "episodes");
}

TEST_F(VerifyTest, MissingManifest) {
  fs::remove(dir_ / "manifest.json");
  expect_first("missing_file", "manifest.json", std::nullopt, "not a shard set");
}

TEST_F(VerifyTest, AllListsEveryProblem) {
  flip(kShard, entries_[1].offset + 20);
  fs::remove(dir_ / "s/shard-00001.tfrecord");
  testing::spit(dir_ / "t/stray.tfrecord", "x");
  VerifyOptions o;
  o.all = true;
  VerifyReport r = verify_shard_set(dir_.path(), o);
  ASSERT_EQ(r.problems.size(), 3u);
  EXPECT_EQ(r.problems[0].kind, "corrupted_payload");
  EXPECT_EQ(r.problems[1].kind, "missing_file");
  EXPECT_EQ(r.problems[2].kind, "unlisted_file");
  EXPECT_EQ(r.problems[2].file, dir_ / "t/stray.tfrecord");
}

TEST_F(VerifyTest, SoundSetCountsEverything) {
  VerifyReport r = verify_shard_set(dir_.path());
  EXPECT_TRUE(r.ok());
  EXPECT_EQ(r.episodes_checked, 24u);
  EXPECT_EQ(r.bytes_checked, manifest_.total_bytes());
}

}  // namespace
}  // namespace rold::shards
