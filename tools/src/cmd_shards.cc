// `rold inspect` and `rold verify`: look at a shard set, and check every byte of it.
#include <algorithm>
#include <chrono>
#include <cstdio>
#include <iostream>

#include "commands.h"
#include "rold/shards/reader.h"
#include "rold/shards/verify.h"

namespace rold::tools {
namespace {

using shards::ShardSet;

std::string human_bytes(uint64_t b) {
  char buf[32];
  if (b >= (1ull << 30)) std::snprintf(buf, sizeof buf, "%.2f GiB", b / double(1ull << 30));
  else if (b >= (1ull << 20)) std::snprintf(buf, sizeof buf, "%.1f MiB", b / double(1ull << 20));
  else if (b >= 1024) std::snprintf(buf, sizeof buf, "%.1f KiB", b / 1024.0);
  else std::snprintf(buf, sizeof buf, "%llu B", static_cast<unsigned long long>(b));
  return buf;
}

// JSON with objects indented and arrays of scalars kept on one line, for people.
void print_json(const nlohmann::json& j, int indent, std::string* out) {
  const std::string pad(static_cast<size_t>(indent) * 2, ' ');
  if (j.is_object() && !j.empty()) {
    *out += "{\n";
    size_t i = 0;
    for (const auto& [k, v] : j.items()) {
      *out += pad + "  " + nlohmann::json(k).dump() + ": ";
      print_json(v, indent + 1, out);
      *out += ++i < j.size() ? ",\n" : "\n";
    }
    *out += pad + "}";
  } else if (j.is_array() && std::any_of(j.begin(), j.end(), [](const auto& v) { return v.is_structured(); })) {
    *out += "[\n";
    for (size_t i = 0; i < j.size(); ++i) {
      *out += pad + "  ";
      print_json(j[i], indent + 1, out);
      *out += i + 1 < j.size() ? ",\n" : "\n";
    }
    *out += pad + "]";
  } else if (j.is_array()) {
    *out += "[";
    for (size_t i = 0; i < j.size(); ++i) *out += (i ? ", " : "") + j[i].dump();
    *out += "]";
  } else {
    *out += j.dump();
  }
}

struct InspectFlags {
  std::string dir;
  std::string subset;
  int64_t episode = -1;
  int preview = 8;
  bool json = false;
};

int run_inspect(const InspectFlags& f) {
  auto set = ShardSet::open(f.dir);
  if (!set.ok()) return report_failure("inspect", set.status());
  const shards::Manifest& m = (*set)->manifest();

  if (f.episode >= 0) {
    // Episode K of --subset, or the K-th episode of the whole set in subset-name order.
    std::string subset = f.subset;
    uint64_t k = static_cast<uint64_t>(f.episode);
    if (subset.empty()) {
      for (const auto& [name, info] : m.subsets) {
        if (k < info.episodes) {
          subset = name;
          break;
        }
        k -= info.episodes;
      }
      if (subset.empty())
        return report_failure("inspect", not_found("the set has " + std::to_string(m.total_episodes()) +
                                                   " episodes, no episode " + std::to_string(f.episode)));
    }
    shards::Episode e;
    if (Status s = (*set)->read_episode(subset, k, &e); !s.ok()) return report_failure("inspect", s);
    nlohmann::json j = shards::describe_episode(e, f.preview);
    j["location"] = {{"subset", subset}, {"episode_in_subset", k}};
    std::string text;
    print_json(j, 0, &text);
    std::cout << text << "\n";
    return kExitOk;
  }

  if (f.json) {
    nlohmann::json j;
    j["created_by"] = m.created_by;
    j["created_at"] = m.created_at;
    for (const auto& [name, info] : m.subsets) {
      j["subsets"][name] = {{"episodes", info.episodes}, {"steps", info.steps}, {"bytes", info.bytes},
                            {"shards", info.shards.size()}, {"schema", shards::schema_to_json(info.schema)},
                            {"sections", info.sections}};
    }
    std::cout << j.dump(2) << "\n";
    return kExitOk;
  }

  std::printf("shard set %s (format %d, %s, %s)\n", f.dir.c_str(), m.format_version, m.created_by.c_str(),
              m.created_at.c_str());
  std::printf("%-32s %9s %11s %7s %12s\n", "subset", "episodes", "steps", "shards", "size");
  uint64_t steps = 0, shard_count = 0;
  for (const auto& [name, info] : m.subsets) {
    std::printf("%-32s %9llu %11llu %7zu %12s\n", name.c_str(), static_cast<unsigned long long>(info.episodes),
                static_cast<unsigned long long>(info.steps), info.shards.size(), human_bytes(info.bytes).c_str());
    steps += info.steps;
    shard_count += info.shards.size();
  }
  std::printf("%-32s %9llu %11llu %7llu %12s\n", "total", static_cast<unsigned long long>(m.total_episodes()),
              static_cast<unsigned long long>(steps), static_cast<unsigned long long>(shard_count),
              human_bytes(m.total_bytes()).c_str());
  for (const auto& [name, info] : m.subsets) {
    if (!f.subset.empty() && name != f.subset) continue;
    std::printf("\nschema of %s:\n", name.c_str());
    for (const shards::KeySpec& k : info.schema) {
      std::string shape = "[";
      if (k.per_step) shape += "T";
      for (int64_t d : k.shape) shape += (shape.size() > 1 ? "," : "") + std::to_string(d);
      shape += "]";
      std::printf("  %-44s %-8s %-11s %s\n", k.key.c_str(), k.dtype.c_str(), shards::feature_kind_name(k.kind),
                  shape.c_str());
    }
    if (!info.sections.empty()) {
      std::printf("  sections:");
      for (const auto& [sname, value] : info.sections.items()) std::printf(" %s", sname.c_str());
      std::printf("\n");
    }
  }
  return kExitOk;
}

int run_verify(const std::string& dir, bool all, bool quiet) {
  shards::VerifyOptions opts;
  opts.all = all;
  auto t0 = std::chrono::steady_clock::now();
  shards::VerifyReport r = shards::verify_shard_set(dir, opts);
  double secs = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
  for (const shards::Problem& p : r.problems) std::fprintf(stderr, "rold verify: %s\n", p.to_string().c_str());
  if (!r.ok()) {
    std::fprintf(stderr, "rold verify: %zu problem%s found%s\n", r.problems.size(), r.problems.size() == 1 ? "" : "s",
                 all ? "" : " (stopped at the first; --all lists every one)");
    return kExitDataError;
  }
  if (!quiet)
    std::printf("ok: %llu shards, %llu episodes, %s verified in %.2f s (%.0f MB/s)\n",
                static_cast<unsigned long long>(r.shards_checked), static_cast<unsigned long long>(r.episodes_checked),
                human_bytes(r.bytes_checked).c_str(), secs, secs > 0 ? r.bytes_checked / secs / 1e6 : 0.0);
  return kExitOk;
}

}  // namespace

void add_inspect_command(CLI::App& root, Action* action) {
  auto f = std::make_shared<InspectFlags>();
  CLI::App* c = root.add_subcommand("inspect", "Show a shard set: subsets, counts, sizes, schema; or one episode");
  c->add_option("dir", f->dir, "Shard set directory (holds manifest.json)")->required();
  c->add_option("--subset", f->subset, "Only this subset (with --episode: K counts within it)");
  c->add_option("--episode", f->episode, "Print episode K as JSON, arrays summarized")->check(CLI::NonNegativeNumber);
  c->add_option("--preview", f->preview, "Values shown per array with --episode")->check(CLI::NonNegativeNumber);
  c->add_flag("--json", f->json, "Print the summary as JSON");
  c->callback([f, action] { *action = [f] { return run_inspect(*f); }; });
}

void add_verify_command(CLI::App& root, Action* action) {
  auto dir = std::make_shared<std::string>();
  auto all = std::make_shared<bool>(false);
  auto quiet = std::make_shared<bool>(false);
  CLI::App* c = root.add_subcommand(
      "verify", "Check every byte of a shard set: checksums, framing, indexes, manifest; exit 2 on a problem");
  c->add_option("dir", *dir, "Shard set directory")->required();
  c->add_flag("--all", *all, "List every problem instead of stopping at the first");
  c->add_flag("-q,--quiet", *quiet, "Print nothing when the set is sound");
  c->callback([=] { *action = [=] { return run_verify(*dir, *all, *quiet); }; });
}

}  // namespace rold::tools
