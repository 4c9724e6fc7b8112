// Reading TFDS/RLDS datasets without TensorFlow (formats.md section 3): features.json,
// dataset_info.json, the shard files of every split, and the decoding of one serialized
// tf.train.Example into a typed, shaped episode. Streaming: one record at a time.
#pragma once

#include <cstdint>
#include <map>
#include <memory>
#include <string>
#include <string_view>
#include <vector>

#include "rold/shards/example.h"
#include "rold/shards/file_io.h"
#include "rold/shards/record.h"
#include "rold/shards/status.h"

namespace rold::ingest {

// ---- features.json ----------------------------------------------------------------

// One leaf of the feature tree, addressed by its flattened path ("steps/observation/image").
struct FeatureLeaf {
  enum class Kind { kTensor, kImage, kText };
  enum class Encoding { kNone, kBytes, kZlib };
  std::string path;
  Kind kind = Kind::kTensor;            // Scalar and ClassLabel are Tensors with shape {}
  std::string class_name;               // pythonClassName, "" when the file omits it
  std::string dtype;                    // numpy name: float32 float64 int32 int64 uint8 bool string ...
  std::vector<int64_t> shape;           // per step for per-step leaves; -1 = unknown
  Encoding encoding = Encoding::kNone;  // Tensor only
  std::string image_format;             // Image: "jpeg", "png", "" (sniff), "raw" (H*W*C pixels)
  bool per_step = false;                // inside the `steps` Dataset
  std::string description;

  int64_t elements_per_step() const;  // product of shape (1 for scalars)
  bool is_numeric() const;            // stored as float_list / int64_list (or raw bytes of numbers)
};

struct FeatureSpec {
  std::string steps_name = "steps";  // name of the RLDS Dataset node
  std::vector<FeatureLeaf> leaves;   // in file order
  const FeatureLeaf* find(std::string_view path) const;
};

// Bounds on what a features.json may declare (real OXE datasets stay far below): values per
// step of one leaf (2^24, e.g. a 2048 x 2048 x 4 depth tensor), and nesting of feature dicts.
inline constexpr int64_t kMaxElementsPerStep = int64_t{1} << 24;
inline constexpr int kMaxFeatureDepth = 32;

// Parses features.json text; errors are DataError naming `file` and the JSON path.
Result<FeatureSpec> parse_features_json(std::string_view text, const std::string& file);

// ---- dataset_info.json ------------------------------------------------------------

struct SplitInfo {
  std::string name;
  std::vector<uint64_t> shard_lengths;  // episodes per shard
  uint64_t num_bytes = 0;
  std::string filepath_template;  // "{DATASET}-{SPLIT}.{FILEFORMAT}-{SHARD_X_OF_Y}" by default
  uint64_t episodes() const;
};

struct DatasetInfo {
  std::string name, version, file_format = "tfrecord", description;
  std::vector<SplitInfo> splits;
};

Result<DatasetInfo> parse_dataset_info(std::string_view text, const std::string& file);

// The file name of shard i of n of a split (TFDS naming, 5+ digit shard numbers).
std::string tfds_shard_name(const DatasetInfo& info, const SplitInfo& split, size_t i, size_t n);

// ---- a dataset directory ----------------------------------------------------------

struct TfdsShard {
  std::string path;
  std::string split;
  size_t index = 0;
  uint64_t expected_episodes = 0;  // shardLengths[index]
};

struct TfdsDataset {
  std::string dir;  // <root>/<name>/<version>
  DatasetInfo info;
  FeatureSpec features;
  std::vector<TfdsShard> shards;  // every split, in dataset_info order; all exist
  uint32_t json_crc = 0;          // CRC-32C of features.json then dataset_info.json, as read

  // Reads both JSON files and checks that every shard file is present.
  static Result<TfdsDataset> open(const std::string& dir);
  uint64_t episodes() const;
};

// Finds TFDS dataset directories (those holding features.json and dataset_info.json) under
// root, at most three levels deep (<root>[/<name>[/<version>]]), sorted by path.
Result<std::vector<std::string>> find_tfds_dirs(const std::string& root);

// ---- one episode ------------------------------------------------------------------

// A decoded leaf: numbers (every bool/int/float dtype, float64 included, as double) or byte
// strings (Text, string tensors, encoded images: one per step).
struct LeafValue {
  const FeatureLeaf* spec = nullptr;
  int64_t steps = 0;               // T for per-step leaves, 1 for episode-level ones
  std::vector<double> numbers;     // steps x elements_per_step, row-major
  std::vector<std::string> bytes;  // steps entries
};

struct RawEpisode {
  std::string source_file;
  uint64_t source_offset = 0;  // of the record in the file
  int64_t source_index = 0;    // index of the episode in its file
  int64_t num_steps = 0;       // T, agreed by every per-step leaf
  std::map<std::string, LeafValue, std::less<>> leaves;
  std::string skill;  // a label the source keeps outside its leaves (robomimic's demo attribute); empty when none
  const LeafValue* find(std::string_view path) const;
};

// Decodes one serialized Example as the spec says (formats.md 3.5.3): list kinds by dtype,
// counts divisible by the per-step size, every per-step leaf with the same T, bytes/zlib
// tensors inflated and reinterpreted. Errors are DataError naming file, offset and key.
Status decode_tfds_episode(const FeatureSpec& spec, std::string_view payload, const std::string& file, uint64_t offset,
                           RawEpisode* out, shards::ExampleView* scratch);

// ---- streaming the records of one shard --------------------------------------------

class TfdsShardReader {
 public:
  static Result<std::unique_ptr<TfdsShardReader>> open(const TfdsShard& shard);
  // Next record (valid until the next call): true, false at the end (after checking the
  // count against dataset_info.json), or the framing error with file and offset.
  Result<bool> next(std::string_view* payload);
  uint64_t record_offset() const { return reader_->record_offset(); }
  uint64_t position() const { return reader_->position(); }
  uint64_t file_size() const { return file_.size(); }
  int64_t index() const { return count_ - 1; }  // of the record last returned

 private:
  TfdsShardReader() = default;
  TfdsShard shard_;
  shards::InputFile file_;
  std::unique_ptr<shards::RecordReader> reader_;
  int64_t count_ = 0;
};

}  // namespace rold::ingest
