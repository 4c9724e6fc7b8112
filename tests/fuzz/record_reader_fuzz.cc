// libFuzzer target: RecordReader over memory, iterated to the end or the first error.
// Beyond "no crash": every record returned is one parse_record also accepts at the same
// offset; an error is DataLoss with the reader's name, an offset inside the input and the
// same kind and offset parse_record gives; a clean end consumed exactly the input, whose
// stream CRC is then the CRC of the input; a failed reader stays failed.
#include <cstdint>
#include <string>
#include <string_view>

#include "fuzz_check.h"
#include "rold/shards/crc32c.h"
#include "rold/shards/record.h"

namespace {

std::string_view kind_of(const std::string& message) {
  for (std::string_view k :
       {"truncated record header", "corrupted record length", "truncated record payload", "corrupted record payload"})
    if (message.starts_with(k)) return k;
  return {};
}

}  // namespace

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  using namespace rold::shards;
  const char* bytes = reinterpret_cast<const char*>(data);
  const std::string_view input(bytes, size);
  RecordReader reader(input, "fuzz-input", /*whole_file_crc=*/true);
  uint64_t expect_offset = 0;
  for (;;) {
    std::string_view payload;
    auto got = reader.next(&payload);
    if (!got.ok()) {
      const rold::Status& s = got.status();
      FUZZ_CHECK(s.code() == rold::StatusCode::kDataLoss);
      FUZZ_CHECK(s.file() == "fuzz-input");
      FUZZ_CHECK(s.offset().has_value());
      FUZZ_CHECK(*s.offset() == expect_offset || *s.offset() == expect_offset + kRecordHeaderSize);
      FUZZ_CHECK(!kind_of(s.message()).empty());
      // The one-shot parser agrees on what is wrong and where.
      std::string_view p;
      rold::Status direct = parse_record(bytes + expect_offset, size - expect_offset, expect_offset, &p);
      FUZZ_CHECK(!direct.ok());
      FUZZ_CHECK(kind_of(direct.message()) == kind_of(s.message()));
      FUZZ_CHECK(direct.offset() == s.offset());
      // Failed stays failed.
      auto again = reader.next(&payload);
      FUZZ_CHECK(!again.ok() && again.status().message() == s.message());
      break;
    }
    if (!*got) {
      FUZZ_CHECK(reader.position() == size);
      FUZZ_CHECK(expect_offset == size);
      FUZZ_CHECK(reader.stream_crc() == crc32c(data, size));
      auto again = reader.next(&payload);
      FUZZ_CHECK(again.ok() && !*again);
      break;
    }
    FUZZ_CHECK(reader.record_offset() == expect_offset);
    FUZZ_CHECK(reader.position() == expect_offset + kRecordOverhead + payload.size());
    FUZZ_CHECK(reader.position() <= size);
    std::string_view direct_payload;
    FUZZ_CHECK(parse_record(bytes + expect_offset, size - expect_offset, expect_offset, &direct_payload).ok());
    FUZZ_CHECK(direct_payload == payload);
    // Re-framing the payload reproduces the input's bytes.
    std::string framed;
    append_record(payload, &framed);
    FUZZ_CHECK(input.substr(expect_offset, framed.size()) == framed);
    expect_offset = reader.position();
  }
  return 0;
}
