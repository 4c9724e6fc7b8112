// Full verification of a shard set: every byte of every listed file is checksummed and
// every record parsed; indexes, counts and schema are checked against the manifest; files
// present but not listed are reported. Problems carry file, offset and a kind (FORMAT.md 6).
#pragma once

#include <cstdint>
#include <functional>
#include <optional>
#include <string>
#include <vector>

#include "rold/shards/status.h"

namespace rold::shards {

struct Problem {
  std::string kind;  // truncated_header, corrupted_length, ..., unlisted_file (FORMAT.md 6)
  std::string file;
  std::optional<uint64_t> offset;
  std::string message;
  std::string to_string() const;  // "<kind>: <file>: offset <o>: <message>"
};

struct VerifyOptions {
  bool all = false;  // keep going after the first problem
  // Called after each shard file with (bytes checked so far, total bytes listed).
  std::function<void(uint64_t, uint64_t)> progress;
};

struct VerifyReport {
  std::vector<Problem> problems;
  uint64_t shards_checked = 0;
  uint64_t episodes_checked = 0;
  uint64_t bytes_checked = 0;
  bool ok() const { return problems.empty(); }
};

// Never fails itself: what it cannot read becomes a problem in the report.
VerifyReport verify_shard_set(const std::string& root, const VerifyOptions& options = {});

// The verify kind of a record-framing error from parse_record/RecordReader.
std::string record_problem_kind(const Status& s);

}  // namespace rold::shards
