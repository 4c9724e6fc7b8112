#include "rold/shards/writer.h"

#include <sys/stat.h>

#include <cerrno>
#include <chrono>
#include <cstdio>
#include <cstring>
#include <ctime>
#include <filesystem>
#include <optional>

#include "rold/shards/clock.h"
#include "rold/shards/crc32c.h"
#include "rold/shards/fault.h"
#include "rold/shards/file_io.h"
#include "rold/shards/index.h"
#include "rold/shards/record.h"
#include "rold/version.h"

namespace rold::shards {
namespace {

namespace fs = std::filesystem;

// mkdir -p.
Status make_dir(const std::string& path) {
  for (size_t slash = path.find('/', 1);; slash = path.find('/', slash + 1)) {
    std::string part = path.substr(0, slash);
    if (::mkdir(part.c_str(), 0755) != 0 && errno != EEXIST)
      return io_error(std::string("cannot create directory: ") + std::strerror(errno)).at_file(part);
    if (slash == std::string::npos) return {};
  }
}

std::string hex32(uint32_t v) {
  char buf[16];
  std::snprintf(buf, sizeof buf, "%08x", v);
  return buf;
}

std::string shard_name(const std::string& prefix, int n, const char* ext) {
  char buf[32];
  std::snprintf(buf, sizeof buf, "%05d.%s", n, ext);
  return prefix + buf;
}

}  // namespace

void encode_episode(const Episode& e, EpisodeEncoder* encoder, EncodedEpisode* out) {
  out->subset = e.subset;
  out->schema = episode_schema(e);
  out->num_steps = e.num_steps;
  encoder->encode(e, &out->example);
}

EncodedEpisode encode_episode(const Episode& e, EpisodeEncoder* encoder) {
  EncodedEpisode out;
  encode_episode(e, encoder, &out);
  return out;
}

// One shard being written.
struct OpenShard {
  int number = 0;
  std::string file, index_file;  // relative to root
  AtomicFile out;
  uint32_t crc = 0;  // of the whole file so far
  uint64_t steps = 0;
  ShardIndex index;
};

struct ShardSetWriter::Impl {
  std::string root;
  WriterOptions options;
  Manifest manifest;
  std::map<std::string, OpenShard> open;
  std::map<std::string, int> next_number;
  EpisodeEncoder encoder;
  EncodedEpisode scratch;
  Status failed;
  bool finished = false;

  std::string abs(const std::string& rel) const { return root + "/" + rel; }

  Status open_shard(const std::string& subset, OpenShard* s) {
    ROLD_RETURN_IF_ERROR(make_dir(abs(subset)));
    s->number = next_number[subset]++;
    s->file = subset + "/" + shard_name(options.name_prefix, s->number, "tfrecord");
    s->index_file = subset + "/" + shard_name(options.name_prefix, s->number, "index");
    ROLD_ASSIGN_OR_RETURN(s->out, AtomicFile::create(abs(s->file)));
    return {};
  }

  // Makes the shard durable under its final name, writes its index, records it.
  Status close_shard(const std::string& subset, OpenShard* s) {
    s->index.shard_bytes = s->out.bytes_written();
    ROLD_RETURN_IF_ERROR(s->out.commit());
    fault_point("shards.shard_committed");  // the shard under its name, no index, not in the manifest
    std::string index_bytes = encode_index(s->index);
    ROLD_RETURN_IF_ERROR(write_file_atomic(abs(s->index_file), index_bytes));
    fault_point("shards.index_written");
    SubsetInfo& info = manifest.subsets[subset];
    ShardInfo sh;
    sh.file = s->file;
    sh.bytes = s->index.shard_bytes;
    sh.episodes = s->index.entries.size();
    sh.steps = s->steps;
    sh.crc32c = s->crc;
    sh.index = s->index_file;
    sh.index_bytes = index_bytes.size();
    sh.index_crc32c = crc32c(index_bytes);
    info.episodes += sh.episodes;
    info.steps += sh.steps;
    info.bytes += sh.bytes;
    info.shards.push_back(std::move(sh));
    return {};
  }

