// tf.train.Example (formats.md section 2), encoded and decoded by hand: no protobuf
// runtime on the hot path, no allocation per record once buffers have grown.
#pragma once

#include <cstdint>
#include <span>
#include <string>
#include <string_view>
#include <vector>

#include "rold/shards/status.h"

namespace rold::shards {

enum class FeatureKind : uint8_t { kNone = 0, kBytes, kFloat, kInt64 };
const char* feature_kind_name(FeatureKind kind);  // "bytes_list", "float_list", ...

// ---- encoding -----------------------------------------------------------------

// Collects features by reference (the caller keeps the data alive until serialize) and
// writes the Example with keys in sorted order, so equal content gives equal bytes.
class ExampleBuilder {
 public:
  void clear();
  void add_bytes(std::string_view key, std::span<const std::string_view> values);
  void add_bytes(std::string_view key, std::span<const std::string> values);
  void add_floats(std::string_view key, std::span<const float> values);
  void add_int64s(std::string_view key, std::span<const int64_t> values);

  // Replaces *out with the serialized Example.
  void serialize(std::string* out);

 private:
  struct Entry {
    std::string_view key;
    FeatureKind kind;
    uint32_t first, count;  // into the pool of its kind
    const void* data;       // floats / int64s
    // Filled by serialize(): body sizes of the packed blob, the list, the Feature, the entry.
    uint64_t packed_size = 0, list_size = 0, feature_size = 0, entry_size = 0;
  };
  std::vector<Entry> entries_;
  std::vector<std::string_view> bytes_pool_;
};

// ---- decoding -----------------------------------------------------------------

struct FeatureView {
  std::string_view key;
  FeatureKind kind = FeatureKind::kNone;
  uint32_t first = 0, count = 0;  // into the pool of its kind
};

// A decoded Example. Byte values are views into the payload, which must outlive it;
// numbers are copied out. Duplicate keys: the last one wins (protobuf map semantics).
class ExampleView {
 public:
  const std::vector<FeatureView>& features() const { return features_; }  // sorted by key
  const FeatureView* find(std::string_view key) const;
  std::span<const std::string_view> bytes(const FeatureView& f) const {
    return {bytes_pool_.data() + f.first, f.count};
  }
  std::span<const float> floats(const FeatureView& f) const {
    return {float_pool_.data() + f.first, f.count};
  }
  std::span<const int64_t> int64s(const FeatureView& f) const {
    return {int64_pool_.data() + f.first, f.count};
  }

 private:
  friend Status parse_example(std::string_view payload, ExampleView* out);
  std::vector<FeatureView> features_;
  std::vector<std::string_view> bytes_pool_;
  std::vector<float> float_pool_;
  std::vector<int64_t> int64_pool_;
};

// Decodes a serialized Example into *out (reusing its buffers). Accepts packed and unpacked
// numbers, concatenated list chunks, and unknown fields; rejects malformed wire data with
// a DataLoss status whose offset is the byte position inside the payload.
Status parse_example(std::string_view payload, ExampleView* out);

// A parse_example error's message with its position inside the payload, for reports that
// locate the record itself (file and record offset).
std::string example_error_text(const Status& s);

}  // namespace rold::shards
