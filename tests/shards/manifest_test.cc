#include "rold/shards/manifest.h"

#include <gtest/gtest.h>

#include "rold/shards/synthetic.h"
#include "testing.h"

namespace rold::shards {
namespace {

Manifest sample() {
  Manifest m;
  m.created_by = "rold test";
  m.created_at = "2026-12-13T00:00:00Z";
  Episode e;
  make_synthetic_episode(0, testing::small_options("a"), &e);
  SubsetInfo& s = m.subsets["a"];
  s.schema = episode_schema(e);
  for (int i = 0; i < 2; ++i) {
    ShardInfo sh;
    sh.file = "a/shard-0000" + std::to_string(i) + ".tfrecord";
    sh.index = "a/shard-0000" + std::to_string(i) + ".index";
    sh.bytes = 1000 + i;
    sh.episodes = 3;
    sh.steps = 30;
    sh.crc32c = 0xdeadbeef;
    sh.index_bytes = 112;
    sh.index_crc32c = 0x01234567;
    s.shards.push_back(sh);
    s.bytes += sh.bytes;
    s.episodes += sh.episodes;
    s.steps += sh.steps;
  }
  s.sections["normalization"] = {{"q01", {-0.5, -0.25}}, {"note", "free-form"}};
  return m;
}

TEST(Manifest, RoundTrip) {
  Manifest m = sample();
  std::string text = manifest_to_string(m);
  auto back = parse_manifest(text, "manifest.json");
  ASSERT_TRUE(back.ok()) << back.status().to_string();
  EXPECT_EQ(back->created_by, m.created_by);
  const SubsetInfo& s = back->subsets.at("a");
  EXPECT_EQ(s.episodes, 6u);
  EXPECT_EQ(s.shards.size(), 2u);
  EXPECT_EQ(s.shards[1].bytes, 1001u);
  EXPECT_EQ(s.shards[0].crc32c, 0xdeadbeefu);
  EXPECT_EQ(s.schema, m.subsets.at("a").schema);
  EXPECT_EQ(s.sections, m.subsets.at("a").sections);
  EXPECT_EQ(manifest_to_string(*back), text);
  EXPECT_NE(text.find("\"crc32c\": \"deadbeef\""), std::string::npos);
}

std::string edit(std::string text, const std::string& from, const std::string& to) {
  size_t at = text.find(from);
  EXPECT_NE(at, std::string::npos) << from;
  return text.replace(at, from.size(), to);
}

TEST(Manifest, AnyEditBreaksTheSeal) {
  std::string text = manifest_to_string(sample());
  for (auto [from, to] : std::vector<std::pair<std::string, std::string>>{
           {"\"bytes\": 1001", "\"bytes\": 1002"}, {"free-form", "free-farm"}, {"-0.25", "-0.26"},
           {"deadbeef", "deadbeee"}, {"rold test", "rold tess"}}) {
    auto r = parse_manifest(edit(text, from, to), "m.json");
    ASSERT_FALSE(r.ok()) << from;
    EXPECT_EQ(r.status().code(), StatusCode::kDataLoss);
    EXPECT_EQ(r.status().file(), "m.json");
    EXPECT_NE(r.status().message().find("manifest_crc32c"), std::string::npos) << r.status().to_string();
  }
  // Whitespace is not content.
  EXPECT_TRUE(parse_manifest(edit(text, "{\n", "{ \n\n"), "m.json").ok());
}

TEST(Manifest, StructuralErrors) {
  EXPECT_EQ(parse_manifest("{not json", "m").status().message(), "manifest mismatch: not valid JSON");
  EXPECT_EQ(parse_manifest("[]", "m").status().message(), "manifest mismatch: not a JSON object");
  EXPECT_EQ(parse_manifest("{\"format\":\"x\"}", "m").status().message(),
            "manifest mismatch: \"format\" is not \"rold-shards\"");
  EXPECT_EQ(parse_manifest("{\"format\":\"rold-shards\"}", "m").status().message(),
            "manifest mismatch: no valid \"manifest_crc32c\"");
}

// A manifest re-sealed after an inconsistent edit (as a buggy tool might write it).
TEST(Manifest, TotalsMustEqualShardSums) {
  Manifest m = sample();
  m.subsets["a"].episodes = 7;
  auto r = parse_manifest(manifest_to_string(m), "m");
  ASSERT_FALSE(r.ok());
  EXPECT_NE(r.status().message().find("differ from the sums over its shards"), std::string::npos) << r.status().to_string();
}

TEST(Manifest, PathsMustStayInsideTheSet) {
  Manifest m = sample();
  m.subsets["a"].shards[0].file = "../../etc/passwd";
  auto r = parse_manifest(manifest_to_string(m), "m");
  ASSERT_FALSE(r.ok());
  EXPECT_NE(r.status().message().find("must be relative"), std::string::npos);
}

TEST(Manifest, NewerFormatIsUnimplemented) {
  Manifest m = sample();
  m.format_version = 2;
  auto r = parse_manifest(manifest_to_string(m), "m");
  ASSERT_FALSE(r.ok());
  EXPECT_EQ(r.status().code(), StatusCode::kUnimplemented);
}

}  // namespace
}  // namespace rold::shards
