#include "rold/shards/reader.h"

#include <algorithm>
#include <cstring>
#include <map>
#include <mutex>
#include <optional>

#include "rold/shards/crc32c.h"
#include "rold/shards/file_io.h"
#include "rold/shards/record.h"

namespace rold::shards {
namespace {

Status size_mismatch(const InputFile& f, uint64_t listed) {
  return data_loss("manifest mismatch: file has " + std::to_string(f.size()) + " bytes, the manifest lists " +
                   std::to_string(listed))
      .at_file(f.path())
      .at_offset(std::min(f.size(), listed));
}

}  // namespace

// ---- ShardSet ---------------------------------------------------------------------

struct ShardSet::Impl {
  std::string root;
  Manifest manifest;
  // Per subset: first episode number of each shard (prefix sums), for random access.
  std::map<std::string, std::vector<uint64_t>> first_episode;

  struct Cached {
    std::optional<ShardIndex> index;
    std::optional<InputFile> file;
  };
  mutable std::mutex mu;
  mutable std::map<std::pair<std::string, size_t>, Cached> cache;

  Result<const ShardInfo*> shard(const std::string& subset, size_t n) const {
    auto it = manifest.subsets.find(subset);
    if (it == manifest.subsets.end()) return not_found("no subset '" + subset + "' in the shard set").at_file(root);
    if (n >= it->second.shards.size())
      return not_found("subset '" + subset + "' has " + std::to_string(it->second.shards.size()) +
                       " shards, no shard " + std::to_string(n))
          .at_file(root);
    return &it->second.shards[n];
  }

