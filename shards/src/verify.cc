#include "rold/shards/verify.h"

#include <dirent.h>
#include <sys/stat.h>

#include <cstring>
#include <set>

#include "rold/shards/crc32c.h"
#include "rold/shards/episode.h"
#include "rold/shards/file_io.h"
#include "rold/shards/index.h"
#include "rold/shards/manifest.h"
#include "rold/shards/record.h"

namespace rold::shards {

std::string Problem::to_string() const {
  std::string s = kind + ": " + file;
  if (offset) s += ": offset " + std::to_string(*offset);
  return s + ": " + message;
}

std::string record_problem_kind(const Status& s) {
  const std::string& m = s.message();
  if (m.starts_with("truncated record header")) return "truncated_header";
  if (m.starts_with("corrupted record length")) return "corrupted_length";
  if (m.starts_with("truncated record payload")) return "truncated_payload";
  if (m.starts_with("corrupted record payload")) return "corrupted_payload";
  return s.code() == StatusCode::kIoError ? "io_error" : "bad_record";
}

namespace {

bool is_shard_file(const std::string& name) {
  return name.ends_with(".tfrecord") || name.ends_with(".index") || name.ends_with(".tmp");
}

class Verifier {
 public:
  Verifier(std::string root, const VerifyOptions& options) : root_(std::move(root)), options_(options) {}

  VerifyReport run() {
    const std::string mpath = root_ + "/" + kManifestName;
    auto text = read_file(mpath);
    if (!text.ok()) {
      add(text.status().code() == StatusCode::kNotFound ? "missing_file" : "io_error", mpath, std::nullopt,
          text.status().code() == StatusCode::kNotFound ? "no manifest.json: not a shard set" : text.status().message());
      return std::move(report_);
    }
    auto manifest = parse_manifest(*text, mpath);
    if (!manifest.ok()) {
      add("manifest_mismatch", mpath, std::nullopt, manifest.status().message());
      return std::move(report_);
    }
    manifest_ = std::move(manifest).value();
    total_ = manifest_.total_bytes();
    for (const auto& [name, info] : manifest_.subsets) {
      for (const ShardInfo& sh : info.shards) {
        listed_.insert(sh.file);
        listed_.insert(sh.index);
      }
    }
    for (const auto& [name, info] : manifest_.subsets) {
      for (const ShardInfo& sh : info.shards) {
        if (done()) return std::move(report_);
        check_shard(info, sh);
        if (options_.progress) options_.progress(report_.bytes_checked, total_);
      }
    }
    if (!done()) find_unlisted();
    return std::move(report_);
  }

 private:
  bool done() const { return !options_.all && !report_.problems.empty(); }

  void add(std::string kind, std::string file, std::optional<uint64_t> offset, std::string message) {
    report_.problems.push_back({std::move(kind), std::move(file), offset, std::move(message)});
  }
  void add_status(const std::string& kind, const std::string& file, const Status& s) {
    add(kind, s.file().empty() ? file : s.file(), s.offset(),
        s.key().empty() ? s.message() : "key '" + s.key() + "': " + s.message());
  }

  void add_open_failure(const std::string& path, const Status& s) {
    bool missing = s.code() == StatusCode::kNotFound;
    add(missing ? "missing_file" : "io_error", path, std::nullopt,
        missing ? "listed in the manifest but does not exist" : s.message());
  }

  // Reads every record: framing, Example, episode, schema; then size and whole-file
  // checksum against the manifest; then the index against the records seen.
  void check_shard(const SubsetInfo& info, const ShardInfo& sh) {
    const std::string path = root_ + "/" + sh.file;
    auto file = InputFile::open(path);
    if (!file.ok()) return add_open_failure(path, file.status());
    file->advise_sequential();
    ++report_.shards_checked;
    RecordReader reader(&*file, /*whole_file_crc=*/true);
    std::vector<IndexEntry> seen;
    uint64_t steps = 0;
    bool framing_ok = true;
    for (;;) {
      std::string_view payload;
      auto got = reader.next(&payload);
      if (!got.ok()) {
        add_status(record_problem_kind(got.status()), path, got.status());
        framing_ok = false;
        break;
      }
      if (!*got) break;
      const uint64_t at = reader.record_offset();
      IndexEntry e;
      e.offset = at;
      e.length = payload.size();
      std::memcpy(&e.payload_crc, payload.data() + payload.size(), 4);
      if (Status s = parse_example(payload, &view_); !s.ok()) {
        add("bad_example", path, at, example_error_text(s));
      } else if (Status d = decode_episode(view_, &episode_); !d.ok()) {
        add("bad_example", path, at, d.key().empty() ? d.message() : "key '" + d.key() + "': " + d.message());
      } else {
        e.num_steps = static_cast<uint32_t>(episode_.num_steps);
        steps += static_cast<uint64_t>(episode_.num_steps);
        if (std::string diff = schema_difference(info.schema, episode_schema(episode_)); !diff.empty())
          add("schema_mismatch", path, at, "episode differs from the manifest's schema: " + diff);
        ++report_.episodes_checked;
      }
      seen.push_back(e);
      if (done()) return;
    }
    report_.bytes_checked += reader.position();
    if (!framing_ok) return;
    if (reader.position() != sh.bytes) {
      add("manifest_mismatch", path, std::min(reader.position(), sh.bytes),
          "file has " + std::to_string(reader.position()) + " bytes, the manifest lists " + std::to_string(sh.bytes));
    } else if (reader.stream_crc() != sh.crc32c) {
      char buf[64];
      std::snprintf(buf, sizeof buf, "whole-file crc32c %08x, the manifest lists %08x", reader.stream_crc(), sh.crc32c);
      add("manifest_mismatch", path, 0, buf);
    } else if (seen.size() != sh.episodes || steps != sh.steps) {
      add("manifest_mismatch", path, std::nullopt,
          std::to_string(seen.size()) + " episodes of " + std::to_string(steps) + " steps, the manifest lists " +
              std::to_string(sh.episodes) + " of " + std::to_string(sh.steps));
    }
    if (done()) return;
    check_index(sh, seen);
  }

