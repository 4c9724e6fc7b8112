#include "rold/ingest/tfds.h"

#include <zlib.h>

#include <algorithm>
#include <cstring>
#include <filesystem>
#include <set>

#include <nlohmann/json.hpp>

#include "rold/shards/crc32c.h"

namespace rold::ingest {
namespace {

namespace fs = std::filesystem;
using json = nlohmann::json;

bool is_float_dtype(const std::string& d) {
  return d == "float16" || d == "float32" || d == "float64" || d == "bfloat16";
}
bool is_int_dtype(const std::string& d) {
  static const std::set<std::string> k = {"bool",  "int8",   "int16",  "int32", "int64",
                                          "uint8", "uint16", "uint32", "uint64"};
  return k.count(d) > 0;
}
size_t dtype_size(const std::string& d) {
  if (d == "bool" || d == "int8" || d == "uint8") return 1;
  if (d == "int16" || d == "uint16" || d == "float16" || d == "bfloat16") return 2;
  if (d == "int32" || d == "uint32" || d == "float32") return 4;
  if (d == "int64" || d == "uint64" || d == "float64") return 8;
  return 0;
}

Status spec_error(const std::string& file, const std::string& where, const std::string& what) {
  return data_error("features.json: " + what).at_file(file).at_key(where);
}

Result<std::vector<int64_t>> parse_shape(const json& j, const std::string& file, const std::string& where) {
  std::vector<int64_t> shape;
  if (j.is_null()) return shape;
  if (!j.is_object()) return spec_error(file, where, "shape must be an object {\"dimensions\": [...]}");
  if (!j.contains("dimensions")) return shape;  // {} = scalar
  const json& dims = j["dimensions"];
  if (!dims.is_array()) return spec_error(file, where, "shape.dimensions must be an array");
  for (const json& d : dims) {
    int64_t v = 0;
    if (d.is_string()) {
      const std::string& s = d.get_ref<const std::string&>();
      char* end = nullptr;
      v = std::strtoll(s.c_str(), &end, 10);
      if (s.empty() || *end != '\0') return spec_error(file, where, "dimension '" + s + "' is not an integer");
    } else if (d.is_number_integer()) {
      v = d.get<int64_t>();
    } else {
      return spec_error(file, where, "dimension is not an integer string");
    }
    if (v < -1) return spec_error(file, where, "dimension " + std::to_string(v) + " is negative");
    if (v > kMaxElementsPerStep)
      return spec_error(file, where,
                        "dimension " + std::to_string(v) + " is larger than " + std::to_string(kMaxElementsPerStep));
    shape.push_back(v);
  }
  int64_t elements = 1;  // unknown (-1) dimensions are refused or checked by the caller
  for (int64_t d : shape)
    if (d > 0 && (elements *= d) > kMaxElementsPerStep)
      return spec_error(file, where, "shape has more than " + std::to_string(kMaxElementsPerStep) + " values per step");
  return shape;
}

std::string str_or(const json& j, const char* key, std::string def = "") {
  auto it = j.find(key);
  if (it == j.end() || !it->is_string()) return def;
  return it->get<std::string>();
}

struct SpecParser {
  const std::string& file;
  FeatureSpec* out;
  bool seen_steps = false;

