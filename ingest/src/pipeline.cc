#include "rold/ingest/pipeline.h"

#include <unistd.h>

#include <algorithm>
#include <atomic>
#include <chrono>
#include <cmath>
#include <condition_variable>
#include <cstdio>
#include <deque>
#include <filesystem>
#include <map>
#include <mutex>
#include <optional>
#include <set>
#include <thread>

#include <opencv2/core.hpp>

#include "rold/ingest/registry.h"
#include "rold/ingest/robomimic.h"
#include "rold/ingest/tfds.h"
#include "rold/normalize/encoder.h"
#include "rold/normalize/image.h"
#include "rold/normalize/stats.h"
#include "rold/shards/crc32c.h"
#include "rold/shards/episode.h"
#include "rold/shards/file_io.h"
#include "rold/shards/manifest.h"
#include "rold/shards/writer.h"
#include "rold/version.h"

namespace rold::ingest {
namespace {

namespace fs = std::filesystem;
using json = nlohmann::json;
using Clock = std::chrono::steady_clock;

constexpr size_t kMaxExamples = 20;
constexpr size_t kRobomimicDemosPerUnit = 50;
constexpr const char* kStateDir = "ingest-state";

// ---- per-subset accounting --------------------------------------------------------

struct Counters {
  uint64_t episodes_in = 0, episodes_out = 0, steps_in = 0, steps_out = 0, bytes_in = 0;
  uint64_t gripper_values = 0, gripper_violations = 0;
  std::map<std::string, uint64_t> drops;
  json examples = json::array();
  json warnings = json::array();
  double seconds = 0;

