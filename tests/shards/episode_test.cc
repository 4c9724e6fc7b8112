#include "rold/shards/episode.h"

#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <functional>

#include "rold/shards/crc32c.h"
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

std::string encoded(const Episode& e) {
  EpisodeEncoder enc;
  std::string payload;
  enc.encode(e, &payload);
  return payload;
}

// Adds feature f of v to b as it is, for hand-built variants of an Example.
void copy_feature(const ExampleView& v, const FeatureView& f, ExampleBuilder& b) {
  switch (f.kind) {
    case FeatureKind::kBytes: b.add_bytes(f.key, v.bytes(f)); break;
    case FeatureKind::kFloat: b.add_floats(f.key, v.floats(f)); break;
    case FeatureKind::kInt64: b.add_int64s(f.key, v.int64s(f)); break;
    case FeatureKind::kNone: break;
  }
}

// Decodes the Example b holds.
Status decode_built(ExampleBuilder& b) {
  std::string payload;
  b.serialize(&payload);
  ExampleView v;
  ROLD_RETURN_IF_ERROR(parse_example(payload, &v));
  Episode out;
  return decode_episode(v, &out);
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

// An episode without a skill encodes as before the key existed: the CRC-32C and sizes of
// these payloads were taken from the encoder at 0b413e5.
TEST(Episode, WithoutSkillBytesAndSchemaAsBefore) {
  const struct {
    uint32_t crc;
    size_t bytes;
  } before[] = {{0xd3989028u, 1055}, {0x2eea013eu, 2472}, {0x7c8aa657u, 2268}, {0x6c1e3769u, 2066}};
  EpisodeEncoder enc;
  std::string payload;
  for (uint64_t id = 0; id < 4; ++id) {
    Episode e = synthetic(id);
    ASSERT_TRUE(e.skill.empty());
    enc.encode(e, &payload);
    EXPECT_EQ(crc32c(payload), before[id].crc) << id;
    EXPECT_EQ(payload.size(), before[id].bytes) << id;
    for (const KeySpec& k : episode_schema(e)) EXPECT_NE(k.key, keys::kSkill);
    Episode out;
    out.skill = "stale";  // a reused buffer: an absent key reads as ""
    ASSERT_TRUE(round_trip(e, &out).ok());
    EXPECT_EQ(out.skill, "");
  }
}

TEST(Episode, SkillRoundTripsAndIsInTheSchema) {
  Episode in = synthetic(4);
  in.skill = "open_drawer";
  Episode out;
  ASSERT_TRUE(round_trip(in, &out).ok());
  EXPECT_EQ(out.skill, "open_drawer");
  const Schema s = episode_schema(in);
  EXPECT_EQ(episode_schema(out), s);
  auto k = std::find_if(s.begin(), s.end(), [](const KeySpec& x) { return x.key == keys::kSkill; });
  ASSERT_NE(k, s.end());
  EXPECT_EQ(*k, (KeySpec{std::string(keys::kSkill), "string", FeatureKind::kBytes, {}, false}));
  EXPECT_EQ(describe_episode(out)["episode_metadata"]["skill"], "open_drawer");
  // Only the skill is read, as decode_episode reads it.
  const std::string payload = encoded(in);
  ExampleView v;
  ASSERT_TRUE(parse_example(payload, &v).ok());
  std::string skill;
  ASSERT_TRUE(decode_episode_skill(v, &skill).ok());
  EXPECT_EQ(skill, "open_drawer");
}

// A skill that is not one string is a DataError naming the key, like the other metadata.
TEST(Episode, SkillThatIsNotOneStringNamesTheKey) {
  Episode good = synthetic(2);
  const std::vector<std::string> two = {"lift", "push"};
  const std::vector<float> number = {1.0f};
  struct Case {
    std::function<void(ExampleBuilder&)> add;
    std::string expect_text;
  };
  std::vector<Case> cases = {
      {[&](ExampleBuilder& b) { b.add_bytes(keys::kSkill, two); }, "holds 2 values, expected 1 (one value per episode)"},
      {[&](ExampleBuilder& b) { b.add_floats(keys::kSkill, number); }, "stored as float_list, expected bytes_list"},
  };
  for (const Case& c : cases) {
    const std::string payload = encoded(good);
    ExampleView v;
    ASSERT_TRUE(parse_example(payload, &v).ok());
    ExampleBuilder b;
    for (const FeatureView& f : v.features()) {
      copy_feature(v, f, b);
    }
    c.add(b);
    Status s = decode_built(b);
    ASSERT_FALSE(s.ok()) << c.expect_text;
    EXPECT_EQ(s.code(), StatusCode::kDataError);
    EXPECT_EQ(s.key(), keys::kSkill) << s.to_string();
    EXPECT_NE(s.message().find(c.expect_text), std::string::npos) << s.to_string();
  }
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
    const std::string payload = encoded(good);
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
      copy_feature(v, f, b);
    }
    Status s = decode_built(b);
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

// A subset's schema lists the skill when any episode has one; an episode without fits it.
TEST(Schema, SkillIsOptionalPerEpisode) {
  Episode with = synthetic(0);
  with.skill = "lift";
  const Schema plain = episode_schema(synthetic(0)), skilled = episode_schema(with);
  EXPECT_EQ(schema_difference(skilled, plain), "");
  EXPECT_EQ(schema_difference(plain, skilled), "key 'episode_metadata/skill' is not in the schema");
  Schema grown = plain;
  add_optional_keys(skilled, &grown);
  EXPECT_EQ(grown, skilled);
  add_optional_keys(plain, &grown);
  EXPECT_EQ(grown, skilled);
}

// A policy that reads every view sees them in the schema's key order, whatever order the
// episode lists them in; a view with only images stored is not one of them.
TEST(Schema, FeatureViewsAreInKeyOrder) {
  Episode e = synthetic(0);
  const int64_t T = e.num_steps;
  e.views = {{"wrist", {}, 2, std::vector<uint16_t>(size_t(T) * 2, 0)},
             {"agentview", {}, 2, std::vector<uint16_t>(size_t(T) * 2, 0)},
             {"side", std::vector<std::string>(size_t(T), "jpeg"), 0, {}}};
  EXPECT_EQ(feature_views(episode_schema(e)), (std::vector<std::string>{"agentview", "wrist"}));
  e.views.clear();
  EXPECT_TRUE(feature_views(episode_schema(e)).empty());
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