  Status add(const EncodedEpisode& e) {
    if (finished) return internal_error("ShardSetWriter used after finish()");
    ROLD_RETURN_IF_ERROR(check_schema(e.subset, e.schema));
    auto [it, fresh] = open.try_emplace(e.subset);
    OpenShard& s = it->second;
    if (fresh) ROLD_RETURN_IF_ERROR(open_shard(e.subset, &s));

    char header[kRecordHeaderSize], footer[kRecordFooterSize];
    record_header(e.example.size(), header);
    record_footer(e.example, footer);
    IndexEntry entry;
    entry.offset = s.out.bytes_written();
    entry.length = e.example.size();
    entry.num_steps = static_cast<uint32_t>(e.num_steps);
    std::memcpy(&entry.payload_crc, footer, 4);
    for (std::string_view part : {std::string_view(header, sizeof header), std::string_view(e.example),
                                  std::string_view(footer, sizeof footer)}) {
      ROLD_RETURN_IF_ERROR(s.out.append(part));
      s.crc = crc32c_extend(s.crc, part.data(), part.size());
    }
    s.index.entries.push_back(entry);
    s.steps += static_cast<uint64_t>(e.num_steps);
    if (s.out.bytes_written() >= options.target_shard_bytes) {
      Status st = close_shard(e.subset, &s);
      open.erase(it);
      return st;
    }
    return {};
  }

  // Closes the subset's open shard, if any (what comes next follows its episodes).
  Status close_open(const std::string& subset) {
    auto it = open.find(subset);
    if (it == open.end()) return {};
    Status st = close_shard(subset, &it->second);
    open.erase(it);
    return st;
  }

  // The subset's schema extended by (and checked against) an episode's or a shard's.
  Status check_schema(const std::string& subset, const Schema& schema) {
    SubsetInfo& info = manifest.subsets[subset];
    if (info.schema.empty()) {
      info.schema = schema;
      return {};
    }
    add_optional_keys(schema, &info.schema);
    if (std::string diff = schema_difference(info.schema, schema); !diff.empty())
      return data_error("episode does not match the schema of subset '" + subset + "': " + diff);
    return {};
  }

  // from (relative) to the name `to`, or already there with `bytes` bytes.
  Status move_into_place(const std::string& from, const std::string& to, uint64_t bytes) {
    std::error_code ec;
    if (!fs::exists(abs(from), ec) && fs::is_regular_file(abs(to), ec) && fs::file_size(abs(to), ec) == bytes)
      return {};
    if (::rename(abs(from).c_str(), abs(to).c_str()) != 0)
      return io_error(std::string("cannot rename to ") + to + ": " + std::strerror(errno)).at_file(abs(from));
    return {};
  }

  Status adopt_shard(const std::string& subset, const Schema& schema, const ShardInfo& info) {
    if (finished) return internal_error("ShardSetWriter used after finish()");
    ROLD_RETURN_IF_ERROR(check_schema(subset, schema));
    ROLD_RETURN_IF_ERROR(close_open(subset));
    const int number = next_number[subset]++;
    ShardInfo sh = info;
    sh.file = subset + "/" + shard_name(options.name_prefix, number, "tfrecord");
    sh.index = subset + "/" + shard_name(options.name_prefix, number, "index");
    ROLD_RETURN_IF_ERROR(move_into_place(info.file, sh.file, info.bytes));
    ROLD_RETURN_IF_ERROR(move_into_place(info.index, sh.index, info.index_bytes));
    ROLD_RETURN_IF_ERROR(fsync_dir(abs(subset)));
    SubsetInfo& s = manifest.subsets[subset];
    s.episodes += sh.episodes;
    s.steps += sh.steps;
    s.bytes += sh.bytes;
    s.shards.push_back(std::move(sh));
    return {};
  }

