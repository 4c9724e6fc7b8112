#include "rold/sim/tfds_writer.h"

#include <cctype>
#include <cstdio>
#include <filesystem>
#include <map>
#include <set>

#include <nlohmann/json.hpp>

#include "rold/shards/example.h"
#include "rold/shards/file_io.h"
#include "rold/shards/record.h"

namespace rold::sim {
namespace {

namespace fs = std::filesystem;
using ojson = nlohmann::ordered_json;

constexpr const char* kClassDict = "tensorflow_datasets.core.features.features_dict.FeaturesDict";
constexpr const char* kClassDataset = "tensorflow_datasets.core.features.dataset_feature.Dataset";
constexpr const char* kClassTensor = "tensorflow_datasets.core.features.tensor_feature.Tensor";
constexpr const char* kClassScalar = "tensorflow_datasets.core.features.scalar.Scalar";
constexpr const char* kClassImage = "tensorflow_datasets.core.features.image_feature.Image";
constexpr const char* kClassText = "tensorflow_datasets.core.features.text_feature.Text";

const std::set<std::string>& known_dtypes() {
  static const std::set<std::string> k = {"float16", "float32", "float64", "int8",   "int16", "int32", "int64",
                                          "uint8",   "uint16",  "uint32",  "uint64", "bool",  "string"};
  return k;
}

ojson shape_json(const std::vector<int64_t>& shape) {
  ojson s = ojson::object();
  if (!shape.empty()) {
    ojson dims = ojson::array();
    for (int64_t d : shape) dims.push_back(std::to_string(d));
    s["dimensions"] = dims;
  }
  return s;
}

ojson leaf_json(const TfdsLeaf& leaf) {
  ojson j = ojson::object();
  switch (leaf.type) {
    case TfdsLeaf::Type::kTensor:
    case TfdsLeaf::Type::kScalar: {
      j["pythonClassName"] = leaf.type == TfdsLeaf::Type::kScalar ? kClassScalar : kClassTensor;
      ojson t = ojson::object();
      t["shape"] = shape_json(leaf.type == TfdsLeaf::Type::kScalar ? std::vector<int64_t>{} : leaf.shape);
      t["dtype"] = leaf.dtype;
      t["encoding"] = leaf.encoding.empty() ? "none" : leaf.encoding;
      j["tensor"] = t;
      break;
    }
    case TfdsLeaf::Type::kImage: {
      j["pythonClassName"] = kClassImage;
      ojson t = ojson::object();
      t["shape"] = shape_json(leaf.shape);
      t["dtype"] = leaf.dtype.empty() || leaf.dtype == "float32" ? std::string("uint8") : leaf.dtype;
      if (!leaf.encoding.empty()) t["encodingFormat"] = leaf.encoding;
      j["image"] = t;
      break;
    }
    case TfdsLeaf::Type::kText:
      j["pythonClassName"] = kClassText;
      j["text"] = ojson::object();
      break;
  }
  if (!leaf.description.empty()) j["description"] = leaf.description;
  return j;
}

ojson dict_json() {
  ojson j = ojson::object();
  j["pythonClassName"] = kClassDict;
  j["featuresDict"]["features"] = ojson::object();
  return j;
}

// Inserts a leaf at `parts` under a FeaturesDict node, creating dicts (and the `steps`
// Dataset at top level) on the way.
void insert_leaf(ojson* dict, const std::vector<std::string>& parts, size_t i, const TfdsLeaf& leaf, bool top) {
  ojson& features = (*dict)["featuresDict"]["features"];
  const std::string& name = parts[i];
  if (i + 1 == parts.size()) {
    features[name] = leaf_json(leaf);
    return;
  }
  if (top && i == 0 && name == "steps") {
    if (!features.contains(name)) {
      ojson ds = ojson::object();
      ds["pythonClassName"] = kClassDataset;
      ds["sequence"]["feature"] = dict_json();
      ds["sequence"]["length"] = "-1";
      features[name] = ds;
    }
    insert_leaf(&features[name]["sequence"]["feature"], parts, i + 1, leaf, false);
    return;
  }
  if (!features.contains(name)) features[name] = dict_json();
  insert_leaf(&features[name], parts, i + 1, leaf, false);
}

std::vector<std::string> split_path(const std::string& path) {
  std::vector<std::string> parts;
  size_t start = 0;
  while (true) {
    size_t slash = path.find('/', start);
    parts.push_back(path.substr(start, slash == std::string::npos ? std::string::npos : slash - start));
    if (slash == std::string::npos) break;
    start = slash + 1;
  }
  return parts;
}

std::string shard_suffix(size_t i, size_t n) {
  size_t digits = std::max<size_t>(std::to_string(n).size(), 5);
  char buf[64];
  std::snprintf(buf, sizeof buf, "%0*zu-of-%0*zu", static_cast<int>(digits), i, static_cast<int>(digits), n);
  return buf;
}

struct SplitState {
  std::vector<uint64_t> lengths;  // episodes per closed or open shard
  std::vector<uint64_t> bytes;
  std::vector<std::string> tmp_paths;
  std::unique_ptr<shards::AtomicFile> open;  // the shard being written, if any
};

class TfdsWriterImpl final : public TfdsWriter {
 public:
  TfdsWriterImpl(std::string dir, std::string name, std::string version, std::vector<TfdsLeaf> leaves,
                 TfdsWriterOptions options)
      : dir_(std::move(dir)),
        name_(std::move(name)),
        version_(std::move(version)),
        leaves_(std::move(leaves)),
        options_(std::move(options)) {
    for (const auto& l : leaves_) by_path_[l.path] = &l;
  }