  void check_index(const ShardInfo& sh, const std::vector<IndexEntry>& seen) {
    const std::string path = root_ + "/" + sh.index;
    auto bytes = read_file(path);
    if (!bytes.ok()) return add_open_failure(path, bytes.status());
    auto index = parse_index(*bytes, path);
    if (!index.ok()) {
      add_status("index_mismatch", path, index.status());
      return;
    }
    compare_index(path, *index, sh, seen);
    if (done()) return;
    // Checked last: an index that disagrees with the records is the more useful report.
    if (bytes->size() != sh.index_bytes || crc32c(*bytes) != sh.index_crc32c)
      add("manifest_mismatch", path, std::nullopt, "index size or checksum differs from the manifest's");
  }

  void compare_index(const std::string& path, const ShardIndex& index, const ShardInfo& sh,
                     const std::vector<IndexEntry>& seen) {
    if (index.shard_bytes != sh.bytes) {
      add("index_mismatch", path, 24,
          "describes a shard of " + std::to_string(index.shard_bytes) + " bytes, the shard has " + std::to_string(sh.bytes));
      return;
    }
    if (index.entries.size() != seen.size()) {
      add("index_mismatch", path, 16,
          "lists " + std::to_string(index.entries.size()) + " episodes, the shard holds " + std::to_string(seen.size()));
      return;
    }
    for (size_t i = 0; i < seen.size(); ++i) {
      const IndexEntry& a = index.entries[i];
      const IndexEntry& b = seen[i];
      bool steps_known = b.num_steps != 0;  // 0 when the record itself was bad (already reported)
      if (a.offset != b.offset || a.length != b.length || a.payload_crc != b.payload_crc ||
          (steps_known && a.num_steps != b.num_steps)) {
        add("index_mismatch", path, kIndexHeaderSize + i * kIndexEntrySize,
            "entry " + std::to_string(i) + " (offset " + std::to_string(a.offset) + ", " + std::to_string(a.length) +
                " bytes, " + std::to_string(a.num_steps) + " steps) disagrees with the record at offset " +
                std::to_string(b.offset) + " (" + std::to_string(b.length) + " bytes, " + std::to_string(b.num_steps) +
                " steps)");
        if (done()) return;
      }
    }
  }

  // Shard-like files in the root or its subset folders that the manifest does not name.
  void find_unlisted() {
    std::set<std::string> dirs = {""};
    for (const std::string& f : listed_) dirs.insert(f.substr(0, f.find_last_of('/') + 1));
    if (DIR* d = ::opendir(root_.c_str())) {
      while (dirent* e = ::readdir(d)) {
        std::string name = e->d_name;
        if (name == "." || name == "..") continue;
        struct stat st {};
        if (::stat((root_ + "/" + name).c_str(), &st) == 0 && S_ISDIR(st.st_mode)) dirs.insert(name + "/");
      }
      ::closedir(d);
    }
    for (const std::string& dir : dirs) {
      DIR* d = ::opendir((root_ + "/" + dir).c_str());
      if (!d) continue;
      std::set<std::string> names;
      while (dirent* e = ::readdir(d)) names.insert(e->d_name);
      ::closedir(d);
      for (const std::string& name : names) {
        std::string rel = dir + name;
        if (is_shard_file(name) && !listed_.contains(rel)) {
          add("unlisted_file", root_ + "/" + rel, std::nullopt,
              "not named in manifest.json, so readers ignore it (left by an interrupted writer?)");
          if (done()) return;
        }
      }
    }
  }

  std::string root_;
  const VerifyOptions& options_;
  Manifest manifest_;
  uint64_t total_ = 0;
  std::set<std::string> listed_;
  ExampleView view_;
  Episode episode_;
  VerifyReport report_;
};

}  // namespace

VerifyReport verify_shard_set(const std::string& root, const VerifyOptions& options) {
  return Verifier(root, options).run();
}

}  // namespace rold::shards
