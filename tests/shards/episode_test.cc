#include "rold/shards/episode.h"

#include <gtest/gtest.h>

#include <cmath>

#include "rold/shards/synthetic.h"
#include "testing.h"

namespace rold::shards {
namespace {

Episode synthetic(uint64_t id) {
  Episode e;
  make_synthetic_episode(id, testing::small_options("sub"), &e);
  return e;
}

Status round_trip(const Episode& in, Episode* out) {
  EpisodeEncoder enc;
  std::string payload;
  enc.encode(in, &payload);
  ExampleView v;
  ROLD_RETURN_IF_ERROR(parse_example(payload, &v));
  return decode_episode(v, out);
}

TEST(Episode, RoundTripIsExact) {
  Episode out;
  for (uint64_t id = 0; id < 30; ++id) {
    Episode in = synthetic(id);
    ASSERT_TRUE(in.validate().ok());
    ASSERT_TRUE(round_trip(in, &out).ok());
    ASSERT_TRUE(check_synthetic_episode(out, testing::small_options("sub")).ok()) << id;
    EXPECT_EQ(episode_schema(out), episode_schema(in));
  }
}

TEST(Episode, DecodeReusesBuffersAcrossDifferentShapes) {
  Episode out;
  Episode many = synthetic(3);
  Episode few = synthetic(3);
  few.views.resize(1);
  few.state_dim = 0;
  few.state.clear();
  few.language_instruction.clear();
  ASSERT_TRUE(round_trip(many, &out).ok());
  ASSERT_TRUE(round_trip(few, &out).ok());
  EXPECT_EQ(out.views.size(), 1u);
  EXPECT_EQ(out.state_dim, 0);
  EXPECT_TRUE(out.language_instruction.empty());
  EXPECT_EQ(episode_schema(out), episode_schema(few));
}

TEST(Episode, EncodingIsDeterministic) {
  EpisodeEncoder a, b;
  std::string x, y;
  a.encode(synthetic(5), &x);
  b.encode(synthetic(5), &y);
  EXPECT_EQ(x, y);
}

TEST(Episode, ValidateNamesTheKey) {
  struct Case {
    std::function<void(Episode&)> damage;
    std::string key;
  };
  std::vector<Case> cases = {
      {[](Episode& e) { e.action.pop_back(); }, "steps/action"},
      {[](Episode& e) { e.action_mask.push_back(1); }, "steps/action_mask"},
      {[](Episode& e) { e.state.pop_back(); }, "steps/observation/state"},
      {[](Episode& e) { e.reward.push_back(0); }, "steps/reward"},
      {[](Episode& e) { e.language_instruction.pop_back(); }, "steps/language_instruction"},
      {[](Episode& e) { e.language_embedding.pop_back(); }, "steps/language_embedding"},
      {[](Episode& e) { e.views[0].jpeg.pop_back(); }, "steps/observation/image/jpeg"},
      {[](Episode& e) { e.views[1].feature.pop_back(); }, "steps/observation/wrist_image/feature"},
      {[](Episode& e) { e.views[1].name = "Bad Name"; }, "steps/observation/Bad Name"},
      {[](Episode& e) { e.views[1].name = "image"; }, "steps/observation/image"},
      {[](Episode& e) { e.subset = "../escape"; }, "episode_metadata/subset"},
      {[](Episode& e) { e.num_steps = 0; }, "episode_metadata/num_steps"},
  };
  for (const Case& c : cases) {
    Episode e = synthetic(1);
    c.damage(e);
    Status s = e.validate();
    ASSERT_FALSE(s.ok()) << c.key;
    EXPECT_EQ(s.code(), StatusCode::kDataError);
    EXPECT_EQ(s.key(), c.key) << s.to_string();
  }
}

// Hand-built Examples that break one rule each; the error names the key.
TEST(Episode, DecodeErrorsNameTheKey) {
  Episode good = synthetic(2);
  const int64_t T = good.num_steps;
  struct Case {
    std::string drop;         // key to leave out
    std::string replace;      // key to replace with a wrong value
    std::string expect_key;
    std::string expect_text;
  };
  std::vector<Case> cases = {
      {"steps/action", "", "steps/action", "required key is missing"},
      {"episode_metadata/num_steps", "", "episode_metadata/num_steps", "required key is missing"},
      {"", "steps/action", "steps/action", "not a multiple of the " + std::to_string(T) + " steps"},
      {"", "steps/is_first", "steps/is_first", "stored as float_list, expected int64_list"},
      {"", "steps/observation/image/jpeg", "steps/observation/image/jpeg", "expected " + std::to_string(T) + " (one per step)"},
  };
  for (const Case& c : cases) {
    EpisodeEncoder enc;
    std::string payload;
    enc.encode(good, &payload);
    ExampleView v;
    ASSERT_TRUE(parse_example(payload, &v).ok());
    // Rebuild the Example without / with a damaged key.
    ExampleBuilder b;
    std::vector<float> odd(static_cast<size_t>(T * 7 + 1), 1.0f);
    std::vector<std::string> one_image = {"img"};
    std::vector<std::vector<float>> keep_f;
    for (const FeatureView& f : v.features()) {
      if (f.key == c.drop) continue;
      if (f.key == c.replace) {
        if (c.replace == "steps/observation/image/jpeg") b.add_bytes(f.key, one_image);
        else b.add_floats(f.key, odd);
        continue;
      }
      switch (f.kind) {
        case FeatureKind::kBytes: b.add_bytes(f.key, v.bytes(f)); break;
        case FeatureKind::kFloat: b.add_floats(f.key, v.floats(f)); break;
        case FeatureKind::kInt64: b.add_int64s(f.key, v.int64s(f)); break;
        case FeatureKind::kNone: break;
      }
    }
    std::string bad;
    b.serialize(&bad);
    ExampleView bv;
    ASSERT_TRUE(parse_example(bad, &bv).ok());
    Episode out;
    Status s = decode_episode(bv, &out);
    ASSERT_FALSE(s.ok()) << c.expect_key;
    EXPECT_EQ(s.code(), StatusCode::kDataError);
    EXPECT_EQ(s.key(), c.expect_key) << s.to_string();
    EXPECT_NE(s.message().find(c.expect_text), std::string::npos) << s.to_string();
  }
}

TEST(Schema, JsonRoundTripAndDifferences) {
  Schema s = episode_schema(synthetic(0));
  auto back = schema_from_json(schema_to_json(s));
  ASSERT_TRUE(back.ok());
  EXPECT_EQ(*back, s);
  EXPECT_EQ(schema_difference(s, s), "");
  Episode other = synthetic(0);
  other.state_dim = 4;
  other.state.assign(other.num_steps * 4, 0.0f);
  EXPECT_EQ(schema_difference(s, episode_schema(other)), "key 'steps/observation/state' has shape [4], the schema says [3]");
  other = synthetic(0);
  other.reward.clear();
  EXPECT_EQ(schema_difference(s, episode_schema(other)), "key 'steps/reward' is missing");
  EXPECT_FALSE(schema_from_json(nlohmann::json::parse(R"([{"key":"k"}])")).ok());
}

TEST(Half, EveryHalfRoundTripsThroughFloat) {
  for (uint32_t h = 0; h < 65536; ++h) {
    float f = half_to_float(static_cast<uint16_t>(h));
    if (std::isnan(f)) {
      EXPECT_TRUE(std::isnan(half_to_float(float_to_half(f))));
      continue;
    }
    ASSERT_EQ(float_to_half(f), h) << h;
  }
}

TEST(Half, RoundsToNearestEven) {
  EXPECT_EQ(half_to_float(float_to_half(1.0f)), 1.0f);
  EXPECT_EQ(float_to_half(65504.0f), 0x7bff);      // largest half
  EXPECT_EQ(float_to_half(65520.0f), 0x7c00);      // rounds up to inf
  EXPECT_EQ(float_to_half(1.0f + 1.0f / 2048), 0x3c00);  // tie -> even (down)
  EXPECT_EQ(float_to_half(1.0f + 3.0f / 2048), 0x3c02);  // tie -> even (up)
  EXPECT_EQ(float_to_half(5.96046448e-8f), 0x0001);      // smallest subnormal
  EXPECT_EQ(float_to_half(2.98e-8f), 0x0000);            // below half of it
  EXPECT_EQ(float_to_half(-0.0f), 0x8000);
}

TEST(Describe, SummarizesArrays) {
  Episode e = synthetic(4);
  nlohmann::json j = describe_episode(e, 3);
  EXPECT_EQ(j["episode_metadata"]["source_episode_index"], 4);
  EXPECT_EQ(j["steps"]["action"]["shape"], nlohmann::json::array({e.num_steps, 7}));
  EXPECT_EQ(j["steps"]["action"]["first"].size(), 3u);
  EXPECT_EQ(j["steps"]["observation/image/jpeg"]["count"], e.num_steps);
  EXPECT_EQ(j["steps"]["language_instruction"][0]["steps"], e.num_steps);
}

}  // namespace
}  // namespace rold::shards
