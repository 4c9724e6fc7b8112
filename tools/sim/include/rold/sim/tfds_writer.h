// Writes a dataset exactly as TFDS stores it (formats.md section 3):
//   <root>/<name>/<version>/dataset_info.json
//   <root>/<name>/<version>/features.json
//   <root>/<name>/<version>/<name>-<split>.tfrecord-<i:05d>-of-<n:05d>
// one serialized tf.train.Example per episode, keys flattened with '/', per-step leaves
// stacked step-major (float64 written as float32, bool/ints as int64, images/text as
// one bytes entry per step). Used by the simulator's corpus writer, `rold bench ingest` and
// the ingest tests' fixtures; `rold ingest` reads what it writes with the same code that
// reads real OXE data.
#pragma once

#include <cstdint>
#include <memory>
#include <string>
#include <string_view>
#include <vector>

#include "rold/shards/status.h"

namespace rold::sim {

// One leaf of features.json, addressed by its flattened path: "steps/<...>" for per-step
// leaves inside the RLDS `steps` Dataset, anything else for episode-level leaves
// (e.g. "episode_metadata/file_path").
struct TfdsLeaf {
  enum class Type { kTensor, kScalar, kImage, kText };
  std::string path;
  Type type = Type::kTensor;
  std::string dtype = "float32";  // numpy names: float32 float64 int32 int64 uint8 bool string
  std::vector<int64_t> shape;     // per step (Tensor/Image), empty for Scalar/Text
  std::string encoding;           // Image: "jpeg" or "png" ("" = omitted); Tensor: "none"
  std::string description;
};

struct TfdsWriterOptions {
  uint64_t target_shard_bytes = 64u << 20;  // start a new shard past this size
  std::string description;                  // dataset_info.json "description"
};

class TfdsWriter {
 public:
  // dir is <root>/<name>/<version>; it is created. The leaves define features.json.
  static Result<std::unique_ptr<TfdsWriter>> create(const std::string& dir, std::string name, std::string version,
                                                    std::vector<TfdsLeaf> leaves, TfdsWriterOptions options = {});
  virtual ~TfdsWriter() = default;

  // Appends one episode: a serialized tf.train.Example whose keys are the leaves' paths
  // (build it with rold::shards::ExampleBuilder). Episodes may go to several splits.
  virtual Status write_episode(std::string_view split, std::string_view serialized_example) = 0;
  // Closes the shards, names them <name>-<split>.tfrecord-<i>-of-<n>, and writes
  // features.json and dataset_info.json (shardLengths and numBytes as strings).
  virtual Status finish() = 0;
};

}  // namespace rold::sim
