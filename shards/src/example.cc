#include "rold/shards/example.h"

#include <algorithm>
#include <cstring>

namespace rold::shards {
namespace {

// ---- wire helpers ---------------------------------------------------------------

constexpr int kVarint = 0, kFixed64 = 1, kLen = 2, kFixed32 = 5;

size_t varint_size(uint64_t v) {
  size_t n = 1;
  while (v >= 0x80) {
    v >>= 7;
    ++n;
  }
  return n;
}

char* put_varint(char* p, uint64_t v) {
  while (v >= 0x80) {
    *p++ = static_cast<char>(v | 0x80);
    v >>= 7;
  }
  *p++ = static_cast<char>(v);
  return p;
}

// A length-delimited field's total size given its body size.
uint64_t len_field_size(uint64_t body) { return 1 + varint_size(body) + body; }

char* put_len_header(char* p, uint8_t tag, uint64_t body) {
  *p++ = static_cast<char>(tag);
  return put_varint(p, body);
}

// A length-delimited field with its body. Empty views may have a null data(): no memcpy then.
char* put_bytes(char* p, uint8_t tag, std::string_view body) {
  p = put_len_header(p, tag, body.size());
  if (!body.empty()) std::memcpy(p, body.data(), body.size());
  return p + body.size();
}

class Cursor {
 public:
  Cursor(std::string_view data, size_t base) : p_(data.data()), end_(data.data() + data.size()),
                                               begin_(data.data()), base_(base) {}
  bool done() const { return p_ == end_; }
  size_t offset() const { return base_ + static_cast<size_t>(p_ - begin_); }

  Status varint(uint64_t* v) {
    uint64_t result = 0;
    for (int shift = 0; shift < 64; shift += 7) {
      if (p_ == end_) return error("truncated varint");
      uint8_t b = static_cast<uint8_t>(*p_++);
      result |= static_cast<uint64_t>(b & 0x7F) << shift;
      if ((b & 0x80) == 0) {
        *v = result;
        return {};
      }
    }
    return error("varint longer than 10 bytes");
  }
  Status tag(uint32_t* field, int* wire) {
    uint64_t t = 0;
    ROLD_RETURN_IF_ERROR(varint(&t));
    *field = static_cast<uint32_t>(t >> 3);
    *wire = static_cast<int>(t & 7);
    if (*field == 0) return error("field number 0");
    return {};
  }
  Status bytes(std::string_view* out, size_t* body_offset) {
    uint64_t n = 0;
    ROLD_RETURN_IF_ERROR(varint(&n));
    if (n > static_cast<uint64_t>(end_ - p_))
      return error("length " + std::to_string(n) + " runs past the end of its message");
    *body_offset = offset();
    *out = std::string_view(p_, n);
    p_ += n;
    return {};
  }
  Status fixed32(uint32_t* v) {
    if (end_ - p_ < 4) return error("truncated fixed32");
    std::memcpy(v, p_, 4);
    p_ += 4;
    return {};
  }
  Status skip(int wire) {
    uint64_t v = 0;
    std::string_view s;
    size_t o;
    switch (wire) {
      case kVarint: return varint(&v);
      case kFixed64:
        if (end_ - p_ < 8) return error("truncated fixed64");
        p_ += 8;
        return {};
      case kLen: return bytes(&s, &o);
      case kFixed32:
        if (end_ - p_ < 4) return error("truncated fixed32");
        p_ += 4;
        return {};
      default: return error("unsupported wire type " + std::to_string(wire));
    }
  }
  Status error(const std::string& what) const {
    return data_loss("malformed tf.train.Example: " + what).at_offset(offset());
  }

