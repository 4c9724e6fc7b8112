// The checkpoint directory (checkpoint_dir.h): names, pointers, checks, the write protocol and
// the search under a root.
#include "rold/trainer/checkpoint_dir.h"

#include <algorithm>
#include <cctype>
#include <cinttypes>
#include <cstdio>
#include <cstdlib>
#include <filesystem>
#include <optional>

#include "rold/shards/crc32c.h"
#include "rold/shards/fault.h"
#include "rold/shards/file_io.h"
#include "rold/trainer/checkpoint.h"
#include "rold/shards/safetensors.h"

namespace rold::trainer {
namespace fs = std::filesystem;
using nlohmann::json;

namespace {

constexpr const char* kTmpPrefix = ".tmp-";

// What state.json records of a file, and what the checks compare.
json entry_of(std::string_view bytes) {
  return {{"bytes", bytes.size()}, {"crc32c", shards::crc32c(bytes)}};
}

// check_checkpoint; *model (when given) receives the parsed model file.
Result<CheckpointInfo> check(const std::string& dir, std::optional<shards::SafetensorsFile>* model) {
  const std::string sp = dir + "/" + kStateFile;
  auto text = shards::read_file(sp);
  if (!text.ok()) return data_error(sp + ": cannot read (" + text.status().message() + ")");
  json st = json::parse(text.value(), nullptr, false);
  if (!st.is_object() || !st.contains("step") || !st["step"].is_number_integer() || !st.contains("files") ||
      !st["files"].is_object())
    return data_error(sp + ": not a checkpoint state (expected an object with step and files)");
  if (!st["files"].contains(kModelFile)) return data_error(sp + ": lists no model.safetensors");
  for (const auto& [name, want] : st["files"].items()) {
    const std::string p = dir + "/" + name;
    auto bytes = shards::read_file(p);
    if (!bytes.ok()) return data_error(p + ": missing or unreadable (" + bytes.status().message() + ")");
    const json got = entry_of(bytes.value());
    // An entry that is no object records nothing (and must not make the lookups throw).
    const json want_bytes = want.is_object() ? want.value("bytes", json()) : json();
    const json want_crc = want.is_object() ? want.value("crc32c", json()) : json();
    if (got["bytes"] != want_bytes)
      return data_error(p + ": " + got["bytes"].dump() + " bytes, state.json says " + want_bytes.dump());
    if (got["crc32c"] != want_crc)
      return data_error(p + ": CRC-32C " + got["crc32c"].dump() + ", state.json says " + want_crc.dump());
    if (name == kModelFile) {  // the bytes just checked, parsed as safetensors
      auto f = shards::SafetensorsFile::parse(std::move(bytes).value(), p);
      if (!f.ok()) {  // the file named in the message, as in the rejections above
        const Status& e = f.status();
        Status located = data_error(e.message()).at_file(p);
        if (e.offset()) located.at_offset(*e.offset());
        if (!e.key().empty()) located.at_key(e.key());
        return data_error(located.to_string());
      }
      if (model) *model = std::move(f).value();
    }
  }
  return CheckpointInfo{fs::absolute(dir).lexically_normal().string(), st["step"].get<int64_t>(), st};
}

}  // namespace

// ---- names ---------------------------------------------------------------------------------
std::string checkpoint_name(int64_t step) {
  char b[32];
  std::snprintf(b, sizeof b, "step-%07" PRId64, step);
  return b;
}

std::string best_pointer_name(ModelKind phase) {
  return std::string("best-") + model_kind_name(phase);
}

std::vector<std::pair<int64_t, std::string>> list_step_dirs(const std::string& run_dir) {
  std::vector<std::pair<int64_t, std::string>> out;
  std::error_code ec;
  for (const auto& e : fs::directory_iterator(run_dir, ec)) {
    const std::string n = e.path().filename().string();
    if (!e.is_directory(ec) || n.rfind("step-", 0) != 0) continue;
    char* end = nullptr;
    long long s = std::strtoll(n.c_str() + 5, &end, 10);
    if (*end == 0 && n.size() > 5) out.push_back({s, e.path().string()});
  }
  std::sort(out.begin(), out.end());
  return out;
}

// ---- pointer files -------------------------------------------------------------------------
std::string read_pointer(const std::string& path) {
  auto t = shards::read_file(path);
  if (!t.ok()) return "";
  std::string s = t.value();
  while (!s.empty() && std::isspace(static_cast<unsigned char>(s.back()))) s.pop_back();
  return s;
}

Status write_pointer(const std::string& run_dir, const std::string& pointer, const std::string& name) {
  ROLD_RETURN_IF_ERROR(shards::write_file_atomic(run_dir + "/" + pointer, name + "\n"));
  shards::fault_point("checkpoint.pointer." + pointer);  // "checkpoint.pointer.latest", ".best-ata", ...
  return {};
}

// ---- checks --------------------------------------------------------------------------------
Result<CheckpointInfo> check_checkpoint(const std::string& dir) {
  auto info = check(dir, nullptr);
  // What the trainer and `rold eval` print of a rejection: the message alone, as always.
  if (!info.ok()) return Status(info.status().code(), info.status().message());
  return info;
}

Result<CheckpointInfo> find_checkpoint(const std::string& run_dir, std::vector<std::string>* messages) {
  std::vector<std::string> candidates;
  const std::string latest = read_pointer(run_dir + "/" + kLatestPointer);
  if (!latest.empty()) candidates.push_back(run_dir + "/" + latest);
  auto dirs = list_step_dirs(run_dir);
  for (auto it = dirs.rbegin(); it != dirs.rend(); ++it)
    if (candidates.empty() || it->second != candidates.front()) candidates.push_back(it->second);
  for (const auto& c : candidates) {
    auto info = check_checkpoint(c);
    if (info.ok()) return info;
    if (messages) messages->push_back("checkpoint " + c + " rejected: " + info.status().message());
  }
  return not_found("no usable checkpoint in " + run_dir);
}

Result<std::string> resolve_model_path(const std::string& path) {
  std::error_code ec;
  if (fs::is_regular_file(path, ec)) {
    // A run's `latest` / `best-<phase>` pointer: a short file naming a sibling checkpoint.
    if (fs::file_size(path, ec) < 256) {
      const std::string name = read_pointer(path);
      const fs::path target = fs::path(path).parent_path() / name;
      if (!name.empty() && name.find('/') == std::string::npos && fs::exists(target / kStateFile, ec)) {
        ROLD_ASSIGN_OR_RETURN(auto info, check_checkpoint(target.string()));
        return info.dir + "/" + kModelFile;
      }
    }
    return path;
  }
  if (!fs::is_directory(path, ec)) return not_found(path + ": no such checkpoint, run directory or model file");
  if (fs::exists(path + "/" + kStateFile, ec)) {
    ROLD_ASSIGN_OR_RETURN(auto info, check_checkpoint(path));
    return info.dir + "/" + kModelFile;
  }
  ROLD_ASSIGN_OR_RETURN(auto info, find_checkpoint(path));
  return info.dir + "/" + kModelFile;
}

// ---- writing -------------------------------------------------------------------------------
Result<std::string> begin_checkpoint(const std::string& run_dir, int64_t step) {
  const std::string tmp = run_dir + "/" + kTmpPrefix + checkpoint_name(step);
  std::error_code ec;
  fs::remove_all(tmp, ec);
  fs::create_directories(tmp, ec);
  if (ec) return io_error("cannot create " + tmp + ": " + ec.message());
  shards::fault_point("checkpoint.begun");  // an empty .tmp-step-N
  return tmp;
}

Status write_checkpoint_state(const std::string& dir, json state, const std::vector<std::string>& files) {
  shards::fault_point("checkpoint.files_written");  // the model and optimizer files in .tmp-step-N, no state
  json entries = json::object();
  for (const auto& f : files) {
    ROLD_ASSIGN_OR_RETURN(std::string bytes, shards::read_file(dir + "/" + f));
    entries[f] = entry_of(bytes);
  }
  state["files"] = entries;
  ROLD_RETURN_IF_ERROR(shards::write_file_atomic(dir + "/" + kStateFile, state.dump(2) + "\n"));
  shards::fault_point("checkpoint.state_written");  // a complete .tmp-step-N, not renamed
  return {};
}

Result<std::string> commit_checkpoint(const std::string& run_dir, int64_t step) {
  const std::string name = checkpoint_name(step);
  const std::string tmp = run_dir + "/" + kTmpPrefix + name, final_dir = run_dir + "/" + name;
  std::error_code ec;
  fs::remove_all(final_dir, ec);  // a checkpoint of the same step from an abandoned session
  fs::rename(tmp, final_dir, ec);
  if (ec) return io_error("cannot rename " + tmp + " to " + final_dir + ": " + ec.message());
  ROLD_RETURN_IF_ERROR(shards::fsync_dir(run_dir));
  shards::fault_point("checkpoint.committed");  // step-N under its name, the pointers still old
  return final_dir;
}

void remove_unfinished_checkpoints(const std::string& run_dir) {
  std::error_code ec;
  for (const auto& e : fs::directory_iterator(run_dir, ec))
    if (e.path().filename().string().rfind(kTmpPrefix, 0) == 0) fs::remove_all(e.path(), ec);
}

// ---- every checkpoint under a root ---------------------------------------------------------
Result<std::vector<std::string>> list_checkpoint_dirs(const std::string& root) {
  std::vector<std::string> dirs;
  std::error_code ec;
  fs::recursive_directory_iterator it(root, fs::directory_options::skip_permission_denied, ec), end;
  if (ec) return io_error("cannot read " + root + ": " + ec.message());
  for (; it != end; it.increment(ec)) {
    if (ec) break;
    if (it.depth() > 4) it.disable_recursion_pending();
    if (!it->is_directory(ec) || it->is_symlink(ec)) continue;
    // Hidden directories are work in progress (a `.tmp-step-*` being written) or not ours:
    // never a checkpoint, never searched.
    if (it->path().filename().string().rfind('.', 0) == 0) {
      it.disable_recursion_pending();
      continue;
    }
    if (fs::exists(it->path() / kModelFile, ec) && fs::exists(it->path() / kStateFile, ec))
      dirs.push_back(it->path().string());
  }
  return dirs;
}

Result<CheckpointSummary> inspect_checkpoint(const std::string& dir) {
  std::optional<shards::SafetensorsFile> model;
  ROLD_ASSIGN_OR_RETURN(CheckpointInfo info, check(dir, &model));
  CheckpointSummary s;
  ROLD_ASSIGN_OR_RETURN(s.config, read_model_config(*model, dir + "/" + kModelFile));
  for (const char* k : {"val_loss", "validation_loss"})  // PROTOCOL.md accepts either
    if (info.state.contains(k) && info.state[k].is_number()) s.val_loss = info.state[k].get<double>();
  s.info = std::move(info);
  return s;
}

}  // namespace rold::trainer
