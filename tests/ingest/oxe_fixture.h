// Small OXE-style TFDS datasets written by code with TfdsWriter, in both schema families,
// whose values encode their own position (episode e, step t, dimension d) so that every
// read-back can be checked by arithmetic.
#pragma once

#include <unistd.h>

#include <cmath>
#include <filesystem>
#include <functional>
#include <string>
#include <vector>

#include <opencv2/core.hpp>
#include <opencv2/imgcodecs.hpp>

#include "ingest/tfds_example.h"
#include "rold/sim/tfds_writer.h"

namespace rold::testing {

inline std::string fresh_dir(const std::string& name) {
  auto d = std::filesystem::temp_directory_path() / ("rold_ingest_" + name + "_" + std::to_string(::getpid()));
  std::filesystem::remove_all(d);
  std::filesystem::create_directories(d);
  return d.string();
}

// A w x h colour image whose pixels depend on (e, t); encoded as JPEG or PNG.
inline std::string make_image(int e, int t, int h, int w, const std::string& ext = ".jpg") {
  cv::Mat img(h, w, CV_8UC3);
  for (int y = 0; y < h; ++y)
    for (int x = 0; x < w; ++x)
      img.at<cv::Vec3b>(y, x) = cv::Vec3b(static_cast<uint8_t>((x * 7 + e * 40) & 255),
                                          static_cast<uint8_t>((y * 5 + t * 9) & 255),
                                          static_cast<uint8_t>((x + y) & 255));
  std::vector<uint8_t> buf;
  cv::imencode(ext, img, buf);
  return std::string(buf.begin(), buf.end());
}

// Family 1 ("Google-converted"): action is a dict, instruction inside observation.
// world_vector = (e + 0.01 t + 0.001 d), rotation_delta = 0.001 (t + d), gripper
// closedness +1 for t >= 2 (relative: close), else -1 (open) in the first steps.
struct DictFamily {
  int image_h = 16, image_w = 24;
  std::vector<sim::TfdsLeaf> leaves() const {
    using L = sim::TfdsLeaf;
    return {
        {"steps/action/world_vector", L::Type::kTensor, "float32", {3}, "none", "Delta change in XYZ"},
        {"steps/action/rotation_delta", L::Type::kTensor, "float32", {3}, "none", "Delta rpy"},
        {"steps/action/gripper_closedness_action", L::Type::kTensor, "float32", {1}, "none", ""},
        {"steps/action/terminate_episode", L::Type::kTensor, "int32", {3}, "none", ""},
        {"steps/observation/image", L::Type::kImage, "uint8", {image_h, image_w, 3}, "", ""},
        {"steps/observation/natural_language_instruction", L::Type::kTensor, "string", {}, "none", ""},
        {"steps/observation/natural_language_embedding", L::Type::kTensor, "float32", {4}, "none", ""},
        {"steps/observation/state", L::Type::kTensor, "float64", {2}, "none", ""},
        {"steps/observation/gripper_closed", L::Type::kTensor, "float32", {1}, "zlib", ""},
        {"steps/is_first", L::Type::kTensor, "bool", {}, "none", ""},
        {"steps/is_last", L::Type::kTensor, "bool", {}, "none", ""},
        {"steps/is_terminal", L::Type::kTensor, "bool", {}, "none", ""},
        {"steps/reward", L::Type::kScalar, "float32", {}, "none", ""},
        {"episode_id", L::Type::kTensor, "string", {}, "none", ""},
    };
  }
  static float world(int e, int t, int d) { return static_cast<float>(e + 0.01 * t + 0.001 * d); }
  static float rot(int t, int d) { return static_cast<float>(0.001 * (t + d)); }
  static float grip(int t) { return t >= 2 ? 1.f : -1.f; }
  // Hook to damage an episode before it is serialized: (episode, world vector values).
  std::function<void(int, std::vector<float>*)> damage;
  // Hook to replace an episode's actions before it is serialized: (episode, world vector
  // T x 3, rotation delta T x 3, gripper closedness T).
  std::function<void(int, std::vector<float>*, std::vector<float>*, std::vector<float>*)> edit_actions;

