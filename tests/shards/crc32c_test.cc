#include "rold/shards/crc32c.h"

#include <gtest/gtest.h>

#include <random>
#include <string>

namespace rold::shards {
namespace {

struct Vector {
  std::string data;
  uint32_t crc;
};

std::vector<Vector> vectors() {
  std::string zeros(32, '\0'), ones(32, '\xff'), up(32, 0), down(32, 0);
  for (int i = 0; i < 32; ++i) {
    up[i] = static_cast<char>(i);
    down[i] = static_cast<char>(31 - i);
  }
  // formats.md 1.2 (TF's crc32c_test.cc, RFC 3720 B.4) and the standard check value.
  return {{zeros, 0x8a9136aa}, {ones, 0x62a8ab43}, {up, 0x46dd794e}, {down, 0x113fdb5c}, {"123456789", 0xe3069283},
          {"", 0}};
}

TEST(Crc32c, PortableMatchesVectors) {
  for (const auto& v : vectors()) EXPECT_EQ(crc32c_extend_portable(0, v.data.data(), v.data.size()), v.crc) << v.data.size();
}

TEST(Crc32c, HardwareMatchesVectors) {
  if (!crc32c_hardware_available()) GTEST_SKIP() << "no SSE4.2 on this CPU; the portable path is checked above";
  for (const auto& v : vectors()) EXPECT_EQ(crc32c_extend_hardware(0, v.data.data(), v.data.size()), v.crc);
}

TEST(Crc32c, DispatchMatchesVectors) {
  for (const auto& v : vectors()) EXPECT_EQ(crc32c(v.data), v.crc);
}

TEST(Crc32c, ImplementationsAgreeOnEveryLengthAndAlignment) {
  std::mt19937 rng(7);
  std::string buf(4096 + 16, '\0');
  for (char& c : buf) c = static_cast<char>(rng());
  for (size_t align = 0; align < 8; ++align)
    for (size_t n = 0; n < 300; ++n)
      ASSERT_EQ(crc32c_extend_portable(0, buf.data() + align, n), crc32c(buf.data() + align, n)) << align << " " << n;
  ASSERT_EQ(crc32c_extend_portable(0, buf.data(), 4096), crc32c(buf.data(), 4096));
}

TEST(Crc32c, ExtendEqualsWhole) {
  std::string s = "The quick brown fox jumps over the lazy dog, twice over.";
  for (size_t cut = 0; cut <= s.size(); ++cut)
    EXPECT_EQ(crc32c_extend(crc32c(s.data(), cut), s.data() + cut, s.size() - cut), crc32c(s));
}

TEST(Crc32c, MaskMatchesTensorFlow) {
  // formats.md 1.2: CRC("hello") = 0x9a71bb4c masks to 0x191c1fbb; Mask(0) = 0xa282ead8.
  EXPECT_EQ(crc32c(std::string_view("hello")), 0x9a71bb4cu);
  EXPECT_EQ(crc32c_mask(0x9a71bb4cu), 0x191c1fbbu);
  EXPECT_EQ(crc32c_mask(0), 0xa282ead8u);
  for (uint32_t c : {0u, 1u, 0xdeadbeefu, 0xffffffffu, 0x80000000u}) EXPECT_EQ(crc32c_unmask(crc32c_mask(c)), c);
}

}  // namespace
}  // namespace rold::shards