  // The checked index of a shard, and its open file; loaded once. Caller holds mu.
  Result<Cached*> load(const std::string& subset, size_t n) const {
    Cached& c = cache[{subset, n}];
    if (c.index) return &c;
    ROLD_ASSIGN_OR_RETURN(const ShardInfo* sh, shard(subset, n));
    const std::string index_path = root + "/" + sh->index;
    ROLD_ASSIGN_OR_RETURN(std::string bytes, read_file(index_path));
    if (bytes.size() != sh->index_bytes || crc32c(bytes) != sh->index_crc32c)
      return data_loss("index mismatch: " + std::to_string(bytes.size()) +
                       " bytes whose checksum differs from the manifest's (" + std::to_string(sh->index_bytes) +
                       " bytes listed)")
          .at_file(index_path)
          .at_offset(0);
    ROLD_ASSIGN_OR_RETURN(ShardIndex index, parse_index(bytes, index_path));
    if (index.entries.size() != sh->episodes || index.shard_bytes != sh->bytes)
      return data_loss("index mismatch: index lists " + std::to_string(index.entries.size()) + " episodes in " +
                       std::to_string(index.shard_bytes) + " bytes, the manifest " + std::to_string(sh->episodes) +
                       " in " + std::to_string(sh->bytes))
          .at_file(index_path)
          .at_offset(16);
    const std::string shard_path = root + "/" + sh->file;
    ROLD_ASSIGN_OR_RETURN(InputFile f, InputFile::open(shard_path));
    if (f.size() != sh->bytes) return size_mismatch(f, sh->bytes);
    c.file = std::move(f);
    c.index = std::move(index);
    return &c;
  }
};

ShardSet::ShardSet(std::unique_ptr<Impl> impl) : impl_(std::move(impl)) {}
ShardSet::~ShardSet() = default;

Result<std::shared_ptr<ShardSet>> ShardSet::open(const std::string& root) {
  auto impl = std::make_unique<Impl>();
  impl->root = root;
  const std::string path = root + "/" + kManifestName;
  auto text = read_file(path);
  if (!text.ok()) {
    if (text.status().code() == StatusCode::kNotFound)
      return not_found("not a shard set: no manifest.json (a set becomes visible only when its writer finishes)")
          .at_file(path);
    return text.status();
  }
  ROLD_ASSIGN_OR_RETURN(impl->manifest, parse_manifest(*text, path));
  for (const auto& [name, info] : impl->manifest.subsets) {
    std::vector<uint64_t>& first = impl->first_episode[name];
    uint64_t n = 0;
    for (const ShardInfo& sh : info.shards) {
      first.push_back(n);
      n += sh.episodes;
    }
  }
  return std::shared_ptr<ShardSet>(new ShardSet(std::move(impl)));
}

const std::string& ShardSet::root() const { return impl_->root; }
const Manifest& ShardSet::manifest() const { return impl_->manifest; }
std::string ShardSet::path_of(const std::string& relative) const { return impl_->root + "/" + relative; }

Result<const ShardIndex*> ShardSet::index(const std::string& subset, size_t shard) const {
  std::lock_guard lock(impl_->mu);
  ROLD_ASSIGN_OR_RETURN(Impl::Cached * c, impl_->load(subset, shard));
  return &*c->index;
}

Status ShardSet::read_payload(const std::string& subset, uint64_t k, std::string* payload) const {
  std::string file;
  uint64_t offset;
  return read_record(subset, k, payload, &file, &offset);
}

Status ShardSet::read_record(const std::string& subset, uint64_t k, std::string* payload, std::string* file_path,
                             uint64_t* record_offset) const {
  auto it = impl_->manifest.subsets.find(subset);
  if (it == impl_->manifest.subsets.end()) return not_found("no subset '" + subset + "' in the shard set").at_file(impl_->root);
  if (k >= it->second.episodes)
    return not_found("subset '" + subset + "' has " + std::to_string(it->second.episodes) + " episodes, no episode " +
                     std::to_string(k))
        .at_file(impl_->root);
  const std::vector<uint64_t>& first = impl_->first_episode.at(subset);
  size_t shard = static_cast<size_t>(std::upper_bound(first.begin(), first.end(), k) - first.begin() - 1);
  const InputFile* file;
  IndexEntry entry;
  {
    std::lock_guard lock(impl_->mu);
    ROLD_ASSIGN_OR_RETURN(Impl::Cached * c, impl_->load(subset, shard));
    file = &*c->file;
    entry = c->index->entries[k - first[shard]];
  }
  *file_path = file->path();
  *record_offset = entry.offset;
  // One positioned read of the whole record; parse_record checks both checksums.
  payload->resize(entry.length + kRecordOverhead);
  ROLD_RETURN_IF_ERROR(file->pread_exact(entry.offset, payload->data(), payload->size()));
  std::string_view body;
  Status s = parse_record(payload->data(), payload->size(), entry.offset, &body);
  if (!s.ok()) return std::move(s).at_file(file->path());
  if (body.size() != entry.length) return internal_error("record length changed under the index");
  uint32_t footer;
  std::memcpy(&footer, body.data() + body.size(), 4);
  if (footer != entry.payload_crc)
    return data_loss("index mismatch: the record's checksum differs from the index entry's").at_file(file->path())
        .at_offset(entry.offset);
  payload->erase(0, kRecordHeaderSize);
  payload->resize(entry.length);
  return {};
}

Status ShardSet::read_episode(const std::string& subset, uint64_t k, Episode* out) const {
  thread_local std::string payload;
  thread_local ExampleView view;
  std::string file;
  uint64_t offset;
  ROLD_RETURN_IF_ERROR(read_record(subset, k, &payload, &file, &offset));
  auto at = [&](Status s) { return std::move(s).at_file(file).at_offset(offset); };
  if (Status s = parse_example(payload, &view); !s.ok())
    return at(data_loss(example_error_text(s)));
  if (Status s = decode_episode(view, out); !s.ok()) return at(std::move(s));
  return {};
}

// ---- EpisodeStream ----------------------------------------------------------------

struct EpisodeStream::Impl {
  std::shared_ptr<const ShardSet> set;
  std::vector<std::string> subsets;
  size_t subset_i = 0, shard_i = 0;
  std::optional<InputFile> file;
  std::optional<RecordReader> reader;
  uint64_t in_shard = 0;            // records returned from the current shard
  uint64_t returned_in_subset = 0;  // episodes returned from the current subset
  StreamPosition pos;
  ExampleView view;
  Status failed;

