#include "rold/ingest/pipeline.h"

#include <unistd.h>

#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <filesystem>
#include <thread>

#include "commit.h"
#include "partition.h"
#include "rold/shards/comm.h"
#include "rold/shards/dir_lock.h"
#include "stages.h"
#include "units.h"

namespace rold::ingest {
namespace {

using json = nlohmann::json;
using Clock = std::chrono::steady_clock;

std::string format_duration(double s) {
  if (!std::isfinite(s) || s < 0) return "?";
  char buf[32];
  int t = static_cast<int>(s + 0.5);
  if (t >= 3600)
    std::snprintf(buf, sizeof buf, "%dh%02dm", t / 3600, (t / 60) % 60);
  else if (t >= 60)
    std::snprintf(buf, sizeof buf, "%dm%02ds", t / 60, t % 60);
  else
    std::snprintf(buf, sizeof buf, "%ds", t);
  return buf;
}

// "%g" of a number.
std::string number(double v) {
  char buf[32];
  std::snprintf(buf, sizeof buf, "%g", v);
  return buf;
}

class Progress {
 public:
  Progress(std::FILE* f, double every, uint64_t total_bytes)
      : f_(f), every_(every), total_(total_bytes), tty_(f && ::isatty(::fileno(f))), start_(Clock::now()) {}
  void update(uint64_t episodes, uint64_t bytes, bool final = false) {
    if (!f_) return;
    auto now = Clock::now();
    double since = std::chrono::duration<double>(now - last_).count();
    if (!final && since < (tty_ ? 0.5 : every_)) return;
    last_ = now;
    double el = std::chrono::duration<double>(now - start_).count();
    double eps = el > 0 ? static_cast<double>(episodes) / el : 0;
    double mbs = el > 0 ? static_cast<double>(bytes) / el / 1e6 : 0;
    double pct = total_ ? 100.0 * static_cast<double>(bytes) / static_cast<double>(total_) : 100.0;
    double eta =
        bytes > 0 ? el * (static_cast<double>(total_) - static_cast<double>(bytes)) / static_cast<double>(bytes) : NAN;
    std::fprintf(f_, "%singest: %llu episodes, %.1f episodes/s, %.1f MB/s, %.0f%%, ETA %s%s", tty_ ? "\r" : "",
                 static_cast<unsigned long long>(episodes), eps, mbs, std::min(pct, 100.0),
                 final ? "0s" : format_duration(eta).c_str(), tty_ && !final ? "" : "\n");
    std::fflush(f_);
  }

