#include "rold/shards/reader.h"

#include <gtest/gtest.h>

#include <filesystem>
#include <thread>

#include "testing.h"

namespace rold::shards {
namespace {

namespace fs = std::filesystem;

class ReaderTest : public ::testing::Test {
 protected:
  void SetUp() override {
    ASSERT_TRUE(testing::write_set(dir_.path(), {"alpha", "beta", "gamma"}, 25, 3000).ok());
    auto set = ShardSet::open(dir_.path());
    ASSERT_TRUE(set.ok()) << set.status().to_string();
    set_ = *set;
  }
  testing::ScratchDir dir_;
  std::shared_ptr<ShardSet> set_;
};

TEST_F(ReaderTest, StreamReturnsEveryEpisodeInOrderWithPositions) {
  auto stream = EpisodeStream::open(set_);
  ASSERT_TRUE(stream.ok());
  Episode e;
  std::vector<std::string> order;
  int n = 0;
  for (;;) {
    auto got = (*stream)->next(&e);
    ASSERT_TRUE(got.ok()) << got.status().to_string();
    if (!*got) break;
    const StreamPosition& p = (*stream)->position();
    EXPECT_EQ(p.subset, e.subset);
    EXPECT_EQ(p.episode_in_subset, static_cast<uint64_t>(e.source_episode_index));
    ASSERT_TRUE(check_synthetic_episode(e, testing::small_options(e.subset)).ok());
    if (order.empty() || order.back() != e.subset) order.push_back(e.subset);
    ++n;
  }
  EXPECT_EQ(n, 75);
  EXPECT_EQ(order, (std::vector<std::string>{"alpha", "beta", "gamma"}));
}

TEST_F(ReaderTest, StreamOfChosenSubsets) {
  auto stream = EpisodeStream::open(set_, {"gamma", "alpha"});
  ASSERT_TRUE(stream.ok());
  Episode e;
  std::vector<std::string> seen;
  while (*(*stream)->next(&e)) seen.push_back(e.subset);
  ASSERT_EQ(seen.size(), 50u);
  EXPECT_EQ(seen.front(), "gamma");
  EXPECT_EQ(seen.back(), "alpha");
  auto bad = EpisodeStream::open(set_, {"nope"});
  ASSERT_FALSE(bad.ok());
  EXPECT_EQ(bad.status().code(), StatusCode::kNotFound);
}

TEST_F(ReaderTest, RandomAccessToEveryEpisode) {
  Episode e;
  for (const char* s : {"alpha", "beta", "gamma"})
    for (uint64_t k = 25; k-- > 0;) {  // backwards: no reliance on order
      Status st = set_->read_episode(s, k, &e);
      ASSERT_TRUE(st.ok()) << st.to_string();
      EXPECT_EQ(e.source_episode_index, static_cast<int64_t>(k));
      ASSERT_TRUE(check_synthetic_episode(e, testing::small_options(s)).ok());
    }
  Status st = set_->read_episode("alpha", 25, &e);
  EXPECT_EQ(st.code(), StatusCode::kNotFound);
  EXPECT_EQ(set_->read_episode("delta", 0, &e).code(), StatusCode::kNotFound);
}

TEST_F(ReaderTest, RandomAccessFromManyThreads) {
  std::vector<std::thread> threads;
  std::atomic<int> bad{0};
  for (int t = 0; t < 4; ++t)
    threads.emplace_back([&, t] {
      Episode e;
      for (int i = 0; i < 200; ++i) {
        uint64_t k = static_cast<uint64_t>((i * 7 + t) % 25);
        if (!set_->read_episode("beta", k, &e).ok() || e.source_episode_index != static_cast<int64_t>(k)) ++bad;
      }
    });
  for (auto& th : threads) th.join();
  EXPECT_EQ(bad.load(), 0);
}

TEST_F(ReaderTest, IndexIsCheckedAgainstTheManifest) {
  auto idx = set_->index("alpha", 0);
  ASSERT_TRUE(idx.ok());
  EXPECT_EQ((*idx)->entries.size(), set_->manifest().subsets.at("alpha").shards[0].episodes);
}

TEST_F(ReaderTest, CorruptPayloadIsReportedWithFileAndOffset) {
  const ShardInfo& sh = set_->manifest().subsets.at("beta").shards[0];
  auto idx = set_->index("beta", 0);
  ASSERT_TRUE(idx.ok());
  const IndexEntry second = (*idx)->entries[1];
  std::string bytes = testing::slurp(dir_ / sh.file);
  bytes[second.offset + 12 + 3] ^= 0x10;
  testing::spit(dir_ / sh.file, bytes);
  auto set = ShardSet::open(dir_.path());  // fresh: nothing cached
  ASSERT_TRUE(set.ok());
  Episode e;
  ASSERT_TRUE((*set)->read_episode("beta", 0, &e).ok());
  Status s = (*set)->read_episode("beta", 1, &e);
  ASSERT_FALSE(s.ok());
  EXPECT_EQ(s.code(), StatusCode::kDataLoss);
  EXPECT_EQ(s.file(), dir_ / sh.file);
  EXPECT_EQ(*s.offset(), second.offset + 12);
  EXPECT_TRUE(s.message().starts_with("corrupted record payload")) << s.to_string();

  auto stream = EpisodeStream::open(*set, {"beta"});
  ASSERT_TRUE(stream.ok());
  ASSERT_TRUE(*(*stream)->next(&e));
  auto got = (*stream)->next(&e);
  ASSERT_FALSE(got.ok());
  EXPECT_EQ(*got.status().offset(), second.offset + 12);
  EXPECT_FALSE((*stream)->next(&e).ok()) << "the stream stays failed";
}

TEST_F(ReaderTest, UnlistedShardsDoNotExistForReaders) {
  fs::copy_file(dir_ / "alpha/shard-00000.tfrecord", dir_ / "alpha/shard-00099.tfrecord");
  auto set = ShardSet::open(dir_.path());
  ASSERT_TRUE(set.ok());
  auto stream = EpisodeStream::open(*set, {"alpha"});
  Episode e;
  int n = 0;
  while (*(*stream)->next(&e)) ++n;
  EXPECT_EQ(n, 25);
}

TEST_F(ReaderTest, TruncatedShardIsAManifestMismatchOnOpen) {
  const ShardInfo& sh = set_->manifest().subsets.at("gamma").shards[0];
  fs::resize_file(dir_ / sh.file, sh.bytes - 1);
  auto set = ShardSet::open(dir_.path());
  ASSERT_TRUE(set.ok());
  Episode e;
  Status s = (*set)->read_episode("gamma", 0, &e);
  ASSERT_FALSE(s.ok());
  EXPECT_TRUE(s.message().starts_with("manifest mismatch: file has")) << s.to_string();
  EXPECT_EQ(*s.offset(), sh.bytes - 1);
}

TEST(Reader, MissingManifestSaysWhy) {
  testing::ScratchDir dir;
  auto set = ShardSet::open(dir.path());
  ASSERT_FALSE(set.ok());
  EXPECT_EQ(set.status().code(), StatusCode::kNotFound);
  EXPECT_NE(set.status().message().find("no manifest.json"), std::string::npos);
}

}  // namespace
}  // namespace rold::shards
