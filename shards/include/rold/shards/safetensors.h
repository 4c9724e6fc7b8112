// safetensors files (formats.md section 5): 8-byte little-endian header length, JSON
// header, contiguous little-endian data. The writer orders tensors as the reference
// writer does (descending dtype alignment, then name), serializes __metadata__ first and
// pads the header with spaces to 8 bytes; the reader enforces every check of 5.4.
#pragma once

#include <cstdint>
#include <map>
#include <string>
#include <string_view>
#include <vector>

#include "rold/shards/status.h"

namespace rold::shards {

// Bits per element of a dtype name ("F32" -> 32); 0 when the name is unknown.
int safetensors_dtype_bits(std::string_view dtype);

struct TensorInfo {
  std::string name;
  std::string dtype;
  std::vector<int64_t> shape;
  uint64_t begin = 0, end = 0;  // into the byte buffer
};

// A parsed file: the whole file in memory, its header entries and metadata.
class SafetensorsFile {
 public:
  // Validates (5.4) and indexes bytes; path is used in error messages only.
  static Result<SafetensorsFile> parse(std::string bytes, const std::string& path = "");
  static Result<SafetensorsFile> read(const std::string& path);

  const std::map<std::string, std::string>& metadata() const { return metadata_; }
  const std::vector<TensorInfo>& tensors() const { return tensors_; }  // by name
  const TensorInfo* find(const std::string& name) const;
  // The number of values of every tensor together (a model file's parameter count).
  int64_t values() const;
  std::string_view data(const TensorInfo& t) const;

 private:
  std::string bytes_;
  uint64_t buffer_start_ = 0;
  std::map<std::string, std::string> metadata_;
  std::vector<TensorInfo> tensors_;
};

// One tensor to write; data must hold exactly prod(shape) * bits / 8 bytes.
struct TensorRef {
  std::string name;
  std::string dtype;
  std::vector<int64_t> shape;
  std::string_view data;
};

Result<std::string> serialize_safetensors(const std::vector<TensorRef>& tensors,
                                          const std::map<std::string, std::string>& metadata);
// Atomic write (temporary file, fsync, rename).
Status write_safetensors(const std::string& path, const std::vector<TensorRef>& tensors,
                         const std::map<std::string, std::string>& metadata);

}  // namespace rold::shards
