#include "rold/shards/manifest.h"

#include <cstdio>

#include "rold/shards/crc32c.h"

namespace rold::shards {
namespace {

using nlohmann::json;

constexpr const char* kSealKey = "manifest_crc32c";

std::string hex32(uint32_t v) {
  char buf[9];
  std::snprintf(buf, sizeof buf, "%08x", v);
  return buf;
}

bool parse_hex32(const json& j, uint32_t* out) {
  if (!j.is_string()) return false;
  const std::string& s = j.get_ref<const std::string&>();
  if (s.size() != 8) return false;
  uint32_t v = 0;
  for (char c : s) {
    int d = (c >= '0' && c <= '9') ? c - '0' : (c >= 'a' && c <= 'f') ? c - 'a' + 10 : -1;
    if (d < 0) return false;
    v = (v << 4) | static_cast<uint32_t>(d);
  }
  *out = v;
  return true;
}

uint32_t seal_of(const json& unsealed) { return crc32c(unsealed.dump()); }

}  // namespace

uint64_t Manifest::total_episodes() const {
  uint64_t n = 0;
  for (const auto& [name, s] : subsets) n += s.episodes;
  return n;
}

uint64_t Manifest::total_bytes() const {
  uint64_t n = 0;
  for (const auto& [name, s] : subsets) n += s.bytes;
  return n;
}

json shard_info_to_json(const ShardInfo& sh) {
  return {{"file", sh.file},
          {"bytes", sh.bytes},
          {"episodes", sh.episodes},
          {"steps", sh.steps},
          {"crc32c", hex32(sh.crc32c)},
          {"index", sh.index},
          {"index_bytes", sh.index_bytes},
          {"index_crc32c", hex32(sh.index_crc32c)}};
}

Result<ShardInfo> shard_info_from_json(const json& sh) {
  auto u64 = [](const json& o, const char* k, uint64_t* out) {
    if (!o.contains(k) || !o[k].is_number_unsigned()) return false;
    *out = o[k].get<uint64_t>();
    return true;
  };
  ShardInfo si;
  if (!sh.is_object() || !sh.contains("file") || !sh["file"].is_string() || !sh.contains("index") ||
      !sh["index"].is_string() || !u64(sh, "bytes", &si.bytes) || !u64(sh, "episodes", &si.episodes) ||
      !u64(sh, "steps", &si.steps) || !u64(sh, "index_bytes", &si.index_bytes) ||
      !parse_hex32(sh.value("crc32c", json()), &si.crc32c) ||
      !parse_hex32(sh.value("index_crc32c", json()), &si.index_crc32c))
    return data_error("shard entry needs file, bytes, episodes, steps, crc32c, index, index_bytes, index_crc32c: " +
                      sh.dump());
  si.file = sh["file"].get<std::string>();
  si.index = sh["index"].get<std::string>();
  if (si.file.find("..") != std::string::npos || si.file.starts_with("/") ||
      si.index.find("..") != std::string::npos || si.index.starts_with("/"))
    return data_error("shard paths must be relative and stay inside the set: " + si.file);
  return si;
}

std::string manifest_to_string(const Manifest& m) {
  json subsets = json::object();
  for (const auto& [name, s] : m.subsets) {
    json shards = json::array();
    for (const ShardInfo& sh : s.shards) shards.push_back(shard_info_to_json(sh));
    subsets[name] = {{"episodes", s.episodes}, {"steps", s.steps},   {"bytes", s.bytes},
                     {"schema", schema_to_json(s.schema)},          {"shards", shards},
                     {"sections", s.sections}};
  }
  json j = {{"format", "rold-shards"},
            {"format_version", m.format_version},
            {"created_by", m.created_by},
            {"created_at", m.created_at},
            {"subsets", subsets}};
  j[kSealKey] = hex32(seal_of(j));
  return j.dump(2) + "\n";
}

Result<Manifest> parse_manifest(std::string_view text, const std::string& path) {
  auto bad = [&](const std::string& what) { return data_loss("manifest mismatch: " + what).at_file(path); };
  json j = json::parse(text, nullptr, /*allow_exceptions=*/false);
  if (j.is_discarded()) return bad("not valid JSON");
  if (!j.is_object()) return bad("not a JSON object");
  if (j.value("format", "") != "rold-shards") return bad("\"format\" is not \"rold-shards\"");
  uint32_t seal = 0;
  if (!j.contains(kSealKey) || !parse_hex32(j[kSealKey], &seal)) return bad("no valid \"manifest_crc32c\"");
  json unsealed = j;
  unsealed.erase(kSealKey);
  if (seal_of(unsealed) != seal)
    return bad("manifest_crc32c " + hex32(seal) + " does not match its content (" + hex32(seal_of(unsealed)) +
               "): the manifest was edited or damaged");

  Manifest m;
  if (!j.contains("format_version") || !j["format_version"].is_number_integer())
    return bad("no integer \"format_version\"");
  m.format_version = j["format_version"].get<int>();
  if (m.format_version != kFormatVersion)
    return Status(StatusCode::kUnimplemented, "format_version " + std::to_string(m.format_version) +
                                                  ", this rold reads version " + std::to_string(kFormatVersion))
        .at_file(path);
  m.created_by = j.value("created_by", "");
  m.created_at = j.value("created_at", "");
  if (!j.contains("subsets") || !j["subsets"].is_object()) return bad("no \"subsets\" object");

  auto u64 = [](const json& o, const char* k, uint64_t* out) {
    if (!o.contains(k) || !o[k].is_number_unsigned()) return false;
    *out = o[k].get<uint64_t>();
    return true;
  };
  for (const auto& [name, s] : j["subsets"].items()) {
    const std::string where = "subset '" + name + "': ";
    SubsetInfo info;
    if (!s.is_object() || !u64(s, "episodes", &info.episodes) || !u64(s, "steps", &info.steps) ||
        !u64(s, "bytes", &info.bytes) || !s.contains("shards") || !s["shards"].is_array() || !s.contains("schema"))
      return bad(where + "needs episodes, steps, bytes, schema and shards");
    auto schema = schema_from_json(s["schema"]);
    if (!schema.ok()) return bad(where + schema.status().to_string());
    info.schema = std::move(schema).value();
    if (s.contains("sections")) info.sections = s["sections"];
    uint64_t episodes = 0, steps = 0, bytes = 0;
    for (const auto& sh : s["shards"]) {
      auto parsed = shard_info_from_json(sh);
      if (!parsed.ok()) return bad(where + parsed.status().message());
      ShardInfo si = std::move(parsed).value();
      episodes += si.episodes;
      steps += si.steps;
      bytes += si.bytes;
      info.shards.push_back(std::move(si));
    }
    if (episodes != info.episodes || steps != info.steps || bytes != info.bytes)
      return bad(where + "totals (" + std::to_string(info.episodes) + " episodes, " + std::to_string(info.steps) +
                 " steps, " + std::to_string(info.bytes) + " bytes) differ from the sums over its shards (" +
                 std::to_string(episodes) + ", " + std::to_string(steps) + ", " + std::to_string(bytes) + ")");
    m.subsets.emplace(name, std::move(info));
  }
  return m;
}

}  // namespace rold::shards
