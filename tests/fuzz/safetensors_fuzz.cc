// libFuzzer target: shards::SafetensorsFile::parse (formats.md 5.4), the reader of every
// checkpoint and of the trained image encoder. Beyond "no crash": an error is a DataLoss or
// DataError naming the file; a parsed file has its tensors sorted by name and found by find(),
// known dtypes, data slices of exactly prod(shape) * bits / 8 bytes that tile the buffer; and
// serialize_safetensors of what was parsed succeeds and parses back to the same tensors,
// bytes and metadata.
#include <cstdint>
#include <string>
#include <string_view>
#include <vector>

#include "fuzz_check.h"
#include "rold/shards/safetensors.h"

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  using namespace rold::shards;
  const std::string input(reinterpret_cast<const char*>(data), size);
  auto r = SafetensorsFile::parse(input, "fuzz/model.safetensors");
  if (!r.ok()) {
    FUZZ_CHECK(r.status().code() == rold::StatusCode::kDataLoss || r.status().code() == rold::StatusCode::kDataError);
    FUZZ_CHECK(r.status().file() == "fuzz/model.safetensors");
    return 0;
  }
  const SafetensorsFile& f = *r;
  uint64_t total = 0;
  std::vector<TensorRef> refs;
  for (size_t i = 0; i < f.tensors().size(); ++i) {
    const TensorInfo& t = f.tensors()[i];
    if (i) FUZZ_CHECK(f.tensors()[i - 1].name < t.name);
    FUZZ_CHECK(t.name != "__metadata__" && f.find(t.name) == &t);
    const int bits = safetensors_dtype_bits(t.dtype);
    FUZZ_CHECK(bits > 0 && t.begin <= t.end);
    uint64_t elements = 1;
    for (int64_t d : t.shape) {
      FUZZ_CHECK(d >= 0);
      elements *= static_cast<uint64_t>(d);  // no overflow: the parser checked prod * bits
    }
    FUZZ_CHECK(elements * static_cast<uint64_t>(bits) == (t.end - t.begin) * 8);
    const std::string_view d = f.data(t);
    FUZZ_CHECK(d.size() == t.end - t.begin);
    total += d.size();
    refs.push_back({t.name, t.dtype, t.shape, d});
  }
  FUZZ_CHECK(total <= size);
  auto bytes = serialize_safetensors(refs, f.metadata());
  FUZZ_CHECK(bytes.ok());
  auto again = SafetensorsFile::parse(*bytes, "fuzz/again.safetensors");
  FUZZ_CHECK(again.ok());
  FUZZ_CHECK(again->metadata() == f.metadata() && again->tensors().size() == f.tensors().size());
  for (size_t i = 0; i < f.tensors().size(); ++i) {
    const TensorInfo& a = f.tensors()[i];
    const TensorInfo& b = again->tensors()[i];
    FUZZ_CHECK(a.name == b.name && a.dtype == b.dtype && a.shape == b.shape);
    FUZZ_CHECK(f.data(a) == again->data(b));
  }
  return 0;
}
