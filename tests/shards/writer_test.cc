#include "rold/shards/writer.h"

#include <gtest/gtest.h>

#include <algorithm>
#include <filesystem>

#include "rold/shards/reader.h"
#include "rold/shards/crc32c.h"
#include "rold/shards/verify.h"
#include "testing.h"

namespace rold::shards {
namespace {

namespace fs = std::filesystem;

TEST(Writer, RotatesShardsBySizeAndListsThemInTheManifest) {
  testing::ScratchDir dir;
  ASSERT_TRUE(testing::write_set(dir.path(), {"alpha", "beta"}, 40, /*shard_bytes=*/4096).ok());
  auto set = ShardSet::open(dir.path());
  ASSERT_TRUE(set.ok()) << set.status().to_string();
  const Manifest& m = (*set)->manifest();
  ASSERT_EQ(m.subsets.size(), 2u);
  for (const auto& [name, info] : m.subsets) {
    EXPECT_EQ(info.episodes, 40u);
    EXPECT_GT(info.shards.size(), 2u) << "rotation by size";
    uint64_t total = 0;
    for (size_t i = 0; i < info.shards.size(); ++i) {
      const ShardInfo& sh = info.shards[i];
      char want[64];
      std::snprintf(want, sizeof want, "%s/shard-%05zu.tfrecord", name.c_str(), i);
      EXPECT_EQ(sh.file, want);
      EXPECT_EQ(fs::file_size(dir / sh.file), sh.bytes);
      EXPECT_EQ(fs::file_size(dir / sh.index), sh.index_bytes);
      EXPECT_EQ(crc32c(testing::slurp(dir / sh.file)), sh.crc32c);
      if (i + 1 < info.shards.size()) {
        EXPECT_GE(sh.bytes, 4096u);
      }
      total += sh.episodes;
    }
    EXPECT_EQ(total, 40u);
  }
  // No temporary file is left behind.
  for (const auto& e : fs::recursive_directory_iterator(dir.path()))
    EXPECT_FALSE(e.path().string().ends_with(".tmp")) << e.path();
}

TEST(Writer, NothingIsVisibleBeforeFinish) {
  testing::ScratchDir dir;
  {
    auto w = ShardSetWriter::create(dir.path(), {.target_shard_bytes = 2048});
    ASSERT_TRUE(w.ok());
    Episode e;
    for (int i = 0; i < 30; ++i) {
      make_synthetic_episode(i, testing::small_options("s"), &e);
      ASSERT_TRUE((*w)->add(e).ok());
    }
    EXPECT_FALSE(fs::exists(dir / "manifest.json"));
    auto set = ShardSet::open(dir.path());
    ASSERT_FALSE(set.ok());
    EXPECT_EQ(set.status().code(), StatusCode::kNotFound);
    // The writer is dropped here without finish(), as after a crash.
  }
  EXPECT_FALSE(fs::exists(dir / "manifest.json"));
  for (const auto& e : fs::recursive_directory_iterator(dir.path()))
    EXPECT_FALSE(e.path().string().ends_with(".tmp")) << "abandoned temp files are removed: " << e.path();
}

TEST(Writer, RefusesToOverwriteAnExistingSet) {
  testing::ScratchDir dir;
  ASSERT_TRUE(testing::write_set(dir.path(), {"s"}, 3).ok());
  std::string before = testing::slurp(dir / "manifest.json");
  auto w = ShardSetWriter::create(dir.path());
  ASSERT_FALSE(w.ok());
  EXPECT_EQ(w.status().code(), StatusCode::kAlreadyExists);
  EXPECT_EQ(testing::slurp(dir / "manifest.json"), before);
}

TEST(Writer, AppendKeepsOldShardsAndAddsNewOnes) {
  testing::ScratchDir dir;
  ASSERT_TRUE(testing::write_set(dir.path(), {"s"}, 5).ok());
  const std::string old_shard = testing::slurp(dir / "s/shard-00000.tfrecord");
  {
    auto w = ShardSetWriter::create(dir.path(), {.append = true});
    ASSERT_TRUE(w.ok()) << w.status().to_string();
    Episode e;
    for (int i = 5; i < 9; ++i) {
      make_synthetic_episode(i, testing::small_options("s"), &e);
      ASSERT_TRUE((*w)->add(e).ok());
    }
    make_synthetic_episode(0, testing::small_options("t"), &e);
    ASSERT_TRUE((*w)->add(e).ok());
    ASSERT_TRUE((*w)->finish().ok());
  }
  EXPECT_EQ(testing::slurp(dir / "s/shard-00000.tfrecord"), old_shard);
  auto set = ShardSet::open(dir.path());
  ASSERT_TRUE(set.ok());
  const SubsetInfo& s = (*set)->manifest().subsets.at("s");
  ASSERT_EQ(s.shards.size(), 2u);
  EXPECT_EQ(s.shards[1].file, "s/shard-00001.tfrecord");
  EXPECT_EQ(s.episodes, 9u);
  Episode e;
  for (uint64_t k = 0; k < 9; ++k) {
    ASSERT_TRUE((*set)->read_episode("s", k, &e).ok());
    EXPECT_EQ(e.source_episode_index, static_cast<int64_t>(k));
  }
}

TEST(Writer, SchemaChangeWithinASubsetIsADataErrorAndWritingGoesOn) {
  testing::ScratchDir dir;
  auto w = ShardSetWriter::create(dir.path());
  ASSERT_TRUE(w.ok());
  Episode e;
  make_synthetic_episode(0, testing::small_options("s"), &e);
  ASSERT_TRUE((*w)->add(e).ok());
  SyntheticOptions other = testing::small_options("s");
  other.state_dim = 5;
  make_synthetic_episode(1, other, &e);
  Status s = (*w)->add(e);
  ASSERT_FALSE(s.ok());
  EXPECT_EQ(s.code(), StatusCode::kDataError);
  EXPECT_EQ(s.message(),
            "episode does not match the schema of subset 's': key 'steps/observation/state' has shape [5], the schema says [3]");
  make_synthetic_episode(2, testing::small_options("s"), &e);
  ASSERT_TRUE((*w)->add(e).ok());
  ASSERT_TRUE((*w)->finish().ok());
  auto set = ShardSet::open(dir.path());
  ASSERT_TRUE(set.ok());
  EXPECT_EQ((*set)->manifest().subsets.at("s").episodes, 2u);
}

// The skill is optional per episode (an empty instruction gives none): a subset may mix
// episodes with and without one, and its schema lists the key once any episode has it.
TEST(Writer, SkillMayBeMissingFromSomeEpisodesOfASubset) {
  testing::ScratchDir dir;
  auto w = ShardSetWriter::create(dir.path());
  ASSERT_TRUE(w.ok());
  Episode e;
  for (uint64_t id = 0; id < 3; ++id) {
    make_synthetic_episode(id, testing::small_options("s"), &e);
    e.skill = id == 1 ? "lift" : "";
    ASSERT_TRUE((*w)->add(e).ok()) << id;
  }
  ASSERT_TRUE((*w)->finish().ok());
  auto set = ShardSet::open(dir.path());
  ASSERT_TRUE(set.ok());
  const Schema& schema = (*set)->manifest().subsets.at("s").schema;
  EXPECT_TRUE(std::any_of(schema.begin(), schema.end(), [](const KeySpec& k) { return k.key == keys::kSkill; }));
  for (uint64_t id = 0; id < 3; ++id) {
    ASSERT_TRUE((*set)->read_episode("s", id, &e).ok());
    EXPECT_EQ(e.skill, id == 1 ? "lift" : "") << id;
  }
  EXPECT_TRUE(verify_shard_set(dir.path()).ok());
}

TEST(Writer, InvalidEpisodeIsRejectedBeforeWriting) {
  testing::ScratchDir dir;
  auto w = ShardSetWriter::create(dir.path());
  ASSERT_TRUE(w.ok());
  Episode e;
  make_synthetic_episode(0, testing::small_options("s"), &e);
  e.action.pop_back();
  Status s = (*w)->add(e);
  EXPECT_EQ(s.code(), StatusCode::kDataError);
  EXPECT_EQ(s.key(), "steps/action");
}

TEST(Writer, SectionsAreStoredPerSubsetEvenWithoutEpisodes) {
  testing::ScratchDir dir;
  auto w = ShardSetWriter::create(dir.path());
  ASSERT_TRUE(w.ok());
  (*w)->set_section("dropped", "filter_report", {{"excluded", "navigation"}});
  Episode e;
  make_synthetic_episode(0, testing::small_options("kept"), &e);
  ASSERT_TRUE((*w)->add(e).ok());
  (*w)->set_section("kept", "normalization", {{"scale", {1, 2, 3}}});
  ASSERT_TRUE((*w)->finish().ok());
  auto set = ShardSet::open(dir.path());
  ASSERT_TRUE(set.ok());
  EXPECT_EQ((*set)->manifest().subsets.at("dropped").sections["filter_report"]["excluded"], "navigation");
  EXPECT_EQ((*set)->manifest().subsets.at("dropped").episodes, 0u);
  EXPECT_EQ((*set)->manifest().subsets.at("kept").sections["normalization"]["scale"][2], 3);
}

// A shard of another set is added as it is: the same bytes under the next name, after the
// subset's episodes written so far; one that does not match its manifest entry is refused.
TEST(Writer, ShardCopiesKeepTheirBytesAndTakeTheNextName) {
  testing::ScratchDir dir;
  const std::string src = dir.path() + "/src", dst = dir.path() + "/dst";
  ASSERT_TRUE(testing::write_set(src, {"alpha"}, 30, /*shard_bytes=*/4096).ok());
  auto in = ShardSet::open(src);
  ASSERT_TRUE(in.ok());
  const SubsetInfo& info = (*in)->manifest().subsets.at("alpha");
  ASSERT_GE(info.shards.size(), 2u);
  auto w = ShardSetWriter::create(dst);
  ASSERT_TRUE(w.ok());
  Episode e;
  make_synthetic_episode(1000, testing::small_options("alpha"), &e);
  ASSERT_TRUE((*w)->add(e).ok());  // an open shard: closed before the copy
  for (const ShardInfo& sh : info.shards) ASSERT_TRUE((*w)->add_shard_copy("alpha", info.schema, src, sh).ok());
  ASSERT_TRUE((*w)->finish().ok());
  auto out = ShardSet::open(dst);
  ASSERT_TRUE(out.ok()) << out.status().to_string();
  const SubsetInfo& got = (*out)->manifest().subsets.at("alpha");
  ASSERT_EQ(got.shards.size(), info.shards.size() + 1);
  EXPECT_EQ(got.episodes, info.episodes + 1);
  for (size_t i = 0; i < info.shards.size(); ++i) {
    const ShardInfo &a = info.shards[i], &b = got.shards[i + 1];
    char want[64];
    std::snprintf(want, sizeof want, "alpha/shard-%05zu.tfrecord", i + 1);
    EXPECT_EQ(b.file, want);
    EXPECT_EQ(testing::slurp(dst + "/" + b.file), testing::slurp(src + "/" + a.file));
    EXPECT_EQ(testing::slurp(dst + "/" + b.index), testing::slurp(src + "/" + a.index));
    EXPECT_EQ(b.crc32c, a.crc32c);
    EXPECT_EQ(b.steps, a.steps);
  }
  EXPECT_TRUE(verify_shard_set(dst).ok());

  // A flipped byte, or a manifest entry that names another size: a data error naming the file.
  std::string bytes = testing::slurp(src + "/" + info.shards[0].file);
  bytes[bytes.size() / 3] ^= 1;
  testing::spit(src + "/" + info.shards[0].file, bytes);
  auto w2 = ShardSetWriter::create(dir.path() + "/dst2");
  ASSERT_TRUE(w2.ok());
  Status st = (*w2)->add_shard_copy("alpha", info.schema, src, info.shards[0]);
  EXPECT_EQ(st.code(), StatusCode::kDataError);
  EXPECT_EQ(st.file(), src + "/" + info.shards[0].file);
  EXPECT_NE(st.message().find("does not match its manifest entry"), std::string::npos) << st.to_string();
  ShardInfo other = info.shards[1];
  other.index_crc32c ^= 1;
  st = (*w2)->add_shard_copy("alpha", info.schema, src, other);
  EXPECT_EQ(st.code(), StatusCode::kDataError);
  EXPECT_EQ(st.file(), src + "/" + other.index);
}

// A partitioned ingest's rank: shards under another prefix and no manifest; then rank 0's
// writer adopts them as the next shard-NNNNN (renamed, same bytes), also when a crash left
// one already renamed.
TEST(Writer, ShardsOfAnotherPrefixAreAdoptedUnderTheNextNames) {
  testing::ScratchDir dir;
  const std::string root = dir.path();
  WriterOptions wo;
  wo.name_prefix = "unit-000007-";
  wo.write_manifest = false;
  wo.target_shard_bytes = 2048;
  auto rank = ShardSetWriter::create(root, wo);
  ASSERT_TRUE(rank.ok());
  Episode e;
  for (uint64_t i = 0; i < 12; ++i) {
    make_synthetic_episode(i, testing::small_options("alpha"), &e);
    ASSERT_TRUE((*rank)->add(e).ok());
  }
  ASSERT_TRUE((*rank)->finish().ok());
  EXPECT_FALSE(fs::exists(dir / "manifest.json"));
  const SubsetInfo written = (*rank)->manifest().subsets.at("alpha");
  ASSERT_GE(written.shards.size(), 2u);
  EXPECT_EQ(written.shards[0].file, "alpha/unit-000007-00000.tfrecord");
  std::vector<std::string> bytes;
  for (const auto& sh : written.shards) bytes.push_back(testing::slurp(dir / sh.file));
  // A crash after the first rename: that shard is under its new name already.
  fs::rename(dir / written.shards[0].file, dir / "alpha/shard-00000.tfrecord");
  fs::rename(dir / written.shards[0].index, dir / "alpha/shard-00000.index");
  auto w = ShardSetWriter::create(root);
  ASSERT_TRUE(w.ok());
  for (const auto& sh : written.shards) ASSERT_TRUE((*w)->adopt_shard("alpha", written.schema, sh).ok());
  ASSERT_TRUE((*w)->finish().ok());
  auto set = ShardSet::open(root);
  ASSERT_TRUE(set.ok()) << set.status().to_string();
  const SubsetInfo& got = (*set)->manifest().subsets.at("alpha");
  ASSERT_EQ(got.shards.size(), written.shards.size());
  EXPECT_EQ(got.episodes, 12u);
  for (size_t i = 0; i < got.shards.size(); ++i) {
    char want[64];
    std::snprintf(want, sizeof want, "alpha/shard-%05zu.tfrecord", i);
    EXPECT_EQ(got.shards[i].file, want);
    EXPECT_EQ(testing::slurp(dir / got.shards[i].file), bytes[i]);
    EXPECT_FALSE(fs::exists(dir / written.shards[i].file));
  }
  EXPECT_TRUE(verify_shard_set(root).ok());
  // A shard that is nowhere: an I/O error naming it.
  auto w2 = ShardSetWriter::create(dir.path() + "/other");
  ASSERT_TRUE(w2.ok());
  Status st = (*w2)->adopt_shard("alpha", written.schema, written.shards[1]);
  EXPECT_EQ(st.code(), StatusCode::kIoError);
  EXPECT_NE(st.file().find("unit-000007-00001.tfrecord"), std::string::npos) << st.to_string();
}

TEST(Writer, WriteErrorsNameTheFile) {
  testing::ScratchDir dir;
  testing::spit(dir / "blocker", "x");  // a file where the subset directory should go
  auto w = ShardSetWriter::create(dir.path());
  ASSERT_TRUE(w.ok());
  Episode e;
  make_synthetic_episode(0, testing::small_options("blocker"), &e);
  Status s = (*w)->add(e);
  ASSERT_FALSE(s.ok());
  EXPECT_EQ(s.code(), StatusCode::kIoError);
  EXPECT_NE(s.file().find("blocker"), std::string::npos) << s.to_string();
}

}  // namespace
}  // namespace rold::shards