  ~TfdsWriterImpl() override {
    if (finished_) return;
    for (auto& [split, s] : splits_) {
      if (s.open) s.open->abandon();
      for (const auto& p : s.tmp_paths) {
        std::error_code ec;
        fs::remove(p, ec);
      }
    }
  }

  Status write_episode(std::string_view split, std::string_view serialized_example) override {
    if (finished_) return internal_error("TfdsWriter: write_episode after finish");
    if (split.empty()) return invalid_argument("TfdsWriter: empty split name");
    for (char c : split) {
      if (!(std::isalnum(static_cast<unsigned char>(c)) || c == '_' || c == '-'))
        return invalid_argument("TfdsWriter: split name '" + std::string(split) + "' does not match (\\w|-)+");
    }
    ROLD_RETURN_IF_ERROR(check_example(serialized_example));
    SplitState& s = splits_[std::string(split)];
    if (s.open && s.open->bytes_written() >= options_.target_shard_bytes) {
      ROLD_RETURN_IF_ERROR(s.open->commit());
      s.open.reset();
    }
    if (!s.open) {
      std::string tmp =
          dir_ + "/" + name_ + "-" + std::string(split) + ".tfrecord-" + std::to_string(s.lengths.size()) + ".part";
      ROLD_ASSIGN_OR_RETURN(shards::AtomicFile f, shards::AtomicFile::create(tmp));
      s.open = std::make_unique<shards::AtomicFile>(std::move(f));
      s.tmp_paths.push_back(tmp);
      s.lengths.push_back(0);
      s.bytes.push_back(0);
    }
    record_.clear();
    shards::append_record(serialized_example, &record_);
    ROLD_RETURN_IF_ERROR(s.open->append(record_));
    s.lengths.back() += 1;
    s.bytes.back() += record_.size();
    return {};
  }

  Status finish() override {
    if (finished_) return internal_error("TfdsWriter: finish called twice");
    ojson splits = ojson::array();
    for (auto& [split, s] : splits_) {
      if (s.open) {
        ROLD_RETURN_IF_ERROR(s.open->commit());
        s.open.reset();
      }
      uint64_t total = 0;
      ojson lengths = ojson::array();
      for (size_t i = 0; i < s.tmp_paths.size(); ++i) {
        std::string final_path = dir_ + "/" + name_ + "-" + split + ".tfrecord-" + shard_suffix(i, s.tmp_paths.size());
        std::error_code ec;
        fs::rename(s.tmp_paths[i], final_path, ec);
        if (ec) return io_error("cannot rename shard: " + ec.message()).at_file(s.tmp_paths[i]);
        lengths.push_back(std::to_string(s.lengths[i]));
        total += s.bytes[i];
      }
      s.tmp_paths.clear();
      ojson sj = ojson::object();
      sj["filepathTemplate"] = "{DATASET}-{SPLIT}.{FILEFORMAT}-{SHARD_X_OF_Y}";
      sj["name"] = split;
      sj["numBytes"] = std::to_string(total);
      sj["shardLengths"] = lengths;
      splits.push_back(sj);
    }
    ROLD_RETURN_IF_ERROR(shards::fsync_dir(dir_));

    ojson features = dict_json();
    for (const auto& leaf : leaves_) insert_leaf(&features, split_path(leaf.path), 0, leaf, true);
    ROLD_RETURN_IF_ERROR(shards::write_file_atomic(dir_ + "/features.json", features.dump(4)));

    ojson info = ojson::object();
    info["citation"] = "";
    info["description"] = options_.description;
    info["fileFormat"] = "tfrecord";
    // The writer's first home (ingest/) names it: kept, so that the files stay byte-identical.
    info["moduleName"] = "rold.ingest.tfds_writer";
    info["name"] = name_;
    info["releaseNotes"] = ojson::object();
    info["splits"] = splits;
    info["version"] = version_;
    ROLD_RETURN_IF_ERROR(shards::write_file_atomic(dir_ + "/dataset_info.json", info.dump(4)));
    finished_ = true;
    return {};
  }