  Status add_shard_copy(const std::string& subset, const Schema& schema, const std::string& src_root,
                        const ShardInfo& src) {
    if (finished) return internal_error("ShardSetWriter used after finish()");
    ROLD_RETURN_IF_ERROR(check_schema(subset, schema));
    ROLD_RETURN_IF_ERROR(close_open(subset));
    OpenShard s;
    ROLD_RETURN_IF_ERROR(open_shard(subset, &s));
    const std::string from = src_root + "/" + src.file;
    ROLD_ASSIGN_OR_RETURN(InputFile in, InputFile::open(from));
    in.advise_sequential();
    std::string buf(1 << 20, '\0');
    for (;;) {
      ROLD_ASSIGN_OR_RETURN(size_t n, in.read(buf.data(), buf.size()));
      if (n == 0) break;
      ROLD_RETURN_IF_ERROR(s.out.append(std::string_view(buf.data(), n)));
      s.crc = crc32c_extend(s.crc, buf.data(), n);
    }
    if (s.out.bytes_written() != src.bytes || s.crc != src.crc32c)
      return data_error("shard does not match its manifest entry (" + std::to_string(s.out.bytes_written()) +
                        " bytes, crc32c " + hex32(s.crc) + "; the manifest says " + std::to_string(src.bytes) +
                        " bytes, crc32c " + hex32(src.crc32c) + ")")
          .at_file(from);
    const std::string index_from = src_root + "/" + src.index;
    ROLD_ASSIGN_OR_RETURN(std::string index_bytes, read_file(index_from));
    if (index_bytes.size() != src.index_bytes || crc32c(index_bytes) != src.index_crc32c)
      return data_error("index does not match its manifest entry").at_file(index_from);
    ROLD_ASSIGN_OR_RETURN(s.index, parse_index(index_bytes, index_from));
    if (s.index.shard_bytes != src.bytes || s.index.entries.size() != src.episodes ||
        encode_index(s.index) != index_bytes)
      return data_error("index does not describe the shard its manifest entry names").at_file(index_from);
    s.steps = src.steps;
    return close_shard(subset, &s);  // writes the index anew: encode_index gives the same bytes
  }
};

ShardSetWriter::ShardSetWriter(std::unique_ptr<Impl> impl) : impl_(std::move(impl)) {}
ShardSetWriter::~ShardSetWriter() = default;

Result<std::unique_ptr<ShardSetWriter>> ShardSetWriter::create(const std::string& root,
                                                               WriterOptions options) {
  auto impl = std::make_unique<Impl>();
  impl->root = root;
  impl->options = options;
  if (options.target_shard_bytes == 0) return invalid_argument("target_shard_bytes must be positive");
  ROLD_RETURN_IF_ERROR(make_dir(root));
  const std::string manifest_path = root + "/" + kManifestName;
  auto existing = read_file(manifest_path);
  if (existing.ok()) {
    if (!options.append)
      return Status(StatusCode::kAlreadyExists,
                    "a shard set already exists here; choose a new output directory or append")
          .at_file(manifest_path);
    ROLD_ASSIGN_OR_RETURN(impl->manifest, parse_manifest(*existing, manifest_path));
    for (const auto& [name, info] : impl->manifest.subsets)
      impl->next_number[name] = static_cast<int>(info.shards.size());
  } else if (existing.status().code() != StatusCode::kNotFound) {
    return existing.status();
  }
  impl->manifest.created_by =
      options.created_by.empty() ? std::string("rold ") + ROLD_VERSION : options.created_by;
  return std::unique_ptr<ShardSetWriter>(new ShardSetWriter(std::move(impl)));
}

Status ShardSetWriter::add(const Episode& e) {
  ROLD_RETURN_IF_ERROR(e.validate());
  encode_episode(e, &impl_->encoder, &impl_->scratch);
  return add(impl_->scratch);
}

Status ShardSetWriter::add(const EncodedEpisode& e) {
  if (!impl_->failed.ok()) return impl_->failed;
  Status s = impl_->add(e);
  if (!s.ok() && s.code() != StatusCode::kDataError) impl_->failed = s;  // I/O: the writer is done
  return s;
}

Status ShardSetWriter::add_shard_copy(const std::string& subset, const Schema& schema, const std::string& src_root,
                                      const ShardInfo& src) {
  if (!impl_->failed.ok()) return impl_->failed;
  Status s = impl_->add_shard_copy(subset, schema, src_root, src);
  if (!s.ok() && s.code() != StatusCode::kDataError) impl_->failed = s;
  return s;
}

Status ShardSetWriter::adopt_shard(const std::string& subset, const Schema& schema, const ShardInfo& info) {
  if (!impl_->failed.ok()) return impl_->failed;
  Status s = impl_->adopt_shard(subset, schema, info);
  if (!s.ok() && s.code() != StatusCode::kDataError) impl_->failed = s;
  return s;
}

void ShardSetWriter::set_section(const std::string& subset, const std::string& name, nlohmann::json value) {
  impl_->manifest.subsets[subset].sections[name] = std::move(value);
}

Status ShardSetWriter::finish() {
  if (!impl_->failed.ok()) return impl_->failed;
  for (auto& [subset, shard] : impl_->open) ROLD_RETURN_IF_ERROR(impl_->close_shard(subset, &shard));
  impl_->open.clear();
  impl_->manifest.created_at = utc_now();
  if (impl_->options.write_manifest) {
    fault_point("shards.before_manifest");  // every shard closed, the old manifest in place
    ROLD_RETURN_IF_ERROR(write_file_atomic(impl_->root + "/" + kManifestName, manifest_to_string(impl_->manifest)));
    fault_point("shards.manifest_written");
  }
  impl_->finished = true;
  return {};
}

const Manifest& ShardSetWriter::manifest() const { return impl_->manifest; }

}  // namespace rold::shards
