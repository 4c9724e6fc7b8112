#include "rold/shards/record.h"

#include <algorithm>
#include <bit>
#include <cstring>

#include "rold/shards/crc32c.h"

namespace rold::shards {
namespace {

static_assert(std::endian::native == std::endian::little, "rold assumes a little-endian host");

constexpr size_t kReadChunk = 8u << 20;

uint64_t load64(const char* p) {
  uint64_t v;
  std::memcpy(&v, p, 8);
  return v;
}
uint32_t load32(const char* p) {
  uint32_t v;
  std::memcpy(&v, p, 4);
  return v;
}

Status truncated_payload(uint64_t length, uint64_t left, uint64_t payload_offset) {
  return data_loss("truncated record payload: length " + std::to_string(length) + " plus 4 checksum bytes, but only " +
                   std::to_string(left) + " bytes left")
      .at_offset(payload_offset);
}

}  // namespace

void record_header(uint64_t length, char out[kRecordHeaderSize]) {
  std::memcpy(out, &length, 8);
  uint32_t crc = crc32c_mask(crc32c(out, 8));
  std::memcpy(out + 8, &crc, 4);
}

void record_footer(std::string_view payload, char out[kRecordFooterSize]) {
  uint32_t crc = crc32c_mask(crc32c(payload));
  std::memcpy(out, &crc, 4);
}

void append_record(std::string_view payload, std::string* out) {
  char header[kRecordHeaderSize];
  char footer[kRecordFooterSize];
  record_header(payload.size(), header);
  record_footer(payload, footer);
  out->append(header, kRecordHeaderSize);
  out->append(payload);
  out->append(footer, kRecordFooterSize);
}

Status parse_record(const char* data, uint64_t avail, uint64_t file_offset,
                    std::string_view* payload) {
  if (avail < kRecordHeaderSize)
    return data_loss("truncated record header: " + std::to_string(avail) +
                     " bytes left, a header needs 12")
        .at_offset(file_offset);
  if (crc32c_unmask(load32(data + 8)) != crc32c(data, 8))
    return data_loss("corrupted record length: header checksum mismatch").at_offset(file_offset);
  uint64_t length = load64(data);
  uint64_t left = avail - kRecordHeaderSize;
  if (left < kRecordFooterSize || length > left - kRecordFooterSize)
    return truncated_payload(length, left, file_offset + kRecordHeaderSize);
  const char* body = data + kRecordHeaderSize;
  if (crc32c_unmask(load32(body + length)) != crc32c(body, length))
    return data_loss("corrupted record payload: payload checksum mismatch")
        .at_offset(file_offset + kRecordHeaderSize);
  *payload = std::string_view(body, length);
  return {};
}

RecordReader::RecordReader(InputFile* file, bool whole_file_crc)
    : file_(file), name_(file->path()), crc_stream_(whole_file_crc) {}

RecordReader::RecordReader(std::string_view memory, std::string name, bool whole_file_crc)
    : memory_(memory), name_(std::move(name)), crc_stream_(whole_file_crc) {}

Status RecordReader::fill(size_t need) {
  while (end_ - begin_ < need && !eof_) {
    if (begin_ > 0) {  // move the partial record to the front
      std::memmove(buf_.data(), buf_.data() + begin_, end_ - begin_);
      end_ -= begin_;
      begin_ = 0;
    }
    // Files are read in large chunks; memory needs no more room than it has left.
    size_t input_left = file_ != nullptr ? SIZE_MAX : (end_ - begin_) + memory_.size();
    size_t want = std::max(need, std::min(kReadChunk, input_left));
    if (buf_.size() < want) buf_.resize(want);
    size_t got = 0;
    if (file_ != nullptr) {
      auto r = file_->read(buf_.data() + end_, buf_.size() - end_);
      if (!r.ok()) return r.status();
      got = *r;
    } else {
      got = std::min(buf_.size() - end_, memory_.size());
      if (got > 0) std::memcpy(buf_.data() + end_, memory_.data(), got);  // an empty view may be null
      memory_.remove_prefix(got);
    }
    if (got == 0) {
      eof_ = true;
      break;
    }
    if (crc_stream_) stream_crc_ = crc32c_extend(stream_crc_, buf_.data() + end_, got);
    end_ += got;
  }
  return {};
}

Result<bool> RecordReader::next(std::string_view* payload) {
  if (!failed_.ok()) return failed_;
  auto fail = [&](Status s) -> Result<bool> {
    failed_ = std::move(s);
    if (failed_.file().empty()) failed_.at_file(name_);
    return failed_;
  };
  if (Status s = fill(kRecordHeaderSize); !s.ok()) return fail(std::move(s));
  if (begin_ == end_) return false;  // clean end at a record boundary
  size_t have = end_ - begin_;
  if (have >= kRecordHeaderSize) {
    const char* h = buf_.data() + begin_;
    // Only trust the length once its checksum holds; then buffer the whole record.
    if (crc32c_unmask(load32(h + 8)) == crc32c(h, 8)) {
      // Never buffer more than the input still holds: a damaged length stays an error
      // about truncation, not an allocation of its claimed size.
      uint64_t length = load64(h);
      uint64_t remaining = file_ != nullptr ? file_->size() - std::min(file_->size(), pos_)
                                            : have + memory_.size();
      if (length > remaining || remaining - length < kRecordOverhead)
        return fail(truncated_payload(length, remaining - kRecordHeaderSize, pos_ + kRecordHeaderSize));
      if (Status s = fill(static_cast<size_t>(length + kRecordOverhead)); !s.ok())
        return fail(std::move(s));
    }
  }
  have = end_ - begin_;
  std::string_view body;
  Status s = parse_record(buf_.data() + begin_, have, pos_, &body);
  if (!s.ok()) return fail(std::move(s));
  record_offset_ = pos_;
  size_t consumed = kRecordOverhead + body.size();
  begin_ += consumed;
  pos_ += consumed;
  *payload = body;
  return true;
}

}  // namespace rold::shards
