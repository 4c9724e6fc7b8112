// The subset registry (configs/oxe.yaml, configs/robomimic.yaml; docs/registry.md): one
// entry per subset declaring its feature keys, the mapping of its action into the unified
// 7-D action, its gripper convention, camera views, instruction key, include/exclude with
// a reason, and the thresholds of its quality checks. Typos and mappings that do not fit
// the data are errors naming the subset and the key.
#pragma once

#include <cstdint>
#include <string>
#include <vector>

#include "rold/ingest/tfds.h"
#include "rold/normalize/action.h"
#include "rold/shards/status.h"

namespace rold::ingest {

struct QualityChecks {
  int64_t min_steps = 1;                 // shorter episodes are dropped (the horizon)
  double max_position_jump = 0;          // |a_{t+1} - a_t| in dx/dy/dz beyond this: erratic (0 = off)
  double max_rotation_jump = 0;          // the same for droll/dpitch/dyaw (0 = off)
  double max_gripper_violation_share = 0.0;  // share of raw gripper values breaking the convention
  double max_bad_episode_share = 0.5;    // subset excluded when more of its episodes are bad
  double max_clipped_share = 0.2;        // subset excluded when a dimension clips more than this
};

struct ViewSpec {
  std::string name;  // output view name, [a-z0-9_]+
  std::string key;   // source key, relative to the step ("observation/image")
};

struct SubsetConfig {
  std::string name;         // output subset name
  std::string dataset;      // source directory name under --input (default: name)
  std::string format = "tfds";  // "tfds" or "robomimic"
  std::string embodiment;
  bool include = true;
  std::string exclude_kind;     // navigation, bimanual, ambiguous_action, erratic, other
  std::string exclude_reason;
  bool downstream = false;      // keep the original action distribution (robomimic)

  std::vector<std::string> action_keys;  // concatenated in order into the source action
  normalize::ActionMapping mapping;
  std::vector<ViewSpec> views;
  std::string canonical_view;
  std::string instruction_key;           // "" = none
  std::string instruction;               // a fixed instruction when the data has none
  std::string language_embedding_key;    // the source's own embedding, "" = none
  std::vector<std::string> state_keys;   // concatenated proprioceptive state
  QualityChecks checks;
};

struct RegistryDefaults {
  int image_size = 224;
  int jpeg_quality = 90;
  bool keep_jpeg = true;
  std::string image_encoder = "builtin";  // builtin, builtin:SEED, onnx:PATH, none
  std::string text_encoder = "hashed";    // hashed, hashed:DIM, table:PATH, source
  double low_quantile = 0.01, high_quantile = 0.99;
  QualityChecks checks;
};

struct Registry {
  std::string path;
  RegistryDefaults defaults;
  std::vector<SubsetConfig> subsets;  // sorted by name
  const SubsetConfig* find(const std::string& name) const;
};

Result<Registry> load_registry(const std::string& path);
Result<Registry> parse_registry(const std::string& text, const std::string& path);

// The leaf path of a step-relative key in a TFDS spec ("observation/image" ->
// "steps/observation/image").
std::string step_key(const FeatureSpec& spec, const std::string& key);

// What a subset's declaration resolves to in one dataset's features.
struct ResolvedSubset {
  std::vector<const FeatureLeaf*> action;  // in the declared order
  int source_action_dim = 0;
  std::vector<const FeatureLeaf*> views;   // parallel to SubsetConfig::views
  const FeatureLeaf* instruction = nullptr;
  const FeatureLeaf* language_embedding = nullptr;
  std::vector<const FeatureLeaf*> state;
  int state_dim = 0;
};

// Checks a subset's declaration against a dataset's features.json: every key exists with
// a usable type and shape, and the action mapping fits the source action dimension.
// Errors name the subset and the key.
Result<ResolvedSubset> resolve_subset(const SubsetConfig& config, const FeatureSpec& spec);

}  // namespace rold::ingest