 private:
  const char* p_;
  const char* end_;
  const char* begin_;
  size_t base_;
};

Status wrong_wire(const Cursor& c, const char* what, int wire) {
  return c.error(std::string(what) + " has wire type " + std::to_string(wire));
}

}  // namespace

const char* feature_kind_name(FeatureKind kind) {
  switch (kind) {
    case FeatureKind::kNone: return "none";
    case FeatureKind::kBytes: return "bytes_list";
    case FeatureKind::kFloat: return "float_list";
    case FeatureKind::kInt64: return "int64_list";
  }
  return "unknown";
}

// ---- ExampleBuilder ---------------------------------------------------------------

void ExampleBuilder::clear() {
  entries_.clear();
  bytes_pool_.clear();
}

void ExampleBuilder::add_bytes(std::string_view key, std::span<const std::string_view> values) {
  entries_.push_back({key, FeatureKind::kBytes, static_cast<uint32_t>(bytes_pool_.size()),
                      static_cast<uint32_t>(values.size()), nullptr});
  bytes_pool_.insert(bytes_pool_.end(), values.begin(), values.end());
}

void ExampleBuilder::add_bytes(std::string_view key, std::span<const std::string> values) {
  entries_.push_back({key, FeatureKind::kBytes, static_cast<uint32_t>(bytes_pool_.size()),
                      static_cast<uint32_t>(values.size()), nullptr});
  for (const auto& v : values) bytes_pool_.emplace_back(v);
}

void ExampleBuilder::add_floats(std::string_view key, std::span<const float> values) {
  entries_.push_back({key, FeatureKind::kFloat, 0, static_cast<uint32_t>(values.size()),
                      values.data()});
}

void ExampleBuilder::add_int64s(std::string_view key, std::span<const int64_t> values) {
  entries_.push_back({key, FeatureKind::kInt64, 0, static_cast<uint32_t>(values.size()),
                      values.data()});
}

void ExampleBuilder::serialize(std::string* out) {
  std::sort(entries_.begin(), entries_.end(),
            [](const Entry& a, const Entry& b) { return a.key < b.key; });
  // Sizes first: protobuf writes each length before its body.
  uint64_t features_body = 0;
  for (Entry& e : entries_) {
    e.packed_size = 0;
    e.list_size = 0;
    switch (e.kind) {
      case FeatureKind::kBytes:
        for (uint32_t i = 0; i < e.count; ++i)
          e.list_size += len_field_size(bytes_pool_[e.first + i].size());
        break;
      case FeatureKind::kFloat:
        e.packed_size = 4ull * e.count;
        break;
      case FeatureKind::kInt64: {
        const auto* v = static_cast<const int64_t*>(e.data);
        for (uint32_t i = 0; i < e.count; ++i)
          e.packed_size += varint_size(static_cast<uint64_t>(v[i]));
        break;
      }
      case FeatureKind::kNone: break;
    }
    // An empty packed list is omitted, as protobuf does: Feature{float_list{}} = 12 00.
    if (e.kind != FeatureKind::kBytes && e.count > 0) e.list_size = len_field_size(e.packed_size);
    e.feature_size = e.kind == FeatureKind::kNone ? 0 : len_field_size(e.list_size);
    e.entry_size = len_field_size(e.key.size()) + len_field_size(e.feature_size);
    features_body += len_field_size(e.entry_size);
  }
  out->resize(len_field_size(features_body));
  char* p = out->data();
  p = put_len_header(p, 0x0a, features_body);  // Example.features
  for (const Entry& e : entries_) {
    p = put_len_header(p, 0x0a, e.entry_size);  // Features.feature: one map entry
    p = put_bytes(p, 0x0a, e.key);  // entry key
    p = put_len_header(p, 0x12, e.feature_size);  // entry value: Feature
    if (e.kind == FeatureKind::kNone) continue;
    // Feature.bytes_list = 1, float_list = 2, int64_list = 3, each a list with field 1.
    p = put_len_header(p, static_cast<uint8_t>((static_cast<int>(e.kind) << 3) | kLen), e.list_size);
    if (e.kind == FeatureKind::kBytes) {
      for (uint32_t i = 0; i < e.count; ++i) {
        p = put_bytes(p, 0x0a, bytes_pool_[e.first + i]);
      }
    } else if (e.count > 0) {
      p = put_len_header(p, 0x0a, e.packed_size);
      if (e.kind == FeatureKind::kFloat) {
        std::memcpy(p, e.data, e.packed_size);  // count > 0 here, so data is not null
        p += e.packed_size;
      } else {
        const auto* v = static_cast<const int64_t*>(e.data);
        for (uint32_t i = 0; i < e.count; ++i) p = put_varint(p, static_cast<uint64_t>(v[i]));
      }
    }
  }
  out->resize(static_cast<size_t>(p - out->data()));
}

// ---- decoding ------------------------------------------------------------------------

std::string example_error_text(const Status& s) {
  return s.message() + " (payload byte " + std::to_string(s.offset().value_or(0)) + ")";
}

const FeatureView* ExampleView::find(std::string_view key) const {
  auto it = std::lower_bound(features_.begin(), features_.end(), key,
                             [](const FeatureView& f, std::string_view k) { return f.key < k; });
  return it != features_.end() && it->key == key ? &*it : nullptr;
}

namespace {

struct Pools {
  std::vector<std::string_view>* bytes;
  std::vector<float>* floats;
  std::vector<int64_t>* ints;
};

Status parse_list(std::string_view body, size_t base, FeatureKind kind, Pools pools) {
  Cursor c(body, base);
  while (!c.done()) {
    uint32_t field;
    int wire;
    ROLD_RETURN_IF_ERROR(c.tag(&field, &wire));
    if (field != 1) {
      ROLD_RETURN_IF_ERROR(c.skip(wire));
      continue;
    }
    switch (kind) {
      case FeatureKind::kBytes: {
        if (wire != kLen) return wrong_wire(c, "BytesList.value", wire);
        std::string_view v;
        size_t o;
        ROLD_RETURN_IF_ERROR(c.bytes(&v, &o));
        pools.bytes->push_back(v);
        break;
      }
      case FeatureKind::kFloat: {
        if (wire == kFixed32) {
          uint32_t bits = 0;
          ROLD_RETURN_IF_ERROR(c.fixed32(&bits));
          float f;
          std::memcpy(&f, &bits, 4);
          pools.floats->push_back(f);
        } else if (wire == kLen) {
          std::string_view v;
          size_t o;
          ROLD_RETURN_IF_ERROR(c.bytes(&v, &o));
          if (v.size() % 4 != 0)
            return data_loss("malformed tf.train.Example: packed FloatList of " +
                             std::to_string(v.size()) + " bytes, not a multiple of 4")
                .at_offset(o);
          size_t n = v.size() / 4, old = pools.floats->size();
          pools.floats->resize(old + n);
          if (n > 0) std::memcpy(pools.floats->data() + old, v.data(), v.size());  // v may be empty and null
        } else {
          return wrong_wire(c, "FloatList.value", wire);
        }
        break;
      }
      case FeatureKind::kInt64: {
        uint64_t v = 0;
        if (wire == kVarint) {
          ROLD_RETURN_IF_ERROR(c.varint(&v));
          pools.ints->push_back(static_cast<int64_t>(v));
        } else if (wire == kLen) {
          std::string_view packed;
          size_t o;
          ROLD_RETURN_IF_ERROR(c.bytes(&packed, &o));
          Cursor pc(packed, o);
          while (!pc.done()) {
            ROLD_RETURN_IF_ERROR(pc.varint(&v));
            pools.ints->push_back(static_cast<int64_t>(v));
          }
        } else {
          return wrong_wire(c, "Int64List.value", wire);
        }
        break;
      }
      case FeatureKind::kNone: break;
    }
  }
  return {};
}

size_t pool_size(FeatureKind kind, const Pools& pools) {
  switch (kind) {
    case FeatureKind::kBytes: return pools.bytes->size();
    case FeatureKind::kFloat: return pools.floats->size();
    case FeatureKind::kInt64: return pools.ints->size();
    case FeatureKind::kNone: return 0;
  }
  return 0;
}

void truncate_pool(FeatureKind kind, size_t n, const Pools& pools) {
  switch (kind) {
    case FeatureKind::kBytes: pools.bytes->resize(n); break;
    case FeatureKind::kFloat: pools.floats->resize(n); break;
    case FeatureKind::kInt64: pools.ints->resize(n); break;
    case FeatureKind::kNone: break;
  }
}

// Feature: a oneof of the three lists. The same list twice merges (concatenates);
// a different list replaces the earlier one. A value field seen twice in one map entry
// merges into the same *f, as protobuf merges repeated embedded messages.
Status parse_feature(std::string_view body, size_t base, FeatureView* f, Pools pools) {
  Cursor c(body, base);
  while (!c.done()) {
    uint32_t field;
    int wire;
    ROLD_RETURN_IF_ERROR(c.tag(&field, &wire));
    if (field < 1 || field > 3) {
      ROLD_RETURN_IF_ERROR(c.skip(wire));
      continue;
    }
    if (wire != kLen) return wrong_wire(c, "Feature list", wire);
    auto kind = static_cast<FeatureKind>(field);  // 1 bytes, 2 float, 3 int64
    if (kind != f->kind) {
      truncate_pool(f->kind, f->first, pools);  // drop the replaced list's values
      f->kind = kind;
      f->first = static_cast<uint32_t>(pool_size(kind, pools));
    }
    std::string_view list;
    size_t o;
    ROLD_RETURN_IF_ERROR(c.bytes(&list, &o));
    ROLD_RETURN_IF_ERROR(parse_list(list, o, kind, pools));
  }
  f->count = static_cast<uint32_t>(pool_size(f->kind, pools) - f->first);
  return {};
}

}  // namespace

Status parse_example(std::string_view payload, ExampleView* out) {
  out->features_.clear();
  out->bytes_pool_.clear();
  out->float_pool_.clear();
  out->int64_pool_.clear();
  Pools pools{&out->bytes_pool_, &out->float_pool_, &out->int64_pool_};
  Cursor ex(payload, 0);
  while (!ex.done()) {
    uint32_t field;
    int wire;
    ROLD_RETURN_IF_ERROR(ex.tag(&field, &wire));
    if (field != 1) {
      ROLD_RETURN_IF_ERROR(ex.skip(wire));
      continue;
    }
    if (wire != kLen) return wrong_wire(ex, "Example.features", wire);
    std::string_view features;
    size_t fo;
    ROLD_RETURN_IF_ERROR(ex.bytes(&features, &fo));
    Cursor fc(features, fo);
    while (!fc.done()) {
      ROLD_RETURN_IF_ERROR(fc.tag(&field, &wire));
      if (field != 1) {
        ROLD_RETURN_IF_ERROR(fc.skip(wire));
        continue;
      }
      if (wire != kLen) return wrong_wire(fc, "Features.feature", wire);
      std::string_view entry;
      size_t eo;
      ROLD_RETURN_IF_ERROR(fc.bytes(&entry, &eo));
      Cursor ec(entry, eo);
      FeatureView f;
      while (!ec.done()) {
        ROLD_RETURN_IF_ERROR(ec.tag(&field, &wire));
        if (field == 1 && wire == kLen) {
          size_t ko;
          ROLD_RETURN_IF_ERROR(ec.bytes(&f.key, &ko));
        } else if (field == 2 && wire == kLen) {
          std::string_view value;
          size_t vo;
          ROLD_RETURN_IF_ERROR(ec.bytes(&value, &vo));
          ROLD_RETURN_IF_ERROR(parse_feature(value, vo, &f, pools));
        } else if (field == 1 || field == 2) {
          return wrong_wire(ec, "map entry", wire);
        } else {
          ROLD_RETURN_IF_ERROR(ec.skip(wire));
        }
      }
      out->features_.push_back(f);
    }
  }
  // Sorted by key; for a repeated key the last entry wins. Values of the losers stay in the
  // pools unreferenced, which is harmless.
  std::stable_sort(out->features_.begin(), out->features_.end(),
                   [](const FeatureView& a, const FeatureView& b) { return a.key < b.key; });
  auto& fs = out->features_;
  size_t w = 0;
  for (size_t r = 0; r < fs.size(); ++r) {
    if (r + 1 < fs.size() && fs[r + 1].key == fs[r].key) continue;
    fs[w++] = fs[r];
  }
  fs.resize(w);
  return {};
}

}  // namespace rold::shards
