#include "rold/shards/example.h"

#include <gtest/gtest.h>

#include <random>

#include "testing.h"

namespace rold::shards {
namespace {

using testing::bytes_of;

// Wraps one Feature's bytes into an Example with one key, by hand.
std::string example_with(const std::string& key, const std::string& feature) {
  std::string entry = bytes_of({0x0a, static_cast<int>(key.size())}) + key +
                      bytes_of({0x12, static_cast<int>(feature.size())}) + feature;
  std::string features = bytes_of({0x0a, static_cast<int>(entry.size())}) + entry;
  return bytes_of({0x0a, static_cast<int>(features.size())}) + features;
}

TEST(ExampleBuilder, WorkedEncodingsFromFormatsDoc) {
  ExampleBuilder b;
  std::string out;
  const int64_t flags[] = {1, 0};
  b.add_int64s("steps/is_first", flags);
  b.serialize(&out);
  // formats.md 2.2, the whole Example.
  EXPECT_EQ(out, bytes_of({0x0a, 0x1a, 0x0a, 0x18, 0x0a, 0x0e, 0x73, 0x74, 0x65, 0x70, 0x73, 0x2f, 0x69, 0x73,
                           0x5f, 0x66, 0x69, 0x72, 0x73, 0x74, 0x12, 0x06, 0x1a, 0x04, 0x0a, 0x02, 0x01, 0x00}));

  // The Feature encodings of the same table, each checked inside a one-key Example.
  struct Case {
    std::string feature;
    std::function<void(ExampleBuilder&)> add;
  };
  const float fl[] = {1.0f, 2.0f};
  const int64_t neg[] = {-1};
  const std::string strs[] = {"ab", "c"};
  std::vector<Case> cases = {
      {bytes_of({0x12, 0x0a, 0x0a, 0x08, 0, 0, 0x80, 0x3f, 0, 0, 0, 0x40}),
       [&](ExampleBuilder& x) { x.add_floats("k", fl); }},
      {bytes_of({0x1a, 0x0c, 0x0a, 0x0a, 0xff, 0xff, 0xff, 0xff, 0xff, 0xff, 0xff, 0xff, 0xff, 0x01}),
       [&](ExampleBuilder& x) { x.add_int64s("k", neg); }},
      {bytes_of({0x0a, 0x07, 0x0a, 0x02, 0x61, 0x62, 0x0a, 0x01, 0x63}),
       [&](ExampleBuilder& x) { x.add_bytes("k", strs); }},
      {bytes_of({0x12, 0x00}), [&](ExampleBuilder& x) { x.add_floats("k", std::span<const float>()); }},
  };
  for (const Case& c : cases) {
    ExampleBuilder x;
    c.add(x);
    x.serialize(&out);
    EXPECT_EQ(out, example_with("k", c.feature));
  }
}

TEST(ExampleBuilder, KeysAreSortedSoEqualContentGivesEqualBytes) {
  const float a[] = {1.5f};
  const int64_t b[] = {7};
  std::string one, two;
  ExampleBuilder x;
  x.add_floats("zeta", a);
  x.add_int64s("alpha", b);
  x.serialize(&one);
  ExampleBuilder y;
  y.add_int64s("alpha", b);
  y.add_floats("zeta", a);
  y.serialize(&two);
  EXPECT_EQ(one, two);
}

TEST(ParseExample, RoundTripOfEveryKind) {
  std::vector<float> floats = {0.0f, -1.25f, 3e38f, 1e-30f};
  std::vector<int64_t> ints = {0, 1, -1, INT64_MIN, INT64_MAX, 300};
  std::vector<std::string> strs = {"", "x", std::string(1000, '\xff'), std::string("a\0b", 3)};
  ExampleBuilder b;
  b.add_floats("f", floats);
  b.add_int64s("i", ints);
  b.add_bytes("s", strs);
  b.add_floats("empty", std::span<const float>());
  std::string payload;
  b.serialize(&payload);
  ExampleView v;
  ASSERT_TRUE(parse_example(payload, &v).ok());
  ASSERT_EQ(v.features().size(), 4u);
  const FeatureView* f = v.find("f");
  ASSERT_NE(f, nullptr);
  EXPECT_EQ(f->kind, FeatureKind::kFloat);
  EXPECT_EQ(std::vector<float>(v.floats(*f).begin(), v.floats(*f).end()), floats);
  const FeatureView* i = v.find("i");
  ASSERT_NE(i, nullptr);
  EXPECT_EQ(std::vector<int64_t>(v.int64s(*i).begin(), v.int64s(*i).end()), ints);
  const FeatureView* s = v.find("s");
  ASSERT_NE(s, nullptr);
  ASSERT_EQ(s->count, strs.size());
  for (size_t k = 0; k < strs.size(); ++k) EXPECT_EQ(v.bytes(*s)[k], strs[k]);
  const FeatureView* e = v.find("empty");
  ASSERT_NE(e, nullptr);
  EXPECT_EQ(e->kind, FeatureKind::kFloat);
  EXPECT_EQ(e->count, 0u);
  EXPECT_EQ(v.find("missing"), nullptr);
}

TEST(ParseExample, AcceptsUnpackedAndConcatenatedLists) {
  // FloatList with value 1.0 as fixed32, then a packed chunk {2.0}; Int64List unpacked 5 then packed {6,7}.
  std::string fl = bytes_of({0x12, 0x0c, 0x0d, 0, 0, 0x80, 0x3f, 0x0a, 0x04, 0, 0, 0, 0x40, 0x0d, 0, 0, 0x40, 0x40});
  fl[1] = static_cast<char>(fl.size() - 2);
  ExampleView v;  // views point into the payload, which must outlive them
  std::string payload = example_with("k", fl);
  ASSERT_TRUE(parse_example(payload, &v).ok());
  auto vals = v.floats(*v.find("k"));
  EXPECT_EQ(std::vector<float>(vals.begin(), vals.end()), (std::vector<float>{1.0f, 2.0f, 3.0f}));

  std::string il = bytes_of({0x1a, 0x06, 0x08, 0x05, 0x0a, 0x02, 0x06, 0x07});
  payload = example_with("k", il);
  ASSERT_TRUE(parse_example(payload, &v).ok());
  auto iv = v.int64s(*v.find("k"));
  EXPECT_EQ(std::vector<int64_t>(iv.begin(), iv.end()), (std::vector<int64_t>{5, 6, 7}));

  // The same list field twice in one Feature merges: float_list{1} float_list{2}.
  std::string twice = bytes_of({0x12, 0x06, 0x0a, 0x04, 0, 0, 0x80, 0x3f, 0x12, 0x06, 0x0a, 0x04, 0, 0, 0, 0x40});
  payload = example_with("k", twice);
  ASSERT_TRUE(parse_example(payload, &v).ok());
  EXPECT_EQ(v.find("k")->count, 2u);
  // A different list replaces: float_list{1} then int64_list{9} -> int64 {9}.
  std::string replaced = bytes_of({0x12, 0x06, 0x0a, 0x04, 0, 0, 0x80, 0x3f, 0x1a, 0x03, 0x0a, 0x01, 0x09});
  payload = example_with("k", replaced);
  ASSERT_TRUE(parse_example(payload, &v).ok());
  ASSERT_EQ(v.find("k")->kind, FeatureKind::kInt64);
  EXPECT_EQ(v.int64s(*v.find("k"))[0], 9);
}

TEST(ParseExample, SkipsUnknownFieldsAndLastDuplicateKeyWins) {
  const int64_t one[] = {1}, two[] = {2};
  ExampleBuilder b;
  b.add_int64s("k", one);
  std::string first;
  b.serialize(&first);
  b.clear();
  b.add_int64s("k", two);
  std::string second;
  b.serialize(&second);
  // Two Example.features fields concatenated (protobuf merge) + an unknown varint field 9.
  std::string merged = first + second + bytes_of({0x48, 0x2a});
  ExampleView v;
  ASSERT_TRUE(parse_example(merged, &v).ok());
  ASSERT_EQ(v.features().size(), 1u);
  EXPECT_EQ(v.int64s(*v.find("k"))[0], 2);
}

TEST(ParseExample, MalformedInputsAreDataLossWithOffsets) {
  struct Bad {
    std::string data;
    std::string message;
    uint64_t offset;
  };
  std::vector<Bad> cases = {
      {bytes_of({0x0a}), "malformed tf.train.Example: truncated varint", 1},
      {bytes_of({0x0a, 0x05, 0x0a}), "malformed tf.train.Example: length 5 runs past the end of its message", 2},
      {bytes_of({0x0b}), "malformed tf.train.Example: Example.features has wire type 3", 1},
      {bytes_of({0x00}), "malformed tf.train.Example: field number 0", 1},
      {bytes_of({0x17}), "malformed tf.train.Example: unsupported wire type 7", 1},
      {example_with("k", bytes_of({0x12, 0x03, 0x0a, 0x01, 0x00})),
       "malformed tf.train.Example: packed FloatList of 1 bytes, not a multiple of 4", 13},
      {bytes_of({0x10, 0xff, 0xff, 0xff, 0xff, 0xff, 0xff, 0xff, 0xff, 0xff, 0xff, 0x01}),
       "malformed tf.train.Example: varint longer than 10 bytes", 11},
  };
  ExampleView v;
  for (const Bad& c : cases) {
    Status s = parse_example(c.data, &v);
    ASSERT_FALSE(s.ok()) << c.message;
    EXPECT_EQ(s.code(), StatusCode::kDataLoss);
    EXPECT_EQ(s.message(), c.message);
    EXPECT_EQ(s.offset().value_or(999), c.offset) << c.message;
  }
}

TEST(ParseExample, RandomBytesNeverCrash) {
  std::mt19937 rng(1);
  ExampleView v;
  std::string valid;
  ExampleBuilder b;
  const float f[] = {1, 2, 3};
  b.add_floats("steps/action", f);
  b.serialize(&valid);
  for (int i = 0; i < 20000; ++i) {
    std::string s = valid;
    int flips = 1 + static_cast<int>(rng() % 4);
    for (int k = 0; k < flips; ++k) s[rng() % s.size()] = static_cast<char>(rng());
    s.resize(rng() % (s.size() + 1));
    (void)parse_example(s, &v);  // any status, no crash (run under ASan in the sanitizer build)
  }
}

}  // namespace
}  // namespace rold::shards
