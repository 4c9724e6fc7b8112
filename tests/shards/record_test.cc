#include "rold/shards/record.h"

#include <gtest/gtest.h>

#include "rold/shards/crc32c.h"
#include "testing.h"

namespace rold::shards {
namespace {

using testing::bytes_of;

TEST(Record, HelloMatchesFormatsDoc) {
  std::string out;
  append_record("hello", &out);
  // formats.md 1.2
  EXPECT_EQ(out, bytes_of({0x05, 0, 0, 0, 0, 0, 0, 0, 0xea, 0xb2, 0x04, 0x3e}) + "hello" +
                     bytes_of({0xbb, 0x1f, 0x1c, 0x19}));
}

TEST(Record, EmptyPayloadMatchesFormatsDoc) {
  std::string out;
  append_record("", &out);
  EXPECT_EQ(out, bytes_of({0, 0, 0, 0, 0, 0, 0, 0, 0x29, 0x03, 0x98, 0x07, 0xd8, 0xea, 0x82, 0xa2}));
}

std::vector<std::string> payloads() {
  std::vector<std::string> p;
  for (int i = 0; i < 20; ++i) p.push_back(std::string(static_cast<size_t>(i * 37), static_cast<char>('a' + i)));
  return p;
}

TEST(RecordReader, RoundTripFromMemoryWithOffsetsAndStreamCrc) {
  std::string file;
  std::vector<uint64_t> offsets;
  for (const auto& p : payloads()) {
    offsets.push_back(file.size());
    append_record(p, &file);
  }
  RecordReader r(file, "mem", true);
  std::string_view got;
  for (size_t i = 0; i < payloads().size(); ++i) {
    auto more = r.next(&got);
    ASSERT_TRUE(more.ok()) << more.status().to_string();
    ASSERT_TRUE(*more);
    EXPECT_EQ(got, payloads()[i]);
    EXPECT_EQ(r.record_offset(), offsets[i]);
  }
  auto end = r.next(&got);
  ASSERT_TRUE(end.ok());
  EXPECT_FALSE(*end);
  EXPECT_EQ(r.position(), file.size());
  EXPECT_EQ(r.stream_crc(), crc32c(file));
}

TEST(RecordReader, EmptyInputIsZeroRecords) {
  RecordReader r(std::string_view(), "mem");
  std::string_view got;
  auto more = r.next(&got);
  ASSERT_TRUE(more.ok());
  EXPECT_FALSE(*more);
}

TEST(RecordReader, ReadsRecordsLargerThanItsChunkFromAFile) {
  testing::ScratchDir dir;
  std::string file;
  std::string big(20u << 20, 'x');  // larger than the reader's 8 MiB chunk
  for (size_t i = 0; i < big.size(); i += 4096) big[i] = static_cast<char>(i / 4096);
  append_record("small", &file);
  append_record(big, &file);
  append_record("tail", &file);
  testing::spit(dir / "f.tfrecord", file);
  auto in = InputFile::open(dir / "f.tfrecord");
  ASSERT_TRUE(in.ok());
  RecordReader r(&*in, true);
  std::string_view got;
  ASSERT_TRUE(*r.next(&got));
  EXPECT_EQ(got, "small");
  ASSERT_TRUE(*r.next(&got));
  EXPECT_EQ(got, big);
  ASSERT_TRUE(*r.next(&got));
  EXPECT_EQ(got, "tail");
  EXPECT_FALSE(*r.next(&got));
  EXPECT_EQ(r.stream_crc(), crc32c(file));
}

// Every truncation point of a 3-record file: at a boundary it is a clean shorter file;
// inside a header, "truncated record header" at the record start; inside the payload or
// footer, "truncated record payload" at record start + 12.
TEST(RecordReader, TruncationAtEveryByte) {
  std::string file;
  std::vector<uint64_t> starts;
  for (const char* p : {"first payload", "", "third one!"}) {
    starts.push_back(file.size());
    append_record(p, &file);
  }
  starts.push_back(file.size());
  for (size_t cut = 0; cut <= file.size(); ++cut) {
    RecordReader r(std::string_view(file.data(), cut), "f");
    std::string_view got;
    size_t records = 0;
    Status error;
    for (;;) {
      auto more = r.next(&got);
      if (!more.ok()) {
        error = more.status();
        break;
      }
      if (!*more) break;
      ++records;
    }
    size_t rec = 0;
    while (rec + 1 < starts.size() && starts[rec + 1] <= cut) ++rec;  // the record the cut falls in (or after the last)
    if (cut == starts[rec]) {
      EXPECT_TRUE(error.ok()) << cut << ": " << error.to_string();
      EXPECT_EQ(records, rec) << cut;
      continue;
    }
    ASSERT_FALSE(error.ok()) << "cut " << cut;
    EXPECT_EQ(error.code(), StatusCode::kDataLoss);
    EXPECT_EQ(error.file(), "f");
    EXPECT_EQ(records, rec);
    if (cut - starts[rec] < kRecordHeaderSize) {
      EXPECT_TRUE(error.message().starts_with("truncated record header")) << error.to_string();
      EXPECT_EQ(*error.offset(), starts[rec]);
    } else {
      EXPECT_TRUE(error.message().starts_with("truncated record payload")) << error.to_string();
      EXPECT_EQ(*error.offset(), starts[rec] + kRecordHeaderSize);
    }
  }
}

// Every single-bit flip: in the length or its CRC -> corrupted length at the record start;
// in the payload or its CRC -> corrupted payload at start + 12.
TEST(RecordReader, EveryBitFlipIsDetectedAndLocated) {
  std::string file;
  append_record("abc", &file);
  const uint64_t second = file.size();
  append_record("payload with some bytes", &file);
  for (size_t byte = second; byte < file.size(); ++byte)
    for (int bit = 0; bit < 8; ++bit) {
      std::string bad = file;
      bad[byte] = static_cast<char>(bad[byte] ^ (1 << bit));
      RecordReader r(bad, "f");
      std::string_view got;
      ASSERT_TRUE(*r.next(&got));
      auto more = r.next(&got);
      ASSERT_FALSE(more.ok()) << byte << ":" << bit;
      const Status& s = more.status();
      if (byte - second < kRecordHeaderSize) {
        EXPECT_TRUE(s.message().starts_with("corrupted record length")) << s.to_string();
        EXPECT_EQ(*s.offset(), second);
      } else {
        EXPECT_TRUE(s.message().starts_with("corrupted record payload")) << s.to_string();
        EXPECT_EQ(*s.offset(), second + kRecordHeaderSize);
      }
      // The reader stays failed.
      EXPECT_FALSE(r.next(&got).ok());
    }
}

TEST(RecordReader, HugeLengthWithValidChecksumIsTruncationNotAllocation) {
  std::string file(kRecordHeaderSize, '\0');
  record_header(uint64_t{1} << 60, file.data());
  file += "short";
  RecordReader r(file, "f");
  std::string_view got;
  auto more = r.next(&got);
  ASSERT_FALSE(more.ok());
  EXPECT_TRUE(more.status().message().starts_with("truncated record payload")) << more.status().to_string();
  EXPECT_EQ(*more.status().offset(), 12u);
}

TEST(ParseRecord, ReportsTheSameErrorsOnMemory) {
  std::string file;
  append_record("xyz", &file);
  std::string_view body;
  EXPECT_TRUE(parse_record(file.data(), file.size(), 100, &body).ok());
  EXPECT_EQ(body, "xyz");
  Status s = parse_record(file.data(), 5, 100, &body);
  EXPECT_EQ(s.message().substr(0, 23), "truncated record header");
  EXPECT_EQ(*s.offset(), 100u);
  s = parse_record(file.data(), file.size() - 1, 100, &body);
  EXPECT_EQ(s.message().substr(0, 24), "truncated record payload");
  EXPECT_EQ(*s.offset(), 112u);
}

}  // namespace
}  // namespace rold::shards