 private:
  // Every key of the Example must be a declared leaf of the matching list kind.
  Status check_example(std::string_view payload) {
    Status st = shards::parse_example(payload, &view_);
    if (!st.ok()) return data_error("TfdsWriter: episode is not a valid tf.train.Example: " + st.message());
    for (const auto& f : view_.features()) {
      auto it = by_path_.find(std::string(f.key));
      if (it == by_path_.end())
        return invalid_argument("TfdsWriter: key is not a declared leaf").at_key(std::string(f.key));
      const TfdsLeaf& leaf = *it->second;
      shards::FeatureKind want = shards::FeatureKind::kBytes;
      if ((leaf.type == TfdsLeaf::Type::kTensor || leaf.type == TfdsLeaf::Type::kScalar) &&
          (leaf.encoding.empty() || leaf.encoding == "none") && leaf.dtype != "string") {
        want = (leaf.dtype.rfind("float", 0) == 0) ? shards::FeatureKind::kFloat : shards::FeatureKind::kInt64;
      }
      if (f.kind != want && f.count > 0)
        return invalid_argument(std::string("TfdsWriter: leaf of dtype ") + leaf.dtype + " must be a " +
                                shards::feature_kind_name(want) + ", got a " + shards::feature_kind_name(f.kind))
            .at_key(std::string(f.key));
    }
    return {};
  }

  std::string dir_, name_, version_;
  std::vector<TfdsLeaf> leaves_;
  TfdsWriterOptions options_;
  std::map<std::string, const TfdsLeaf*> by_path_;
  std::map<std::string, SplitState> splits_;
  std::string record_;
  shards::ExampleView view_;
  bool finished_ = false;
};

}  // namespace

Result<std::unique_ptr<TfdsWriter>> TfdsWriter::create(const std::string& dir, std::string name, std::string version,
                                                       std::vector<TfdsLeaf> leaves, TfdsWriterOptions options) {
  if (name.empty()) return invalid_argument("TfdsWriter: empty dataset name");
  if (leaves.empty()) return invalid_argument("TfdsWriter: no leaves");
  std::set<std::string> paths;
  for (const auto& l : leaves) {
    if (l.path.empty() || l.path.front() == '/' || l.path.back() == '/' || l.path.find("//") != std::string::npos)
      return invalid_argument("TfdsWriter: bad leaf path '" + l.path + "'");
    if (!paths.insert(l.path).second) return invalid_argument("TfdsWriter: duplicate leaf '" + l.path + "'");
    if (l.path == "steps") return invalid_argument("TfdsWriter: 'steps' must hold leaves, not be one");
    if ((l.type == TfdsLeaf::Type::kTensor || l.type == TfdsLeaf::Type::kScalar) && !known_dtypes().count(l.dtype))
      return invalid_argument("TfdsWriter: unknown dtype '" + l.dtype + "'").at_key(l.path);
    if (l.type == TfdsLeaf::Type::kImage && l.shape.size() != 3)
      return invalid_argument("TfdsWriter: an Image needs shape [H, W, C]").at_key(l.path);
    if (l.type == TfdsLeaf::Type::kImage && !l.encoding.empty() && l.encoding != "jpeg" && l.encoding != "png")
      return invalid_argument("TfdsWriter: image encoding must be jpeg or png").at_key(l.path);
    if ((l.type == TfdsLeaf::Type::kTensor || l.type == TfdsLeaf::Type::kScalar) && !l.encoding.empty() &&
        l.encoding != "none" && l.encoding != "bytes" && l.encoding != "zlib")
      return invalid_argument("TfdsWriter: tensor encoding must be none, bytes or zlib").at_key(l.path);
  }
  // A leaf may not also be a dict (prefix of another leaf).
  for (const auto& p : paths) {
    auto it = paths.lower_bound(p + "/");
    if (it != paths.end() && it->rfind(p + "/", 0) == 0)
      return invalid_argument("TfdsWriter: leaf '" + p + "' is also a parent of '" + *it + "'");
  }
  std::error_code ec;
  fs::create_directories(dir, ec);
  if (ec) return io_error("cannot create directory: " + ec.message()).at_file(dir);
  return std::unique_ptr<TfdsWriter>(
      new TfdsWriterImpl(dir, std::move(name), std::move(version), std::move(leaves), std::move(options)));
}

}  // namespace rold::sim
