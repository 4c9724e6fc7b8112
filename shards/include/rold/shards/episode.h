// The episode as rold stores it: one tf.train.Example per episode with RLDS-style
// flattened keys (FORMAT.md, "Episode keys"), and the per-subset schema derived from it.
#pragma once

#include <cstdint>
#include <string>
#include <string_view>
#include <vector>

#include <nlohmann/json.hpp>

#include "rold/shards/example.h"
#include "rold/shards/status.h"

namespace rold::shards {

// One camera view: encoded images and/or frozen-encoder features, one per step.
struct EpisodeView {
  std::string name;                 // [a-z0-9_]+, e.g. "image", "wrist_image"
  std::vector<std::string> jpeg;    // T encoded images, or empty when not kept
  int feature_dim = 0;              // F, 0 when no features
  std::vector<uint16_t> feature;    // T x F IEEE float16 bits, row-major
};

struct Episode {
  // episode_metadata/*
  std::string subset;
  std::string source_file;
  int64_t source_episode_index = 0;
  std::string embodiment;
  // The task family or skill ("lift", "pick"), "" when unknown; stored only when non-empty,
  // so episodes without one encode as before.
  std::string skill;

  int64_t num_steps = 0;  // T
  int action_dim = 7;     // A (7 for the unified action)
  std::vector<float> action;          // T x A
  std::vector<uint8_t> action_mask;   // T x A, 1 where the dimension is real
  int state_dim = 0;                  // S, 0 when absent
  std::vector<float> state;           // T x S
  std::vector<float> reward;          // T, or empty
  std::vector<std::string> language_instruction;  // T (RLDS repeats it per step), or empty
  int language_embedding_dim = 0;     // E, 0 when absent
  std::vector<float> language_embedding;          // T x E
  std::vector<EpisodeView> views;

  // Checks internal consistency (sizes against T and the dims, view names); the error
  // names the offending key.
  Status validate() const;
};

// Key names, shared by writer, reader and tools.
namespace keys {
inline constexpr std::string_view kSubset = "episode_metadata/subset";
inline constexpr std::string_view kSourceFile = "episode_metadata/source_file";
inline constexpr std::string_view kSourceEpisodeIndex = "episode_metadata/source_episode_index";
inline constexpr std::string_view kEmbodiment = "episode_metadata/embodiment";
inline constexpr std::string_view kSkill = "episode_metadata/skill";  // optional
inline constexpr std::string_view kNumSteps = "episode_metadata/num_steps";
inline constexpr std::string_view kIsFirst = "steps/is_first";
inline constexpr std::string_view kIsLast = "steps/is_last";
inline constexpr std::string_view kIsTerminal = "steps/is_terminal";
inline constexpr std::string_view kAction = "steps/action";
inline constexpr std::string_view kActionMask = "steps/action_mask";
inline constexpr std::string_view kState = "steps/observation/state";
inline constexpr std::string_view kReward = "steps/reward";
inline constexpr std::string_view kLanguageInstruction = "steps/language_instruction";
inline constexpr std::string_view kLanguageEmbedding = "steps/language_embedding";
std::string view_jpeg(std::string_view view);     // steps/observation/<view>/jpeg
std::string view_feature(std::string_view view);  // steps/observation/<view>/feature
// The inverse: "steps/observation/<view>/feature" -> "<view>", "" for any other key.
std::string feature_key_view(std::string_view key);
}  // namespace keys

// One key of a subset's schema: how it is stored and its per-step (or per-episode) shape.
struct KeySpec {
  std::string key;
  std::string dtype;         // float32, int64, bool, string, jpeg, float16
  FeatureKind kind;          // the tf.train.Feature list it is stored in
  std::vector<int64_t> shape;  // per step for steps/*, per episode for episode_metadata/*
  bool per_step = true;
  bool operator==(const KeySpec&) const = default;
};
using Schema = std::vector<KeySpec>;  // sorted by key

Schema episode_schema(const Episode& e);
nlohmann::json schema_to_json(const Schema& s);
Result<Schema> schema_from_json(const nlohmann::json& j);
// Describes how episode schema b differs from subset schema a (first difference), or "" when
// it fits. The optional per-episode key episode_metadata/skill of a may be absent from b:
// a subset's schema lists the skill when any of its episodes has one.
std::string schema_difference(const Schema& a, const Schema& b);
// Adds to the subset schema *a the optional per-episode keys of b that it lacks (the rule
// above; the writer grows a subset's schema with it).
void add_optional_keys(const Schema& b, Schema* a);
// The views whose features a schema stores (a per-step feature key of shape [F], F > 0), in
// its key order: the order of the image tokens of a policy that reads every view (the window
// sampler's data.all_views, and evaluation's and diagnosis's view "all").
std::vector<std::string> feature_views(const Schema& s);

// Serializes episodes as tf.train.Examples; keeps its scratch buffers between calls.
class EpisodeEncoder {
 public:
  // Replaces *out with the Example of e, which must validate().
  void encode(const Episode& e, std::string* out);

 private:
  ExampleBuilder builder_;
  std::vector<int64_t> first_, last_, mask_, scalars_;
  std::vector<std::string_view> strings_, blobs_;
  std::vector<std::string> view_keys_;
};

// Decodes a parsed Example into *e (reusing its buffers). Errors are DataError naming the key.
Status decode_episode(const ExampleView& ex, Episode* e);
// Reads only episode_metadata/skill ("" when absent), checked as decode_episode checks it:
// for a label per episode without decoding its arrays.
Status decode_episode_skill(const ExampleView& ex, std::string* skill);

// A JSON description of e: metadata, and every array as dtype, shape, min/max/mean and
// its first `preview` values (images as count and byte sizes).
nlohmann::json describe_episode(const Episode& e, int preview = 8);

// IEEE binary16 conversions (round to nearest even), for features.
uint16_t float_to_half(float f);
float half_to_float(uint16_t h);

}  // namespace rold::shards
