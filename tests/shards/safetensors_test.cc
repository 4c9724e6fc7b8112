// shards/src/safetensors.cc: byte layout of the writer, round trip, and a corpus of bad
// inputs with the error each must give (formats.md 5.4).
#include "rold/shards/safetensors.h"

#include <gtest/gtest.h>

#include <cstring>

namespace rold::shards {
namespace {

std::string with_header(const std::string& header, const std::string& buffer) {
  std::string out(8, '\0');
  const uint64_t n = header.size();
  for (int i = 0; i < 8; ++i) out[i] = char((n >> (8 * i)) & 0xFF);
  return out + header + buffer;
}

// A header of the tensors given as {name, dtype, shape, data_offsets} (the last two as JSON).
struct Entry {
  const char *name, *dtype, *shape, *offsets;
};
std::string header_of(std::initializer_list<Entry> tensors) {
  std::string h = "{";
  for (const Entry& t : tensors)
    h += std::string(h.size() > 1 ? "," : "") + "\"" + t.name + "\":{\"dtype\":\"" + t.dtype +
         "\",\"shape\":" + t.shape + ",\"data_offsets\":" + t.offsets + "}";
  return h + "}";
}

TEST(Safetensors, WriterLayoutIsTheReferenceOne) {
  const float a[2] = {1.f, 2.f};
  const uint16_t b[3] = {1, 2, 3};
  const float c[1] = {3.f};
  std::vector<TensorRef> t{
      {"b", "F16", {3}, std::string_view(reinterpret_cast<const char*>(b), 6)},
      {"z", "F32", {1}, std::string_view(reinterpret_cast<const char*>(c), 4)},
      {"a", "F32", {2, 1}, std::string_view(reinterpret_cast<const char*>(a), 8)}};
  auto bytes = serialize_safetensors(t, {{"config", "{\"d\":1}"}});
  ASSERT_TRUE(bytes.ok());
  uint64_t n = 0;
  std::memcpy(&n, bytes->data(), 8);
  EXPECT_EQ(n % 8, 0u);
  const std::string header = bytes->substr(8, n);
  // __metadata__ first, then F32 (higher alignment) by name, then F16
  const std::string expect =
      "{\"__metadata__\":{\"config\":\"{\\\"d\\\":1}\"},"
      "\"a\":{\"dtype\":\"F32\",\"shape\":[2,1],\"data_offsets\":[0,8]},"
      "\"z\":{\"dtype\":\"F32\",\"shape\":[1],\"data_offsets\":[8,12]},"
      "\"b\":{\"dtype\":\"F16\",\"shape\":[3],\"data_offsets\":[12,18]}}";
  EXPECT_EQ(header.substr(0, expect.size()), expect);
  EXPECT_EQ(header.find_first_not_of(' ', expect.size()), std::string::npos);
  EXPECT_EQ(bytes->size(), 8 + n + 18);

  auto f = SafetensorsFile::parse(*bytes);
  ASSERT_TRUE(f.ok()) << f.status().to_string();
  EXPECT_EQ(f->metadata().at("config"), "{\"d\":1}");
  ASSERT_NE(f->find("a"), nullptr);
  EXPECT_EQ(f->find("a")->shape, (std::vector<int64_t>{2, 1}));
  float back[2];
  std::memcpy(back, f->data(*f->find("a")).data(), 8);
  EXPECT_EQ(back[1], 2.f);
  EXPECT_EQ(f->data(*f->find("b")).size(), 6u);
  EXPECT_EQ(f->values(), 2 + 1 + 3);
}

TEST(Safetensors, AcceptsNameOrderedUnpaddedFilesAndEmptyTensors) {
  const std::string h =
      header_of({{"w", "U8", "[2]", "[0,2]"}, {"e", "F32", "[0,3]", "[2,2]"}, {"s", "U8", "[]", "[2,3]"}});
  auto f = SafetensorsFile::parse(with_header(h, "abc"));
  ASSERT_TRUE(f.ok()) << f.status().to_string();
  EXPECT_EQ(f->tensors().size(), 3u);
  EXPECT_EQ(f->data(*f->find("s")), "c");
  EXPECT_EQ(f->values(), 2 + 0 + 1);  // a scalar (shape []) is one value, an empty tensor none
}

struct BadCase {
  const char* what;
  std::string bytes;
  const char* error;  // the error text must contain this
};

TEST(Safetensors, BadInputsCorpus) {
  const std::string ok_entry = header_of({{"x", "F32", "[1]", "[0,4]"}});
  std::string huge(8, '\0');
  huge[4] = 0x01;  // 2^32
  std::string too_long = with_header(ok_entry, "1234");
  too_long[0] = char(0xF0);  // header length past the end
  std::vector<BadCase> cases{
      {"shorter than 8 bytes", "abc", "HeaderTooSmall"},
      {"header length > 100 MB", huge, "HeaderTooLarge"},
      {"header past end of file", too_long, "InvalidHeaderLength"},
      {"truncated header", with_header(ok_entry, "1234").substr(0, 20), "InvalidHeaderLength"},
      {"not UTF-8", with_header("{\"\xff\":1}", ""), "InvalidHeader"},
      {"not JSON", with_header("{\"x\":", ""), "InvalidHeaderDeserialization"},
      {"metadata value not a string", with_header("{\"__metadata__\":{\"a\":1}}", ""), "InvalidHeaderDeserialization"},
      {"duplicate key", with_header(header_of({{"x", "U8", "[1]", "[0,1]"}, {"x", "U8", "[1]", "[1,2]"}}), "ab"),
       "duplicate key 'x'"},
      {"unknown dtype", with_header(header_of({{"x", "F33", "[1]", "[0,4]"}}), "1234"), "unknown dtype"},
      {"negative shape", with_header(header_of({{"x", "F32", "[-1]", "[0,4]"}}), "1234"), "non-negative"},
      {"first offset not 0", with_header(header_of({{"x", "U8", "[1]", "[1,2]"}}), "ab"), "InvalidOffset"},
      {"hole between tensors",
       with_header(header_of({{"x", "U8", "[1]", "[0,1]"}, {"y", "U8", "[1]", "[2,3]"}}), "abc"),
       "InvalidOffset: tensor 'y'"},
      {"overlap", with_header(header_of({{"x", "U8", "[2]", "[0,2]"}, {"y", "U8", "[1]", "[1,2]"}}), "ab"),
       "InvalidOffset"},
      {"end before begin", with_header(header_of({{"x", "U8", "[0]", "[0,0]"}, {"y", "U8", "[1]", "[0,1]"}}), "a"), ""},
      {"size overflow", with_header(header_of({{"x", "F64", "[4294967296,4294967296]", "[0,8]"}}), "12345678"),
       "ValidationOverflow"},
      {"misaligned slice", with_header(header_of({{"x", "F4", "[3]", "[0,1]"}}), "a"), "MisalignedSlice"},
      {"size does not match shape", with_header(header_of({{"x", "F32", "[2]", "[0,4]"}}), "1234"),
       "TensorInvalidInfo"},
      {"trailing bytes", with_header(ok_entry, "12345"), "MetadataIncompleteBuffer"},
      {"truncated buffer", with_header(ok_entry, "123"), "MetadataIncompleteBuffer"},
  };
  for (const auto& c : cases) {
    auto f = SafetensorsFile::parse(c.bytes, "bad.safetensors");
    if (std::string(c.what) == "end before begin") {
      // a zero-size tensor at 0 followed by one at 0 is legal (both contiguous); keep the
      // case as a guard that the loader does not reject it.
      EXPECT_TRUE(f.ok()) << c.what << ": " << f.status().to_string();
      continue;
    }
    ASSERT_FALSE(f.ok()) << c.what;
    EXPECT_NE(f.status().to_string().find(c.error), std::string::npos)
        << c.what << ": " << f.status().to_string();
    EXPECT_NE(f.status().to_string().find("bad.safetensors"), std::string::npos) << c.what;
  }
  // END < BEGIN
  auto f = SafetensorsFile::parse(with_header(
      header_of({{"x", "U8", "[0]", "[0,0]"}, {"y", "U8", "[1]", "[0,1]"}, {"z", "U8", "[0]", "[1,0]"}}), "a"));
  ASSERT_FALSE(f.ok());
  EXPECT_NE(f.status().message().find("InvalidOffset"), std::string::npos) << f.status().to_string();
}

TEST(Safetensors, WriterRejectsInconsistentTensors) {
  const float a[2] = {1.f, 2.f};
  std::vector<TensorRef> t{{"a", "F32", {3}, std::string_view(reinterpret_cast<const char*>(a), 8)}};
  EXPECT_FALSE(serialize_safetensors(t, {}).ok());
  t = {{"a", "F32", {2}, std::string_view(reinterpret_cast<const char*>(a), 8)},
       {"a", "F32", {2}, std::string_view(reinterpret_cast<const char*>(a), 8)}};
  EXPECT_FALSE(serialize_safetensors(t, {}).ok());
}

}  // namespace
}  // namespace rold::shards
