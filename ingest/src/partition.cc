#include "partition.h"

#include <chrono>
#include <cstdio>
#include <filesystem>
#include <memory>
#include <optional>
#include <thread>

#include "commit.h"
#include "rold/shards/comm.h"
#include "rold/shards/dir_lock.h"
#include "rold/shards/file_io.h"
#include "rold/shards/manifest.h"
#include "rold/shards/writer.h"
#include "stages.h"
#include "units.h"

namespace rold::ingest {
namespace {

namespace fs = std::filesystem;
using json = nlohmann::json;
using Clock = std::chrono::steady_clock;

std::string unit_tag(size_t u) {
  char buf[32];
  std::snprintf(buf, sizeof buf, "%06zu", u);
  return buf;
}

std::string units_dir(const std::string& output) { return output + "/" + kStateDir + "/units"; }
std::string record_path(const std::string& output, size_t u) {
  return units_dir(output) + "/unit-" + unit_tag(u) + ".json";
}

// ---- a unit's record ----------------------------------------------------------------------

struct UnitRecord {
  size_t unit = 0;
  shards::Schema schema;
  std::vector<shards::ShardInfo> shards;
  normalize::ActionStats stats;
  normalize::EpisodeCounts counts;
};

json record_to_json(const std::string& fingerprint, const UnitRecord& r) {
  json sh = json::array();
  for (const auto& s : r.shards) sh.push_back(shards::shard_info_to_json(s));
  return {{"fingerprint", fingerprint},     {"unit", r.unit},
          {"schema", shards::schema_to_json(r.schema)}, {"shards", sh},
          {"stats", r.stats.to_json()},     {"counters", r.counts.to_json(true)}};
}

// A record of this ingest's unit u, or an error saying what does not fit (the caller names
// the file).
Result<UnitRecord> record_from_json(const json& j, const std::string& fingerprint, size_t u) {
  if (!j.is_object()) return data_error("a unit record is not a JSON object");
  if (j.value("fingerprint", std::string()) != fingerprint) return data_error("a unit record of another ingest");
  if (!j.contains("unit") || !j["unit"].is_number_unsigned() || j["unit"].get<uint64_t>() != u)
    return data_error("a unit record of another unit").at_key("unit");
  UnitRecord r;
  r.unit = u;
  if (j.contains("schema") && !j["schema"].empty()) {
    auto schema = shards::schema_from_json(j["schema"]);
    if (!schema.ok()) return data_error(schema.status().message()).at_key("schema");
    r.schema = std::move(schema).value();
  }
  if (!j.contains("shards") || !j["shards"].is_array()) return data_error("expected an array").at_key("shards");
  for (const json& s : j["shards"]) {
    auto info = shards::shard_info_from_json(s);
    if (!info.ok()) return data_error(info.status().message()).at_key("shards");
    r.shards.push_back(std::move(info).value());
  }
  auto stats = normalize::ActionStats::from_json(j.value("stats", json()));
  if (!stats.ok()) return data_error(stats.status().message()).at_key("stats");
  r.stats = std::move(stats).value();
  auto counts = normalize::EpisodeCounts::from_json(j.value("counters", json::object()));
  if (!counts.ok()) return data_error(counts.status().message()).at_key("counters." + counts.status().key());
  r.counts = std::move(counts).value();
  return r;
}

// The record of unit u on disk, when it is one of this ingest's and its shards are there.
std::optional<json> done_record(const std::string& output, const std::string& fingerprint, size_t u) {
  auto text = shards::read_file(record_path(output, u));
  if (!text.ok()) return std::nullopt;
  json j = json::parse(*text, nullptr, false);
  auto r = record_from_json(j, fingerprint, u);
  if (!r.ok()) return std::nullopt;
  std::error_code ec;
  for (const auto& sh : r->shards)
    if (fs::file_size(output + "/" + sh.file, ec) != sh.bytes || ec) return std::nullopt;
  return j;
}

// ---- statuses between ranks ---------------------------------------------------------------

json status_to_json(const Status& s) {
  json j = {{"code", static_cast<int>(s.code())}, {"message", s.message()}, {"file", s.file()}, {"key", s.key()}};
  if (s.offset()) j["offset"] = *s.offset();
  return j;
}

Status status_from_json(const json& j, const std::string& prefix = "") {
  Status s(static_cast<StatusCode>(j.value("code", static_cast<int>(StatusCode::kInternal))),
           prefix + j.value("message", std::string("?")));
  s.at_file(j.value("file", std::string())).at_key(j.value("key", std::string()));
  if (j.contains("offset")) s.at_offset(j["offset"].get<uint64_t>());
  return s;
}

Status gather_error(const Status& s) {
  return internal_error("the ranks could not exchange their results: " + s.to_string());
}

// ---- one rank's share ---------------------------------------------------------------------

struct ShareResult {
  uint64_t units_written = 0, episodes = 0, bytes = 0;
};

// Runs this rank's units that have no record yet through the stages; each unit's shards are
// written under its own names, then its record.
Status run_share(const IngestOptions& opt, const IngestPlan& plan, int rank, int ranks, const StageOptions& stages,
                 ShareResult* out) {
  std::vector<size_t> todo;
  for (size_t u = static_cast<size_t>(rank); u < plan.units.size(); u += static_cast<size_t>(ranks))
    if (!done_record(opt.output, plan.fingerprint, u)) todo.push_back(u);
  if (todo.empty()) return {};
  std::error_code ec;
  fs::create_directories(units_dir(opt.output), ec);
  if (ec) return io_error("cannot create directory: " + ec.message()).at_file(units_dir(opt.output));

  size_t current = SIZE_MAX;
  std::unique_ptr<shards::ShardSetWriter> writer;
  UnitRecord rec;
  auto unit_start = Clock::now();
  return run_stages(plan, todo, stages, [&](Out& o) -> Status {
    if (o.unit != current) {  // a unit's first outcome
      current = o.unit;
      writer.reset();
      rec = UnitRecord();
      rec.unit = o.unit;
      unit_start = Clock::now();
    }
    const std::string& subset = plan.runs[o.subset].cfg->name;
    if (o.kind == Job::kUnitEnd) {
      rec.counts.seconds = std::chrono::duration<double>(Clock::now() - unit_start).count();
      if (writer) {
        ROLD_RETURN_IF_ERROR(writer->finish());  // the unit's shards, durable (no manifest)
        auto it = writer->manifest().subsets.find(subset);
        if (it != writer->manifest().subsets.end()) {
          rec.schema = it->second.schema;
          rec.shards = it->second.shards;
        }
      }
      ROLD_RETURN_IF_ERROR(
          shards::write_file_atomic(record_path(opt.output, o.unit), record_to_json(plan.fingerprint, rec).dump()));
      ++out->units_written;
      current = SIZE_MAX;
      return {};
    }
    if (o.kind == Job::kEpisode) {
      ++out->episodes;
      out->bytes += o.bytes;
    }
    if (!account_outcome(o, &rec.counts, &rec.stats)) return {};
    if (!writer) {
      shards::WriterOptions wo;
      wo.target_shard_bytes = opt.target_shard_bytes;
      wo.name_prefix = "unit-" + unit_tag(o.unit) + "-";
      wo.write_manifest = false;
      ROLD_ASSIGN_OR_RETURN(writer, shards::ShardSetWriter::create(opt.output, wo));
    }
    return writer->add(o.enc);
  });
}

// Rank 0's end: every unit's record, in unit order, into the plan's subsets (statistics,
// counts) and the Committer (shards adopted as the subsets' shard-NNNNN); the final
// sections, the one manifest and the report.
Result<json> finish_on_root(const IngestOptions& opt, IngestPlan* plan, const std::vector<json>& per_rank,
                            Clock::time_point t0, int workers) {
  const size_t n = plan->units.size();
  std::vector<const json*> by_unit(n, nullptr);
  uint64_t episodes = 0, bytes = 0;
  for (size_t r = 0; r < per_rank.size(); ++r) {
    const json& j = per_rank[r];
    if (j.contains("error")) return status_from_json(j["error"], "rank " + std::to_string(r) + ": ");
    episodes += j.value("episodes_this_run", uint64_t{0});
    bytes += j.value("bytes_this_run", uint64_t{0});
    if (!j.contains("records") || !j["records"].is_array()) return internal_error("rank " + std::to_string(r) + " sent no records");
    for (const json& rec : j["records"]) {  // by reference: by_unit points into per_rank
      const uint64_t u = rec.value("unit", uint64_t{n});
      if (u >= n || u % per_rank.size() != r) return internal_error("rank " + std::to_string(r) + " sent unit " + std::to_string(u));
      by_unit[u] = &rec;
    }
  }
  std::vector<UnitRecord> records;
  records.reserve(n);
  for (size_t u = 0; u < n; ++u) {
    if (!by_unit[u]) return internal_error("no rank sent the record of unit " + std::to_string(u));
    auto rec = record_from_json(*by_unit[u], plan->fingerprint, u);
    if (!rec.ok()) {
      Status st = rec.status();
      return std::move(st).at_file(record_path(opt.output, u));
    }
    SubsetRun& run = plan->runs[plan->units[u].subset];
    run.stats.merge(rec->stats);
    add_counts(&run.counts, rec->counts);
    records.push_back(std::move(rec).value());
  }
  ROLD_ASSIGN_OR_RETURN(std::unique_ptr<Committer> committer, Committer::open(opt, *plan, ResumePoint{}));
  for (const UnitRecord& rec : records) {
    const std::string& subset = plan->runs[plan->units[rec.unit].subset].cfg->name;
    for (const auto& sh : rec.shards) ROLD_RETURN_IF_ERROR(committer->adopt(subset, rec.schema, sh));
  }
  ROLD_ASSIGN_OR_RETURN(json report, committer->finish(n, true, t0, episodes, bytes, workers));
  report["ranks"] = per_rank.size();
  ROLD_RETURN_IF_ERROR(shards::write_file_atomic(opt.output + "/report.json", report.dump(2)));
  std::error_code ec;
  fs::remove_all(units_dir(opt.output), ec);  // the manifest names everything they said
  return report;
}

}  // namespace

Result<json> run_partitioned_ingest(const IngestOptions& opt) {
  const auto t0 = Clock::now();
  shards::Comm& comm = *opt.comm;
  const int rank = comm.rank(), ranks = comm.size();
  auto planned = plan_ingest(opt);

  // Rank 0 takes the output and says whether there is work: "go", "finished" or an error.
  shards::DirLock lock;
  std::optional<json> finished;
  json decision = {{"go", true}};
  if (comm.is_root()) {
    Status st = [&]() -> Status {
      if (!planned.ok()) return planned.status();
      std::error_code ec;
      fs::create_directories(opt.output, ec);
      if (ec) return io_error("cannot create " + opt.output + ": " + ec.message());
      ROLD_ASSIGN_OR_RETURN(lock, shards::DirLock::acquire(opt.output, "rold ingest"));
      if (opt.progress && !lock.takeover_message().empty())
        std::fprintf(opt.progress, "rold ingest: %s\n", lock.takeover_message().c_str());
      ROLD_ASSIGN_OR_RETURN(ResumePoint resume, find_resume_point(opt.output, planned->get()));
      if (resume.finished) {
        finished = std::move(*resume.finished);
        fs::remove_all(units_dir(opt.output), ec);
        return {};
      }
      if (resume.append)
        return Status(StatusCode::kAlreadyExists,
                      "the output holds " + std::to_string(resume.units_done) +
                          " committed units of an ingest by one process: resume it with one process (without "
                          "mpirun), or choose a new --output")
            .at_file(opt.output + "/" + shards::kManifestName);
      return {};
    }();
    if (!st.ok())
      decision = {{"error", status_to_json(st)}};
    else if (finished)
      decision = {{"go", false}};
  }
  std::string text = decision.dump();
  if (Status b = comm.broadcast(text, 0); !b.ok()) return gather_error(b);
  decision = json::parse(text, nullptr, false);
  if (decision.contains("error")) return status_from_json(decision["error"]);
  if (!planned.ok()) return planned.status();
  if (!decision.value("go", false)) {
    if (!comm.is_root()) return json{{"rank", rank}, {"units_written", 0}, {"episodes_this_run", 0}};
    return finished_report(std::move(*finished), t0);
  }

  // This rank's share, then its units' records (written now or by an earlier run) to rank 0.
  IngestPlan& plan = **planned;
  StageOptions stages;
  stages.workers = opt.workers > 0 ? opt.workers : static_cast<int>(std::max(1u, std::thread::hardware_concurrency()));
  stages.queue_episodes = opt.queue_episodes > 0 ? opt.queue_episodes : static_cast<size_t>(2 * stages.workers + 2);
  ShareResult share;
  Status local = run_share(opt, plan, rank, ranks, stages, &share);
  json mine = {{"rank", rank},
               {"units_written", share.units_written},
               {"episodes_this_run", share.episodes},
               {"bytes_this_run", share.bytes},
               {"records", json::array()}};
  for (size_t u = static_cast<size_t>(rank); local.ok() && u < plan.units.size(); u += static_cast<size_t>(ranks)) {
    std::optional<json> rec = done_record(opt.output, plan.fingerprint, u);
    if (!rec) {
      local = data_error("unit " + std::to_string(u) + " has no complete record").at_file(record_path(opt.output, u));
      break;
    }
    mine["records"].push_back(std::move(*rec));
  }
  if (!local.ok()) mine = {{"rank", rank}, {"error", status_to_json(local)}};
  auto gathered = comm.gather(mine.dump(), 0);
  if (!gathered.ok()) return gather_error(gathered.status());

  // Rank 0 writes the shard set; every rank ends with its outcome.
  Result<json> result = json();
  if (comm.is_root()) {
    std::vector<json> per_rank;
    for (const std::string& t : *gathered) per_rank.push_back(json::parse(t, nullptr, false));
    result = finish_on_root(opt, &plan, per_rank, t0, stages.workers);
    text = result.ok() ? json({{"ok", true}}).dump() : json({{"error", status_to_json(result.status())}}).dump();
  }
  if (Status b = comm.broadcast(text, 0); !b.ok()) return gather_error(b);
  if (comm.is_root()) return result;
  if (!local.ok()) return local;
  json outcome = json::parse(text, nullptr, false);
  if (outcome.contains("error")) return status_from_json(outcome["error"], "rank 0: ");
  return json{{"rank", rank}, {"units_written", share.units_written}, {"episodes_this_run", share.episodes}};
}

}  // namespace rold::ingest
