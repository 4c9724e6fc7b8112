// A minimal protobuf wire writer, by hand, for the forms rold's encoder never emits (unpacked
// numbers, split lists, unknown fields, repeated keys, ...): the compat test's cases and the
// fuzz seeds. It shares no code with rold.
#pragma once

#include <bit>
#include <cstdint>
#include <string>

namespace rold::testing {

struct Wire {
  std::string s;
  Wire& varint(uint64_t v) {
    while (v >= 0x80) {
      s.push_back(static_cast<char>(v | 0x80));
      v >>= 7;
    }
    s.push_back(static_cast<char>(v));
    return *this;
  }
  Wire& tag(uint32_t field, int wire) { return varint((uint64_t{field} << 3) | static_cast<uint64_t>(wire)); }
  Wire& len(uint32_t field, const std::string& body) {
    tag(field, 2).varint(body.size());
    s += body;
    return *this;
  }
  Wire& fixed32(uint32_t field, uint32_t v) {
    tag(field, 5);
    for (int i = 0; i < 4; ++i) s.push_back(static_cast<char>(v >> (8 * i)));
    return *this;
  }
  Wire& fixed64(uint32_t field, uint64_t v) {
    tag(field, 1);
    for (int i = 0; i < 8; ++i) s.push_back(static_cast<char>(v >> (8 * i)));
    return *this;
  }
  Wire& f32(uint32_t field, float f) { return fixed32(field, std::bit_cast<uint32_t>(f)); }
  Wire& field_varint(uint32_t field, uint64_t v) { return tag(field, 0).varint(v); }
};

// One entry of Features.feature (a map<string, Feature>): key, then the Feature's bytes.
inline std::string entry(const std::string& key, const std::string& feature) {
  return Wire().len(1, key).len(2, feature).s;
}

}  // namespace rold::testing