  Status node(const json& j, const std::string& path, bool per_step, int depth = 0) {
    if (!j.is_object()) return spec_error(file, path, "feature node is not an object");
    if (depth > kMaxFeatureDepth)
      return spec_error(file, path, "features nested deeper than " + std::to_string(kMaxFeatureDepth));
    std::string cls = str_or(j, "pythonClassName");
    std::string desc = str_or(j, "description");
    if (j.contains("featuresDict")) {
      const json& fd = j["featuresDict"];
      if (!fd.is_object() || !fd.contains("features") || !fd["features"].is_object())
        return spec_error(file, path, "featuresDict has no \"features\" object");
      for (auto it = fd["features"].begin(); it != fd["features"].end(); ++it) {
        if (it.key().empty() || it.key().find('/') != std::string::npos)
          return spec_error(file, path, "bad feature name '" + it.key() + "'");
        ROLD_RETURN_IF_ERROR(node(it.value(), path.empty() ? it.key() : path + "/" + it.key(), per_step, depth + 1));
      }
      return {};
    }
    if (j.contains("sequence")) {
      const json& seq = j["sequence"];
      if (per_step) return spec_error(file, path, "a Sequence inside the steps Dataset (ragged) is not supported");
      if (!seq.is_object() || !seq.contains("feature")) return spec_error(file, path, "sequence has no \"feature\"");
      const json& inner = seq["feature"];
      if (!inner.is_object() || !inner.contains("featuresDict"))
        return spec_error(file, path, "a top-level Sequence of a non-dict feature is not supported");
      if (seen_steps) return spec_error(file, path, "more than one Dataset/Sequence of steps");
      if (path.find('/') != std::string::npos)
        return spec_error(file, path, "the steps Dataset must be a top-level feature");
      seen_steps = true;
      out->steps_name = path;
      return node(inner, path, true, depth + 1);
    }
    FeatureLeaf leaf;
    leaf.path = path;
    leaf.class_name = cls;
    leaf.description = desc;
    leaf.per_step = per_step;
    if (path.empty()) return spec_error(file, "", "the root feature must be a FeaturesDict");
    if (j.contains("tensor")) {
      const json& t = j["tensor"];
      if (!t.is_object()) return spec_error(file, path, "tensor is not an object");
      ROLD_ASSIGN_OR_RETURN(leaf.shape, parse_shape(t.value("shape", json()), file, path));
      leaf.dtype = str_or(t, "dtype");
      if (leaf.dtype.empty()) return spec_error(file, path, "tensor has no dtype");
      if (!is_float_dtype(leaf.dtype) && !is_int_dtype(leaf.dtype) && leaf.dtype != "string")
        return spec_error(file, path, "unsupported dtype '" + leaf.dtype + "'");
      std::string enc = str_or(t, "encoding", "none");
      if (enc == "none" || enc.empty())
        leaf.encoding = FeatureLeaf::Encoding::kNone;
      else if (enc == "bytes")
        leaf.encoding = FeatureLeaf::Encoding::kBytes;
      else if (enc == "zlib")
        leaf.encoding = FeatureLeaf::Encoding::kZlib;
      else
        return spec_error(file, path, "unknown tensor encoding '" + enc + "' (expected none, bytes or zlib)");
      if (leaf.encoding != FeatureLeaf::Encoding::kNone && leaf.dtype == "string")
        return spec_error(file, path, "a string tensor cannot have encoding " + enc);
      for (size_t i = 0; i < leaf.shape.size(); ++i)
        if (leaf.shape[i] < 0) return spec_error(file, path, "tensors with unknown dimensions are not supported");
      if (leaf.dtype == "string" && !leaf.shape.empty())
        return spec_error(file, path, "only scalar string tensors are supported");
      leaf.kind = FeatureLeaf::Kind::kTensor;
    } else if (j.contains("classLabel")) {
      leaf.kind = FeatureLeaf::Kind::kTensor;
      leaf.dtype = "int64";
    } else if (j.contains("image")) {
      const json& t = j["image"];
      if (!t.is_object()) return spec_error(file, path, "image is not an object");
      ROLD_ASSIGN_OR_RETURN(leaf.shape, parse_shape(t.value("shape", json()), file, path));
      if (leaf.shape.size() != 3) return spec_error(file, path, "image shape must be [H, W, C]");
      leaf.dtype = str_or(t, "dtype", "uint8");
      if (leaf.dtype != "uint8" && leaf.dtype != "uint16" && leaf.dtype != "float32")
        return spec_error(file, path, "unsupported image dtype '" + leaf.dtype + "'");
      leaf.image_format = str_or(t, "encodingFormat");
      if (!leaf.image_format.empty() && leaf.image_format != "jpeg" && leaf.image_format != "png")
        return spec_error(file, path, "unknown image encodingFormat '" + leaf.image_format + "'");
      leaf.kind = FeatureLeaf::Kind::kImage;
    } else if (j.contains("text")) {
      leaf.kind = FeatureLeaf::Kind::kText;
      leaf.dtype = "string";
    } else if (j.contains("type") && j.contains("content")) {
      return spec_error(file, path, "legacy features.json form ({\"type\", \"content\"}) is not supported");
    } else {
      std::string keys;
      for (auto it = j.begin(); it != j.end(); ++it) keys += (keys.empty() ? "" : ", ") + it.key();
      return spec_error(file, path,
                        "no known content key (featuresDict, sequence, tensor, image, text, classLabel); "
                        "found: " +
                            keys);
    }
    out->leaves.push_back(std::move(leaf));
    return {};
  }
};

Status decode_error(const std::string& file, uint64_t offset, std::string_view key, const std::string& what) {
  return data_error(what).at_file(file).at_offset(offset).at_key(std::string(key));
}

template <typename T>
void append_raw(const char* p, size_t n, std::vector<double>* out) {
  for (size_t i = 0; i < n; ++i) {
    T v;
    std::memcpy(&v, p + i * sizeof(T), sizeof(T));
    out->push_back(static_cast<double>(v));
  }
}

float half_bits_to_float(uint16_t h) {
  uint32_t sign = (h & 0x8000u) << 16, exp = (h >> 10) & 0x1f, mant = h & 0x3ff;
  uint32_t bits;
  if (exp == 0) {
    if (mant == 0)
      bits = sign;
    else {
      exp = 127 - 15 + 1;
      while (!(mant & 0x400)) {
        mant <<= 1;
        --exp;
      }
      mant &= 0x3ff;
      bits = sign | (exp << 23) | (mant << 13);
    }
  } else if (exp == 31) {
    bits = sign | 0x7f800000u | (mant << 13);
  } else {
    bits = sign | ((exp + 127 - 15) << 23) | (mant << 13);
  }
  float f;
  std::memcpy(&f, &bits, 4);
  return f;
}

// Reinterprets a raw little-endian blob of `dtype` values.
bool append_blob(const std::string& dtype, std::string_view blob, std::vector<double>* out) {
  size_t sz = dtype_size(dtype);
  if (sz == 0 || blob.size() % sz) return false;
  size_t n = blob.size() / sz;
  const char* p = blob.data();
  if (dtype == "bool" || dtype == "uint8")
    append_raw<uint8_t>(p, n, out);
  else if (dtype == "int8")
    append_raw<int8_t>(p, n, out);
  else if (dtype == "int16")
    append_raw<int16_t>(p, n, out);
  else if (dtype == "uint16")
    append_raw<uint16_t>(p, n, out);
  else if (dtype == "int32")
    append_raw<int32_t>(p, n, out);
  else if (dtype == "uint32")
    append_raw<uint32_t>(p, n, out);
  else if (dtype == "int64")
    append_raw<int64_t>(p, n, out);
  else if (dtype == "uint64")
    append_raw<uint64_t>(p, n, out);
  else if (dtype == "float32")
    append_raw<float>(p, n, out);
  else if (dtype == "float64")
    append_raw<double>(p, n, out);
  else if (dtype == "float16") {
    for (size_t i = 0; i < n; ++i) {
      uint16_t h;
      std::memcpy(&h, p + 2 * i, 2);
      out->push_back(half_bits_to_float(h));
    }
  } else {
    return false;
  }
  if (dtype == "bool")
    for (size_t i = out->size() - n; i < out->size(); ++i) (*out)[i] = (*out)[i] != 0;
  return true;
}

bool inflate_exact(std::string_view in, size_t expected, std::string* out) {
  out->resize(expected);
  uLongf len = static_cast<uLongf>(expected);
  int rc = ::uncompress(reinterpret_cast<Bytef*>(out->data()), &len, reinterpret_cast<const Bytef*>(in.data()),
                        static_cast<uLong>(in.size()));
  return rc == Z_OK && len == expected;
}

}  // namespace

// ---- FeatureLeaf / FeatureSpec ---------------------------------------------------

int64_t FeatureLeaf::elements_per_step() const {
  int64_t n = 1;
  for (int64_t d : shape) n *= d;
  return n;
}

bool FeatureLeaf::is_numeric() const {
  return kind == Kind::kTensor && dtype != "string";
}

const FeatureLeaf* FeatureSpec::find(std::string_view path) const {
  for (const auto& l : leaves)
    if (l.path == path) return &l;
  return nullptr;
}

Result<FeatureSpec> parse_features_json(std::string_view text, const std::string& file) {
  json j = json::parse(text, nullptr, /*allow_exceptions=*/false);
  if (j.is_discarded()) return data_error("features.json: not valid JSON").at_file(file);
  FeatureSpec spec;
  spec.steps_name.clear();
  SpecParser p{file, &spec};
  if (!j.is_object() || !j.contains("featuresDict"))
    return data_error("features.json: the root feature must be a FeaturesDict").at_file(file);
  ROLD_RETURN_IF_ERROR(p.node(j, "", false));
  if (spec.steps_name.empty())
    return data_error("features.json: no steps Dataset (an RLDS dataset has a 'steps' sequence)").at_file(file);
  return spec;
}

// ---- dataset_info.json -----------------------------------------------------------

uint64_t SplitInfo::episodes() const {
  uint64_t n = 0;
  for (auto l : shard_lengths) n += l;
  return n;
}

Result<DatasetInfo> parse_dataset_info(std::string_view text, const std::string& file) {
  json j = json::parse(text, nullptr, false);
  if (j.is_discarded() || !j.is_object()) return data_error("dataset_info.json: not a JSON object").at_file(file);
  DatasetInfo info;
  info.name = str_or(j, "name");
  info.version = str_or(j, "version");
  info.description = str_or(j, "description");
  info.file_format = str_or(j, "fileFormat", "tfrecord");
  if (info.name.empty()) return data_error("dataset_info.json: no \"name\"").at_file(file);
  if (info.file_format != "tfrecord")
    return Status(StatusCode::kUnimplemented,
                  "dataset_info.json: fileFormat '" + info.file_format + "' is not supported (only tfrecord)")
        .at_file(file);
  if (!j.contains("splits") || !j["splits"].is_array() || j["splits"].empty())
    return data_error("dataset_info.json: no \"splits\"").at_file(file);
  for (const json& s : j["splits"]) {
    SplitInfo si;
    si.name = str_or(s, "name");
    if (si.name.empty()) return data_error("dataset_info.json: a split has no name").at_file(file);
    si.filepath_template = str_or(s, "filepathTemplate", "{DATASET}-{SPLIT}.{FILEFORMAT}-{SHARD_X_OF_Y}");
    auto as_u64 = [&](const json& v, uint64_t* out) {
      if (v.is_string()) {
        const std::string& str = v.get_ref<const std::string&>();
        char* end = nullptr;
        *out = std::strtoull(str.c_str(), &end, 10);
        return !str.empty() && *end == '\0' && str[0] != '-';
      }
      if (v.is_number_unsigned()) {
        *out = v.get<uint64_t>();
        return true;
      }
      return false;
    };
    if (s.contains("numBytes") && !as_u64(s["numBytes"], &si.num_bytes))
      return data_error("dataset_info.json: split '" + si.name + "': numBytes is not an integer").at_file(file);
    if (!s.contains("shardLengths") || !s["shardLengths"].is_array())
      return data_error("dataset_info.json: split '" + si.name + "' has no shardLengths").at_file(file);
    for (const json& l : s["shardLengths"]) {
      uint64_t v = 0;
      if (!as_u64(l, &v))
        return data_error("dataset_info.json: split '" + si.name + "': shardLengths entry is not an integer")
            .at_file(file);
      si.shard_lengths.push_back(v);
    }
    info.splits.push_back(std::move(si));
  }
  return info;
}

std::string tfds_shard_name(const DatasetInfo& info, const SplitInfo& split, size_t i, size_t n) {
  size_t digits = std::max<size_t>(std::to_string(n).size(), 5);
  auto pad = [&](size_t v) {
    std::string s = std::to_string(v);
    return std::string(digits > s.size() ? digits - s.size() : 0, '0') + s;
  };
  std::string out = split.filepath_template;
  auto replace = [&](const std::string& from, const std::string& to) {
    for (size_t p = out.find(from); p != std::string::npos; p = out.find(from, p + to.size()))
      out.replace(p, from.size(), to);
  };
  replace("{SHARD_X_OF_Y}", pad(i) + "-of-" + pad(n));
  replace("{SHARD_INDEX}", pad(i));
  replace("{NUM_SHARDS}", pad(n));
  replace("{DATASET}", info.name);
  replace("{SPLIT}", split.name);
  replace("{FILEFORMAT}", info.file_format);
  return out;
}

// ---- TfdsDataset ------------------------------------------------------------------

Result<TfdsDataset> TfdsDataset::open(const std::string& dir) {
  TfdsDataset ds;
  ds.dir = dir;
  std::string fpath = dir + "/features.json", ipath = dir + "/dataset_info.json";
  ROLD_ASSIGN_OR_RETURN(std::string ftext, shards::read_file(fpath));
  ROLD_ASSIGN_OR_RETURN(ds.features, parse_features_json(ftext, fpath));
  ROLD_ASSIGN_OR_RETURN(std::string itext, shards::read_file(ipath));
  ROLD_ASSIGN_OR_RETURN(ds.info, parse_dataset_info(itext, ipath));
  ds.json_crc = shards::crc32c(ftext + itext);
  for (const auto& split : ds.info.splits) {
    size_t n = split.shard_lengths.size();
    for (size_t i = 0; i < n; ++i) {
      TfdsShard s;
      s.path = dir + "/" + tfds_shard_name(ds.info, split, i, n);
      s.split = split.name;
      s.index = i;
      s.expected_episodes = split.shard_lengths[i];
      std::error_code ec;
      if (!fs::is_regular_file(s.path, ec))
        return not_found("shard " + std::to_string(i) + " of split '" + split.name +
                         "' listed in dataset_info.json is missing")
            .at_file(s.path);
      ds.shards.push_back(std::move(s));
    }
  }
  return ds;
}

uint64_t TfdsDataset::episodes() const {
  uint64_t n = 0;
  for (const auto& s : info.splits) n += s.episodes();
  return n;
}

Result<std::vector<std::string>> find_tfds_dirs(const std::string& root) {
  std::vector<std::string> out;
  std::error_code ec;
  if (!fs::is_directory(root, ec)) return not_found("input directory does not exist").at_file(root);
  auto is_ds = [](const fs::path& p) {
    std::error_code e;
    return fs::is_regular_file(p / "features.json", e) && fs::is_regular_file(p / "dataset_info.json", e);
  };
  std::vector<fs::path> level = {fs::path(root)};
  for (int depth = 0; depth < 3 && !level.empty(); ++depth) {
    std::vector<fs::path> next;
    for (const auto& d : level) {
      if (is_ds(d)) {
        out.push_back(d.string());
        continue;
      }
      for (const auto& e : fs::directory_iterator(d, ec))
        if (e.is_directory()) next.push_back(e.path());
    }
    level = std::move(next);
  }
  std::sort(out.begin(), out.end());
  return out;
}

// ---- episodes ---------------------------------------------------------------------

const LeafValue* RawEpisode::find(std::string_view path) const {
  auto it = leaves.find(path);
  return it == leaves.end() ? nullptr : &it->second;
}

Status decode_tfds_episode(const FeatureSpec& spec, std::string_view payload, const std::string& file, uint64_t offset,
                           RawEpisode* out, shards::ExampleView* ex) {
  using shards::FeatureKind;
  Status st = shards::parse_example(payload, ex);
  if (!st.ok()) {
    return data_loss("record is not a valid tf.train.Example: " + st.message() +
                     (st.offset() ? " (at payload byte " + std::to_string(*st.offset()) + ")" : ""))
        .at_file(file)
        .at_offset(offset);
  }
  out->source_file = file;
  out->source_offset = offset;
  out->num_steps = -1;
  out->leaves.clear();
  std::string first_step_key;
  std::string scratch;
  for (const FeatureLeaf& leaf : spec.leaves) {
    const shards::FeatureView* f = ex->find(leaf.path);
    LeafValue v;
    v.spec = &leaf;
    int64_t per = leaf.elements_per_step();
    bool as_bytes = leaf.kind != FeatureLeaf::Kind::kTensor || leaf.dtype == "string" ||
                    leaf.encoding != FeatureLeaf::Encoding::kNone;
    FeatureKind want =
        as_bytes ? FeatureKind::kBytes : (is_float_dtype(leaf.dtype) ? FeatureKind::kFloat : FeatureKind::kInt64);
    uint32_t count = 0;
    if (f == nullptr) {
      if (!leaf.per_step) return decode_error(file, offset, leaf.path, "missing key (declared in features.json)");
    } else {
      if (f->kind != want && f->count > 0)
        return decode_error(file, offset, leaf.path,
                            std::string("wrong list type: dtype ") + leaf.dtype + " expects a " +
                                shards::feature_kind_name(want) + ", found a " + shards::feature_kind_name(f->kind));
      count = f->count;
    }
    int64_t steps;
    if (as_bytes) {
      steps = count;
      if (!leaf.per_step && count != 1)
        return decode_error(file, offset, leaf.path,
                            "expected 1 value for an episode-level leaf, found " + std::to_string(count));
      if (f) {
        auto values = ex->bytes(*f);
        if (leaf.kind == FeatureLeaf::Kind::kTensor && leaf.encoding != FeatureLeaf::Encoding::kNone) {
          size_t expected = static_cast<size_t>(per) * dtype_size(leaf.dtype);
          for (size_t i = 0; i < values.size(); ++i) {
            std::string_view blob = values[i];
            if (leaf.encoding == FeatureLeaf::Encoding::kZlib) {
              if (!inflate_exact(blob, expected, &scratch))
                return decode_error(file, offset, leaf.path,
                                    "step " + std::to_string(i) + ": zlib data does not inflate to " +
                                        std::to_string(expected) + " bytes");
              blob = scratch;
            }
            if (blob.size() != expected)
              return decode_error(file, offset, leaf.path,
                                  "step " + std::to_string(i) + ": raw tensor has " + std::to_string(blob.size()) +
                                      " bytes, expected " + std::to_string(expected));
            append_blob(leaf.dtype, blob, &v.numbers);
          }
        } else {
          v.bytes.assign(values.begin(), values.end());
        }
      }
    } else {
      if (per == 0) {
        steps = 0;
      } else {
        if (count % per != 0)
          return decode_error(
              file, offset, leaf.path,
              std::to_string(count) + " values is not a multiple of the per-step size " + std::to_string(per));
        steps = count / per;
      }
      if (!leaf.per_step && steps != 1)
        return decode_error(file, offset, leaf.path,
                            "expected " + std::to_string(per) + " values, found " + std::to_string(count));
      if (f) {
        if (f->kind == FeatureKind::kFloat) {
          auto fl = ex->floats(*f);
          v.numbers.assign(fl.begin(), fl.end());
        } else if (f->kind == FeatureKind::kInt64) {
          auto il = ex->int64s(*f);
          v.numbers.resize(il.size());
          bool is_bool = leaf.dtype == "bool";
          for (size_t i = 0; i < il.size(); ++i) {
            if (is_bool && il[i] != 0 && il[i] != 1)
              return decode_error(
                  file, offset, leaf.path,
                  "bool value " + std::to_string(il[i]) + " at index " + std::to_string(i) + " is neither 0 nor 1");
            v.numbers[i] = static_cast<double>(il[i]);
          }
        }
      }
    }
    v.steps = leaf.per_step ? steps : 1;
    if (leaf.per_step) {
      if (out->num_steps < 0) {
        out->num_steps = steps;
        first_step_key = leaf.path;
      } else if (steps != out->num_steps) {
        if (f == nullptr)
          return decode_error(file, offset, leaf.path,
                              "missing key (declared in features.json; '" + first_step_key + "' has " +
                                  std::to_string(out->num_steps) + " steps)");
        return decode_error(file, offset, leaf.path,
                            "has " + std::to_string(steps) + " steps, but '" + first_step_key + "' has " +
                                std::to_string(out->num_steps));
      }
    }
    out->leaves.emplace(leaf.path, std::move(v));
  }
  if (out->num_steps < 0) out->num_steps = 0;
  return {};
}

// ---- TfdsShardReader --------------------------------------------------------------

Result<std::unique_ptr<TfdsShardReader>> TfdsShardReader::open(const TfdsShard& shard) {
  std::unique_ptr<TfdsShardReader> r(new TfdsShardReader());
  r->shard_ = shard;
  ROLD_ASSIGN_OR_RETURN(r->file_, shards::InputFile::open(shard.path));
  r->file_.advise_sequential();
  r->reader_ = std::make_unique<shards::RecordReader>(&r->file_);
  return r;
}

Result<bool> TfdsShardReader::next(std::string_view* payload) {
  ROLD_ASSIGN_OR_RETURN(bool got, reader_->next(payload));
  if (!got) {
    if (static_cast<uint64_t>(count_) != shard_.expected_episodes)
      return data_error("shard holds " + std::to_string(count_) + " episodes, dataset_info.json shardLengths says " +
                        std::to_string(shard_.expected_episodes))
          .at_file(shard_.path);
    return false;
  }
  ++count_;
  return true;
}

}  // namespace rold::ingest