  // Advances to the next shard with a file to read; false when none are left.
  Result<bool> open_next() {
    while (subset_i < subsets.size()) {
      const SubsetInfo& info = set->manifest().subsets.at(subsets[subset_i]);
      if (shard_i < info.shards.size()) {
        const ShardInfo& sh = info.shards[shard_i];
        const std::string path = set->path_of(sh.file);
        ROLD_ASSIGN_OR_RETURN(InputFile f, InputFile::open(path));
        if (f.size() != sh.bytes) return size_mismatch(f, sh.bytes);
        f.advise_sequential();
        file = std::move(f);
        reader.emplace(&*file);
        in_shard = 0;
        pos.subset = subsets[subset_i];
        pos.shard = shard_i;
        pos.file = path;
        return true;
      }
      ++subset_i;
      shard_i = 0;
      returned_in_subset = 0;
    }
    return false;
  }

  Result<bool> next(std::string_view* payload) {
    for (;;) {
      if (!reader) {
        ROLD_ASSIGN_OR_RETURN(bool more, open_next());
        if (!more) return false;
      }
      ROLD_ASSIGN_OR_RETURN(bool got, reader->next(payload));
      const ShardInfo& sh = set->manifest().subsets.at(subsets[subset_i]).shards[shard_i];
      if (got) {
        if (in_shard == sh.episodes)
          return data_loss("manifest mismatch: more records than the " + std::to_string(sh.episodes) + " listed")
              .at_file(pos.file)
              .at_offset(reader->record_offset());
        pos.offset = reader->record_offset();
        pos.episode_in_subset = returned_in_subset++;
        ++in_shard;
        return true;
      }
      if (in_shard != sh.episodes)
        return data_loss("manifest mismatch: " + std::to_string(in_shard) + " records, the manifest lists " +
                         std::to_string(sh.episodes))
            .at_file(pos.file)
            .at_offset(reader->position());
      reader.reset();
      file.reset();
      ++shard_i;
    }
  }
};

EpisodeStream::EpisodeStream(std::unique_ptr<Impl> impl) : impl_(std::move(impl)) {}
EpisodeStream::~EpisodeStream() = default;

Result<std::unique_ptr<EpisodeStream>> EpisodeStream::open(std::shared_ptr<const ShardSet> set,
                                                           std::vector<std::string> subsets) {
  auto impl = std::make_unique<Impl>();
  if (subsets.empty()) {
    for (const auto& [name, info] : set->manifest().subsets) subsets.push_back(name);
  } else {
    for (const std::string& s : subsets)
      if (!set->manifest().subsets.contains(s))
        return not_found("no subset '" + s + "' in the shard set").at_file(set->root());
  }
  impl->set = std::move(set);
  impl->subsets = std::move(subsets);
  return std::unique_ptr<EpisodeStream>(new EpisodeStream(std::move(impl)));
}

Result<bool> EpisodeStream::next_payload(std::string_view* payload) {
  if (!impl_->failed.ok()) return impl_->failed;
  auto r = impl_->next(payload);
  if (!r.ok()) impl_->failed = r.status();
  return r;
}

Result<bool> EpisodeStream::next(Episode* out) {
  std::string_view payload;
  ROLD_ASSIGN_OR_RETURN(bool got, next_payload(&payload));
  if (!got) return false;
  auto at = [&](Status s) {
    impl_->failed = std::move(s).at_file(impl_->pos.file).at_offset(impl_->pos.offset);
    return impl_->failed;
  };
  if (Status s = parse_example(payload, &impl_->view); !s.ok())
    return at(data_loss(example_error_text(s)));
  if (Status s = decode_episode(impl_->view, out); !s.ok()) return at(std::move(s));
  return true;
}

const StreamPosition& EpisodeStream::position() const { return impl_->pos; }

}  // namespace rold::shards