 private:
  std::FILE* f_;
  double every_;
  uint64_t total_;
  bool tty_;
  Clock::time_point start_, last_{};
};

}  // namespace

Result<json> run_ingest(const IngestOptions& opt) {
  if (opt.comm && opt.comm->size() > 1) return run_partitioned_ingest(opt);
  const auto t0 = Clock::now();
  ROLD_ASSIGN_OR_RETURN(std::unique_ptr<IngestPlan> plan, plan_ingest(opt));
  // One writer per output, held until everything below (the committer too) is gone: taken
  // before the output's manifest and state are read, so that what they say stays true.
  std::error_code ec;
  std::filesystem::create_directories(opt.output, ec);
  if (ec) return io_error("cannot create " + opt.output + ": " + ec.message());
  ROLD_ASSIGN_OR_RETURN(shards::DirLock lock, shards::DirLock::acquire(opt.output, "rold ingest"));
  if (opt.progress && !lock.takeover_message().empty())
    std::fprintf(opt.progress, "rold ingest: %s\n", lock.takeover_message().c_str());
  ROLD_ASSIGN_OR_RETURN(ResumePoint resume, find_resume_point(opt.output, plan.get()));
  if (resume.finished) return finished_report(std::move(*resume.finished), t0);
  ROLD_ASSIGN_OR_RETURN(std::unique_ptr<Committer> committer, Committer::open(opt, *plan, resume));

  StageOptions stages;
  stages.workers = opt.workers > 0 ? opt.workers : static_cast<int>(std::max(1u, std::thread::hardware_concurrency()));
  stages.queue_episodes = opt.queue_episodes > 0 ? opt.queue_episodes : static_cast<size_t>(2 * stages.workers + 2);
  size_t stop_at = plan->units.size();
  if (opt.stop_after_units > 0)
    stop_at = std::min(stop_at, resume.units_done + static_cast<size_t>(opt.stop_after_units));

  // The writer stage: outcomes in reading order into the counts, the statistics and the
  // shards; each unit's end commits.
  Progress progress(opt.progress, opt.progress_seconds, plan->total_bytes);
  uint64_t run_episodes = 0, run_bytes = 0;
  size_t committed = resume.units_done;
  auto unit_start = Clock::now();
  // A unit's statistics are its own until its end, then merged into its subset's in unit
  // order: the same merges, in the same order, as a partitioned ingest's rank 0 makes.
  normalize::ActionStats unit_stats;
  Status st = run_stages(*plan, resume.units_done, stop_at, stages, [&](Out& o) -> Status {
    SubsetRun& r = plan->runs[o.subset];
    if (o.kind == Job::kUnitEnd) {
      r.counts.seconds += std::chrono::duration<double>(Clock::now() - unit_start).count();
      unit_start = Clock::now();
      r.stats.merge(unit_stats);
      unit_stats = normalize::ActionStats();
      ROLD_RETURN_IF_ERROR(committer->commit(o.unit + 1));
      committed = o.unit + 1;
      return {};
    }
    if (o.kind == Job::kEpisode) {
      run_bytes += o.bytes;
      ++run_episodes;
    }
    if (account_outcome(o, &r.counts, &unit_stats)) ROLD_RETURN_IF_ERROR(committer->add(o.enc));
    if (o.kind == Job::kEpisode) progress.update(run_episodes, run_bytes);
    return {};
  });
  if (!st.ok()) return st;
  progress.update(run_episodes, run_bytes, true);
  // The plan's subsets now hold every committed unit's statistics: normalization, reports.
  return committer->finish(committed, committed == plan->units.size(), t0, run_episodes, run_bytes, stages.workers);
}

std::string summarize_report(const json& report) {
  std::string out;
  char buf[512];
  for (auto it = report["subsets"].begin(); it != report["subsets"].end(); ++it) {
    const json& s = *it;
    if (s.value("excluded", false)) {
      std::snprintf(buf, sizeof buf, "%-40s EXCLUDED (%s): %s\n", it.key().c_str(),
                    s.value("exclude_kind", std::string()).c_str(), s.value("reason", std::string()).c_str());
      out += buf;
      if (s.contains("drops")) {
        // quality exclusion: show the counts too
      } else {
        continue;
      }
    }
    if (s.value("status", std::string()) == "missing_input") {
      std::snprintf(buf, sizeof buf, "%-40s no input found\n", it.key().c_str());
      out += buf;
      continue;
    }
    std::string drops;
    if (s.contains("drops"))
      for (auto d = s["drops"].begin(); d != s["drops"].end(); ++d)
        drops += (drops.empty() ? "" : ", ") + d.key() + " " + std::to_string(d->get<uint64_t>());
    const uint64_t lost = s.value("lost_episodes", uint64_t{0});
    const std::string lost_text = lost ? "; " + std::to_string(lost) + " lost" : "";
    std::snprintf(buf, sizeof buf, "%-40s %6llu in, %6llu out%s%s%s\n", it.key().c_str(),
                  static_cast<unsigned long long>(s.value("episodes_in", uint64_t{0})),
                  static_cast<unsigned long long>(s.value("episodes_out", uint64_t{0})),
                  drops.empty() ? "" : "; dropped: ", drops.c_str(), lost_text.c_str());
    out += buf;
    for (const json& m : s.value("masked_dims", json::array())) {
      const std::string value = number(m.value("value", 0.0)), count = std::to_string(m.value("count", uint64_t{0}));
      out += "  masked: " + m.value("name", std::string("?")) + " is ";
      if (m.value("constant", false))
        out += value + " at every step (" + count + " values)\n";
      else
        out += "nearly constant at " + value + " (" + count + " values from " + number(m.value("min", 0.0)) + " to " +
               number(m.value("max", 0.0)) + ")\n";
    }
    for (const json& w : s.value("warnings", json::array())) out += "  warning: " + w.get<std::string>() + "\n";
  }
  if (report.contains("totals")) {
    const json& t = report["totals"];
    const uint64_t lost = t.value("lost_episodes", uint64_t{0});
    const std::string lost_text = lost ? ", " + std::to_string(lost) + " lost" : "";
    std::snprintf(buf, sizeof buf,
                  "total: %llu episodes in, %llu out%s; this run %.1f s, %.1f episodes/s, %.1f MB/s%s\n",
                  static_cast<unsigned long long>(t.value("episodes_in", uint64_t{0})),
                  static_cast<unsigned long long>(t.value("episodes_out", uint64_t{0})), lost_text.c_str(),
                  t.value("seconds_this_run", 0.0), t.value("episodes_per_second", 0.0), t.value("mb_per_second", 0.0),
                  report.value("complete", false) ? "" : " (incomplete: run the same command again to resume)");
    out += buf;
  }
  return out;
}

bool is_lost_source_data(std::string_view reason) {
  for (std::string_view r : {"corrupt_record", "read_error", "decode_error", "shape_mismatch", "image_error"})
    if (reason == r) return true;
  return false;
}

std::string data_loss_warning(const json& report) {
  if (!report.contains("subsets") || !report["subsets"].is_object()) return "";
  uint64_t lost = 0;
  int subsets = 0;
  std::string first;
  for (auto it = report["subsets"].begin(); it != report["subsets"].end(); ++it) {
    const json& s = *it;
    uint64_t n = 0;
    if (s.contains("drops") && s["drops"].is_object())
      for (auto d = s["drops"].begin(); d != s["drops"].end(); ++d)
        if (is_lost_source_data(d.key()) && d->is_number_unsigned()) n += d->get<uint64_t>();
    if (n == 0) continue;
    lost += n;
    ++subsets;
    if (!first.empty() || !s.contains("examples") || !s["examples"].is_array()) continue;
    for (const json& e : s["examples"]) {
      const std::string reason = e.value("reason", std::string());
      if (!is_lost_source_data(reason)) continue;
      first = it.key() + ", " + e.value("file", std::string("?")) + " offset " +
              std::to_string(e.value("offset", uint64_t{0})) +
              (e.contains("key") ? " key '" + e.value("key", std::string()) + "'" : "") + ": " +
              e.value("message", std::string()) + " [" + reason + "]";
      break;
    }
  }
  if (lost == 0) return "";
  return std::to_string(lost) + (lost == 1 ? " source episode" : " source episodes") + " lost" +
         (subsets > 1 ? " in " + std::to_string(subsets) + " subsets" : "") +
         " (first: " + (first.empty() ? "no example recorded" : first) + "); the shard set omits " +
         (lost == 1 ? "it" : "them");
}

Status refuse_data_loss(const json& report) {
  const std::string warning = data_loss_warning(report);
  if (warning.empty()) return {};
  return data_error(warning).at_file(report.value("output", std::string()));
}

}  // namespace rold::ingest
