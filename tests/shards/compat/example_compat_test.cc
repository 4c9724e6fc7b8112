// rold's shards read by decoders that share no code with rold: a TFRecord framing reader
// with its own bitwise CRC-32C (below), and libprotobuf with classes generated from our
// copy of TF's example.proto. Every value is checked against make_synthetic_episode's
// arithmetic; rold's encoder is checked against libprotobuf's canonical serialization, and
// rold's parser against whatever libprotobuf serializes, including odd but valid forms.
#include <gtest/gtest.h>

#include <google/protobuf/io/coded_stream.h>
#include <google/protobuf/io/zero_copy_stream_impl_lite.h>
#include <google/protobuf/stubs/logging.h>
#include <stdlib.h>

#include <algorithm>
#include <bit>
#include <cmath>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <limits>
#include <map>
#include <random>
#include <sstream>
#include <string>
#include <vector>

#include <nlohmann/json.hpp>

#include "example.pb.h"
#include "rold/shards/episode.h"
#include "rold/shards/example.h"
#include "rold/shards/synthetic.h"
#include "rold/shards/writer.h"
#include "shards/proto_wire.h"

namespace {

namespace fs = std::filesystem;
using rold::shards::Episode;
using rold::shards::ExampleView;
using rold::shards::FeatureKind;
using rold::testing::entry;
using rold::testing::Wire;

// ---- independent CRC-32C and TFRecord framing (formats.md 1) ---------------------------

// Bit at a time, straight from the definition: reflected polynomial 0x82F63B78.
uint32_t crc32c_bitwise(const void* data, size_t n) {
  const auto* p = static_cast<const uint8_t*>(data);
  uint32_t crc = 0xFFFFFFFFu;
  for (size_t i = 0; i < n; ++i) {
    crc ^= p[i];
    for (int k = 0; k < 8; ++k) crc = (crc >> 1) ^ (0x82F63B78u & (0u - (crc & 1u)));
  }
  return ~crc;
}
uint32_t crc32c_bitwise(const std::string& s) {
  return crc32c_bitwise(s.data(), s.size());
}
uint32_t masked(uint32_t crc) {
  return ((crc >> 15) | (crc << 17)) + 0xa282ead8u;
}

uint64_t le(const std::string& s, size_t at, int bytes) {
  uint64_t v = 0;
  for (int i = bytes - 1; i >= 0; --i) v = (v << 8) | static_cast<uint8_t>(s[at + static_cast<size_t>(i)]);
  return v;
}

struct FramedRecord {
  uint64_t offset = 0;  // of the length field
  std::string payload;
  uint32_t footer = 0;  // stored masked payload CRC
};

// Splits a TFRecord file into records; "" or a description of the first framing error.
std::string split_tfrecords(const std::string& file, std::vector<FramedRecord>* out) {
  size_t o = 0;
  while (o < file.size()) {
    if (file.size() - o < 12) return "truncated header at " + std::to_string(o);
    uint64_t n = le(file, o, 8);
    if (le(file, o + 8, 4) != masked(crc32c_bitwise(file.data() + o, 8)))
      return "bad length crc at " + std::to_string(o);
    if (n > file.size() - o - 12 || file.size() - o - 12 - n < 4)
      return "truncated payload at " + std::to_string(o + 12);
    FramedRecord r;
    r.offset = o;
    r.payload = file.substr(o + 12, n);
    r.footer = static_cast<uint32_t>(le(file, o + 12 + n, 4));
    if (r.footer != masked(crc32c_bitwise(r.payload))) return "bad payload crc at " + std::to_string(o + 12);
    out->push_back(std::move(r));
    o += 16 + n;
  }
  return "";
}

std::string slurp(const std::string& path) {
  std::ifstream in(path, std::ios::binary);
  std::stringstream ss;
  ss << in.rdbuf();
  return ss.str();
}

std::string hex8(uint32_t v) {
  char buf[16];
  std::snprintf(buf, sizeof buf, "%08x", v);
  return buf;
}

class TempDir {
 public:
  TempDir() {
    std::string t = (fs::temp_directory_path() / "rold-compat-XXXXXX").string();
    path_ = ::mkdtemp(t.data()) ? t : "";
  }
  ~TempDir() {
    std::error_code ec;
    if (!path_.empty()) fs::remove_all(path_, ec);
  }
  const std::string& path() const { return path_; }

