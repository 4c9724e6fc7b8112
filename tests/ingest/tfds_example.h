// TFDS episodes written by hand for the tests and fuzz seeds: a tf.train.Example whose keys
// and value lists follow a dataset's leaves.
#pragma once

#include <zlib.h>

#include <cstdint>
#include <cstdio>
#include <cstdlib>
#include <string>
#include <string_view>
#include <vector>

#include "rold/shards/example.h"
#include "rold/sim/tfds_writer.h"

namespace rold::testing {

// One episode, column by column: a value list for each leaf, serialized in the leaves' order
// with the list type TFDS stores it in (bytes for strings, images, text and encoded tensors,
// floats for float dtypes, int64s for the others). A column is named by its leaf's path.
class EpisodeExample {
 public:
  explicit EpisodeExample(const std::vector<sim::TfdsLeaf>& leaves) {
    for (const auto& l : leaves) {
      using T = sim::TfdsLeaf::Type;
      const bool as_bytes = l.type == T::kImage || l.type == T::kText || l.dtype == "string" ||
                            !(l.encoding.empty() || l.encoding == "none");
      Column& c = columns_.emplace_back();
      c.key = l.path;
      c.kind = as_bytes                       ? shards::FeatureKind::kBytes
               : l.dtype.starts_with("float") ? shards::FeatureKind::kFloat
                                              : shards::FeatureKind::kInt64;
    }
  }
  std::vector<float>& floats(std::string_view key) { return column(key, shards::FeatureKind::kFloat).floats; }
  std::vector<int64_t>& int64s(std::string_view key) { return column(key, shards::FeatureKind::kInt64).int64s; }
  std::vector<std::string>& bytes(std::string_view key) { return column(key, shards::FeatureKind::kBytes).bytes; }

  std::string serialize() const {
    shards::ExampleBuilder b;
    for (const Column& c : columns_) {
      if (c.kind == shards::FeatureKind::kBytes) b.add_bytes(c.key, c.bytes);
      if (c.kind == shards::FeatureKind::kFloat) b.add_floats(c.key, c.floats);
      if (c.kind == shards::FeatureKind::kInt64) b.add_int64s(c.key, c.int64s);
    }
    std::string out;
    b.serialize(&out);
    return out;
  }

 private:
  struct Column {
    std::string key;
    shards::FeatureKind kind = shards::FeatureKind::kNone;
    std::vector<float> floats;
    std::vector<int64_t> int64s;
    std::vector<std::string> bytes;
  };
  Column& column(std::string_view key, shards::FeatureKind kind) {
    for (Column& c : columns_)
      if (c.key == key && c.kind == kind) return c;
    std::fprintf(stderr, "EpisodeExample: no %s leaf '%.*s'\n", shards::feature_kind_name(kind),
                 static_cast<int>(key.size()), key.data());
    std::abort();
  }
  std::vector<Column> columns_;
};

// zlib's compress() of raw (a tensor leaf of encoding "zlib").
inline std::string zlib_compress(const std::string& raw) {
  uLongf len = compressBound(static_cast<uLong>(raw.size()));
  std::string out(len, '\0');
  compress(reinterpret_cast<Bytef*>(out.data()), &len, reinterpret_cast<const Bytef*>(raw.data()),
           static_cast<uLong>(raw.size()));
  out.resize(len);
  return out;
}

}  // namespace rold::testing
