// Checkpoint discovery and hashing.
#include "rold/server/catalog.h"

#include <openssl/evp.h>

#include <cmath>
#include <cstdio>
#include <cstring>
#include <filesystem>
#include <limits>

#include <nlohmann/json.hpp>

#include "rold/shards/file_io.h"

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

using shards::read_file;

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

// kind and preset from __metadata__["config"] of a safetensors header (no tensor data read).
static void read_model_config(const std::string& path, CheckpointMeta* m) {
  FILE* f = std::fopen(path.c_str(), "rb");
  if (!f) return;
  unsigned char lenb[8];
  uint64_t n = 0;
  if (std::fread(lenb, 1, 8, f) == 8) {
    for (int i = 7; i >= 0; --i) n = (n << 8) | lenb[i];
  }
  std::string header;
  if (n > 0 && n < (100u << 20)) {
    header.resize(n);
    if (std::fread(header.data(), 1, n, f) != n) header.clear();
  }
  std::fclose(f);
  auto j = nlohmann::json::parse(header, nullptr, false);
  if (j.is_discarded() || !j.contains("__metadata__")) return;
  const auto& md = j["__metadata__"];
  if (!md.contains("config") || !md["config"].is_string()) return;
  auto cfg = nlohmann::json::parse(md["config"].get<std::string>(), nullptr, false);
  if (cfg.is_discarded() || !cfg.is_object()) return;
  if (cfg.contains("kind") && cfg["kind"].is_string()) m->model_kind = cfg["kind"];
  if (cfg.contains("preset") && cfg["preset"].is_string()) m->preset = cfg["preset"];
}

static int64_t mtime_ns(const fs::path& p) {
  std::error_code ec;
  auto t = fs::last_write_time(p, ec);
  if (ec) return 0;
  return std::chrono::duration_cast<std::chrono::nanoseconds>(t.time_since_epoch()).count();
}

// file_clock's epoch is not the Unix epoch (libstdc++: 2174): convert before publishing.
static int64_t unix_ms_of(const fs::path& p) {
  std::error_code ec;
  auto t = fs::last_write_time(p, ec);
  if (ec) return 0;
  return std::chrono::duration_cast<std::chrono::milliseconds>(std::chrono::file_clock::to_sys(t).time_since_epoch())
      .count();
}

Result<CheckpointMeta> read_checkpoint(const std::string& root, const std::string& dir) {
  CheckpointMeta m;
  std::error_code ec;
  m.id = fs::relative(dir, root, ec).generic_string();
  if (ec || m.id.empty()) return invalid_argument(dir + " is not under " + root);
  m.val_loss = std::numeric_limits<double>::quiet_NaN();
  for (const char* name : {"model.safetensors", "state.json"}) {
    CheckpointFile cf;
    cf.name = name;
    cf.path = fs::absolute(fs::path(dir) / name).string();
    cf.size = fs::file_size(cf.path, ec);
    if (ec) return io_error("cannot stat " + cf.path + ": " + ec.message());
    cf.mtime_ns = mtime_ns(cf.path);
    ROLD_ASSIGN_OR_RETURN(cf.sha256, sha256_file(cf.path));
    cf.chunk_count = static_cast<uint32_t>((cf.size + kChunkBytes - 1) / kChunkBytes);
    m.size += cf.size;
    m.files.push_back(cf);
  }
  read_model_config(m.files[0].path, &m);
  ROLD_ASSIGN_OR_RETURN(std::string state, read_file(m.files[1].path));
  auto j = nlohmann::json::parse(state, nullptr, false);
  if (j.is_object()) {
    if (j.contains("step") && j["step"].is_number_integer()) m.step = j["step"].get<int64_t>();
    for (const char* k : {"val_loss", "validation_loss"})
      if (j.contains(k) && j[k].is_number()) m.val_loss = j[k].get<double>();
    if (m.model_kind == "unknown" && j.contains("kind") && j["kind"].is_string()) m.model_kind = j["kind"];
    if (m.preset == "unknown" && j.contains("preset") && j["preset"].is_string()) m.preset = j["preset"];
  }
  m.created_unix_ms = unix_ms_of(m.files[1].path);
  std::string cat;
  for (const auto& f : m.files) cat += f.name + ":" + f.sha256 + "\n";
  m.sha256 = sha256_string(cat);
  return m;
}

std::vector<CheckpointMeta> Catalog::scan(std::vector<std::string>* problems) {
  std::vector<std::string> dirs;
  std::error_code ec;
  fs::recursive_directory_iterator it(root_, fs::directory_options::skip_permission_denied, ec), end;
  if (ec) {
    if (problems) problems->push_back("cannot read " + root_ + ": " + ec.message());
    return {};
  }
  for (; it != end; it.increment(ec)) {
    if (ec) break;
    if (it.depth() > 4) it.disable_recursion_pending();
    if (!it->is_directory(ec) || it->is_symlink(ec)) continue;
    // Hidden directories are work in progress (the trainer writes `.tmp-step-*` and renames
    // it into place) or not ours: never a checkpoint, never searched.
    if (it->path().filename().string().rfind('.', 0) == 0) {
      it.disable_recursion_pending();
      continue;
    }
    if (fs::exists(it->path() / "model.safetensors", ec) && fs::exists(it->path() / "state.json", ec))
      dirs.push_back(it->path().string());
  }
  std::vector<CheckpointMeta> changed;
  for (const auto& d : dirs) {
    std::string id = fs::relative(d, root_, ec).generic_string();
    bool same = false;
    {
      std::lock_guard<std::mutex> lock(mu_);
      auto e = entries_.find(id);
      if (e != entries_.end()) {
        same = true;
        for (const auto& f : e->second.files) {
          auto sz = fs::file_size(f.path, ec);
          if (ec || sz != f.size || mtime_ns(f.path) != f.mtime_ns) same = false;
        }
      }
    }
    if (same) continue;
    auto m = read_checkpoint(root_, d);
    if (!m.ok()) {
      if (problems) problems->push_back(m.status().to_string());
      continue;
    }
    std::lock_guard<std::mutex> lock(mu_);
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
