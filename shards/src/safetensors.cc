#include "rold/shards/safetensors.h"

#include <algorithm>
#include <cstring>
#include <set>

#include <nlohmann/json.hpp>

#include "rold/shards/file_io.h"
#include "rold/shards/utf8.h"

namespace rold::shards {

namespace {
constexpr uint64_t kMaxHeaderSize = 100'000'000;

struct DtypeEntry {
  const char* name;
  int bits;
  int rank;  // position in the reference enum (increasing alignment)
};
constexpr DtypeEntry kDtypes[] = {
    {"BOOL", 8, 0},         {"F4", 4, 1},           {"F6_E2M3", 6, 2},      {"F6_E3M2", 6, 3},
    {"U8", 8, 4},           {"I8", 8, 5},           {"F8_E5M2", 8, 6},      {"F8_E4M3", 8, 7},
    {"F8_E8M0", 8, 8},      {"F8_E4M3FNUZ", 8, 9},  {"F8_E5M2FNUZ", 8, 10}, {"I16", 16, 11},
    {"U16", 16, 12},        {"F16", 16, 13},        {"BF16", 16, 14},       {"I32", 32, 15},
    {"U32", 32, 16},        {"F32", 32, 17},        {"C64", 64, 18},        {"F64", 64, 19},
    {"I64", 64, 20},        {"U64", 64, 21}};

const DtypeEntry* find_dtype(std::string_view n) {
  for (const auto& d : kDtypes)
    if (n == d.name) return &d;
  return nullptr;
}

uint64_t read_le64(const char* p) {
  uint64_t v = 0;
  for (int i = 7; i >= 0; --i) v = (v << 8) | static_cast<unsigned char>(p[i]);
  return v;
}

// prod(shape) * bits, or false on overflow.
bool tensor_bits(const std::vector<int64_t>& shape, int bits, uint64_t* out) {
  uint64_t acc = static_cast<uint64_t>(bits);
  for (int64_t s : shape) {
    const uint64_t u = static_cast<uint64_t>(s);
    if (u != 0 && acc > ~uint64_t{0} / u) return false;
    acc *= u;
  }
  *out = acc;
  return true;
}
}  // namespace

int safetensors_dtype_bits(std::string_view dtype) {
  const auto* d = find_dtype(dtype);
  return d ? d->bits : 0;
}

Result<SafetensorsFile> SafetensorsFile::read(const std::string& path) {
  ROLD_ASSIGN_OR_RETURN(std::string bytes, shards::read_file(path));
  return parse(std::move(bytes), path);
}

Result<SafetensorsFile> SafetensorsFile::parse(std::string bytes, const std::string& path) {
  auto fail = [&](Status s) { return std::move(s).at_file(path); };
  if (bytes.size() < 8) return fail(data_loss("HeaderTooSmall: file is shorter than 8 bytes"));
  const uint64_t n = read_le64(bytes.data());
  if (n > kMaxHeaderSize)
    return fail(data_loss("HeaderTooLarge: header length " + std::to_string(n) +
                          " exceeds 100000000").at_offset(0));
  if (8 + n > bytes.size())
    return fail(data_loss("InvalidHeaderLength: header length " + std::to_string(n) +
                          " runs past the end of the file (" + std::to_string(bytes.size()) +
                          " bytes)").at_offset(0));
  const std::string_view header(bytes.data() + 8, n);
  if (const size_t bad = utf8_invalid_at(header); bad != std::string_view::npos)
    return fail(data_loss("InvalidHeader: header is not UTF-8").at_offset(8 + bad));

  std::set<std::string> seen;
  bool duplicate = false;
  std::string dup_name;
  nlohmann::json::parser_callback_t cb = [&](int depth, nlohmann::json::parse_event_t ev,
                                             nlohmann::json& parsed) {
    if (depth == 1 && ev == nlohmann::json::parse_event_t::key) {
      const std::string k = parsed.get<std::string>();
      if (!seen.insert(k).second && !duplicate) {
        duplicate = true;
        dup_name = k;
      }
    }
    return true;
  };
  nlohmann::json j = nlohmann::json::parse(header.begin(), header.end(), cb, false);
  if (j.is_discarded() || !j.is_object())
    return fail(data_loss("InvalidHeaderDeserialization: header is not a JSON object").at_offset(8));
  if (duplicate)
    return fail(data_loss("InvalidHeaderDeserialization: duplicate key '" + dup_name + "'")
                    .at_offset(8).at_key(dup_name));

  SafetensorsFile f;
  for (auto it = j.begin(); it != j.end(); ++it) {
    const std::string& name = it.key();
    const auto& v = it.value();
    if (name == "__metadata__") {
      if (!v.is_object())
        return fail(data_loss("InvalidHeaderDeserialization: __metadata__ is not an object").at_key(name));
      for (auto m = v.begin(); m != v.end(); ++m) {
        if (!m.value().is_string())
          return fail(data_loss("InvalidHeaderDeserialization: __metadata__ value '" + m.key() +
                                "' is not a string").at_key(name));
        f.metadata_[m.key()] = m.value().get<std::string>();
      }
      continue;
    }
    auto bad = [&](const std::string& why) {
      return fail(data_loss("InvalidHeaderDeserialization: tensor '" + name + "': " + why).at_key(name));
    };
    if (!v.is_object()) return bad("entry is not an object");
    for (auto m = v.begin(); m != v.end(); ++m)
      if (m.key() != "dtype" && m.key() != "shape" && m.key() != "data_offsets")
        return bad("unknown field '" + m.key() + "'");
    if (!v.contains("dtype") || !v["dtype"].is_string()) return bad("missing string dtype");
    if (!v.contains("shape") || !v["shape"].is_array()) return bad("missing shape array");
    if (!v.contains("data_offsets") || !v["data_offsets"].is_array() || v["data_offsets"].size() != 2)
      return bad("data_offsets must be [BEGIN, END]");
    TensorInfo t;
    t.name = name;
    t.dtype = v["dtype"].get<std::string>();
    if (!find_dtype(t.dtype)) return bad("unknown dtype '" + t.dtype + "'");
    for (const auto& s : v["shape"]) {
      if (!s.is_number_unsigned()) return bad("shape entries must be non-negative integers");
      t.shape.push_back(static_cast<int64_t>(s.get<uint64_t>()));
      if (t.shape.back() < 0) return bad("shape entry too large");
    }
    for (int k = 0; k < 2; ++k)
      if (!v["data_offsets"][k].is_number_unsigned()) return bad("offsets must be non-negative integers");
    t.begin = v["data_offsets"][0].get<uint64_t>();
    t.end = v["data_offsets"][1].get<uint64_t>();
    f.tensors_.push_back(std::move(t));
  }
  // offsets: contiguous from 0 in offset order, sizes match shapes, buffer fully covered
  std::vector<const TensorInfo*> by_off;
  for (const auto& t : f.tensors_) by_off.push_back(&t);
  std::sort(by_off.begin(), by_off.end(), [](const TensorInfo* a, const TensorInfo* b) {
    return a->begin != b->begin ? a->begin < b->begin : a->end < b->end;
  });
  uint64_t expect = 0;
  for (const TensorInfo* t : by_off) {
    if (t->begin != expect || t->end < t->begin)
      return fail(data_error("InvalidOffset: tensor '" + t->name + "' data_offsets [" +
                             std::to_string(t->begin) + ", " + std::to_string(t->end) +
                             "] (expected BEGIN " + std::to_string(expect) + ")").at_key(t->name));
    uint64_t bits = 0;
    if (!tensor_bits(t->shape, find_dtype(t->dtype)->bits, &bits))
      return fail(data_error("ValidationOverflow: tensor '" + t->name + "' size overflows").at_key(t->name));
    if (bits % 8 != 0)
      return fail(data_error("MisalignedSlice: tensor '" + t->name + "' is not a whole number of bytes").at_key(t->name));
    if (t->end - t->begin != bits / 8)
      return fail(data_error("TensorInvalidInfo: tensor '" + t->name + "' has " +
                             std::to_string(t->end - t->begin) + " bytes, its dtype and shape need " +
                             std::to_string(bits / 8)).at_key(t->name));
    expect = t->end;
  }
  if (8 + n + expect != bytes.size())
    return fail(data_loss("MetadataIncompleteBuffer: tensors cover " + std::to_string(expect) +
                          " bytes but the buffer holds " + std::to_string(bytes.size() - 8 - n))
                    .at_offset(8 + n + expect));
  std::sort(f.tensors_.begin(), f.tensors_.end(),
            [](const TensorInfo& a, const TensorInfo& b) { return a.name < b.name; });
  f.buffer_start_ = 8 + n;
  f.bytes_ = std::move(bytes);
  return f;
}

int64_t SafetensorsFile::values() const {
  int64_t n = 0;
  for (const auto& t : tensors_) {  // no overflow: parse checked prod(shape) * bits
    int64_t k = 1;
    for (int64_t d : t.shape) k *= d;
    n += k;
  }
  return n;
}

const TensorInfo* SafetensorsFile::find(const std::string& name) const {
  auto it = std::lower_bound(tensors_.begin(), tensors_.end(), name,
                             [](const TensorInfo& t, const std::string& n) { return t.name < n; });
  return (it != tensors_.end() && it->name == name) ? &*it : nullptr;
}

std::string_view SafetensorsFile::data(const TensorInfo& t) const {
  return std::string_view(bytes_.data() + buffer_start_ + t.begin, t.end - t.begin);
}

Result<std::string> serialize_safetensors(const std::vector<TensorRef>& tensors,
                                          const std::map<std::string, std::string>& metadata) {
  std::vector<const TensorRef*> order;
  std::set<std::string> names;
  for (const auto& t : tensors) {
    const auto* dt = find_dtype(t.dtype);
    if (!dt) return invalid_argument("unknown dtype '" + t.dtype + "'").at_key(t.name);
    if (t.name == "__metadata__" || !names.insert(t.name).second)
      return invalid_argument("duplicate or reserved tensor name").at_key(t.name);
    uint64_t bits = 0;
    if (!tensor_bits(t.shape, dt->bits, &bits) || bits % 8 != 0 || bits / 8 != t.data.size())
      return invalid_argument("tensor data size does not match dtype and shape").at_key(t.name);
    order.push_back(&t);
  }
  std::sort(order.begin(), order.end(), [](const TensorRef* a, const TensorRef* b) {
    const int ra = find_dtype(a->dtype)->rank, rb = find_dtype(b->dtype)->rank;
    return ra != rb ? ra > rb : a->name < b->name;
  });
  std::string h = "{";
  bool first = true;
  if (!metadata.empty()) {
    h += "\"__metadata__\":{";
    bool f2 = true;
    for (const auto& [k, v] : metadata) {
      if (!f2) h += ",";
      f2 = false;
      h += nlohmann::json(k).dump() + ":" + nlohmann::json(v).dump();
    }
    h += "}";
    first = false;
  }
  uint64_t off = 0;
  for (const TensorRef* t : order) {
    if (!first) h += ",";
    first = false;
    h += nlohmann::json(t->name).dump() + ":{\"dtype\":\"" + t->dtype + "\",\"shape\":[";
    for (size_t i = 0; i < t->shape.size(); ++i) {
      if (i) h += ",";
      h += std::to_string(t->shape[i]);
    }
    h += "],\"data_offsets\":[" + std::to_string(off) + "," + std::to_string(off + t->data.size()) + "]}";
    off += t->data.size();
  }
  h += "}";
  while (h.size() % 8 != 0) h += ' ';
  std::string out;
  out.reserve(8 + h.size() + off);
  uint64_t n = h.size();
  for (int i = 0; i < 8; ++i) out.push_back(static_cast<char>((n >> (8 * i)) & 0xFF));
  out += h;
  for (const TensorRef* t : order) out.append(t->data.data(), t->data.size());
  return out;
}

Status write_safetensors(const std::string& path, const std::vector<TensorRef>& tensors,
                         const std::map<std::string, std::string>& metadata) {
  ROLD_ASSIGN_OR_RETURN(std::string bytes, serialize_safetensors(tensors, metadata));
  return shards::write_file_atomic(path, bytes);
}

}  // namespace rold::shards
