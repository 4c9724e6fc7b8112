#include "rold/shards/writer.h"

#include <sys/stat.h>

#include <cerrno>
#include <chrono>
#include <cstdio>
#include <cstring>
#include <ctime>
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

// mkdir -p.
Status make_dir(const std::string& path) {
  for (size_t slash = path.find('/', 1);; slash = path.find('/', slash + 1)) {
    std::string part = path.substr(0, slash);
    if (::mkdir(part.c_str(), 0755) != 0 && errno != EEXIST)
      return io_error(std::string("cannot create directory: ") + std::strerror(errno)).at_file(part);
    if (slash == std::string::npos) return {};
  }
}

std::string shard_name(int n, const char* ext) {
  char buf[32];
  std::snprintf(buf, sizeof buf, "shard-%05d.%s", n, ext);
  return buf;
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
    s->file = subset + "/" + shard_name(s->number, "tfrecord");
    s->index_file = subset + "/" + shard_name(s->number, "index");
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
    SubsetInfo& info = manifest.subsets[e.subset];
    if (info.schema.empty()) {
      info.schema = e.schema;
    } else {
      add_optional_keys(e.schema, &info.schema);
      if (std::string diff = schema_difference(info.schema, e.schema); !diff.empty())
        return data_error("episode does not match the schema of subset '" + e.subset + "': " + diff);
    }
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

void ShardSetWriter::set_section(const std::string& subset, const std::string& name, nlohmann::json value) {
  impl_->manifest.subsets[subset].sections[name] = std::move(value);
}

Status ShardSetWriter::finish() {
  if (!impl_->failed.ok()) return impl_->failed;
  for (auto& [subset, shard] : impl_->open) ROLD_RETURN_IF_ERROR(impl_->close_shard(subset, &shard));
  impl_->open.clear();
  impl_->manifest.created_at = utc_now();
  fault_point("shards.before_manifest");  // every shard closed, the old manifest in place
  ROLD_RETURN_IF_ERROR(write_file_atomic(impl_->root + "/" + kManifestName, manifest_to_string(impl_->manifest)));
  fault_point("shards.manifest_written");
  impl_->finished = true;
  return {};
}

const Manifest& ShardSetWriter::manifest() const { return impl_->manifest; }

}  // namespace rold::shards