  std::string episode(int e, int steps) const;
};

inline std::string DictFamily::episode(int e, int steps) const {
  EpisodeExample ex(leaves());
  for (int t = 0; t < steps; ++t) {
    for (int d = 0; d < 3; ++d) ex.floats("steps/action/world_vector").push_back(world(e, t, d));
    for (int d = 0; d < 3; ++d) ex.floats("steps/action/rotation_delta").push_back(rot(t, d));
    ex.floats("steps/action/gripper_closedness_action").push_back(grip(t));
    for (int d = 0; d < 3; ++d) ex.int64s("steps/action/terminate_episode").push_back(t == steps - 1 && d == 0);
    ex.bytes("steps/observation/image").push_back(make_image(e, t, image_h, image_w));
    ex.bytes("steps/observation/natural_language_instruction").push_back("pick block " + std::to_string(e % 2));
    for (int d = 0; d < 4; ++d)
      ex.floats("steps/observation/natural_language_embedding").push_back(0.5f * static_cast<float>(d));
    ex.floats("steps/observation/state").push_back(static_cast<float>(e));
    ex.floats("steps/observation/state").push_back(static_cast<float>(t));
    float g = t >= 2 ? 1.f : 0.f;
    std::string raw(reinterpret_cast<const char*>(&g), 4);
    ex.bytes("steps/observation/gripper_closed").push_back(zlib_compress(raw));
    ex.int64s("steps/is_first").push_back(t == 0);
    ex.int64s("steps/is_last").push_back(t == steps - 1);
    ex.int64s("steps/is_terminal").push_back(t == steps - 1);
    ex.floats("steps/reward").push_back(t == steps - 1 ? 1.f : 0.f);
  }
  if (damage) damage(e, &ex.floats("steps/action/world_vector"));
  if (edit_actions)
    edit_actions(e, &ex.floats("steps/action/world_vector"), &ex.floats("steps/action/rotation_delta"),
                 &ex.floats("steps/action/gripper_closedness_action"));
  ex.bytes("episode_id").push_back("episode-" + std::to_string(e));
  return ex.serialize();
}

// Family 2 ("converted externally"): flat action [x, y, z, qx, qy, qz, qw, gripper] as an
// absolute pose, step-level Text instruction and language_embedding, two views.
// Position at step t: (0.3 + 0.01 t, -0.1 + 0.002 t e, 0.2); orientation: a rotation of
// 0.05 t rad about z; gripper 1 (closed, raw high = close) for t >= 3, else 0.
struct FlatFamily {
  int image_h = 20, image_w = 30, wrist_h = 12, wrist_w = 12;
  std::vector<sim::TfdsLeaf> leaves() const {
    using L = sim::TfdsLeaf;
    return {
        {"steps/action", L::Type::kTensor, "float32", {8}, "none", "[3x pos, 4x quat xyzw, 1x gripper]"},
        {"steps/observation/image", L::Type::kImage, "uint8", {image_h, image_w, 3}, "jpeg", ""},
        {"steps/observation/wrist_image", L::Type::kImage, "uint8", {wrist_h, wrist_w, 3}, "png", ""},
        {"steps/observation/state", L::Type::kTensor, "float32", {3}, "none", ""},
        {"steps/language_instruction", L::Type::kText, "string", {}, "", ""},
        {"steps/language_embedding", L::Type::kTensor, "float32", {4}, "none", ""},
        {"steps/discount", L::Type::kScalar, "float32", {}, "none", ""},
        {"steps/reward", L::Type::kScalar, "float32", {}, "none", ""},
        {"steps/is_first", L::Type::kScalar, "bool", {}, "none", ""},
        {"steps/is_last", L::Type::kScalar, "bool", {}, "none", ""},
        {"steps/is_terminal", L::Type::kScalar, "bool", {}, "none", ""},
        {"episode_metadata/file_path", L::Type::kText, "string", {}, "", ""},
    };
  }
  static std::vector<double> pose(int e, int t) {
    double a = 0.05 * t;
    return {0.3 + 0.01 * t, -0.1 + 0.002 * t * e, 0.2, 0, 0, std::sin(a / 2), std::cos(a / 2)};
  }
  static float grip(int t) { return t >= 3 ? 1.f : 0.f; }
  std::string episode(int e, int steps) const {
    EpisodeExample ex(leaves());
    for (int t = 0; t < steps; ++t) {
      std::vector<float>& action = ex.floats("steps/action");
      for (double v : pose(e, t)) action.push_back(static_cast<float>(v));
      action.push_back(grip(t));
      ex.bytes("steps/observation/image").push_back(make_image(e, t, image_h, image_w, ".jpg"));
      ex.bytes("steps/observation/wrist_image").push_back(make_image(e, t, wrist_h, wrist_w, ".png"));
      for (int d = 0; d < 3; ++d)
        ex.floats("steps/observation/state").push_back(static_cast<float>(e * 100 + t * 10 + d));
      ex.bytes("steps/language_instruction").push_back("open the drawer");
      for (int d = 0; d < 4; ++d) ex.floats("steps/language_embedding").push_back(d == e % 4 ? 1.f : 0.f);
      ex.floats("steps/discount").push_back(1.f);
      ex.floats("steps/reward").push_back(t == steps - 1);
      ex.int64s("steps/is_first").push_back(t == 0);
      ex.int64s("steps/is_last").push_back(t == steps - 1);
      ex.int64s("steps/is_terminal").push_back(t == steps - 1);
    }
    ex.bytes("episode_metadata/file_path").push_back("/raw/episode_" + std::to_string(e) + ".npy");
    return ex.serialize();
  }
};

// The registry of the toy datasets: toy_dict (DictFamily), toy_flat (FlatFamily, two views)
// and toy_nav, which the registry excludes.
inline constexpr const char* kToyRegistry = R"(version: 1
defaults:
  image_size: 32
  jpeg_quality: 90
  checks: {min_steps: 3, max_position_jump: 5.0}
subsets:
  toy_dict:
    embodiment: toy_arm
    action:
      keys: [action/world_vector, action/rotation_delta, action/gripper_closedness_action]
      index: [0, 1, 2, 3, 4, 5, 6]
      rotation: euler
    gripper: {kind: relative, close_is_positive: true, threshold: 0.1}
    views: {image: observation/image}
    instruction: observation/natural_language_instruction
    language_embedding: observation/natural_language_embedding
    state: [observation/state]
  toy_flat:
    action:
      keys: [action]
      index: [0, 1, 2, null, null, null, 7]
      rotation: quaternion_xyzw
      rotation_offset: 3
      absolute: true
    gripper: {kind: binary, close_is_positive: true, range: [0, 1]}
    views: {front: observation/image, wrist: observation/wrist_image}
    canonical_view: front
    instruction: language_instruction
  toy_nav:
    include: false
    exclude_kind: navigation
    reason: wheeled base, no manipulation
)";

// Writes `episodes` episodes of `steps_of(e)` steps to <root>/<name>/0.1.0, `per_shard` per
// shard file (by a tiny target size and explicit rotation through the writer's option).
template <typename Family>
inline std::string write_dataset(const std::string& root, const std::string& name, const Family& fam,
                                 int episodes, const std::function<int(int)>& steps_of,
                                 uint64_t target_shard_bytes = 64u << 20) {
  std::string dir = root + "/" + name + "/0.1.0";
  sim::TfdsWriterOptions opt;
  opt.target_shard_bytes = target_shard_bytes;
  auto w = sim::TfdsWriter::create(dir, name, "0.1.0", fam.leaves(), opt);
  if (!w.ok()) return "";
  for (int e = 0; e < episodes; ++e)
    if (!(*w)->write_episode("train", fam.episode(e, steps_of(e))).ok()) return "";
  if (!(*w)->finish().ok()) return "";
  return dir;
}

}  // namespace rold::testing