 private:
  std::string path_;
};

// ---- what an episode's Example must hold, derived from the Episode, not from rold's encoder

struct Want {
  FeatureKind kind = FeatureKind::kNone;
  std::vector<std::string> bytes;
  std::vector<float> floats;
  std::vector<int64_t> ints;
};

std::map<std::string, Want> wanted_features(const Episode& e) {
  std::map<std::string, Want> w;
  auto bytes = [&](const std::string& k, std::vector<std::string> v) {
    w[k] = {FeatureKind::kBytes, std::move(v), {}, {}};
  };
  auto floats = [&](const std::string& k, std::vector<float> v) { w[k] = {FeatureKind::kFloat, {}, std::move(v), {}}; };
  auto ints = [&](const std::string& k, std::vector<int64_t> v) { w[k] = {FeatureKind::kInt64, {}, {}, std::move(v)}; };
  const size_t T = static_cast<size_t>(e.num_steps);
  bytes("episode_metadata/subset", {e.subset});
  bytes("episode_metadata/source_file", {e.source_file});
  bytes("episode_metadata/embodiment", {e.embodiment});
  ints("episode_metadata/source_episode_index", {e.source_episode_index});
  ints("episode_metadata/num_steps", {e.num_steps});
  std::vector<int64_t> first(T, 0), last(T, 0);
  first[0] = 1;
  last[T - 1] = 1;
  ints("steps/is_first", first);
  ints("steps/is_last", last);
  ints("steps/is_terminal", last);
  floats("steps/action", e.action);
  ints("steps/action_mask", std::vector<int64_t>(e.action_mask.begin(), e.action_mask.end()));
  if (e.state_dim > 0) floats("steps/observation/state", e.state);
  if (!e.reward.empty()) floats("steps/reward", e.reward);
  if (!e.language_instruction.empty()) bytes("steps/language_instruction", e.language_instruction);
  if (e.language_embedding_dim > 0) floats("steps/language_embedding", e.language_embedding);
  for (const auto& v : e.views) {
    if (!v.jpeg.empty()) bytes("steps/observation/" + v.name + "/jpeg", v.jpeg);
    if (v.feature_dim > 0) {
      std::vector<std::string> blobs;
      for (size_t t = 0; t < T; ++t) {
        std::string b;
        for (int f = 0; f < v.feature_dim; ++f) {
          uint16_t h = v.feature[t * static_cast<size_t>(v.feature_dim) + static_cast<size_t>(f)];
          b.push_back(static_cast<char>(h & 0xFF));  // float16 little-endian
          b.push_back(static_cast<char>(h >> 8));
        }
        blobs.push_back(std::move(b));
      }
      bytes("steps/observation/" + v.name + "/feature", blobs);
    }
  }
  return w;
}

bool same_float(float a, float b) {
  return std::bit_cast<uint32_t>(a) == std::bit_cast<uint32_t>(b);
}

::testing::AssertionResult feature_is(const std::string& key, const tensorflow::Feature& f, const Want& w) {
  auto fail = [&](const std::string& what) { return ::testing::AssertionFailure() << "key '" << key << "': " << what; };
  switch (w.kind) {
    case FeatureKind::kBytes: {
      if (f.kind_case() != tensorflow::Feature::kBytesList) return fail("not a bytes_list");
      const auto& v = f.bytes_list().value();
      if (static_cast<size_t>(v.size()) != w.bytes.size())
        return fail("holds " + std::to_string(v.size()) + " values, want " + std::to_string(w.bytes.size()));
      for (int i = 0; i < v.size(); ++i)
        if (v[i] != w.bytes[static_cast<size_t>(i)]) return fail("value " + std::to_string(i) + " differs");
      break;
    }
    case FeatureKind::kFloat: {
      if (f.kind_case() != tensorflow::Feature::kFloatList) return fail("not a float_list");
      const auto& v = f.float_list().value();
      if (static_cast<size_t>(v.size()) != w.floats.size())
        return fail("holds " + std::to_string(v.size()) + " values, want " + std::to_string(w.floats.size()));
      for (int i = 0; i < v.size(); ++i)
        if (!same_float(v[i], w.floats[static_cast<size_t>(i)]))
          return fail("value " + std::to_string(i) + " is " + std::to_string(v[i]) + ", want " +
                      std::to_string(w.floats[static_cast<size_t>(i)]));
      break;
    }
    case FeatureKind::kInt64: {
      if (f.kind_case() != tensorflow::Feature::kInt64List) return fail("not an int64_list");
      const auto& v = f.int64_list().value();
      if (static_cast<size_t>(v.size()) != w.ints.size())
        return fail("holds " + std::to_string(v.size()) + " values, want " + std::to_string(w.ints.size()));
      for (int i = 0; i < v.size(); ++i)
        if (v[i] != w.ints[static_cast<size_t>(i)])
          return fail("value " + std::to_string(i) + " is " + std::to_string(v[i]) + ", want " +
                      std::to_string(w.ints[static_cast<size_t>(i)]));
      break;
    }
    case FeatureKind::kNone:
      if (f.kind_case() != tensorflow::Feature::KIND_NOT_SET) return fail("has a list, want none");
      break;
  }
  return ::testing::AssertionSuccess();
}

::testing::AssertionResult example_is(const tensorflow::Example& ex, const std::map<std::string, Want>& want) {
  const auto& m = ex.features().feature();
  for (const auto& [key, w] : want) {
    auto it = m.find(key);
    if (it == m.end()) return ::testing::AssertionFailure() << "key '" << key << "' is missing";
    if (auto r = feature_is(key, it->second, w); !r) return r;
  }
  for (const auto& [key, f] : m)
    if (!want.contains(key)) return ::testing::AssertionFailure() << "unexpected key '" << key << "'";
  return ::testing::AssertionSuccess();
}

// rold's decoded view against libprotobuf's parse of the same bytes: same keys, same lists.
::testing::AssertionResult same_content(const ExampleView& ours, const tensorflow::Example& ref) {
  std::map<std::string, Want> want;
  for (const auto& f : ours.features()) {
    Want w;
    w.kind = f.kind;
    if (f.kind == FeatureKind::kBytes) w.bytes.assign(ours.bytes(f).begin(), ours.bytes(f).end());
    if (f.kind == FeatureKind::kFloat) w.floats.assign(ours.floats(f).begin(), ours.floats(f).end());
    if (f.kind == FeatureKind::kInt64) w.ints.assign(ours.int64s(f).begin(), ours.int64s(f).end());
    if (f.kind == FeatureKind::kNone && f.count != 0)
      return ::testing::AssertionFailure() << "key '" << f.key << "' has no list but " << f.count << " values";
    want[std::string(f.key)] = std::move(w);
  }
  if (want.size() != ours.features().size()) return ::testing::AssertionFailure() << "rold's view repeats a key";
  return example_is(ref, want);
}

// ---- hand-written protobuf wire forms (shards/proto_wire.h), some libprotobuf never emits ---

std::string example_of(const std::vector<std::string>& entries) {
  Wire features;
  for (const auto& e : entries) features.len(1, e);
  return Wire().len(1, features.s).s;
}
std::string packed_floats(const std::vector<float>& v) {
  std::string b;
  for (float f : v) {
    uint32_t u = std::bit_cast<uint32_t>(f);
    for (int i = 0; i < 4; ++i) b.push_back(static_cast<char>(u >> (8 * i)));
  }
  return Wire().len(1, b).s;
}
std::string packed_ints(const std::vector<int64_t>& v) {
  Wire b;
  for (int64_t x : v) b.varint(static_cast<uint64_t>(x));
  return Wire().len(1, b.s).s;
}

// Parses with both decoders; both must accept and agree.
::testing::AssertionResult both_accept_and_agree(const std::string& bytes) {
  tensorflow::Example ref;
  if (!ref.ParseFromString(bytes)) return ::testing::AssertionFailure() << "libprotobuf rejects the case itself";
  ExampleView ours;
  if (auto s = rold::shards::parse_example(bytes, &ours); !s.ok())
    return ::testing::AssertionFailure() << "rold rejects what libprotobuf accepts: " << s.to_string();
  return same_content(ours, ref);
}

rold::shards::SyntheticOptions beta_options() {
  rold::shards::SyntheticOptions o;
  o.subset = "beta";
  o.views = 1;
  o.images = false;
  o.state_dim = 0;
  o.language_embedding_dim = 0;
  o.min_steps = 1;
  o.max_steps = 3;
  return o;
}

// ---- a shard set written by rold, read record by record without rold ---------------------

TEST(ShardsCompat, EveryRecordOfAWrittenSetDecodesIndependently) {
  TempDir dir;
  ASSERT_FALSE(dir.path().empty());
  const std::string root = dir.path() + "/set";
  rold::shards::SyntheticOptions alpha;
  alpha.subset = "alpha";
  const rold::shards::SyntheticOptions beta = beta_options();
  const std::map<std::string, rold::shards::SyntheticOptions> options = {{"alpha", alpha}, {"beta", beta}};
  const std::map<std::string, std::pair<uint64_t, uint64_t>> ids = {{"alpha", {0, 30}}, {"beta", {100, 160}}};
  {
    rold::shards::WriterOptions wo;
    wo.target_shard_bytes = 24 << 10;  // several shards per subset
    auto w = rold::shards::ShardSetWriter::create(root, wo);
    ASSERT_TRUE(w.ok()) << w.status().to_string();
    Episode e;
    for (uint64_t i = 0; i < 60; ++i) {  // interleaved subsets
      if (i < 30) {
        rold::shards::make_synthetic_episode(i, alpha, &e);
        ASSERT_TRUE((*w)->add(e).ok());
      }
      rold::shards::make_synthetic_episode(100 + i, beta, &e);
      ASSERT_TRUE((*w)->add(e).ok());
    }
    ASSERT_TRUE((*w)->finish().ok());
  }

  nlohmann::json manifest = nlohmann::json::parse(slurp(root + "/manifest.json"));
  // The seal: CRC-32C of the compact sorted dump without the seal itself.
  ASSERT_TRUE(manifest.contains("manifest_crc32c"));
  const std::string seal = manifest["manifest_crc32c"].get<std::string>();
  nlohmann::json unsealed = manifest;
  unsealed.erase("manifest_crc32c");
  EXPECT_EQ(seal, hex8(crc32c_bitwise(unsealed.dump())));
  EXPECT_EQ(manifest["format"], "rold-shards");
  EXPECT_EQ(manifest["format_version"], 1);
  ASSERT_EQ(manifest["subsets"].size(), 2u);

  uint64_t records_total = 0;
  for (const auto& [subset, info] : manifest["subsets"].items()) {
    SCOPED_TRACE(subset);
    ASSERT_TRUE(options.contains(subset));
    const auto& opt = options.at(subset);
    uint64_t next_id = ids.at(subset).first, sub_episodes = 0, sub_steps = 0, sub_bytes = 0;
    EXPECT_GE(info["shards"].size(), 2u) << "the test wants several shards per subset";
    for (size_t s = 0; s < info["shards"].size(); ++s) {
      const auto& sh = info["shards"][s];
      char want_name[64];
      std::snprintf(want_name, sizeof want_name, "%s/shard-%05zu.tfrecord", subset.c_str(), s);
      EXPECT_EQ(sh["file"], want_name);
      const std::string file = slurp(root + "/" + sh["file"].get<std::string>());
      SCOPED_TRACE(sh["file"].get<std::string>());
      EXPECT_EQ(file.size(), sh["bytes"].get<uint64_t>());
      EXPECT_EQ(hex8(crc32c_bitwise(file)), sh["crc32c"].get<std::string>());
      std::vector<FramedRecord> records;
      ASSERT_EQ(split_tfrecords(file, &records), "");
      EXPECT_EQ(records.size(), sh["episodes"].get<uint64_t>());
      uint64_t steps = 0;
      for (const FramedRecord& r : records) {
        tensorflow::Example ex;
        ASSERT_TRUE(ex.ParseFromString(r.payload)) << "record at " << r.offset;
        const auto& m = ex.features().feature();
        ASSERT_TRUE(m.contains("episode_metadata/source_episode_index"));
        const auto& idx = m.at("episode_metadata/source_episode_index").int64_list();
        ASSERT_EQ(idx.value_size(), 1);
        EXPECT_EQ(static_cast<uint64_t>(idx.value(0)), next_id) << "episodes in write order";
        Episode want;
        rold::shards::make_synthetic_episode(static_cast<uint64_t>(idx.value(0)), opt, &want);
        EXPECT_TRUE(example_is(ex, wanted_features(want))) << "record at " << r.offset;
        steps += static_cast<uint64_t>(want.num_steps);
        ++next_id;
      }
      EXPECT_EQ(steps, sh["steps"].get<uint64_t>());

      // The sidecar index, decoded from FORMAT.md section 4.
      const std::string index = slurp(root + "/" + sh["index"].get<std::string>());
      ASSERT_EQ(index.size(), 32 + 24 * records.size() + 8);
      EXPECT_EQ(index.size(), sh["index_bytes"].get<uint64_t>());
      EXPECT_EQ(hex8(crc32c_bitwise(index)), sh["index_crc32c"].get<std::string>());
      EXPECT_EQ(index.substr(0, 8), std::string("ROLDIDX\0", 8));
      EXPECT_EQ(le(index, 8, 4), 1u);
      EXPECT_EQ(le(index, 12, 4), 24u);
      EXPECT_EQ(le(index, 16, 8), records.size());
      EXPECT_EQ(le(index, 24, 8), file.size());
      for (size_t i = 0; i < records.size(); ++i) {
        const size_t at = 32 + 24 * i;
        EXPECT_EQ(le(index, at, 8), records[i].offset) << "entry " << i;
        EXPECT_EQ(le(index, at + 8, 8), records[i].payload.size()) << "entry " << i;
        EXPECT_EQ(le(index, at + 20, 4), records[i].footer) << "entry " << i;
        tensorflow::Example ex;
        ASSERT_TRUE(ex.ParseFromString(records[i].payload));
        EXPECT_EQ(static_cast<int64_t>(le(index, at + 16, 4)),
                  ex.features().feature().at("episode_metadata/num_steps").int64_list().value(0));
      }
      const size_t footer = index.size() - 8;
      EXPECT_EQ(le(index, footer, 4), masked(crc32c_bitwise(index.data(), footer)));
      EXPECT_EQ(index.substr(footer + 4), "IDX1");

      sub_episodes += records.size();
      sub_steps += steps;
      sub_bytes += file.size();
      records_total += records.size();
    }
    EXPECT_EQ(next_id, ids.at(subset).second) << "every episode written is read back";
    EXPECT_EQ(info["episodes"].get<uint64_t>(), sub_episodes);
    EXPECT_EQ(info["steps"].get<uint64_t>(), sub_steps);
    EXPECT_EQ(info["bytes"].get<uint64_t>(), sub_bytes);
  }
  EXPECT_EQ(records_total, 90u);
  // Nothing else in the subset folders but listed shards and indexes.
  for (const auto& d : fs::recursive_directory_iterator(root)) {
    if (!d.is_regular_file()) continue;
    std::string rel = fs::relative(d.path(), root).string();
    EXPECT_TRUE(rel == "manifest.json" || rel.ends_with(".tfrecord") || rel.ends_with(".index")) << rel;
  }
}

// ---- rold's encoder against libprotobuf's canonical bytes --------------------------------

TEST(ShardsCompat, BuilderBytesAreLibprotobufDeterministicBytes) {
  const std::vector<std::string> strings = {"", std::string("\0\x01\xff", 3), std::string(300, 'x'), "plain"};
  const std::vector<float> floats = {0.0f,
                                     -0.0f,
                                     1.5f,
                                     -2.25e-40f /* subnormal */,
                                     std::numeric_limits<float>::infinity(),
                                     -std::numeric_limits<float>::infinity(),
                                     std::numeric_limits<float>::max(),
                                     std::numeric_limits<float>::quiet_NaN()};
  const std::vector<int64_t> ints = {0,
                                     1,
                                     -1,
                                     127,
                                     128,
                                     300,
                                     std::numeric_limits<int64_t>::min(),
                                     std::numeric_limits<int64_t>::max(),
                                     int64_t{1} << 35};
  const std::vector<float> no_floats;
  const std::vector<int64_t> no_ints;
  const std::vector<std::string> no_strings;
  const std::string long_key(200, 'k');  // a key whose length takes a 2-byte varint
  rold::shards::ExampleBuilder b;
  b.add_int64s("z/ints", ints);  // added out of order: the builder sorts
  b.add_floats("a/floats", floats);
  b.add_bytes("m/bytes", std::span<const std::string>(strings));
  b.add_floats("e/empty_floats", no_floats);
  b.add_int64s("e/empty_ints", no_ints);
  b.add_bytes("e/empty_bytes", std::span<const std::string>(no_strings));
  b.add_bytes(long_key, std::span<const std::string>(strings.data() + 3, 1));
  std::vector<float> many(5000);
  for (size_t i = 0; i < many.size(); ++i) many[i] = static_cast<float>(i) * 0.5f;
  b.add_floats("b/many", many);  // a list whose lengths take 2- and 3-byte varints
  std::string ours;
  b.serialize(&ours);

  tensorflow::Example ref;
  ASSERT_TRUE(ref.ParseFromString(ours));
  std::map<std::string, Want> want = {
      {"z/ints", {FeatureKind::kInt64, {}, {}, ints}},      {"a/floats", {FeatureKind::kFloat, {}, floats, {}}},
      {"m/bytes", {FeatureKind::kBytes, strings, {}, {}}},  {"e/empty_floats", {FeatureKind::kFloat, {}, {}, {}}},
      {"e/empty_ints", {FeatureKind::kInt64, {}, {}, {}}},  {"e/empty_bytes", {FeatureKind::kBytes, {}, {}, {}}},
      {long_key, {FeatureKind::kBytes, {"plain"}, {}, {}}}, {"b/many", {FeatureKind::kFloat, {}, many, {}}},
  };
  EXPECT_TRUE(example_is(ref, want));

  std::string canonical;
  {
    google::protobuf::io::StringOutputStream so(&canonical);
    google::protobuf::io::CodedOutputStream out(&so);
    out.SetSerializationDeterministic(true);  // map entries in key order
    ASSERT_TRUE(ref.SerializeToCodedStream(&out));
  }
  EXPECT_EQ(ours, canonical) << "rold's bytes differ from libprotobuf's canonical serialization";
}

TEST(ShardsCompat, FormatsDocWorkedEncodingMatches) {
  // formats.md 2.2: Example{features{feature{key:"steps/is_first" value:int64_list{1,0}}}}.
  const std::vector<uint8_t> doc = {0x0a, 0x1a, 0x0a, 0x18, 0x0a, 0x0e, 0x73, 0x74, 0x65, 0x70, 0x73, 0x2f, 0x69, 0x73,
                                    0x5f, 0x66, 0x69, 0x72, 0x73, 0x74, 0x12, 0x06, 0x1a, 0x04, 0x0a, 0x02, 0x01, 0x00};
  const std::vector<int64_t> v = {1, 0};
  rold::shards::ExampleBuilder b;
  b.add_int64s("steps/is_first", v);
  std::string ours;
  b.serialize(&ours);
  EXPECT_EQ(ours, std::string(doc.begin(), doc.end()));
  tensorflow::Example ex;
  (*ex.mutable_features()->mutable_feature())["steps/is_first"].mutable_int64_list()->add_value(1);
  (*ex.mutable_features()->mutable_feature())["steps/is_first"].mutable_int64_list()->add_value(0);
  EXPECT_EQ(ex.SerializeAsString(), ours);
}

TEST(ShardsCompat, EncodedEpisodesAreCanonicalProtobuf) {
  rold::shards::EpisodeEncoder enc;
  Episode e;
  std::string ours;
  for (uint64_t id = 0; id < 24; ++id) {
    SCOPED_TRACE(id);
    rold::shards::SyntheticOptions o = id % 2 ? beta_options() : rold::shards::SyntheticOptions{};
    o.views = static_cast<int>(id % 4);
    o.images = o.views > 0 && id % 3 != 0;
    o.feature_dim = o.views > 0 && !o.images ? 4 : o.feature_dim;
    rold::shards::make_synthetic_episode(id, o, &e);
    ASSERT_TRUE(e.validate().ok());
    enc.encode(e, &ours);
    tensorflow::Example ref;
    ASSERT_TRUE(ref.ParseFromString(ours));
    EXPECT_TRUE(example_is(ref, wanted_features(e)));
    std::string canonical;
    google::protobuf::io::StringOutputStream so(&canonical);
    {
      google::protobuf::io::CodedOutputStream out(&so);
      out.SetSerializationDeterministic(true);
      ASSERT_TRUE(ref.SerializeToCodedStream(&out));
    }
    EXPECT_EQ(ours, canonical);
  }
}

// ---- rold's parser against what libprotobuf serializes -----------------------------------

TEST(ShardsCompat, ParserReadsLibprotobufSerializedEpisodes) {
  rold::shards::EpisodeEncoder enc;
  Episode e, back;
  std::string ours;
  for (uint64_t id = 0; id < 16; ++id) {
    SCOPED_TRACE(id);
    const rold::shards::SyntheticOptions o = id % 2 ? beta_options() : rold::shards::SyntheticOptions{};
    rold::shards::make_synthetic_episode(id, o, &e);
    enc.encode(e, &ours);
    tensorflow::Example ref;
    ASSERT_TRUE(ref.ParseFromString(ours));
    // Rebuild from scratch with the generated classes, keys in reverse order, so the map's
    // own (hash) order and libprotobuf's writer decide the bytes.
    tensorflow::Example rebuilt;
    std::vector<std::string> keys;
    for (const auto& [k, f] : ref.features().feature()) keys.push_back(k);
    std::sort(keys.rbegin(), keys.rend());
    for (const auto& k : keys) (*rebuilt.mutable_features()->mutable_feature())[k] = ref.features().feature().at(k);
    const std::string theirs = rebuilt.SerializeAsString();
    ExampleView view;
    ASSERT_TRUE(rold::shards::parse_example(theirs, &view).ok());
    EXPECT_TRUE(same_content(view, rebuilt));
    ASSERT_TRUE(rold::shards::decode_episode(view, &back).ok());
    EXPECT_TRUE(rold::shards::check_synthetic_episode(back, o).ok());

    // The same episode with every number unpacked, every list split in chunks, entries in
    // reverse key order and unknown fields everywhere.
    std::vector<std::string> entries;
    for (const auto& k : keys) {
      const tensorflow::Feature& f = ref.features().feature().at(k);
      Wire list;
      if (f.has_bytes_list()) {
        for (const auto& v : f.bytes_list().value()) list.len(1, v).field_varint(7, 42);
        entries.push_back(Wire().field_varint(3, 1).len(1, k).len(2, Wire().len(1, list.s).fixed32(9, 0).s).s);
      } else if (f.has_float_list()) {
        const auto& v = f.float_list().value();
        for (int i = 0; i < v.size(); ++i) {
          if (i % 3 == 0)
            list.f32(1, v[i]);
          else
            list.s += packed_floats({v[i]});
        }
        entries.push_back(Wire().len(2, Wire().len(2, list.s).s).len(1, k).s);  // value before key
      } else if (f.has_int64_list()) {
        const auto& v = f.int64_list().value();
        for (int i = 0; i < v.size(); ++i) {
          if (i % 2 == 0)
            list.field_varint(1, static_cast<uint64_t>(v[i]));
          else
            list.s += packed_ints({v[i]});
        }
        list.fixed64(5, 0x1122334455667788ull);
        entries.push_back(entry(k, Wire().len(3, list.s).len(15, "junk").s));
      }
    }
    Wire features;
    for (const auto& en : entries) features.len(1, en).field_varint(2, 5);
    const std::string odd = Wire().fixed64(4, 1).len(1, features.s).len(3, "unknown").s;
    ASSERT_TRUE(both_accept_and_agree(odd));
    ASSERT_TRUE(rold::shards::parse_example(odd, &view).ok());
    ASSERT_TRUE(rold::shards::decode_episode(view, &back).ok());
    EXPECT_TRUE(rold::shards::check_synthetic_episode(back, o).ok());
  }
}

TEST(ShardsCompat, ParserAgreesWithLibprotobufOnRandomExamples) {
  std::mt19937_64 rng(20261213);
  auto pick = [&](uint64_t n) { return static_cast<uint64_t>(rng() % n); };
  for (int round = 0; round < 400; ++round) {
    tensorflow::Example ex;
    auto* m = ex.mutable_features()->mutable_feature();
    const uint64_t n = pick(12);
    for (uint64_t i = 0; i < n; ++i) {
      std::string key = "k";  // (built by appends: GCC 12 warns falsely on a + chain here)
      key.append(std::to_string(pick(20)));
      if (pick(2)) key.append("/steps");
      tensorflow::Feature& f = (*m)[key];
      const uint64_t count = pick(4) == 0 ? 0 : pick(200);
      switch (pick(4)) {
        case 0: {
          auto* l = f.mutable_bytes_list();
          for (uint64_t j = 0; j < count; ++j) {
            std::string v(pick(40), '\0');
            for (char& c : v) c = static_cast<char>(pick(256));
            l->add_value(v);
          }
          break;
        }
        case 1: {
          auto* l = f.mutable_float_list();
          for (uint64_t j = 0; j < count; ++j) l->add_value(std::bit_cast<float>(static_cast<uint32_t>(rng())));
          break;
        }
        case 2: {
          auto* l = f.mutable_int64_list();
          for (uint64_t j = 0; j < count; ++j)
            l->add_value(static_cast<int64_t>(rng() >> pick(64)) * (pick(2) ? -1 : 1));
          break;
        }
        default:
          break;  // a Feature with no list at all
      }
    }
    const std::string bytes = ex.SerializeAsString();
    ExampleView view;
    auto s = rold::shards::parse_example(bytes, &view);
    ASSERT_TRUE(s.ok()) << "round " << round << ": " << s.to_string();
    ASSERT_TRUE(same_content(view, ex)) << "round " << round;
  }
}

TEST(ShardsCompat, ParserAcceptsOddButValidWireForms) {
  struct Case {
    const char* name;
    std::string bytes;
  };
  const std::string f12 = packed_floats({1.0f, 2.0f});
  const std::vector<Case> cases = {
      {"unpacked floats", example_of({entry("a", Wire().len(2, Wire().f32(1, 1.0f).f32(1, -2.5f).f32(1, 3.0f).s).s)})},
      {"unpacked int64s, negative ones 10 bytes",
       example_of({entry(
           "a",
           Wire()
               .len(3,
                    Wire().field_varint(1, 7).field_varint(1, static_cast<uint64_t>(-1)).field_varint(1, 1ull << 63).s)
               .s)})},
      {"packed chunks and unpacked values mixed",
       example_of({entry(
           "a",
           Wire().len(3, packed_ints({1, 2}) + Wire().field_varint(1, 3).s + packed_ints({4}) + packed_ints({})).s)})},
      {"a list message twice in one Feature merges",
       example_of({entry("a", Wire().len(2, f12).len(2, packed_floats({3.0f})).s)})},
      {"a later list of another kind replaces the earlier (oneof)",
       example_of({entry("a", Wire().len(1, Wire().len(1, "x").s).len(3, packed_ints({9})).s)})},
      {"oneof replaced and then the first kind again",
       example_of({entry("a", Wire().len(2, f12).len(3, packed_ints({9})).len(2, packed_floats({5.0f})).s)})},
      {"the value field twice in one map entry merges",
       example_of({Wire().len(1, "a").len(2, Wire().len(2, f12).s).len(2, Wire().len(2, packed_floats({4.0f})).s).s})},
      {"value before key in a map entry", example_of({Wire().len(2, Wire().len(3, packed_ints({5})).s).len(1, "a").s})},
      {"key twice in one entry: the last names it",
       example_of({Wire().len(1, "first").len(2, Wire().len(1, Wire().len(1, "v").s).s).len(1, "second").s})},
      {"a repeated key: the last entry wins",
       example_of({entry("a", Wire().len(2, f12).s), entry("b", Wire().len(1, "").s),
                   entry("a", Wire().len(3, packed_ints({1})).s)})},
      {"Example.features twice: the maps merge",
       Wire()
           .len(1, Wire().len(1, entry("a", Wire().len(2, f12).s)).len(1, entry("b", Wire().len(2, f12).s)).s)
           .len(1, Wire().len(1, entry("a", Wire().len(3, packed_ints({2})).s)).len(1, entry("c", "")).s)
           .s},
      {"unknown fields of every wire type at every level",
       Wire()
           .field_varint(2, 300)
           .fixed64(3, 1)
           .fixed32(4, 2)
           .len(5, "?")
           .len(
               1,
               Wire()
                   .field_varint(2, 1)
                   .len(1,
                        Wire()
                            .fixed32(3, 7)
                            .len(1, "a")
                            .len(2, Wire().field_varint(4, 1).len(2, Wire().fixed64(2, 9).f32(1, 1.0f).s).len(9, "x").s)
                            .s)
                   .len(3, "")
                   .s)
           .s},
      {"an entry with no value, a Feature with no list, an empty key",
       example_of({Wire().len(1, "novalue").s, entry("nolist", ""), entry("", Wire().len(1, "").s)})},
      {"an empty Example", ""},
      {"an empty Features", Wire().len(1, "").s},
      {"empty lists of every kind",
       example_of({entry("b", Wire().len(1, "").s), entry("f", Wire().len(2, "").s), entry("i", Wire().len(3, "").s)})},
      {"non-minimal varint lengths and tags",
       // tag 0x0a as 8a 00; the Features length as a 3-byte varint.
       [] {
         std::string inner = Wire().len(1, entry("a", Wire().len(3, packed_ints({1})).s)).s;
         std::string s = "\x8a";
         s.push_back('\0');
         s.push_back(static_cast<char>(0x80 | (inner.size() & 0x7F)));
         s.push_back(static_cast<char>(0x80 | (inner.size() >> 7)));
         s.push_back('\0');
         return s + inner;
       }()},
  };
  for (const Case& c : cases) EXPECT_TRUE(both_accept_and_agree(c.bytes)) << c.name;
}

// Groups (wire types 3/4, deprecated) as unknown fields: libprotobuf skips them, TF's fast
// Example parser (example_proto_fast_parsing.cc, SkipExtraneousTag: "groups not supported")
// rejects them, and so does rold — with a DataLoss status, not a crash. This pins the
// divergence from libprotobuf down, so a change either way is a decision, not an accident.
TEST(ShardsCompat, UnknownGroupFieldsAreRejectedAsTensorFlowDoes) {
  const std::string group = Wire().tag(6, 3).field_varint(1, 5).len(2, "g").tag(6, 4).s;  // field 6, start..end group
  const std::string bytes = group + example_of({entry("a", Wire().len(3, packed_ints({1})).s)});
  tensorflow::Example ref;
  EXPECT_TRUE(ref.ParseFromString(bytes)) << "libprotobuf skips unknown groups";
  ExampleView ours;
  const rold::Status s = rold::shards::parse_example(bytes, &ours);
  ASSERT_FALSE(s.ok());
  EXPECT_EQ(s.code(), rold::StatusCode::kDataLoss);
  EXPECT_NE(s.message().find("wire type 3"), std::string::npos) << s.to_string();
  ASSERT_TRUE(s.offset().has_value());
  EXPECT_LE(*s.offset(), 1u) << "the offset points at the group's tag";
}

// Random damage to valid Examples: whenever both parsers accept, they must agree; rold must
// never crash (that part is the fuzz targets' job, this adds the differential check).
TEST(ShardsCompat, ParsersAgreeOnDamagedExamples) {
  google::protobuf::LogSilencer quiet;  // libprotobuf logs invalid UTF-8 in keys
  rold::shards::EpisodeEncoder enc;
  Episode e;
  std::vector<std::string> seeds;
  for (uint64_t id = 0; id < 4; ++id) {
    rold::shards::SyntheticOptions o = beta_options();
    o.views = 2;
    o.images = true;
    o.image_bytes = 6;
    rold::shards::make_synthetic_episode(id, o, &e);
    enc.encode(e, &seeds.emplace_back());
  }
  seeds.push_back(example_of(
      {entry("a", Wire().len(2, Wire().f32(1, 1.0f).s).s), entry("b", Wire().len(3, Wire().field_varint(1, 3).s).s)}));
  std::mt19937_64 rng(7);
  int both = 0, only_ref = 0, only_ours = 0;
  ExampleView view;
  for (int round = 0; round < 6000; ++round) {
    std::string s = seeds[rng() % seeds.size()];
    const int edits = 1 + static_cast<int>(rng() % 3);
    for (int k = 0; k < edits && !s.empty(); ++k) {
      const size_t at = rng() % s.size();
      switch (rng() % 4) {
        case 0:
          s[at] = static_cast<char>(s[at] ^ (1 << (rng() % 8)));
          break;
        case 1:
          s[at] = static_cast<char>(rng());
          break;
        case 2:
          s.resize(at);
          break;
        default:
          s.erase(at, 1 + rng() % 4);
          break;
      }
    }
    tensorflow::Example ref;
    const bool ref_ok = ref.ParseFromString(s);
    const rold::Status ours_status = rold::shards::parse_example(s, &view);
    const bool ours_ok = ours_status.ok();
    if (ref_ok && ours_ok) {
      ++both;
      ASSERT_TRUE(same_content(view, ref)) << "round " << round;
    } else if (ref_ok) {
      // Known: rold is stricter than protobuf on a known field with an unexpected wire type
      // (protobuf keeps it as an unknown field) and on groups. Shown, not failed.
      if (++only_ref <= 3) std::printf("only libprotobuf accepts (rold: %s)\n", ours_status.to_string().c_str());
    } else if (ours_ok) {
      ++only_ours;
    }
  }
  std::printf("damaged Examples: %d accepted by both, %d only by libprotobuf, %d only by rold\n", both, only_ref,
              only_ours);
  EXPECT_GT(both, 100);
}

}  // namespace