  json to_json() const {
    return {{"episodes_in", episodes_in},
            {"episodes_out", episodes_out},
            {"steps_in", steps_in},
            {"steps_out", steps_out},
            {"bytes_in", bytes_in},
            {"gripper_values", gripper_values},
            {"gripper_violations", gripper_violations},
            {"drops", drops},
            {"examples", examples},
            {"warnings", warnings},
            {"seconds", seconds}};
  }
  static Counters from_json(const json& j) {
    Counters c;
    c.episodes_in = j.value("episodes_in", uint64_t{0});
    c.episodes_out = j.value("episodes_out", uint64_t{0});
    c.steps_in = j.value("steps_in", uint64_t{0});
    c.steps_out = j.value("steps_out", uint64_t{0});
    c.bytes_in = j.value("bytes_in", uint64_t{0});
    c.gripper_values = j.value("gripper_values", uint64_t{0});
    c.gripper_violations = j.value("gripper_violations", uint64_t{0});
    if (j.contains("drops")) c.drops = j["drops"].get<std::map<std::string, uint64_t>>();
    c.examples = j.value("examples", json::array());
    c.warnings = j.value("warnings", json::array());
    c.seconds = j.value("seconds", 0.0);
    return c;
  }
};

struct SubsetRun {
  const SubsetConfig* cfg = nullptr;
  std::string status = "ok";  // ok, excluded, missing_input
  std::string source;         // dataset dir or HDF5 file
  std::optional<TfdsDataset> tfds;
  FeatureSpec robomimic_spec;
  std::vector<std::string> robomimic_demos;
  json robomimic_meta;
  const FeatureSpec* spec = nullptr;
  ResolvedSubset resolved;
  const FeatureLeaf* reward = nullptr;
  uint64_t source_episodes = 0;
  normalize::ActionStats stats;
  Counters counters;
};

struct Unit {
  int subset = 0;
  std::string file;                     // the TFDS shard or the HDF5 file
  size_t shard = 0;                     // index into tfds->shards
  size_t demo_begin = 0, demo_end = 0;  // robomimic demos [begin, end)
  uint64_t bytes = 0;
  int64_t mtime_ns = 0;  // of the file: with its size, what tells a changed input
};

// ---- jobs flowing through the stages -----------------------------------------------

struct Job {
  enum Kind { kEpisode, kUnitEnd, kReadError } kind = kEpisode;
  uint64_t seq = 0;
  int subset = 0;
  size_t unit = 0;
  std::string file;
  uint64_t offset = 0;
  int64_t index = 0;
  std::string payload;            // TFDS record
  std::optional<RawEpisode> raw;  // robomimic demo, already read
  Status error;                   // kReadError
  uint64_t lost = 1;              // kReadError: the episodes it costs (TFDS: the rest of the shard)
  uint64_t bytes = 0;
};

struct Out {
  Job::Kind kind = Job::kEpisode;
  int subset = 0;
  size_t unit = 0;
  bool keep = false;
  shards::EncodedEpisode enc;
  std::vector<float> action;
  std::vector<uint8_t> mask;
  int64_t steps = 0;
  std::string reason;
  json example;
  uint64_t gripper_values = 0, gripper_violations = 0, bytes = 0;
  uint64_t lost = 1;  // kReadError
  Status fatal;
};

struct WorkerCtx {
  std::unique_ptr<normalize::ImageEncoder> image_encoder;
  std::unique_ptr<normalize::TextEncoder> text_encoder;
  shards::ExampleView view;
  shards::EpisodeEncoder encoder;
  std::map<std::string, std::vector<float>> text_cache;
  std::vector<float> feature;
  normalize::YCbCr420 planes;
};

struct Settings {
  int image_size = 224;
  int jpeg_quality = 90;
  bool keep_jpeg = true;
  std::string image_encoder, text_encoder;
  std::string input;
};

std::string rel_path(const std::string& path, const std::string& root) {
  std::error_code ec;
  auto r = fs::relative(path, root, ec);
  return ec ? path : r.string();
}

// Processes one episode on a worker: decode, check, map, images, text, encode.
Out process(const SubsetRun& s, const Settings& set, Job& job, WorkerCtx& w) {
  Out out;
  out.kind = Job::kEpisode;
  out.subset = job.subset;
  out.unit = job.unit;
  out.bytes = job.bytes;
  const SubsetConfig& cfg = *s.cfg;
  auto drop = [&](const std::string& reason, const std::string& message, const std::string& key = "") {
    out.keep = false;
    out.reason = reason;
    out.example = {{"file", rel_path(job.file, set.input)},
                   {"offset", job.offset},
                   {"episode_index", job.index},
                   {"reason", reason},
                   {"message", message}};
    if (!key.empty()) out.example["key"] = key;
    return std::move(out);
  };
  RawEpisode local;
  RawEpisode* raw = &local;
  if (job.raw) {
    raw = &*job.raw;
  } else {
    Status st = decode_tfds_episode(*s.spec, job.payload, job.file, job.offset, &local, &w.view);
    if (!st.ok()) return drop("decode_error", st.message(), st.key());
  }
  raw->source_index = job.index;
  const int64_t T = raw->num_steps;
  out.steps = T;
  if (T < cfg.checks.min_steps)
    return drop("too_short", std::to_string(T) + " steps < min_steps " + std::to_string(cfg.checks.min_steps));

  // The source action: the declared keys concatenated per step.
  const int D = s.resolved.source_action_dim;
  std::vector<double> src(static_cast<size_t>(T) * D);
  int col = 0;
  for (const FeatureLeaf* leaf : s.resolved.action) {
    const LeafValue* v = raw->find(leaf->path);
    int64_t n = leaf->elements_per_step();
    if (!v || static_cast<int64_t>(v->numbers.size()) != T * n)
      return drop("shape_mismatch", "action leaf has the wrong number of values", leaf->path);
    for (int64_t t = 0; t < T; ++t)
      for (int64_t k = 0; k < n; ++k) {
        double x = v->numbers[t * n + k];
        if (!std::isfinite(x))
          return drop("non_finite_action", "value " + std::to_string(x) + " at step " + std::to_string(t), leaf->path);
        src[t * D + col + k] = x;
      }
    col += static_cast<int>(n);
  }
  const auto& g = cfg.mapping.gripper;
  if (cfg.mapping.index[normalize::kGripperSlot] >= 0) {
    std::vector<double> graw(static_cast<size_t>(T));
    for (int64_t t = 0; t < T; ++t) graw[t] = src[t * D + cfg.mapping.index[normalize::kGripperSlot]];
    out.gripper_violations = static_cast<uint64_t>(normalize::gripper_violations(g, graw.data(), T));
    out.gripper_values = static_cast<uint64_t>(T);
    double share = static_cast<double>(out.gripper_violations) / static_cast<double>(T);
    if (share > cfg.checks.max_gripper_violation_share)
      return drop("gripper_inconsistent", std::to_string(out.gripper_violations) + " of " + std::to_string(T) +
                                              " gripper values break the " + normalize::gripper_kind_name(g.kind) +
                                              " convention (range [" + std::to_string(g.low) + ", " +
                                              std::to_string(g.high) + "])");
  }
  shards::Episode e;
  Status ms = normalize::map_action(cfg.mapping, src, D, T, &e.action, &e.action_mask);
  if (!ms.ok()) return drop("mapping_error", ms.message());
  for (size_t i = 0; i < e.action.size(); ++i)
    if (!std::isfinite(e.action[i]))
      return drop("non_finite_action", "unified action is not finite at step " + std::to_string(i / 7));
  // Erratic control: implausible step-to-step jumps of the unified action.
  for (int d = 0; d < 6; ++d) {
    double limit = d < 3 ? cfg.checks.max_position_jump : cfg.checks.max_rotation_jump;
    if (limit <= 0 || !e.action_mask[d]) continue;
    for (int64_t t = 0; t + 1 < T; ++t) {
      double jump = std::abs(e.action[(t + 1) * 7 + d] - e.action[t * 7 + d]);
      if (jump > limit) {
        static const char* kSlot[6] = {"dx", "dy", "dz", "droll", "dpitch", "dyaw"};
        return drop("erratic_jump", std::string(kSlot[d]) + " jumps by " + std::to_string(jump) + " at step " +
                                        std::to_string(t + 1) + " (limit " + std::to_string(limit) + ")");
      }
    }
  }

  // State.
  if (!s.resolved.state.empty()) {
    e.state_dim = s.resolved.state_dim;
    e.state.resize(static_cast<size_t>(T) * e.state_dim);
    int off = 0;
    for (const FeatureLeaf* leaf : s.resolved.state) {
      const LeafValue* v = raw->find(leaf->path);
      int64_t n = leaf->elements_per_step();
      if (!v || static_cast<int64_t>(v->numbers.size()) != T * n)
        return drop("shape_mismatch", "state leaf has the wrong number of values", leaf->path);
      for (int64_t t = 0; t < T; ++t)
        for (int64_t k = 0; k < n; ++k) {
          double x = v->numbers[t * n + k];
          if (!std::isfinite(x)) return drop("non_finite_state", "value at step " + std::to_string(t), leaf->path);
          e.state[t * e.state_dim + off + k] = static_cast<float>(x);
        }
      off += static_cast<int>(n);
    }
  }
  if (s.reward) {
    const LeafValue* v = raw->find(s.reward->path);
    if (v && static_cast<int64_t>(v->numbers.size()) == T)
      for (double x : v->numbers) e.reward.push_back(std::isfinite(x) ? static_cast<float>(x) : 0.f);
  }

  // Instruction (per step, as RLDS repeats it).
  if (s.resolved.instruction) {
    const LeafValue* v = raw->find(s.resolved.instruction->path);
    if (!v) return drop("shape_mismatch", "missing instruction", s.resolved.instruction->path);
    if (s.resolved.instruction->is_numeric()) {  // UTF-8 bytes in an integer tensor, NUL-padded
      int64_t n = s.resolved.instruction->elements_per_step();
      for (int64_t t = 0; t < T; ++t) {
        std::string str;
        for (int64_t k = 0; k < n; ++k) {
          auto c = static_cast<int64_t>(v->numbers[t * n + k]);
          if (c == 0) break;
          str.push_back(static_cast<char>(c));
        }
        e.language_instruction.push_back(std::move(str));
      }
    } else {
      if (static_cast<int64_t>(v->bytes.size()) != T)
        return drop("shape_mismatch", "instruction is not one string per step", s.resolved.instruction->path);
      e.language_instruction = v->bytes;
    }
  } else if (!cfg.instruction.empty()) {
    e.language_instruction.assign(static_cast<size_t>(T), cfg.instruction);
  }
  // Instruction embedding: the source's own, or the run's text encoder.
  if (set.text_encoder == "source") {
    if (s.resolved.language_embedding) {
      const LeafValue* v = raw->find(s.resolved.language_embedding->path);
      int64_t n = s.resolved.language_embedding->elements_per_step();
      if (!v || static_cast<int64_t>(v->numbers.size()) != T * n)
        return drop("shape_mismatch", "language embedding has the wrong size", s.resolved.language_embedding->path);
      e.language_embedding_dim = static_cast<int>(n);
      e.language_embedding.reserve(v->numbers.size());
      for (double x : v->numbers) e.language_embedding.push_back(static_cast<float>(x));
    }
  } else if (w.text_encoder && !e.language_instruction.empty()) {
    int E = w.text_encoder->dim();
    e.language_embedding_dim = E;
    e.language_embedding.resize(static_cast<size_t>(T) * E);
    for (int64_t t = 0; t < T; ++t) {
      const std::string& text = e.language_instruction[t];
      auto it = w.text_cache.find(text);
      if (it == w.text_cache.end()) {
        std::vector<float> vec(E);
        Status st = w.text_encoder->encode(text, vec.data());
        if (!st.ok()) {
          out.fatal = st;
          return out;
        }
        if (w.text_cache.size() > 4096) w.text_cache.clear();
        it = w.text_cache.emplace(text, std::move(vec)).first;
      }
      std::copy(it->second.begin(), it->second.end(), e.language_embedding.begin() + t * E);
    }
  }

  // Camera views: decode, center-crop, resize, re-encode, frozen feature.
  for (size_t vi = 0; vi < cfg.views.size(); ++vi) {
    const FeatureLeaf* leaf = s.resolved.views[vi];
    const LeafValue* v = raw->find(leaf->path);
    if (!v || static_cast<int64_t>(v->bytes.size()) != T)
      return drop("shape_mismatch", "view '" + cfg.views[vi].name + "' is not one image per step", leaf->path);
    shards::EpisodeView view;
    view.name = cfg.views[vi].name;
    int F = w.image_encoder ? w.image_encoder->dim() : 0;
    view.feature_dim = F;
    view.feature.resize(static_cast<size_t>(T) * F);
    w.feature.resize(F);
    for (int64_t t = 0; t < T; ++t) {
      std::string_view bytes = v->bytes[t];
      std::string format = leaf->image_format;
      if (format != "raw") {
        std::string sniffed = sniff_image_format(bytes);
        if (!sniffed.empty()) format = sniffed;
      }
      const int height = static_cast<int>(leaf->shape[0]), width = static_cast<int>(leaf->shape[1]);
      // The common JPEG stays in its YCbCr planes; the rest (and every error) takes the pixel path.
      const bool planes =
          format == "jpeg" && normalize::crop_resize_jpeg(bytes, height, width, set.image_size, &w.planes);
      cv::Mat sq;
      if (!planes) {
        auto img = normalize::decode_image(bytes, format, height, width, static_cast<int>(leaf->shape[2]));
        if (!img.ok())
          return drop("image_error",
                      "view '" + view.name + "' step " + std::to_string(t) + ": " + img.status().message(), leaf->path);
        sq = normalize::center_crop_resize(*img, set.image_size);
      }
      if (set.keep_jpeg) {
        auto jpg =
            planes ? normalize::encode_jpeg(w.planes, set.jpeg_quality) : normalize::encode_jpeg(sq, set.jpeg_quality);
        if (!jpg.ok()) {
          out.fatal = jpg.status();
          return out;
        }
        view.jpeg.push_back(std::move(jpg).value());
      }
      if (F > 0) {
        Status st = planes ? w.image_encoder->encode_planes(w.planes, w.feature.data())
                           : w.image_encoder->encode(sq, w.feature.data());
        if (!st.ok()) {
          out.fatal = st;
          return out;
        }
        normalize::to_half(w.feature.data(), static_cast<size_t>(F), view.feature.data() + t * F);
      }
    }
    e.views.push_back(std::move(view));
  }

  e.subset = cfg.name;
  e.source_file = rel_path(job.file, set.input);
  e.source_episode_index = job.index;
  e.embodiment = cfg.embodiment;
  e.num_steps = T;
  e.action_dim = normalize::kActionDim;
  Status vs = e.validate();
  if (!vs.ok()) {
    out.fatal = internal_error("built an invalid episode: " + vs.to_string());
    return out;
  }
  out.enc = shards::encode_episode(e, &w.encoder);
  out.action = std::move(e.action);
  out.mask = std::move(e.action_mask);
  out.keep = true;
  return out;
}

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

// Locates a subset's source under the input root.
Status locate(const std::string& input, SubsetRun* run) {
  const SubsetConfig& cfg = *run->cfg;
  std::string base = input + "/" + cfg.dataset;
  std::error_code ec;
  if (cfg.format == "robomimic") {
    for (const std::string& cand : {base, base + ".hdf5", base + ".h5"})
      if (fs::is_regular_file(cand, ec)) {
        run->source = cand;
        return {};
      }
    return not_found("no robomimic HDF5 file for subset '" + cfg.name + "'").at_file(base);
  }
  if (!fs::is_directory(base, ec)) return not_found("no TFDS directory for subset '" + cfg.name + "'").at_file(base);
  ROLD_ASSIGN_OR_RETURN(auto dirs, find_tfds_dirs(base));
  if (dirs.empty())
    return not_found("no features.json + dataset_info.json under the directory of subset '" + cfg.name + "'")
        .at_file(base);
  run->source = dirs.back();  // the highest version when several are present
  return {};
}

int64_t mtime_ns(const std::string& path) {
  std::error_code ec;
  auto t = fs::last_write_time(path, ec);
  return ec ? 0 : std::chrono::duration_cast<std::chrono::nanoseconds>(t.time_since_epoch()).count();
}

// What an output was made from: the registry, the options, each subset's status and TFDS
// JSON files (their content), and each source file's name, size and modification time (a
// content hash of terabytes of input would cost a second pass; a same-size edit that keeps
// the mtime goes unseen).
uint32_t fingerprint(const std::string& registry_text, const Settings& set, const IngestOptions& opt,
                     const std::vector<Unit>& units, const std::vector<SubsetRun>& runs) {
  std::string s = registry_text;
  s += "|" + std::to_string(set.image_size) + "|" + std::to_string(set.jpeg_quality) + "|" + set.image_encoder + "|" +
       set.text_encoder + "|" + std::to_string(opt.target_shard_bytes) + "|" + (set.keep_jpeg ? "1" : "0");
  for (const auto& r : runs) {
    s += "|" + r.cfg->name + ":" + r.status;
    if (r.tfds) s += ":" + std::to_string(r.tfds->json_crc);
  }
  for (const auto& u : units)
    s += "|" + u.file + ":" + std::to_string(u.bytes) + ":" + std::to_string(u.mtime_ns) + ":" +
         std::to_string(u.demo_begin);
  return shards::crc32c(s);
}

std::string hex8(uint32_t v) {
  char buf[16];
  std::snprintf(buf, sizeof buf, "%08x", v);
  return buf;
}

}  // namespace

Result<json> run_ingest(const IngestOptions& opt) {
  auto t0 = Clock::now();
  if (opt.input.empty() || opt.output.empty()) return invalid_argument("ingest needs --input and --output");
  ROLD_ASSIGN_OR_RETURN(std::string registry_text, shards::read_file(opt.registry));
  ROLD_ASSIGN_OR_RETURN(Registry reg, parse_registry(registry_text, opt.registry));

  Settings set;
  set.input = opt.input;
  set.image_size = opt.image_size > 0 ? opt.image_size : reg.defaults.image_size;
  set.jpeg_quality = reg.defaults.jpeg_quality;
  set.keep_jpeg = reg.defaults.keep_jpeg;
  set.image_encoder = opt.image_encoder.empty() ? reg.defaults.image_encoder : opt.image_encoder;
  set.text_encoder = opt.text_encoder.empty() ? reg.defaults.text_encoder : opt.text_encoder;
  if (!set.keep_jpeg && set.image_encoder == "none")
    return invalid_argument("keep_jpeg: false with image_encoder none would store no images");

  // Encoders: check the specs once (and record their names).
  std::string image_encoder_name = "none", text_encoder_name = set.text_encoder == "source" ? "source" : "none";
  if (set.image_encoder != "none") {
    ROLD_ASSIGN_OR_RETURN(auto probe, normalize::make_image_encoder(set.image_encoder));
    image_encoder_name = probe->name();
  }
  if (set.text_encoder != "source") {
    ROLD_ASSIGN_OR_RETURN(auto probe, normalize::make_text_encoder(set.text_encoder));
    text_encoder_name = probe->name();
  }

  // Subsets and their sources.
  std::vector<SubsetRun> runs;
  std::set<std::string> wanted(opt.subsets.begin(), opt.subsets.end());
  for (const auto& w : wanted)
    if (!reg.find(w)) return invalid_argument("subset '" + w + "' is not in the registry").at_file(opt.registry);
  for (const auto& cfg : reg.subsets) {
    if (!wanted.empty() && !wanted.count(cfg.name)) continue;
    SubsetRun r;
    r.cfg = &cfg;
    runs.push_back(std::move(r));
  }
  std::vector<Unit> units;
  for (size_t i = 0; i < runs.size(); ++i) {
    SubsetRun& r = runs[i];
    const SubsetConfig& cfg = *r.cfg;
    Status where = locate(opt.input, &r);
    if (!cfg.include) {
      r.status = "excluded";
      if (where.ok() && cfg.format == "tfds") {  // count what is being left out
        auto ds = TfdsDataset::open(r.source);
        if (ds.ok()) r.source_episodes = ds->episodes();
      }
      continue;
    }
    if (!where.ok()) {
      if (wanted.count(cfg.name)) return where;  // asked for by name: its absence is an error
      r.status = "missing_input";
      continue;
    }
    if (cfg.format == "tfds") {
      ROLD_ASSIGN_OR_RETURN(TfdsDataset ds, TfdsDataset::open(r.source));
      r.tfds = std::move(ds);
      r.spec = &r.tfds->features;
      r.source_episodes = r.tfds->episodes();
      for (size_t k = 0; k < r.tfds->shards.size(); ++k) {
        Unit u;
        u.subset = static_cast<int>(i);
        u.file = r.tfds->shards[k].path;
        u.shard = k;
        std::error_code ec;
        u.bytes = fs::file_size(u.file, ec);
        u.mtime_ns = mtime_ns(u.file);
        units.push_back(u);
      }
    } else {
      ROLD_ASSIGN_OR_RETURN(auto file, RobomimicFile::open(r.source));
      r.robomimic_spec = file->features();
      r.robomimic_demos = file->demos();
      r.spec = &r.robomimic_spec;
      r.source_episodes = r.robomimic_demos.size();
      json masks = json::object();
      for (const auto& [k, v] : file->masks()) masks[k] = v;
      r.robomimic_meta = {{"env_args", file->env_args()}, {"masks", masks}};
      std::error_code ec;
      uint64_t fbytes = fs::file_size(r.source, ec);
      size_t n = r.robomimic_demos.size();
      for (size_t b = 0; b < n; b += kRobomimicDemosPerUnit) {
        Unit u;
        u.subset = static_cast<int>(i);
        u.file = r.source;
        u.demo_begin = b;
        u.demo_end = std::min(n, b + kRobomimicDemosPerUnit);
        u.bytes = n ? fbytes * (u.demo_end - b) / n : 0;
        u.mtime_ns = mtime_ns(u.file);
        units.push_back(u);
      }
    }
    auto res = resolve_subset(cfg, *r.spec);
    if (!res.ok()) {
      Status st = res.status();
      return std::move(st).at_file(cfg.format == "tfds" ? r.source + "/features.json" : r.source);
    }
    r.resolved = std::move(res).value();
    for (const char* k : {"reward", "rewards"}) {
      const FeatureLeaf* l = r.spec->find(step_key(*r.spec, k));
      if (l && l->is_numeric() && l->per_step && l->elements_per_step() == 1) r.reward = l;
    }
    if (set.text_encoder == "source" && !cfg.language_embedding_key.empty() && !r.resolved.language_embedding)
      return internal_error("language embedding not resolved");
  }
  uint64_t total_bytes = 0;
  for (const auto& u : units) total_bytes += u.bytes;
  const uint32_t fp = fingerprint(registry_text, set, opt, units, runs);

  // Resume: an existing manifest of the same ingest tells which units are committed.
  size_t units_done = 0;
  const std::string manifest_path = opt.output + "/" + shards::kManifestName;
  bool append = false;
  {
    auto existing = shards::read_file(manifest_path);
    if (existing.ok()) {
      ROLD_ASSIGN_OR_RETURN(shards::Manifest m, shards::parse_manifest(*existing, manifest_path));
      const json* ingest = nullptr;
      for (const auto& [name, info] : m.subsets)
        if (info.sections.contains("ingest")) ingest = &info.sections["ingest"];
      if (!ingest || ingest->value("fingerprint", "") != hex8(fp))
        return Status(StatusCode::kAlreadyExists,
                      "the output holds a different shard set or ingest (registry, options or input changed); "
                      "choose a new --output")
            .at_file(manifest_path);
      units_done = ingest->value("units_done", size_t{0});
      std::string state_file = opt.output + "/" + ingest->value("state", std::string());
      ROLD_ASSIGN_OR_RETURN(std::string state_text, shards::read_file(state_file));
      json state = json::parse(state_text, nullptr, false);
      if (state.is_discarded() || state.value("units_done", size_t{0}) != units_done)
        return data_error("ingest state does not match the manifest").at_file(state_file);
      for (auto& r : runs) {
        if (!state["subsets"].contains(r.cfg->name)) continue;
        const json& sj = state["subsets"][r.cfg->name];
        ROLD_ASSIGN_OR_RETURN(r.stats, normalize::ActionStats::from_json(sj["stats"]));
        r.counters = Counters::from_json(sj["counters"]);
      }
      // A finished ingest run again: nothing to do and nothing is written; its report stands.
      if (ingest->value("complete", false) && units_done == units.size()) {
        auto rep = shards::read_file(opt.output + "/report.json");
        json report = rep.ok() ? json::parse(*rep, nullptr, false) : json();
        if (report.is_object() && report.contains("totals")) {  // returned with this run's (empty) figures
          json& t = report["totals"];
          t["seconds_this_run"] = std::chrono::duration<double>(Clock::now() - t0).count();
          t["episodes_this_run"] = 0;
          t["bytes_this_run"] = 0;
          t["episodes_per_second"] = 0.0;
          t["mb_per_second"] = 0.0;
          return report;
        }
      }
      append = true;
    } else if (existing.status().code() != StatusCode::kNotFound) {
      return existing.status();
    }
  }
  if (units_done > units.size())
    return data_error("ingest state names more units than there are").at_file(manifest_path);

  shards::WriterOptions wopt;
  wopt.target_shard_bytes = opt.target_shard_bytes;
  wopt.append = append;
  wopt.created_by = std::string("rold ") + ROLD_VERSION + " ingest";
  ROLD_ASSIGN_OR_RETURN(auto writer, shards::ShardSetWriter::create(opt.output, wopt));
  wopt.append = true;

  auto ingest_section = [&](size_t done, bool complete) {
    return json{{"fingerprint", hex8(fp)},
                {"units_done", done},
                {"units_total", units.size()},
                {"complete", complete},
                {"state", std::string(kStateDir) + "/state-" + std::to_string(done) + ".json"},
                {"image_encoder", image_encoder_name},
                {"text_encoder", text_encoder_name},
                {"image_size", set.image_size},
                {"jpeg_quality", set.jpeg_quality},
                {"registry", opt.registry}};
  };
  auto excluded_report = [&](const SubsetRun& r) {
    return json{{"excluded", true},
                {"exclude_kind", r.cfg->exclude_kind},
                {"reason", r.cfg->exclude_reason},
                {"episodes_in", r.source_episodes},
                {"episodes_out", 0}};
  };
  // Commits everything up to `done` units: state file first, then the manifest naming it.
  auto commit = [&](size_t done, bool complete, const std::map<std::string, json>& extra) -> Status {
    json state = {{"fingerprint", hex8(fp)}, {"units_done", done}, {"subsets", json::object()}};
    for (const auto& r : runs)
      if (r.status == "ok")
        state["subsets"][r.cfg->name] = {{"stats", r.stats.to_json()}, {"counters", r.counters.to_json()}};
    std::error_code ec;
    fs::create_directories(opt.output + "/" + kStateDir, ec);
    std::string rel = std::string(kStateDir) + "/state-" + std::to_string(done) + ".json";
    ROLD_RETURN_IF_ERROR(shards::write_file_atomic(opt.output + "/" + rel, state.dump()));
    for (const auto& r : runs) {
      writer->set_section(r.cfg->name, "ingest", ingest_section(done, complete));
      if (r.status == "excluded") writer->set_section(r.cfg->name, "filter_report", excluded_report(r));
      auto it = extra.find(r.cfg->name);
      if (it != extra.end())
        for (auto jt = it->second.begin(); jt != it->second.end(); ++jt)
          writer->set_section(r.cfg->name, jt.key(), *jt);
    }
    ROLD_RETURN_IF_ERROR(writer->finish());
    // Older states are no longer referenced.
    for (const auto& e : fs::directory_iterator(opt.output + "/" + kStateDir, ec))
      if (e.path().filename() != fs::path(rel).filename()) fs::remove(e.path(), ec);
    return {};
  };

  // ---- the stages ------------------------------------------------------------------
  int workers = opt.workers > 0 ? opt.workers : static_cast<int>(std::max(1u, std::thread::hardware_concurrency()));
  size_t cap = opt.queue_episodes > 0 ? opt.queue_episodes : static_cast<size_t>(2 * workers + 2);
  size_t stop_at = units.size();
  if (opt.stop_after_units > 0) stop_at = std::min(stop_at, units_done + static_cast<size_t>(opt.stop_after_units));

  std::mutex mu;
  std::condition_variable cv_jobs, cv_done, cv_space;
  std::deque<Job> jobs;
  std::vector<std::string> spare_payloads;  // processed jobs' buffers: no fresh pages per record
  std::map<uint64_t, Out> done;
  uint64_t issued = 0, written = 0;
  bool reader_finished = false, abort = false;
  Status reader_status;

  int prev_cv_threads = cv::getNumThreads();
  cv::setNumThreads(1);  // parallelism comes from the workers

  auto push = [&](Job j) -> bool {
    std::unique_lock<std::mutex> lk(mu);
    cv_space.wait(lk, [&] { return abort || issued - written < cap; });
    if (abort) return false;
    j.seq = issued++;
    jobs.push_back(std::move(j));
    cv_jobs.notify_one();
    return true;
  };

  std::thread reader([&] {
    std::unique_ptr<RobomimicFile> robo;
    std::string robo_path;
    for (size_t ui = units_done; ui < stop_at; ++ui) {
      const Unit& u = units[ui];
      SubsetRun& r = runs[u.subset];
      if (r.cfg->format == "tfds") {
        auto rd = TfdsShardReader::open(r.tfds->shards[u.shard]);
        if (!rd.ok()) {
          std::lock_guard<std::mutex> lk(mu);
          reader_status = rd.status();
          abort = true;
          cv_done.notify_all();
          break;
        }
        std::string_view payload;
        while (true) {
          auto got = (*rd)->next(&payload);
          if (!got.ok()) {
            Job j;
            j.kind = Job::kReadError;
            j.subset = u.subset;
            j.unit = ui;
            j.file = u.file;
            j.error = got.status();
            j.offset = got.status().offset().value_or((*rd)->position());
            // The damaged record and the rest of its shard (TF stops there too), so that
            // in - out = the drops; at least the one record when the shard holds more than
            // dataset_info.json says.
            const uint64_t read = static_cast<uint64_t>((*rd)->index() + 1);
            const uint64_t expected = r.tfds->shards[u.shard].expected_episodes;
            j.lost = expected > read ? expected - read : 1;
            if (!push(std::move(j))) return;
            break;
          }
          if (!*got) break;
          Job j;
          j.subset = u.subset;
          j.unit = ui;
          j.file = u.file;
          j.offset = (*rd)->record_offset();
          j.index = (*rd)->index();
          {
            std::lock_guard<std::mutex> lk(mu);
            if (!spare_payloads.empty()) {
              j.payload = std::move(spare_payloads.back());
              spare_payloads.pop_back();
            }
          }
          if (j.payload.capacity() < payload.size()) j.payload.reserve(payload.size() + payload.size() / 8);
          j.payload.assign(payload);
          j.bytes = payload.size() + shards::kRecordOverhead;
          if (!push(std::move(j))) return;
        }
      } else {
        if (!robo || robo_path != u.file) {
          auto f = RobomimicFile::open(u.file);
          if (!f.ok()) {
            std::lock_guard<std::mutex> lk(mu);
            reader_status = f.status();
            abort = true;
            cv_done.notify_all();
            break;
          }
          robo = std::move(f).value();
          robo_path = u.file;
        }
        for (size_t d = u.demo_begin; d < u.demo_end; ++d) {
          Job j;
          j.subset = u.subset;
          j.unit = ui;
          j.file = u.file;
          std::string demo = robo->demos()[d];
          j.index = std::atoll(demo.c_str() + demo.find('_') + 1);
          j.offset = 0;
          j.bytes = u.bytes / std::max<size_t>(1, u.demo_end - u.demo_begin);
          RawEpisode ep;
          Status st = robo->read_demo(d, &ep);
          if (!st.ok()) {
            j.kind = Job::kReadError;
            j.error = st;
          } else {
            j.raw = std::move(ep);
          }
          if (!push(std::move(j))) return;
        }
      }
      Job end;
      end.kind = Job::kUnitEnd;
      end.subset = u.subset;
      end.unit = ui;
      if (!push(std::move(end))) return;
    }
    std::lock_guard<std::mutex> lk(mu);
    reader_finished = true;
    cv_jobs.notify_all();
    cv_done.notify_all();
  });

  std::vector<std::thread> pool;
  std::atomic<bool> worker_setup_failed{false};
  Status worker_setup_status;
  for (int wi = 0; wi < workers; ++wi) {
    pool.emplace_back([&] {
      WorkerCtx ctx;
      if (set.image_encoder != "none") {
        auto e = normalize::make_image_encoder(set.image_encoder);
        if (e.ok()) ctx.image_encoder = std::move(e).value();
      }
      if (set.text_encoder != "source") {
        auto t = normalize::make_text_encoder(set.text_encoder);
        if (t.ok()) ctx.text_encoder = std::move(t).value();
      }
      while (true) {
        Job j;
        {
          std::unique_lock<std::mutex> lk(mu);
          cv_jobs.wait(lk, [&] { return abort || !jobs.empty() || reader_finished; });
          if (abort) return;
          if (jobs.empty()) return;  // reader finished
          j = std::move(jobs.front());
          jobs.pop_front();
        }
        Out o;
        if (j.kind == Job::kEpisode) {
          o = process(runs[j.subset], set, j, ctx);
        } else {
          o.kind = j.kind;
          o.subset = j.subset;
          o.unit = j.unit;
          if (j.kind == Job::kReadError) {
            o.reason = j.error.code() == StatusCode::kDataLoss ? "corrupt_record" : "read_error";
            o.lost = j.lost;
            o.example = {{"file", rel_path(j.file, set.input)},
                         {"offset", j.offset},
                         {"reason", o.reason},
                         {"message", j.error.message()},
                         {"episodes_lost", j.lost}};
            if (!j.error.key().empty()) o.example["key"] = j.error.key();
          }
        }
        std::lock_guard<std::mutex> lk(mu);
        done.emplace(j.seq, std::move(o));
        if (!j.payload.empty() && spare_payloads.size() < cap) spare_payloads.push_back(std::move(j.payload));
        cv_done.notify_all();
      }
    });
  }

  auto join_all = [&] {
    {
      std::lock_guard<std::mutex> lk(mu);
      abort = true;
      cv_jobs.notify_all();
      cv_space.notify_all();
    }
    reader.join();
    for (auto& t : pool) t.join();
    cv::setNumThreads(prev_cv_threads);
  };

  // ---- the writer (this thread): in sequence order, so the output is deterministic ----
  Progress progress(opt.progress, opt.progress_seconds, total_bytes);
  uint64_t run_episodes = 0, run_bytes = 0;
  size_t committed = units_done;
  Status fatal;
  auto unit_start = Clock::now();
  while (true) {
    Out o;
    {
      std::unique_lock<std::mutex> lk(mu);
      cv_done.wait(lk, [&] { return abort || done.count(written) || (reader_finished && written == issued); });
      if (abort && !done.count(written)) {
        fatal = reader_status.ok() ? internal_error("ingest stopped") : reader_status;
        break;
      }
      if (!done.count(written)) break;  // all issued jobs written and the reader is done
      o = std::move(done[written]);
      done.erase(written);
      ++written;
      cv_space.notify_one();
    }
    if (!o.fatal.ok()) {
      fatal = o.fatal;
      break;
    }
    SubsetRun& r = runs[o.subset];
    Counters& c = r.counters;
    if (o.kind == Job::kUnitEnd) {
      c.seconds += std::chrono::duration<double>(Clock::now() - unit_start).count();
      unit_start = Clock::now();
      Status st = commit(o.unit + 1, false, {});
      if (st.ok()) {
        auto w = shards::ShardSetWriter::create(opt.output, wopt);
        if (w.ok())
          writer = std::move(w).value();
        else
          st = w.status();
      }
      if (!st.ok()) {
        fatal = st;
        break;
      }
      committed = o.unit + 1;
      continue;
    }
    if (o.kind == Job::kReadError) {  // unread episodes still count as input, and as dropped
      c.episodes_in += o.lost;
      c.drops[o.reason] += o.lost;
      if (c.examples.size() < kMaxExamples) c.examples.push_back(o.example);
      continue;
    }
    c.episodes_in += 1;
    c.steps_in += static_cast<uint64_t>(std::max<int64_t>(o.steps, 0));
    c.bytes_in += o.bytes;
    c.gripper_values += o.gripper_values;
    c.gripper_violations += o.gripper_violations;
    run_bytes += o.bytes;
    ++run_episodes;
    if (!o.keep) {
      c.drops[o.reason] += 1;
      if (c.examples.size() < kMaxExamples) c.examples.push_back(o.example);
    } else {
      r.stats.add(o.action.data(), o.mask.data(), o.steps);
      Status st = writer->add(o.enc);
      if (!st.ok()) {
        fatal = st;
        break;
      }
      c.episodes_out += 1;
      c.steps_out += static_cast<uint64_t>(o.steps);
    }
    progress.update(run_episodes, run_bytes);
  }
  join_all();
  if (!fatal.ok()) return fatal;
  progress.update(run_episodes, run_bytes, true);

  // ---- normalization and the reports -----------------------------------------------
  const bool complete = committed == units.size();
  json report = {{"format", "rold-ingest-report"},
                 {"registry", opt.registry},
                 {"input", opt.input},
                 {"output", opt.output},
                 {"complete", complete},
                 {"units_done", committed},
                 {"units_total", units.size()},
                 {"image_encoder", image_encoder_name},
                 {"text_encoder", text_encoder_name},
                 {"subsets", json::object()}};
  std::map<std::string, json> sections;
  uint64_t tot_in = 0, tot_out = 0, tot_bytes = 0;
  for (auto& r : runs) {
    const SubsetConfig& cfg = *r.cfg;
    json sr;
    if (r.status == "excluded") {
      sr = excluded_report(r);
    } else if (r.status == "missing_input") {
      sr = {{"excluded", false}, {"status", "missing_input"}, {"episodes_in", 0}, {"episodes_out", 0}};
      sections[cfg.name]["filter_report"] = sr;
    } else {
      normalize::NormalizationOptions nopt;
      nopt.low_quantile = reg.defaults.low_quantile;
      nopt.high_quantile = reg.defaults.high_quantile;
      nopt.downstream = cfg.downstream;
      normalize::Normalization norm = normalize::compute_normalization(r.stats, nopt);
      const Counters& c = r.counters;
      json clipped = json::array();
      double max_clipped = 0;
      for (int d = 0; d < normalize::kActionDim; ++d) {
        clipped.push_back(norm.dims[d].clipped_share);
        max_clipped = std::max(max_clipped, norm.dims[d].clipped_share);
      }
      uint64_t bad = c.episodes_in - c.episodes_out;
      double bad_share = c.episodes_in ? static_cast<double>(bad) / static_cast<double>(c.episodes_in) : 0.0;
      std::string exclusion;
      if (c.episodes_in > 0 && bad_share > cfg.checks.max_bad_episode_share)
        exclusion = "bad episode share " + std::to_string(bad_share) + " > max_bad_episode_share " +
                    std::to_string(cfg.checks.max_bad_episode_share);
      else if (!cfg.downstream && max_clipped > cfg.checks.max_clipped_share)
        exclusion = "clipped share " + std::to_string(max_clipped) + " > max_clipped_share " +
                    std::to_string(cfg.checks.max_clipped_share);
      if (complete && c.episodes_in == 0 && r.source_episodes > 0) exclusion = "no episode could be read";
      sr = c.to_json();
      sr["excluded"] = !exclusion.empty();
      if (!exclusion.empty()) {
        sr["exclude_kind"] = "quality";
        sr["reason"] = exclusion;
      }
      sr["source_episodes"] = r.source_episodes;
      sr["bad_episode_share"] = bad_share;
      sr["clipped_share"] = clipped;
      sr["source"] = rel_path(r.source, opt.input);
      json mapping = {{"action_keys", cfg.action_keys},
                      {"index", cfg.mapping.index},
                      {"rotation", normalize::rotation_repr_name(cfg.mapping.rotation)},
                      {"absolute", cfg.mapping.absolute},
                      {"scale", cfg.mapping.scale},
                      {"gripper",
                       {{"kind", normalize::gripper_kind_name(cfg.mapping.gripper.kind)},
                        {"close_is_positive", cfg.mapping.gripper.close_is_positive},
                        {"threshold", cfg.mapping.gripper.threshold},
                        {"range", {cfg.mapping.gripper.low, cfg.mapping.gripper.high}}}},
                      {"mask", cfg.mapping.mask()}};
      json views = json::array();
      for (const auto& v : cfg.views) views.push_back(v.name);
      json nj = norm.to_json();
      nj["mapping"] = mapping;
      nj["views"] = views;
      nj["canonical_view"] = cfg.canonical_view;
      nj["proprioception_for_pretraining"] = false;
      sections[cfg.name]["normalization"] = nj;
      json fr = sr;
      fr.erase("seconds");
      sections[cfg.name]["filter_report"] = fr;
      if (cfg.format == "robomimic") sections[cfg.name]["robomimic"] = r.robomimic_meta;
      tot_in += c.episodes_in;
      tot_out += c.episodes_out;
      tot_bytes += c.bytes_in;
    }
    report["subsets"][cfg.name] = sr;
  }
  if (complete) {
    // The final commit (also when a resumed run found nothing left to do).
    ROLD_RETURN_IF_ERROR(commit(committed, true, sections));
  }
  double secs = std::chrono::duration<double>(Clock::now() - t0).count();
  report["totals"] = {{"episodes_in", tot_in},
                      {"episodes_out", tot_out},
                      {"bytes_in", tot_bytes},
                      {"seconds_this_run", secs},
                      {"episodes_this_run", run_episodes},
                      {"bytes_this_run", run_bytes},
                      {"episodes_per_second", secs > 0 ? static_cast<double>(run_episodes) / secs : 0.0},
                      {"mb_per_second", secs > 0 ? static_cast<double>(run_bytes) / secs / 1e6 : 0.0},
                      {"workers", workers}};
  ROLD_RETURN_IF_ERROR(shards::write_file_atomic(opt.output + "/report.json", report.dump(2)));
  return report;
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
    std::snprintf(buf, sizeof buf, "%-40s %6llu in, %6llu out%s%s\n", it.key().c_str(),
                  static_cast<unsigned long long>(s.value("episodes_in", uint64_t{0})),
                  static_cast<unsigned long long>(s.value("episodes_out", uint64_t{0})),
                  drops.empty() ? "" : "; dropped: ", drops.c_str());
    out += buf;
  }
  if (report.contains("totals")) {
    const json& t = report["totals"];
    std::snprintf(buf, sizeof buf, "total: %llu episodes in, %llu out; this run %.1f s, %.1f episodes/s, %.1f MB/s%s\n",
                  static_cast<unsigned long long>(t.value("episodes_in", uint64_t{0})),
                  static_cast<unsigned long long>(t.value("episodes_out", uint64_t{0})),
                  t.value("seconds_this_run", 0.0), t.value("episodes_per_second", 0.0), t.value("mb_per_second", 0.0),
                  report.value("complete", false) ? "" : " (incomplete: run the same command again to resume)");
    out += buf;
  }
  return out;
}

}  // namespace rold::ingest
