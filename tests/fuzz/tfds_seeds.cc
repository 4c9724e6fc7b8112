#include "tfds_seeds.h"

#include <unistd.h>
#include <zlib.h>

#include <cstdint>
#include <filesystem>

#include "rold/ingest/tfds.h"
#include "rold/shards/example.h"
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

std::string zlib_of(const std::string& raw) {
  uLongf len = compressBound(static_cast<uLong>(raw.size()));
  std::string out(len, '\0');
  compress(reinterpret_cast<Bytef*>(out.data()), &len, reinterpret_cast<const Bytef*>(raw.data()),
           static_cast<uLong>(raw.size()));
  out.resize(len);
  return out;
}

// One episode of the dict family, `steps` long; images are short byte strings with the
// JPEG magic (the decoder keeps image bytes as they are).
std::string dict_episode(int steps) {
  std::vector<float> wv, rd, gr, state, reward;
  std::vector<int64_t> term, first;
  std::vector<std::string> images, instr, zl;
  for (int t = 0; t < steps; ++t) {
    for (int d = 0; d < 3; ++d) {
      wv.push_back(0.01f * static_cast<float>(t + d));
      rd.push_back(-0.001f * static_cast<float>(t * d));
      term.push_back(t == steps - 1 && d == 0);
    }
    gr.push_back(t >= 2 ? 1.f : -1.f);
    state.push_back(static_cast<float>(t));
    state.push_back(0.5f);
    reward.push_back(t == steps - 1);
    first.push_back(t == 0);
    images.push_back(std::string("\xff\xd8\xff\xe0", 4) + std::to_string(t));
    instr.push_back("pick block " + std::to_string(t % 2));
    float g = t >= 2 ? 1.f : 0.f;
    zl.push_back(zlib_of(std::string(reinterpret_cast<const char*>(&g), 4)));
  }
  std::vector<std::string> id = {"episode-" + std::to_string(steps)};
  shards::ExampleBuilder b;
  b.add_floats("steps/action/world_vector", wv);
  b.add_floats("steps/action/rotation_delta", rd);
  b.add_floats("steps/action/gripper_closedness_action", gr);
  b.add_int64s("steps/action/terminate_episode", term);
  b.add_bytes("steps/observation/image", images);
  b.add_bytes("steps/observation/natural_language_instruction", instr);
  b.add_floats("steps/observation/state", state);
  b.add_bytes("steps/observation/gripper_closed", zl);
  b.add_int64s("steps/is_first", first);
  b.add_floats("steps/reward", reward);
  b.add_bytes("episode_id", id);
  std::string out;
  b.serialize(&out);
  return out;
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
