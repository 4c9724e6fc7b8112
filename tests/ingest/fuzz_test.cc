// Deterministic mutation fuzzing of the two parsers that see untrusted bytes first:
// features.json and the Example -> episode decoder. Every mutant must give a value or a
// Status, never a crash, a hang or an exception. (Run under -DROLD_SANITIZE=address,undefined
// to turn memory errors into failures.)
#include <random>

#include <gtest/gtest.h>

#include "ingest/oxe_fixture.h"
#include "rold/ingest/tfds.h"

namespace rold::ingest {
namespace {

std::string mutate(const std::string& in, std::mt19937_64& rng) {
  std::string s = in;
  int edits = 1 + static_cast<int>(rng() % 4);
  for (int e = 0; e < edits && !s.empty(); ++e) {
    size_t pos = rng() % s.size();
    switch (rng() % 5) {
      case 0: s[pos] = static_cast<char>(rng()); break;                       // byte flip
      case 1: s.erase(pos, 1 + rng() % 8); break;                              // deletion
      case 2: s.insert(pos, 1, static_cast<char>(rng())); break;               // insertion
      case 3: s.resize(pos); break;                                            // truncation
      case 4: s.insert(pos, s.substr(rng() % s.size(), 1 + rng() % 16)); break;  // duplication
    }
  }
  return s;
}

std::string features_text() {
  std::string root = testing::fresh_dir("fuzz_features");
  std::string dir = testing::write_dataset(root, "toy", testing::DictFamily{}, 1, [](int) { return 2; });
  auto text = *shards::read_file(dir + "/features.json");
  std::filesystem::remove_all(root);
  return text;
}

TEST(Fuzz, FeaturesJsonParser) {
  const std::string seed = features_text();
  ASSERT_TRUE(parse_features_json(seed, "f.json").ok());
  std::mt19937_64 rng(1);
  int ok = 0;
  for (int i = 0; i < 3000; ++i) {
    auto r = parse_features_json(mutate(seed, rng), "f.json");
    ok += r.ok();
    if (!r.ok()) {
      EXPECT_EQ(r.status().file(), "f.json");
    }
  }
  EXPECT_LT(ok, 3000);  // the mutations did reach the error paths
}

TEST(Fuzz, ExampleToEpisodeDecoder) {
  const std::string text = features_text();
  auto spec = parse_features_json(text, "f.json");
  ASSERT_TRUE(spec.ok());
  testing::DictFamily fam;
  fam.image_h = 4;
  fam.image_w = 4;
  const std::string seed = fam.episode(3, 4);
  shards::ExampleView view;
  RawEpisode ep;
  ASSERT_TRUE(decode_tfds_episode(*spec, seed, "s", 0, &ep, &view).ok());
  std::mt19937_64 rng(2);
  int failed = 0;
  for (int i = 0; i < 20000; ++i) {
    Status st = decode_tfds_episode(*spec, mutate(seed, rng), "s", 0, &ep, &view);
    if (!st.ok()) {
      ++failed;
      EXPECT_TRUE(st.code() == StatusCode::kDataLoss || st.code() == StatusCode::kDataError) << st.to_string();
    } else {
      // A mutant that decodes still satisfies the invariants.
      for (const auto& [k, v] : ep.leaves) {
        if (v.spec->per_step && v.spec->is_numeric() && v.spec->encoding == FeatureLeaf::Encoding::kNone) {
          EXPECT_EQ(static_cast<int64_t>(v.numbers.size()), ep.num_steps * v.spec->elements_per_step()) << k;
        }
      }
    }
  }
  EXPECT_GT(failed, 1000);
}

}  // namespace
}  // namespace rold::ingest
