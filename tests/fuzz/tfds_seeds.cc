#include "tfds_seeds.h"

#include <unistd.h>

#include <cstdint>
#include <filesystem>

#include "ingest/tfds_example.h"
#include "rold/ingest/tfds.h"
#include "rold/shards/file_io.h"
#include "rold/sim/tfds_writer.h"

namespace rold::fuzz {
namespace {

using sim::TfdsLeaf;
using L = TfdsLeaf::Type;

// The leaves of both OXE schema families (formats.md 4.1): the "Google-converted" one with
// dict actions and the instruction in the observation, and the flat one with a 7-D action
// vector, two cameras and the instruction beside the observation.
std::vector<TfdsLeaf> dict_family() {
  return {
      {"steps/action/world_vector", L::kTensor, "float32", {3}, "none", "Delta change in XYZ"},
      {"steps/action/rotation_delta", L::kTensor, "float32", {3}, "none", ""},
      {"steps/action/gripper_closedness_action", L::kTensor, "float32", {1}, "none", ""},
      {"steps/action/terminate_episode", L::kTensor, "int32", {3}, "none", ""},
      {"steps/observation/image", L::kImage, "uint8", {4, 4, 3}, "", ""},
      {"steps/observation/natural_language_instruction", L::kTensor, "string", {}, "none", ""},
      {"steps/observation/state", L::kTensor, "float64", {2}, "none", ""},
      {"steps/observation/gripper_closed", L::kTensor, "float32", {1}, "zlib", ""},
      {"steps/is_first", L::kTensor, "bool", {}, "none", ""},
      {"steps/reward", L::kScalar, "float32", {}, "none", ""},
      {"episode_id", L::kTensor, "string", {}, "none", ""},
  };
}

std::vector<TfdsLeaf> flat_family() {
  return {
      {"steps/action", L::kTensor, "float32", {7}, "none", ""},
      {"steps/observation/image", L::kImage, "uint8", {8, 8, 3}, "jpeg", ""},
      {"steps/observation/wrist_image", L::kImage, "uint8", {8, 8, 3}, "png", ""},
      {"steps/observation/joint_state", L::kTensor, "float64", {7}, "none", ""},
      {"steps/language_instruction", L::kText, "string", {}, "", ""},
      {"steps/language_embedding", L::kTensor, "float32", {4}, "none", ""},
      {"steps/is_terminal", L::kTensor, "bool", {}, "none", ""},
      {"episode_metadata/file_path", L::kText, "string", {}, "", ""},
  };
}

// features.json as TfdsWriter writes it (the same code the simulator's corpus uses).
std::string features_json_of(const std::vector<TfdsLeaf>& leaves, int n) {
  namespace fs = std::filesystem;
  const fs::path dir =
      fs::temp_directory_path() / ("rold-fuzz-seeds-" + std::to_string(::getpid()) + "-" + std::to_string(n));
  std::string text;
  auto w = sim::TfdsWriter::create(dir.string(), "seed", "1.0.0", leaves);
  if (w.ok() && (*w)->finish().ok())
    if (auto t = shards::read_file((dir / "features.json").string()); t.ok()) text = *std::move(t);
  std::error_code ec;
  fs::remove_all(dir, ec);
  return text;
}

// One episode of the dict family, `steps` long; images are short byte strings with the
// JPEG magic (the decoder keeps image bytes as they are).
std::string dict_episode(int steps) {
  testing::EpisodeExample ex(dict_family());
  for (int t = 0; t < steps; ++t) {
    for (int d = 0; d < 3; ++d) {
      ex.floats("steps/action/world_vector").push_back(0.01f * static_cast<float>(t + d));
      ex.floats("steps/action/rotation_delta").push_back(-0.001f * static_cast<float>(t * d));
      ex.int64s("steps/action/terminate_episode").push_back(t == steps - 1 && d == 0);
    }
    ex.floats("steps/action/gripper_closedness_action").push_back(t >= 2 ? 1.f : -1.f);
    ex.floats("steps/observation/state").push_back(static_cast<float>(t));
    ex.floats("steps/observation/state").push_back(0.5f);
    ex.floats("steps/reward").push_back(t == steps - 1);
    ex.int64s("steps/is_first").push_back(t == 0);
    ex.bytes("steps/observation/image").push_back(std::string("\xff\xd8\xff\xe0", 4) + std::to_string(t));
    ex.bytes("steps/observation/natural_language_instruction").push_back("pick block " + std::to_string(t % 2));
    float g = t >= 2 ? 1.f : 0.f;
    ex.bytes("steps/observation/gripper_closed")
        .push_back(testing::zlib_compress(std::string(reinterpret_cast<const char*>(&g), 4)));
  }
  ex.bytes("episode_id").push_back("episode-" + std::to_string(steps));
  return ex.serialize();
}

}  // namespace

std::vector<std::string> features_json_seeds() {
  std::vector<std::string> seeds = {features_json_of(dict_family(), 0), features_json_of(flat_family(), 1)};
  // Forms TfdsWriter does not write: integer dimensions, a ClassLabel, a bytes-encoded
  // tensor, nested dicts, a Scalar without shape, an empty FeaturesDict beside the steps.
  seeds.push_back(R"({"pythonClassName": "tensorflow_datasets.core.features.features_dict.FeaturesDict",
 "featuresDict": {"features": {
  "steps": {"pythonClassName": "tensorflow_datasets.core.features.dataset_feature.Dataset",
   "sequence": {"feature": {"featuresDict": {"features": {
     "action": {"tensor": {"shape": {"dimensions": [2, 3]}, "dtype": "float32", "encoding": "none"}},
     "label": {"classLabel": {"numClasses": "4"}},
     "depth": {"tensor": {"shape": {"dimensions": ["2", "2"]}, "dtype": "uint16", "encoding": "bytes"}},
     "observation": {"featuresDict": {"features": {
       "pose": {"featuresDict": {"features": {"q": {"tensor": {"shape": {"dimensions": ["4"]}, "dtype": "float16"}}}}},
       "reward": {"tensor": {"shape": {}, "dtype": "float64"}}}}}}}}},
    "length": "-1"}},
  "episode_metadata": {"featuresDict": {"features": {}}}}}})");
  return seeds;
}

const ingest::FeatureSpec& tfds_episode_spec() {
  static const ingest::FeatureSpec spec = [] {
    auto r = ingest::parse_features_json(features_json_of(dict_family(), 2), "seed-features.json");
    return r.ok() ? *std::move(r) : ingest::FeatureSpec{};
  }();
  return spec;
}

std::vector<std::string> tfds_episode_seeds() {
  std::vector<std::string> seeds;
  for (int steps : {1, 2, 4}) seeds.push_back(dict_episode(steps));
  seeds.emplace_back();  // no keys: every per-step leaf empty, the episode-level id missing
  return seeds;
}

}  // namespace rold::fuzz
