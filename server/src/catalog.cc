// The catalog (catalog.h): checkpoints found and checked through trainer/checkpoint_dir.h,
// hashed for the wire.
#include "rold/server/catalog.h"

#include <openssl/evp.h>

#include <cerrno>
#include <chrono>
#include <cstdio>
#include <cstring>
#include <filesystem>

#include "rold/shards/file_io.h"
#include "rold/trainer/checkpoint_dir.h"

namespace rold::server {
namespace fs = std::filesystem;

// Lower-case hex of a digest.
static std::string to_hex(const unsigned char* md, unsigned len) {
  static const char* hex = "0123456789abcdef";
  std::string s;
  for (unsigned i = 0; i < len; ++i) {
    s += hex[md[i] >> 4];
    s += hex[md[i] & 15];
  }
  return s;
}

Result<std::string> sha256_file(const std::string& path) {
  FILE* f = std::fopen(path.c_str(), "rb");
  if (!f) return io_error("cannot open " + path + ": " + std::strerror(errno));
  EVP_MD_CTX* ctx = EVP_MD_CTX_new();
  EVP_DigestInit_ex(ctx, EVP_sha256(), nullptr);
  std::vector<unsigned char> buf(1 << 20);
  size_t n;
  while ((n = std::fread(buf.data(), 1, buf.size(), f)) > 0) EVP_DigestUpdate(ctx, buf.data(), n);
  bool err = std::ferror(f);
  std::fclose(f);
  unsigned char md[EVP_MAX_MD_SIZE];
  unsigned int len = 0;
  EVP_DigestFinal_ex(ctx, md, &len);
  EVP_MD_CTX_free(ctx);
  if (err) return io_error("read error on " + path);
  return to_hex(md, len);
}

static std::string sha256_string(const std::string& data) {
  unsigned char md[EVP_MAX_MD_SIZE];
  unsigned int len = 0;
  EVP_Digest(data.data(), data.size(), md, &len, EVP_sha256(), nullptr);
  return to_hex(md, len);
}

// file_clock's epoch is not the Unix epoch (libstdc++: 2174): convert before publishing.
static int64_t unix_ms_of(const fs::path& p) {
  std::error_code ec;
  auto t = fs::last_write_time(p, ec);
  if (ec) return 0;
  return std::chrono::duration_cast<std::chrono::milliseconds>(std::chrono::file_clock::to_sys(t).time_since_epoch())
      .count();
}

// What a client may fetch of a checkpoint, in name order.
static constexpr const char* kServedFiles[] = {trainer::kModelFile, trainer::kStateFile};

// The served files of dir with their sizes and mtimes (not hashed).
static Result<std::vector<CheckpointFile>> stat_files(const std::string& dir) {
  std::vector<CheckpointFile> files;
  std::error_code ec;
  for (const char* name : kServedFiles) {
    CheckpointFile cf;
    cf.name = name;
    cf.path = fs::absolute(fs::path(dir) / name).string();
    cf.size = fs::file_size(cf.path, ec);
    if (ec) return io_error("cannot stat " + cf.path + ": " + ec.message());
    cf.mtime_ns = shards::mtime_ns(cf.path);
    files.push_back(cf);
  }
  return files;
}

// Whether every file still has the size and mtime it had.
static bool unchanged(const std::vector<CheckpointFile>& files) {
  std::error_code ec;
  for (const auto& f : files) {
    auto sz = fs::file_size(f.path, ec);
    if (ec || sz != f.size || shards::mtime_ns(f.path) != f.mtime_ns) return false;
  }
  return true;
}

// The catalog entry of a checked checkpoint: its files hashed.
static Result<CheckpointMeta> describe(const std::string& id, const trainer::CheckpointSummary& s,
                                       std::vector<CheckpointFile> files) {
  CheckpointMeta m;
  m.id = id;
  m.model_kind = s.config.kind;
  m.preset = s.config.preset;
  m.step = s.info.step;
  m.val_loss = s.val_loss;
  for (auto& f : files) {
    ROLD_ASSIGN_OR_RETURN(f.sha256, sha256_file(f.path));
    f.chunk_count = static_cast<uint32_t>((f.size + kChunkBytes - 1) / kChunkBytes);
    m.size += f.size;
  }
  m.files = std::move(files);
  m.created_unix_ms = unix_ms_of(m.files[1].path);
  std::string cat;
  for (const auto& f : m.files) cat += f.name + ":" + f.sha256 + "\n";
  m.sha256 = sha256_string(cat);
  return m;
}

std::vector<CheckpointMeta> Catalog::scan(std::vector<std::string>* problems) {
  auto report = [&](const Status& st) {
    if (problems) problems->push_back(st.to_string());
  };
  auto dirs = trainer::list_checkpoint_dirs(root_);
  if (!dirs.ok()) {
    if (problems) problems->push_back(dirs.status().message());
    return {};
  }
  std::vector<CheckpointMeta> changed;
  std::error_code ec;
  for (const auto& d : dirs.value()) {
    const std::string id = fs::relative(d, root_, ec).generic_string();
    {
      std::lock_guard<std::mutex> lock(mu_);
      auto e = entries_.find(id);
      if (e != entries_.end() && unchanged(e->second.files)) continue;
      auto r = rejected_.find(id);
      if (r != rejected_.end() && unchanged(r->second)) continue;
    }
    // Stat'ed before the checks: a file that changes while it is read is looked at again.
    auto files = stat_files(d);
    if (!files.ok()) {
      report(files.status());
      continue;
    }
    auto checked = trainer::inspect_checkpoint(d);
    if (!checked.ok()) {
      std::lock_guard<std::mutex> lock(mu_);
      entries_.erase(id);
      rejected_[id] = files.value();
      report(checked.status());
      continue;
    }
    auto m = describe(id, checked.value(), std::move(files).value());
    if (!m.ok()) {  // an I/O error: tried again at the next scan
      report(m.status());
      continue;
    }
    std::lock_guard<std::mutex> lock(mu_);
    rejected_.erase(id);
    entries_[id] = m.value();
    changed.push_back(std::move(m).value());
  }
  return changed;
}

std::optional<CheckpointMeta> Catalog::find(const std::string& id) const {
  std::lock_guard<std::mutex> lock(mu_);
  auto e = entries_.find(id);
  if (e == entries_.end()) return std::nullopt;
  return e->second;
}

size_t Catalog::size() const {
  std::lock_guard<std::mutex> lock(mu_);
  return entries_.size();
}

}  // namespace rold::server
