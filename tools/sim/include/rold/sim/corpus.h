// The synthetic Open-X-style corpus: 24 kept subsets plus 3 that ingest must exclude, each
// written as a TFDS directory (<out>/<name>/<version>/) with the heterogeneity of real OXE
// data (action dict vs flat tensor, instruction at the step vs in the observation, key
// names, units, scales, gripper conventions, camera sets and sizes, control rates, a few
// sensor-glitch outliers and defective episodes). The registry that declares them for
// `rold ingest` is generated from the same table (configs/sim-oxe24.yaml).
#pragma once

#include <cstdint>
#include <string>
#include <vector>

#include "rold/sim/env.h"

namespace rold::sim {

struct ViewSpec {
  std::string key;            // observation/<key>
  CameraMount mount;
  int height, width;
};

struct StateSpec {
  std::string key;                  // observation/<key>
  std::vector<std::string> fields;  // Observation::low_dim names, or "ee_matrix" (4x4, 16)
};

struct ActionKeySpec {
  std::string key;   // "action" (flat) or "action/<name>" (dict)
  int length;        // values taken from the codec's action vector, in order
  std::string dtype = "float32";  // or "bool" (values > 0.5 -> true)
};

struct SubsetSpec {
  std::string name;
  std::string imitates;             // the real OXE data set whose conventions it copies
  std::string embodiment;
  std::vector<TaskFamily> tasks;
  double hz = 10;
  ActionSpec action;
  std::vector<ActionKeySpec> action_keys;  // how the action vector is stored
  bool eef_delta_keys = false;      // joint-velocity robots: also store the realized EEF delta
                                    // as action/world_vector + action/rotation_delta
  bool terminate_key = false;       // action/terminate_episode (float, 1 on the last step)
  bool instruction_in_observation = false;  // family 1: observation/natural_language_instruction
  bool language_embedding = false;  // a 512-D instruction embedding beside the text
  std::vector<ViewSpec> views;
  std::vector<StateSpec> state;
  std::string image_format = "jpeg";
  bool include = true;
  std::string exclude_kind, exclude_reason;
  bool glitches = false;            // a few steps with sensor-glitch outliers in the action
  enum class Defect { kNone, kNaN, kTooShort } defect = Defect::kNone;
};

// The 27 subsets (24 kept, 3 to exclude), in a fixed order.
const std::vector<SubsetSpec>& corpus_subsets();

struct PresetSpec {
  std::string name;
  int episodes = 2;             // per kept subset
  int excluded_episodes = 1;    // per excluded subset
  bool defects = false;         // add the defective episodes
};
Result<PresetSpec> find_preset(const std::string& name);  // tiny, default, oxe24, full

struct GenerateOptions {
  std::string output;
  PresetSpec preset;
  int episodes_override = 0;    // >0: episodes per kept subset
  uint64_t seed = 0;
  int workers = 2;
  std::vector<std::string> only;  // subset names (empty: all)
  bool progress = true;
};

struct SubsetReport {
  std::string name;
  bool include = true;
  int episodes = 0, steps = 0, successes = 0;
  std::vector<std::string> defects;  // "episode 7: nan", ...
  int glitch_steps = 0;
  uint64_t bytes = 0;
};
struct GenerateReport {
  std::vector<SubsetReport> subsets;
  double seconds = 0;
  long frames = 0, control_steps = 0, physics_steps = 0;
};

// Writes every subset under options.output, plus <output>/sim_corpus.json (what was
// generated, where the defects are) and <output>/registry.yaml (= configs/sim-oxe24.yaml).
Result<GenerateReport> generate_corpus(const GenerateOptions& options);

// The registry (YAML, configs/oxe.yaml format) declaring every subset for `rold ingest`.
std::string corpus_registry_yaml();

// Deterministic 512-D instruction embedding (hashed character trigrams, L2-normalized):
// stands in for the sources' Universal-Sentence-Encoder embeddings.
std::vector<float> instruction_embedding(const std::string& text);

}  // namespace rold::sim
