// TFRecord framing (formats.md section 1): per record, a little-endian uint64 length, the
// masked CRC-32C of those 8 bytes, the payload, the masked CRC-32C of the payload.
#pragma once

#include <cstdint>
#include <string>
#include <string_view>
#include <vector>

#include "rold/shards/file_io.h"
#include "rold/shards/status.h"

namespace rold::shards {

inline constexpr size_t kRecordHeaderSize = 12;
inline constexpr size_t kRecordFooterSize = 4;
inline constexpr size_t kRecordOverhead = kRecordHeaderSize + kRecordFooterSize;

// Appends one framed record to out.
void append_record(std::string_view payload, std::string* out);

// The 12-byte header and the 4-byte footer of a record, for writers that stream payloads.
void record_header(uint64_t length, char out[kRecordHeaderSize]);
void record_footer(std::string_view payload, char out[kRecordFooterSize]);

// Checks the record that starts at data[0]; avail is the number of bytes that follow
// (including data[0]); file_offset is data[0]'s position, used in errors. On success sets
// *payload to a view into data. Errors (all DataLoss, messages as TF's reader gives them):
//   "truncated record header"  at file_offset   (1..11 bytes left)
//   "corrupted record length"  at file_offset   (header checksum mismatch)
//   "truncated record payload" at file_offset+12
//   "corrupted record payload" at file_offset+12 (payload checksum mismatch)
Status parse_record(const char* data, uint64_t avail, uint64_t file_offset,
                    std::string_view* payload);

// Sequential reader over a byte source. Reuses one buffer: no allocation per record once
// the largest record has been seen. Optionally checksums the whole stream as it goes.
class RecordReader {
 public:
  // Reads from a file from its beginning; errors name file.path().
  explicit RecordReader(InputFile* file, bool whole_file_crc = false);
  // Reads from memory (fuzzing, tests); errors name `name`.
  RecordReader(std::string_view memory, std::string name, bool whole_file_crc = false);

  // Next record: true and *payload set (valid until the next call), false at a clean end
  // of stream, or a DataLoss/IoError status. After an error the reader stays failed.
  Result<bool> next(std::string_view* payload);

  // Offset of the record last returned (of its header).
  uint64_t record_offset() const { return record_offset_; }
  // Bytes consumed so far.
  uint64_t position() const { return pos_; }
  // CRC-32C of every byte read so far (of the whole file once next() returned false).
  uint32_t stream_crc() const { return stream_crc_; }
  const std::string& name() const { return name_; }

 private:
  Status fill(size_t need);  // ensure `need` bytes are buffered, fewer only at end of input

  InputFile* file_ = nullptr;
  std::string_view memory_;
  std::string name_;
  bool crc_stream_;
  uint32_t stream_crc_ = 0;
  std::vector<char> buf_;
  size_t begin_ = 0, end_ = 0;  // buffered bytes are buf_[begin_, end_)
  uint64_t pos_ = 0;            // file offset of buf_[begin_]
  uint64_t record_offset_ = 0;
  bool eof_ = false;
  Status failed_;
};

}  // namespace rold::shards
