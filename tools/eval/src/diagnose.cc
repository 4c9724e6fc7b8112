#include "rold/eval/diagnose.h"

#include "diagnose_windows.h"

#include <algorithm>
#include <cassert>
#include <cmath>
#include <cstdio>
#include <filesystem>
#include <limits>
#include <memory>
#include <span>

#include "rold/eval/eval.h"
#include "rold/ingest/robomimic.h"
#include "rold/normalize/sections.h"
#include "rold/normalize/stats.h"
#include "rold/shards/episode.h"
#include "rold/shards/file_io.h"
#include "rold/shards/reader.h"
#include "rold/sim/robomimic.h"
#include "rold/sim/rng.h"
#include "rold/trainer/checkpoint.h"
#include "rold/trainer/checkpoint_dir.h"
#include "rold/trainer/data.h"

namespace rold::eval {

namespace {

using nlohmann::json;
namespace fs = std::filesystem;
constexpr int kA = 7;           // the unified action
constexpr int kRowsPerPass = 64;  // rows per model call (bounds the activation arena)
constexpr double kDefaultValFraction = 0.05;  // WindowOptions' default

// Which group each of the seven dimensions belongs to: position, rotation, gripper.
constexpr int kGroup[kA] = {0, 0, 0, 1, 1, 1, 2};

}  // namespace

// ---- chunk errors ------------------------------------------------------------------------

json GroupMse::to_json() const {
  return {{"position", position}, {"rotation", rotation}, {"gripper", gripper}, {"all", all}};
}

void MseAccumulator::add(const float* pred, const float* target, const float* mask, int B, int h) {
  for (size_t i = 0; i < size_t(B) * h * kA; ++i) {
    if (mask[i] == 0.f) continue;
    const double e = double(pred[i]) - double(target[i]);
    const int g = kGroup[i % kA];
    sum_[g] += e * e;
    n_[g] += 1;
    sum_[3] += e * e;
    n_[3] += 1;
  }
}

GroupMse MseAccumulator::mean() const {
  auto m = [&](int g) { return n_[g] > 0 ? sum_[g] / n_[g] : 0.0; };
  return {m(0), m(1), m(2), m(3)};
}

std::vector<float> mean_chunk(const float* actions, const float* mask, int B, int h) {
  const size_t w = size_t(h) * kA;
  std::vector<double> sum(w, 0.0), n(w, 0.0);
  for (int b = 0; b < B; ++b)
    for (size_t i = 0; i < w; ++i)
      if (mask[b * w + i] != 0.f) {
        sum[i] += actions[b * w + i];
        n[i] += 1;
      }
  std::vector<float> out(w, 0.f);
  for (size_t i = 0; i < w; ++i) out[i] = n[i] > 0 ? float(sum[i] / n[i]) : 0.f;
  return out;
}

namespace {

// ---- the model ---------------------------------------------------------------------------

struct LoadedModel {
  std::string path;
  std::unique_ptr<trainer::Model<float>> model;
  trainer::ModelConfig cfg;
  double val_fraction = kDefaultValFraction;
  std::string val_fraction_from = "default";
  std::vector<std::string> run_subsets;  // the subsets the run trained on (from state.json)
};

Result<LoadedModel> load_rold_model(const std::string& checkpoint, bool need_lpg, double val_fraction) {
  LoadedModel m;
  ROLD_ASSIGN_OR_RETURN(m.path, trainer::resolve_model_path(checkpoint));
  ROLD_ASSIGN_OR_RETURN(m.model, trainer::load_model(m.path));
  m.cfg = m.model->config();
  const trainer::ModelKind k = m.cfg.kind;
  const bool ok = need_lpg ? trainer::is_lpg(k) : (k == trainer::ModelKind::kAta || trainer::is_lpg(k));
  if (!ok)
    return invalid_argument("checkpoint " + checkpoint + " is a " + trainer::model_kind_name(k) +
                            " model, not a RoLD " +
                            (need_lpg ? std::string("LPG (lpg or lpg_regress: an lpg or finetune run)")
                                      : std::string("ATA (ata, or the frozen ATA of an lpg or lpg_regress model)")));
  if (m.cfg.A != kA)
    return invalid_argument("checkpoint " + checkpoint + " has A = " + std::to_string(m.cfg.A) + ", not 7");
  // The run's split: the val_fraction its fingerprint records (state.json beside the model).
  const std::string state_path = (fs::path(m.path).parent_path() / trainer::kStateFile).string();
  if (auto text = shards::read_file(state_path); text.ok()) {
    const json st = json::parse(*text, nullptr, false);
    const json* d = nullptr;
    if (st.is_object() && st.contains("fingerprint") && st["fingerprint"].is_object() &&
        st["fingerprint"].contains("data") && st["fingerprint"]["data"].is_object())
      d = &st["fingerprint"]["data"];
    if (d && d->contains("val_fraction") && (*d)["val_fraction"].is_number()) {
      m.val_fraction = (*d)["val_fraction"].get<double>();
      m.val_fraction_from = "checkpoint";
    }
    if (d && d->contains("subsets") && (*d)["subsets"].is_array())
      for (const auto& s : (*d)["subsets"])
        if (s.is_string()) m.run_subsets.push_back(s.get<std::string>());
  }
  if (val_fraction >= 0) {
    m.val_fraction = val_fraction;
    m.val_fraction_from = "option";
  }
  return m;
}

// The model's inputs must be the subset's (as rold eval checks them).
Status check_fit(const LoadedModel& m, const SubsetData& d, const std::string& checkpoint) {
  auto mismatch = [&](const std::string& what) {
    return invalid_argument("checkpoint " + checkpoint + " does not fit subset '" + d.name + "': " + what);
  };
  const trainer::ModelConfig& c = m.cfg;
  if (c.reads_observation() && c.n_img != d.V)
    return mismatch("n_img = " + std::to_string(c.n_img) + ", diagnose feeds " + std::to_string(d.V) +
                    " image feature(s) per step (view " + d.view +
                    (c.n_img > 1 && d.V == 1 ? "; --view all: every view" : "") + ")");
  if (c.reads_observation() && c.F != d.F)
    return mismatch("F = " + std::to_string(c.F) + ", view '" + d.view + "' features have " + std::to_string(d.F));
  if (c.S > 0 && c.S != d.S)
    return mismatch("S = " + std::to_string(c.S) + ", the subset's state has " + std::to_string(d.S) + " values");
  if (d.E > 0 && c.T != d.E)
    return mismatch("T = " + std::to_string(c.T) + ", the instruction embedding has " + std::to_string(d.E) +
                    " values");
  return Status::ok_status();
}

}  // namespace

// ---- the subset's episodes, as the window sampler reads them -------------------------------

Result<SubsetData> load_subset(const std::string& root, const std::string& subset, const std::string& view,
                               double val_fraction) {
  ROLD_ASSIGN_OR_RETURN(auto set, shards::ShardSet::open(root));
  const shards::Manifest& m = set->manifest();
  std::string name = subset;
  if (!m.subsets.count(name) && m.subsets.count("robomimic_" + subset)) name = "robomimic_" + subset;
  auto it = m.subsets.find(name);
  if (it == m.subsets.end()) {
    std::string have;
    for (const auto& [n, info] : m.subsets) have += (have.empty() ? "" : ", ") + n;
    return invalid_argument("subset '" + subset + "' is not in the shard set " + root + " (it has: " + have + ")");
  }
  auto sections = normalize::SubsetSections::from_json(it->second.sections);
  if (!sections.ok()) {
    Status st = sections.status();
    return std::move(st).at_file(root + "/manifest.json");
  }
  if (!sections->normalization)
    return data_error("subset '" + name + "' has no 'normalization' manifest section (not written by rold ingest?)");
  if (it->second.episodes == 0) return data_error("subset '" + name + "' has no episodes");
  SubsetData d;
  d.name = name;
  d.norm = sections->normalization->normalization;
  if (view == "all") {  // the window sampler's all_views order, as rold eval's InputBuilder
    d.views = shards::feature_views(it->second.schema);
    if (d.views.empty()) return data_error("subset '" + name + "' stores no view features");
  } else if (!view.empty()) {
    d.views = {view};
  } else if (!sections->normalization->canonical_view.empty()) {
    d.views = {sections->normalization->canonical_view};
  }
  for (uint64_t k = 0; k < it->second.episodes; ++k) {
    shards::Episode e;
    ROLD_RETURN_IF_ERROR(set->read_episode(name, k, &e));
    const std::string where = "subset '" + name + "' episode " + std::to_string(k);
    if (e.action_dim != kA) return data_error(where + ": action dimension " + std::to_string(e.action_dim));
    if (d.views.empty())  // no canonical view recorded: the first with features
      for (const auto& v : e.views)
        if (v.feature_dim > 0 && d.views.empty()) d.views = {v.name};
    if (d.views.empty()) return data_error(where + ": no view stores features");
    std::vector<const shards::EpisodeView*> found;
    std::string have;
    for (const auto& v : e.views)
      if (v.feature_dim > 0) have += (have.empty() ? "" : ", ") + v.name;
    for (const std::string& vn : d.views) {
      const shards::EpisodeView* f = nullptr;
      for (const auto& v : e.views)
        if (v.name == vn && v.feature_dim > 0) f = &v;
      if (!f) return invalid_argument("view '" + vn + "' has no features in " + where + " (views: " + have + ")");
      if (!found.empty() && f->feature_dim != found[0]->feature_dim)
        return data_error(where + ": view '" + vn + "' has " + std::to_string(f->feature_dim) +
                          " feature values, view '" + d.views[0] + "' " + std::to_string(found[0]->feature_dim));
      found.push_back(f);
    }
    StoredEpisode s;
    s.k = k;
    s.validation = trainer::is_validation_episode(name, k, val_fraction);
    s.source_file = e.source_file;
    s.source_index = e.source_episode_index;
    s.T = static_cast<int>(e.num_steps);
    s.raw = e.action;
    std::vector<uint8_t> mask = e.action_mask;
    d.norm.apply(e.action.data(), mask.data(), e.num_steps);
    s.actions = std::move(e.action);
    s.mask.assign(mask.begin(), mask.end());
    if (k == 0) {
      d.V = static_cast<int>(found.size());
      d.F = found[0]->feature_dim;
      d.S = e.state_dim;
      d.E = e.language_embedding_dim;
    } else if (found[0]->feature_dim != d.F || e.state_dim != d.S || e.language_embedding_dim != d.E) {
      return data_error(where + ": feature, state or embedding dimension differs from episode 0's");
    }
    s.feature.resize(size_t(s.T) * d.V * d.F);  // [T, V, F]: each step's views side by side
    for (int t = 0; t < s.T; ++t)
      for (int v = 0; v < d.V; ++v)
        for (int f = 0; f < d.F; ++f)
          s.feature[(size_t(t) * d.V + v) * d.F + f] =
              shards::half_to_float(found[size_t(v)]->feature[size_t(t) * d.F + f]);
    s.state = std::move(e.state);
    s.lang = std::move(e.language_embedding);
    d.episodes.push_back(std::move(s));
  }
  for (const std::string& v : d.views) d.view += (d.view.empty() ? "" : "+") + v;
  return d;
}

// ---- windows -----------------------------------------------------------------------------

Rows::Rows(int B_, const trainer::ModelConfig& c, const SubsetData& d)
    : B(B_),
      h(c.h),
      img_values(d.V * d.F),
      S(c.S),
      T(c.T),
      actions(size_t(B_) * c.h * kA),
      mask(size_t(B_) * c.h * kA),
      img(size_t(B_) * d.V * d.F),
      state(size_t(B_) * std::max(c.S, 0)),
      lang(size_t(B_) * c.T, 0.f) {}

trainer::Inputs<float> Rows::inputs(int b0, int b1) const {
  trainer::Inputs<float> in;
  in.B = b1 - b0;
  in.actions = actions.data() + size_t(b0) * h * kA;
  in.mask = mask.data() + size_t(b0) * h * kA;
  in.img = img.data() + size_t(b0) * img_values;
  in.state = S > 0 ? state.data() + size_t(b0) * S : nullptr;
  in.lang = T > 0 ? lang.data() + size_t(b0) * T : nullptr;
  return in;
}

void put_actions(const StoredEpisode& e, int start, Rows& r, int b) {
  float* act = r.actions.data() + size_t(b) * r.h * kA;
  float* msk = r.mask.data() + size_t(b) * r.h * kA;
  for (int j = 0; j < r.h; ++j) {
    const int t = std::min(start + j, e.T - 1);
    const bool real_step = start + j < e.T;
    for (int d = 0; d < kA; ++d) {
      act[j * kA + d] = e.actions[size_t(t) * kA + d];
      msk[j * kA + d] = real_step && e.mask[size_t(t) * kA + d] != 0.f ? 1.f : 0.f;
    }
  }
}

void put_obs(const SubsetData& d, const StoredEpisode& e, int t, Rows& r, int b) {
  assert(r.img_values == d.V * d.F);  // rows made for d
  std::copy_n(e.feature.data() + size_t(t) * r.img_values, r.img_values, r.img.data() + size_t(b) * r.img_values);
  if (r.S > 0) std::copy_n(e.state.data() + size_t(t) * d.S, r.S, r.state.data() + size_t(b) * r.S);
  if (r.T > 0 && d.E > 0) std::copy_n(e.lang.data() + size_t(t) * d.E, r.T, r.lang.data() + size_t(b) * r.T);
}

Rows make_rows(const SubsetData& d, const trainer::ModelConfig& c, const std::vector<WindowRef>& w) {
  Rows r(static_cast<int>(w.size()), c, d);
  for (size_t b = 0; b < w.size(); ++b) {
    const StoredEpisode& e = d.episodes[size_t(w[b].episode)];
    put_actions(e, w[b].start, r, static_cast<int>(b));
    put_obs(d, e, w[b].start, r, static_cast<int>(b));
  }
  return r;
}

namespace {

// Every start of the episodes `pick` accepts.
template <class Pick>
std::vector<WindowRef> every_window(const SubsetData& d, Pick pick) {
  std::vector<WindowRef> w;
  for (size_t i = 0; i < d.episodes.size(); ++i)
    if (pick(d.episodes[i]))
      for (int t = 0; t < d.episodes[i].T; ++t) w.push_back({static_cast<int>(i), t});
  return w;
}

// At most n of them, evenly spread (the sampler's validation() positions).
std::vector<WindowRef> spread(const std::vector<WindowRef>& all, int n) {
  if (n <= 0 || all.size() <= size_t(n)) return all;
  std::vector<WindowRef> out;
  for (int i = 0; i < n; ++i)
    out.push_back(all[size_t((double(i) + 0.5) * double(all.size()) / double(n))]);
  return out;
}

Result<std::function<bool(const StoredEpisode&)>> split_filter(const std::string& split) {
  if (split == "val") return std::function<bool(const StoredEpisode&)>([](const StoredEpisode& e) { return e.validation; });
  if (split == "train")
    return std::function<bool(const StoredEpisode&)>([](const StoredEpisode& e) { return !e.validation; });
  if (split == "all") return std::function<bool(const StoredEpisode&)>([](const StoredEpisode&) { return true; });
  return invalid_argument("split must be val, train or all, got '" + split + "'");
}

// ---- batched model calls -------------------------------------------------------------------

std::vector<float> encode(trainer::Model<float>& m, const Rows& r) {
  std::vector<float> z(size_t(r.B) * m.config().dz);
  for (int b0 = 0; b0 < r.B; b0 += kRowsPerPass) {
    const int b1 = std::min(r.B, b0 + kRowsPerPass);
    m.ata_encode(r.inputs(b0, b1), z.data() + size_t(b0) * m.config().dz, nullptr);
  }
  return z;
}

std::vector<float> decode(trainer::Model<float>& m, const Rows& r, const std::vector<float>& z) {
  std::vector<float> out(size_t(r.B) * r.h * kA);
  for (int b0 = 0; b0 < r.B; b0 += kRowsPerPass) {
    const int b1 = std::min(r.B, b0 + kRowsPerPass);
    m.ata_decode(r.inputs(b0, b1), z.data() + size_t(b0) * m.config().dz, out.data() + size_t(b0) * r.h * kA);
  }
  return out;
}

Result<std::vector<float>> sample(trainer::Model<float>& m, const Rows& r, trainer::SampleOptions so, uint64_t seed) {
  std::vector<float> z(size_t(r.B) * m.config().dz);
  for (int b0 = 0; b0 < r.B; b0 += kRowsPerPass) {
    const int b1 = std::min(r.B, b0 + kRowsPerPass);
    so.seed = sim::derive_seed(seed, "diagnose/rows", uint64_t(b0));
    ROLD_RETURN_IF_ERROR(trainer::sample_latents(m, r.inputs(b0, b1), so, z.data() + size_t(b0) * m.config().dz).status());
  }
  return z;
}

double mean_distance(const std::vector<float>& a, const std::vector<float>& b, int dz) {
  const size_t B = a.size() / size_t(dz);
  if (B == 0) return 0;
  double total = 0;
  for (size_t i = 0; i < B; ++i) {
    double s = 0;
    for (int j = 0; j < dz; ++j) {
      const double e = double(a[i * dz + j]) - double(b[i * dz + j]);
      s += e * e;
    }
    total += std::sqrt(s);
  }
  return total / double(B);
}

GroupMse mse_of(const std::vector<float>& pred, const Rows& r) {
  MseAccumulator acc;
  acc.add(pred.data(), r.actions.data(), r.mask.data(), r.B, r.h);
  return acc.mean();
}

// The mean chunk of the train split's windows (the trivial baseline), repeated for every row
// of r; *from and *n say what it was computed of.
std::vector<float> baseline_chunks(const SubsetData& d, const trainer::ModelConfig& c, const Rows& r,
                                   const std::vector<WindowRef>& eval_windows, std::string* from, int* n,
                                   std::vector<std::string>* notes) {
  std::vector<WindowRef> train = every_window(d, [](const StoredEpisode& e) { return !e.validation; });
  *from = "train split";
  if (train.empty()) {
    train = eval_windows;
    *from = "the evaluated windows";
    notes->push_back("the subset has no train episode: the mean chunk is of the evaluated windows themselves");
  }
  *n = static_cast<int>(train.size());
  const Rows t = make_rows(d, c, train);
  const std::vector<float> mean = mean_chunk(t.actions.data(), t.mask.data(), t.B, t.h);
  std::vector<float> out;
  out.reserve(size_t(r.B) * mean.size());
  for (int b = 0; b < r.B; ++b) out.insert(out.end(), mean.begin(), mean.end());
  return out;
}

std::string infer_task(const std::string& subset) {
  // robomimic_lift_ph, sim_button_ph, robomimic_lift_ph_object: the first token that is a task.
  size_t p = 0;
  while (p <= subset.size()) {
    const size_t q = std::min(subset.find('_', p), subset.size());
    const std::string tok = subset.substr(p, q - p);
    for (const auto& t : sim::downstream_tasks())
      if (tok == t) return t;
    p = q + 1;
  }
  return "";
}

std::string fmt(const char* f, double v) {
  char b[64];
  std::snprintf(b, sizeof b, f, v);
  return b;
}

std::string mse_row(const std::string& label, const GroupMse& g) {
  char b[256];
  std::snprintf(b, sizeof b, "    %-44s %9.4f %9.4f %9.4f %9.4f\n", label.c_str(), g.position, g.rotation, g.gripper,
                g.all);
  return b;
}

std::string mse_header() {
  char b[256];
  std::snprintf(b, sizeof b, "    %-44s %9s %9s %9s %9s\n", "MSE, normalized units", "position", "rotation", "gripper",
                "all");
  return b;
}

// ---- replay helpers ----------------------------------------------------------------------

double ee_distance(const sim::Observation& o, const std::vector<double>& eef, int t) {
  const auto& p = o.low_dim.at("ee_pos");
  double s = 0;
  for (int d = 0; d < 3; ++d) s += (p[d] - eef[size_t(t) * 3 + d]) * (p[d] - eef[size_t(t) * 3 + d]);
  return std::sqrt(s);
}

using ChunkAt = ReplayChunk;

}  // namespace

// ---- replay ------------------------------------------------------------------------------

Result<ReplayRun> replay_chunks(sim::Env& env, uint64_t seed, int T, int execute, const std::vector<double>& eef,
                                const ReplayChunk& chunk) {
  if (execute < 1) return invalid_argument("execute must be >= 1");
  ReplayRun r;
  ROLD_ASSIGN_OR_RETURN(sim::Observation obs, env.reset(seed));
  int t = 0;
  while (t < T && !env.success() && !env.done()) {
    r.drift = std::max(r.drift, ee_distance(obs, eef, t));
    ROLD_ASSIGN_OR_RETURN(std::vector<float> c, chunk(env, obs, t));
    if (c.size() < size_t(kA) || c.size() % kA != 0)
      return internal_error("a replay chunk of " + std::to_string(c.size()) + " values, not k x 7");
    const int k = std::min<int>({execute, T - t, static_cast<int>(c.size() / kA)});
    for (int j = 0; j < k && !env.success() && !env.done(); ++j) {
      ROLD_RETURN_IF_ERROR(env.advance(std::span<const float>(c.data() + size_t(j) * kA, kA)));
      ++t;
    }
    if (!env.success() && !env.done() && t < T) {
      ROLD_ASSIGN_OR_RETURN(obs, env.observe());
    }
  }
  r.success = env.success();
  r.steps = env.steps();
  return r;
}

// ---- rold diagnose ata -------------------------------------------------------------------

Result<AtaDiagnosis> diagnose_ata(const AtaDiagnoseOptions& opt) {
  if (opt.episodes < 0) return invalid_argument("episodes must be >= 0");
  if (opt.execute < 1) return invalid_argument("execute must be >= 1");
  ROLD_ASSIGN_OR_RETURN(auto pick, split_filter(opt.split));
  ROLD_ASSIGN_OR_RETURN(LoadedModel lm, load_rold_model(opt.checkpoint, false, opt.val_fraction));
  const std::string view = policy_view(opt.view, lm.cfg);
  ROLD_ASSIGN_OR_RETURN(SubsetData d, load_subset(opt.shards, opt.subset, view, lm.val_fraction));
  ROLD_RETURN_IF_ERROR(check_fit(lm, d, opt.checkpoint));
  trainer::Model<float>& model = *lm.model;
  const trainer::ModelConfig& c = lm.cfg;

  AtaDiagnosis r;
  r.checkpoint = lm.path;
  r.model_kind = trainer::model_kind_name(c.kind);
  r.subset = d.name;
  r.view = d.view;
  r.split = opt.split;
  r.val_fraction = lm.val_fraction;
  r.val_fraction_from = lm.val_fraction_from;
  r.h = c.h;
  r.execute = opt.execute;
  r.closed_loop = opt.closed_loop;
  if (lm.val_fraction_from == "default")
    r.notes.push_back("the checkpoint records no val_fraction: the split is the default 0.05's");
  if (!lm.run_subsets.empty() && std::find(lm.run_subsets.begin(), lm.run_subsets.end(), d.name) == lm.run_subsets.end())
    r.notes.push_back("the run did not train on subset '" + d.name + "': every episode of it is unseen");

  // (a) reconstruction of the split's windows, next to the mean chunk.
  const int c_h = c.h;
  const std::vector<WindowRef> windows = every_window(d, pick);
  if (windows.empty())
    return invalid_argument("subset '" + d.name + "' has no episode in the " + opt.split + " split (val_fraction " +
                            fmt("%g", lm.val_fraction) + "); use --split train or all");
  for (const auto& e : d.episodes) r.episodes += pick(e) ? 1 : 0;
  r.windows = static_cast<int>(windows.size());
  const Rows rows = make_rows(d, c, windows);
  const std::vector<float> z = encode(model, rows);
  r.reconstruction = mse_of(decode(model, rows, z), rows);
  r.mean_chunk = mse_of(baseline_chunks(d, c, rows, windows, &r.baseline_from, &r.baseline_windows, &r.notes), rows);

  // (b) replay of the HDF5 file's demos from their seeds.
  if (opt.hdf5.empty() || opt.episodes == 0) return r;
  r.hdf5 = opt.hdf5;
  r.task = opt.task.empty() ? infer_task(d.name) : opt.task;
  if (r.task.empty())
    return invalid_argument("cannot tell the downstream task of subset '" + d.name + "' from its name: pass --task");
  ROLD_ASSIGN_OR_RETURN(sim::EnvConfig env_cfg, sim::downstream_env_config(r.task, false));
  ROLD_ASSIGN_OR_RETURN(auto env, sim::Env::create(env_cfg));
  ROLD_ASSIGN_OR_RETURN(auto file, ingest::RobomimicFile::open(opt.hdf5));
  std::unique_ptr<InputBuilder> inputs;
  std::unique_ptr<sim::Env> env_seen;  // closed loop: the Env rendering the views' cameras
  if (opt.closed_loop) {
    ROLD_ASSIGN_OR_RETURN(inputs, InputBuilder::open(opt.shards, d.name, view, opt.registry));
    if (inputs->spec().view_names() != d.view)  // a canonical view the manifest does not record
      return data_error("subset '" + d.name + "': the closed loop would render view(s) " + inputs->spec().view_names() +
                        ", the windows read " + d.view + "; pass --view");
    if (c.S > 0 && inputs->spec().state_dim != c.S)
      return invalid_argument("the Env's state for subset '" + d.name + "' has " +
                              std::to_string(inputs->spec().state_dim) + " values, the model reads " +
                              std::to_string(c.S));
    ROLD_ASSIGN_OR_RETURN(sim::EnvConfig seen_cfg, inputs->env_config(r.task));
    ROLD_ASSIGN_OR_RETURN(env_seen, sim::Env::create(seen_cfg));
  }
  std::error_code ec;
  const fs::path hdf5_canon = fs::weakly_canonical(opt.hdf5, ec);
  int skipped = 0;
  const int n_demos = std::min<int>(opt.episodes, static_cast<int>(file->demos().size()));
  for (int i = 0; i < n_demos; ++i) {
    const std::string& demo = file->demos()[size_t(i)];
    ROLD_ASSIGN_OR_RETURN(std::string seed_text, file->demo_attribute(size_t(i), "seed"));
    if (seed_text.empty())
      return data_error("demo '" + demo + "' has no 'seed' attribute: the HDF5 file was written before rold recorded "
                        "demo seeds, so its demos cannot be replayed; re-run `rold sim downstream` (and `rold ingest` "
                        "on its output) to get files with seeds")
          .at_file(opt.hdf5);
    uint64_t seed = 0;
    try {
      size_t used = 0;
      seed = std::stoull(seed_text, &used);
      if (used != seed_text.size()) throw std::invalid_argument(seed_text);
    } catch (const std::exception&) {
      return data_error("demo '" + demo + "': attribute seed '" + seed_text + "' is not a decimal uint64")
          .at_file(opt.hdf5);
    }
    ingest::RawEpisode raw;
    ROLD_RETURN_IF_ERROR(file->read_demo(size_t(i), &raw));
    const ingest::LeafValue* acts = raw.find("steps/actions");
    const ingest::LeafValue* eef_leaf = raw.find("steps/obs/robot0_eef_pos");
    if (!acts || !eef_leaf || acts->numbers.size() != size_t(raw.num_steps) * kA ||
        eef_leaf->numbers.size() != size_t(raw.num_steps) * 3)
      return data_error("demo '" + demo + "' has no 7-D actions or 3-D obs/robot0_eef_pos").at_file(opt.hdf5);
    // The shard episode it was ingested as: same demo index, same actions (the file first).
    const StoredEpisode* ep = nullptr;
    for (int pass = 0; pass < 2 && !ep; ++pass)
      for (const auto& e : d.episodes) {
        if (ep || e.source_index != raw.source_index || e.T != raw.num_steps) continue;
        if (pass == 0 && fs::weakly_canonical(e.source_file, ec) != hdf5_canon) continue;
        bool same = true;
        for (size_t j = 0; j < e.raw.size() && same; ++j) same = std::fabs(e.raw[j] - acts->numbers[j]) <= 1e-6;
        if (same) ep = &e;
      }
    if (!ep) {
      ++skipped;
      continue;
    }
    ReplayOutcome o;
    o.demo = demo;
    o.seed = seed;
    o.episode = ep->k;
    o.held_out = ep->validation;
    o.steps = ep->T;
    const std::vector<double>& eef = eef_leaf->numbers;
    // The raw demo actions, open loop, every step's state compared with the stored one.
    ReplayRun rr;
    {
      ROLD_ASSIGN_OR_RETURN(sim::Observation obs, env->reset(seed));
      for (int t = 0; t < ep->T && !env->success() && !env->done(); ++t) {
        rr.drift = std::max(rr.drift, ee_distance(obs, eef, t));
        std::vector<float> a(kA);
        for (int k = 0; k < kA; ++k) a[k] = static_cast<float>(acts->numbers[size_t(t) * kA + k]);
        ROLD_ASSIGN_OR_RETURN(obs, env->step(a));
      }
      rr.success = env->success();
    }
    o.raw_success = rr.success;
    o.raw_drift = rr.drift;
    {  // the raw actions with noise of the ATA's error, as the ATA replay executes chunks
      const double sigma[kA] = {std::sqrt(r.reconstruction.position), std::sqrt(r.reconstruction.position),
                                std::sqrt(r.reconstruction.position), std::sqrt(r.reconstruction.rotation),
                                std::sqrt(r.reconstruction.rotation), std::sqrt(r.reconstruction.rotation),
                                std::sqrt(r.reconstruction.gripper)};
      sim::Rng rng(sim::derive_seed(seed, "diagnose/noise", 0));
      ChunkAt noisy = [&](sim::Env&, const sim::Observation&, int t) -> Result<std::vector<float>> {
        std::vector<float> c;
        for (int j = t; j < std::min(t + c_h, ep->T); ++j)
          for (int k = 0; k < kA; ++k)
            c.push_back(ep->actions[size_t(j) * kA + k] + static_cast<float>(sigma[k] * rng.normal()));
        d.norm.invert(c.data(), static_cast<int64_t>(c.size() / kA));
        return c;
      };
      ROLD_ASSIGN_OR_RETURN(ReplayRun nr, replay_chunks(*env, seed, ep->T, opt.execute, eef, noisy));
      o.noisy_success = nr.success;
    }
    // The ATA's reconstruction of each window, conditioned on the stored observation.
    MseAccumulator acc;
    Rows one(1, c, d);
    auto reconstruct = [&](int t) {
      put_actions(*ep, t, one, 0);
      const std::vector<float> zt = encode(model, one);
      std::vector<float> chunk = decode(model, one, zt);
      acc.add(chunk.data(), one.actions.data(), one.mask.data(), 1, c.h);
      d.norm.invert(chunk.data(), c.h);
      return chunk;
    };
    ChunkAt stored = [&](sim::Env&, const sim::Observation&, int t) -> Result<std::vector<float>> {
      put_obs(d, *ep, t, one, 0);
      return reconstruct(t);
    };
    ROLD_ASSIGN_OR_RETURN(ReplayRun ar, replay_chunks(*env, seed, ep->T, opt.execute, eef, stored));
    o.ata_success = ar.success;
    o.ata_steps = ar.steps;
    o.ata_drift = ar.drift;
    o.ata_mse = acc.mean();
    // (c) the same windows, conditioned on the Env's own observation.
    if (opt.closed_loop) {
      std::vector<float> lang(size_t(std::max(inputs->spec().lang_dim, 0)));
      ChunkAt seen = [&](sim::Env& e, const sim::Observation& obs, int t) -> Result<std::vector<float>> {
        ROLD_RETURN_IF_ERROR(inputs->image_features(obs.images, one.img.data()));  // [V, F]
        if (t == 0)  // the demo's reset: the Env renders the frames the shards store
          for (int i = 0; i < one.img_values; ++i)
            o.closed_feature_gap =
                std::max(o.closed_feature_gap, double(std::fabs(one.img[size_t(i)] - ep->feature[size_t(i)])));
        if (c.S > 0) ROLD_RETURN_IF_ERROR(inputs->state(obs, one.state.data()));
        if (c.T > 0 && inputs->spec().lang_dim > 0) {
          ROLD_RETURN_IF_ERROR(inputs->language(e.instruction(), lang.data()));
          std::copy_n(lang.data(), c.T, one.lang.data());
        }
        return reconstruct(t);
      };
      ROLD_ASSIGN_OR_RETURN(ReplayRun cr, replay_chunks(*env_seen, seed, ep->T, opt.execute, eef, seen));
      o.closed_success = cr.success;
      o.closed_steps = cr.steps;
    }
    r.replays.push_back(o);
  }
  if (skipped > 0)
    r.notes.push_back(std::to_string(skipped) + " of the first " + std::to_string(n_demos) +
                      " demos are not in subset '" + d.name + "' (another file, or dropped by the ingest): not replayed");
  if (r.replays.empty())
    return invalid_argument("no demo of " + opt.hdf5 + " is an episode of subset '" + d.name +
                            "' (is it the file the subset was ingested from?)");
  r.notes.push_back(
      "the replays are open loop: the ATA is conditioned on the demo's stored observations whatever the Env does; "
      "when the Env's state drifts from the demo's (drift > 0), the stored observations no longer describe it and a "
      "failure may be the drift's, not the ATA's");
  int raw_ok = 0;
  double drift = 0, gap = 0;
  for (const auto& o : r.replays) {
    raw_ok += o.raw_success ? 1 : 0;
    drift = std::max(drift, o.raw_drift);
    gap = std::max(gap, o.closed_feature_gap);
  }
  if (gap > 0)
    r.notes.push_back(
        "the Env's features at a demo's reset differ from the stored ones by up to " + fmt("%.3g", gap) +
        ": the closed loop does not see the frames the ATA was trained on (another renderer or encoder?)");
  if (raw_ok < static_cast<int>(r.replays.size()) || drift > 1e-9)
    r.notes.push_back("the raw demo actions do not reproduce every demo (" + std::to_string(raw_ok) + "/" +
                      std::to_string(r.replays.size()) + ", drift up to " + fmt("%.3g", drift) +
                      " m): the simulation is not deterministic here, read the replay figures with care");
  return r;
}

json AtaDiagnosis::to_json() const {
  json reps = json::array();
  for (const auto& o : replays)
    reps.push_back({{"demo", o.demo},
                    {"seed", std::to_string(o.seed)},
                    {"episode", o.episode},
                    {"held_out", o.held_out},
                    {"steps", o.steps},
                    {"raw_success", o.raw_success},
                    {"raw_drift_m", o.raw_drift},
                    {"noisy_raw_success", o.noisy_success},
                    {"ata_success", o.ata_success},
                    {"ata_steps", o.ata_steps},
                    {"ata_drift_m", o.ata_drift},
                    {"ata_mse", o.ata_mse.to_json()},
                    {"closed_loop_success", o.closed_success},
                    {"closed_loop_steps", o.closed_steps},
                    {"closed_loop_feature_gap", o.closed_feature_gap}});
  int raw = 0, ata = 0, closed = 0, held = 0, held_ata = 0, noisy = 0;
  for (const auto& o : replays) {
    raw += o.raw_success;
    noisy += o.noisy_success;
    ata += o.ata_success;
    closed += o.closed_success;
    held += o.held_out;
    held_ata += o.held_out && o.ata_success;
  }
  json j = {{"command", "diagnose ata"},
            {"checkpoint", checkpoint},
            {"model_kind", model_kind},
            {"subset", subset},
            {"view", view},
            {"split", split},
            {"val_fraction", val_fraction},
            {"val_fraction_from", val_fraction_from},
            {"h", h},
            {"episodes", episodes},
            {"windows", windows},
            {"reconstruction", {{"ata", reconstruction.to_json()},
                                {"mean_chunk", mean_chunk.to_json()},
                                {"mean_chunk_of", baseline_from},
                                {"mean_chunk_windows", baseline_windows}}},
            {"notes", notes}};
  if (!replays.empty())
    j["replay"] = {{"hdf5", hdf5},
                   {"task", task},
                   {"execute", execute},
                   {"demos", replays.size()},
                   {"raw_successes", raw},
                   {"noisy_raw_successes", noisy},
                   {"ata_successes", ata},
                   {"held_out_demos", held},
                   {"held_out_ata_successes", held_ata},
                   {"closed_loop", closed_loop},
                   {"closed_loop_successes", closed_loop ? json(closed) : json(nullptr)},
                   {"per_demo", reps}};
  return j;
}

std::string AtaDiagnosis::to_text() const {
  std::string s = "rold diagnose ata: subset " + subset + " (view " + view + "), the ATA of " + checkpoint + " (" +
                  model_kind + ", h = " + std::to_string(h) + ")\n";
  s += "  windows: " + std::to_string(windows) + " (every start) of the " + std::to_string(episodes) + " episodes of the " +
       split + " split (val_fraction " + fmt("%g", val_fraction) + ", from the " + val_fraction_from + ")\n";
  s += mse_header();
  s += mse_row("ATA reconstruction (posterior mean)", reconstruction);
  s += mse_row("mean chunk of the " + baseline_from + " (" + std::to_string(baseline_windows) + " windows)", mean_chunk);
  if (!replays.empty()) {
    int raw = 0, ata = 0, closed = 0, held = 0, held_ata = 0, noisy = 0;
    double drift = 0, ata_drift = 0, gap = 0;
    for (const auto& o : replays) {
      raw += o.raw_success;
      noisy += o.noisy_success;
      ata += o.ata_success;
      closed += o.closed_success;
      held += o.held_out;
      held_ata += o.held_out && o.ata_success;
      drift = std::max(drift, o.raw_drift);
      ata_drift = std::max(ata_drift, o.ata_drift);
      gap = std::max(gap, o.closed_feature_gap);
    }
    const std::string n = std::to_string(replays.size());
    s += "  replay of " + n + " demos of " + hdf5 + " (task " + task + ") from their seeds, executing " +
         std::to_string(execute) + " actions of each chunk:\n";
    s += "    raw demo actions, open loop:                 " + std::to_string(raw) + "/" + n +
         "  (max ee drift from the stored states " + fmt("%.3g", drift) + " m)\n";
    s += "    raw actions + noise of the ATA's RMSE:       " + std::to_string(noisy) + "/" + n + "\n";
    s += "    ATA-reconstructed chunks, stored obs:        " + std::to_string(ata) + "/" + n + "  (held-out demos " +
         std::to_string(held_ata) + "/" + std::to_string(held) + "; max ee drift at re-planning " +
         fmt("%.3g", ata_drift) + " m)\n";
    if (closed_loop)
      s += "    ATA-reconstructed chunks, the Env's obs:     " + std::to_string(closed) + "/" + n +
           "  (max |Env feature - stored| at the demos' resets " + fmt("%.3g", gap) + ")\n";
    for (const auto& o : replays) {
      char b[320];
      std::snprintf(b, sizeof b, "      %-8s episode %3llu%s %3d steps: raw %s, ata %s (MSE %.4f)%s\n", o.demo.c_str(),
                    static_cast<unsigned long long>(o.episode), o.held_out ? " (held out)" : "           ", o.steps,
                    o.raw_success ? "ok  " : "FAIL", o.ata_success ? "ok  " : "FAIL", o.ata_mse.all,
                    closed_loop ? (o.closed_success ? ", closed loop ok" : ", closed loop FAIL") : "");
      s += b;
    }
  }
  for (const auto& n : notes) s += "  note: " + n + "\n";
  return s;
}

// ---- rold diagnose lpg -------------------------------------------------------------------

Result<LpgDiagnosis> diagnose_lpg(const LpgDiagnoseOptions& opt) {
  if (opt.windows < 1) return invalid_argument("windows must be >= 1");
  if (opt.samples < 1) return invalid_argument("samples must be >= 1");
  ROLD_ASSIGN_OR_RETURN(auto pick, split_filter(opt.split));
  ROLD_ASSIGN_OR_RETURN(LoadedModel lm, load_rold_model(opt.checkpoint, true, opt.val_fraction));
  const std::string view = policy_view(opt.view, lm.cfg);
  ROLD_ASSIGN_OR_RETURN(SubsetData d, load_subset(opt.shards, opt.subset, view, lm.val_fraction));
  ROLD_RETURN_IF_ERROR(check_fit(lm, d, opt.checkpoint));
  if (d.episodes.size() < 2)
    return invalid_argument("subset '" + d.name + "' has one episode: the wrong-observation control needs two");
  trainer::Model<float>& model = *lm.model;
  const trainer::ModelConfig& c = lm.cfg;
  const bool regress = c.kind == trainer::ModelKind::kLpgRegress;

  LpgDiagnosis r;
  r.checkpoint = lm.path;
  r.model_kind = trainer::model_kind_name(c.kind);
  r.subset = d.name;
  r.view = d.view;
  r.split = opt.split;
  r.val_fraction = lm.val_fraction;
  r.val_fraction_from = lm.val_fraction_from;
  r.h = c.h;
  r.dz = c.dz;
  r.steps = regress ? 1 : opt.sample.steps;
  switch (opt.sample.sampler) {
    case trainer::Sampler::kDdpm: r.sampler = "ddpm 1000"; break;
    case trainer::Sampler::kOde: r.sampler = "ode tol " + fmt("%g", opt.sample.tol); break;
    default:
      r.sampler = std::string(trainer::kSamplerNames[static_cast<int>(opt.sample.sampler)]) + " " +
                  std::to_string(opt.sample.steps);
  }
  if (regress) r.sampler = "regression";
  r.samples = regress ? 1 : opt.samples;
  if (regress && opt.samples > 1) r.notes.push_back("lpg_regress predicts one latent: one sample per window");
  if (lm.val_fraction_from == "default")
    r.notes.push_back("the checkpoint records no val_fraction: the split is the default 0.05's");
  if (!lm.run_subsets.empty() && std::find(lm.run_subsets.begin(), lm.run_subsets.end(), d.name) == lm.run_subsets.end())
    r.notes.push_back("the run did not train on subset '" + d.name + "': every episode of it is unseen");

  const std::vector<WindowRef> all = every_window(d, pick);
  if (all.empty())
    return invalid_argument("subset '" + d.name + "' has no episode in the " + opt.split + " split (val_fraction " +
                            fmt("%g", lm.val_fraction) + "); use --split train or all");
  for (const auto& e : d.episodes) r.episodes += pick(e) ? 1 : 0;
  const std::vector<WindowRef> windows = spread(all, opt.windows);
  r.windows = static_cast<int>(windows.size());
  const Rows rows = make_rows(d, c, windows);
  // The same chunks with another episode's observation: a step drawn from the others.
  Rows wrong = rows;
  for (size_t b = 0; b < windows.size(); ++b) {
    const uint64_t hsh = sim::derive_seed(opt.sample.seed, "diagnose/wrong-obs", b);
    size_t other = size_t(hsh % (d.episodes.size() - 1));
    if (other >= size_t(windows[b].episode)) ++other;  // any episode but the window's own
    const StoredEpisode& e = d.episodes[other];
    put_obs(d, e, static_cast<int>(shards::splitmix64(hsh) % uint64_t(e.T)), wrong, static_cast<int>(b));
  }

  const std::vector<float> z_post = encode(model, rows);
  r.z_posterior_norm = mean_distance(z_post, std::vector<float>(z_post.size(), 0.f), c.dz);
  r.reconstruction = mse_of(decode(model, rows, z_post), rows);
  r.mean_chunk = mse_of(baseline_chunks(d, c, rows, windows, &r.baseline_from, &r.baseline_windows, &r.notes), rows);
  {  // a draw from the prior N(0, I), decoded given the demo's observation
    sim::Rng rng(sim::derive_seed(opt.sample.seed, "diagnose/prior", 0));
    std::vector<float> z(z_post.size());
    for (auto& v : z) v = static_cast<float>(rng.normal());
    r.prior = mse_of(decode(model, rows, z), rows);
    r.z_prior = mean_distance(z, z_post, c.dz);
    r.z_prior_norm = mean_distance(z, std::vector<float>(z.size(), 0.f), c.dz);
    r.prior_mean = mse_of(decode(model, rows, std::vector<float>(z.size(), 0.f)), rows);
  }
  MseAccumulator sampled, wrong_obs, best;
  std::vector<double> best_mse(size_t(rows.B), std::numeric_limits<double>::infinity());
  std::vector<float> best_chunk(rows.actions.size());
  const size_t w = size_t(c.h) * kA;
  for (int s = 0; s < r.samples; ++s) {
    ROLD_ASSIGN_OR_RETURN(std::vector<float> z, sample(model, rows, opt.sample, sim::derive_seed(opt.sample.seed, "diagnose/sample", uint64_t(s))));
    const std::vector<float> chunk = decode(model, rows, z);
    sampled.add(chunk.data(), rows.actions.data(), rows.mask.data(), rows.B, rows.h);
    r.z_sampled += mean_distance(z, z_post, c.dz) / r.samples;
    r.z_sampled_norm += mean_distance(z, std::vector<float>(z.size(), 0.f), c.dz) / r.samples;
    for (int b = 0; b < rows.B; ++b) {
      MseAccumulator one;
      one.add(chunk.data() + b * w, rows.actions.data() + b * w, rows.mask.data() + b * w, 1, rows.h);
      if (one.mean().all < best_mse[size_t(b)]) {
        best_mse[size_t(b)] = one.mean().all;
        std::copy_n(chunk.data() + b * w, w, best_chunk.data() + b * w);
      }
    }
    ROLD_ASSIGN_OR_RETURN(std::vector<float> zw, sample(model, wrong, opt.sample, sim::derive_seed(opt.sample.seed, "diagnose/wrong", uint64_t(s))));
    const std::vector<float> cw = decode(model, wrong, zw);  // the whole policy sees the wrong observation
    wrong_obs.add(cw.data(), rows.actions.data(), rows.mask.data(), rows.B, rows.h);
    r.z_wrong_obs += mean_distance(zw, z_post, c.dz) / r.samples;
  }
  best.add(best_chunk.data(), rows.actions.data(), rows.mask.data(), rows.B, rows.h);
  r.sampled = sampled.mean();
  r.wrong_obs = wrong_obs.mean();
  r.best_of_samples = best.mean();
  if (r.windows < 20)
    r.notes.push_back("only " + std::to_string(r.windows) + " windows: the figures are noisy");
  return r;
}

json LpgDiagnosis::to_json() const {
  return {{"command", "diagnose lpg"},
          {"checkpoint", checkpoint},
          {"model_kind", model_kind},
          {"subset", subset},
          {"view", view},
          {"split", split},
          {"val_fraction", val_fraction},
          {"val_fraction_from", val_fraction_from},
          {"h", h},
          {"dz", dz},
          {"sampler", sampler},
          {"steps", steps},
          {"samples", samples},
          {"episodes", episodes},
          {"windows", windows},
          {"mse",
           {{"sampled", sampled.to_json()},
            {"best_of_samples", best_of_samples.to_json()},
            {"ata_reconstruction", reconstruction.to_json()},
            {"mean_chunk", mean_chunk.to_json()},
            {"mean_chunk_of", baseline_from},
            {"mean_chunk_windows", baseline_windows},
            {"wrong_observation", wrong_obs.to_json()},
            {"prior_sample", prior.to_json()},
            {"prior_mean", prior_mean.to_json()}}},
          {"latent",
           {{"sampled_to_posterior", z_sampled},
            {"wrong_observation_to_posterior", z_wrong_obs},
            {"prior_to_posterior", z_prior},
            {"posterior_norm", z_posterior_norm},
            {"sampled_norm", z_sampled_norm},
            {"prior_norm", z_prior_norm}}},
          {"notes", notes}};
}

std::string LpgDiagnosis::to_text() const {
  std::string s = "rold diagnose lpg: subset " + subset + " (view " + view + "), " + checkpoint + " (" + model_kind +
                  ", h = " + std::to_string(h) + ", dz = " + std::to_string(dz) + ")\n";
  s += "  windows: " + std::to_string(windows) + " of the " + std::to_string(episodes) + " episodes of the " + split +
       " split (val_fraction " + fmt("%g", val_fraction) + ", from the " + val_fraction_from + "); " +
       std::to_string(samples) + " sample(s) each, " + sampler + "\n";
  s += mse_header();
  s += mse_row("LPG sample, decoded (the policy's chunk)", sampled);
  s += mse_row("best of the " + std::to_string(samples) + " samples per window", best_of_samples);
  s += mse_row("ATA reconstruction (the floor)", reconstruction);
  s += mse_row("mean chunk of the " + baseline_from, mean_chunk);
  s += mse_row("LPG given another episode's observation", wrong_obs);
  s += mse_row("prior draw z ~ N(0, I), decoded", prior);
  s += mse_row("prior mean z = 0, decoded (ACT's inference)", prior_mean);
  s += "  latent distance to the ATA's posterior mean (L2, mean):\n";
  s += "    LPG sample " + fmt("%.3f", z_sampled) + ", LPG with another episode's observation " +
       fmt("%.3f", z_wrong_obs) + ", prior draw " + fmt("%.3f", z_prior) + "\n";
  s += "  latent norms (L2, mean): posterior mean " + fmt("%.3f", z_posterior_norm) + ", LPG sample " +
       fmt("%.3f", z_sampled_norm) + ", prior draw " + fmt("%.3f", z_prior_norm) + "\n";
  if (z_sampled_norm > 3 * std::max(z_prior_norm, z_posterior_norm))
    s += "  reading: the LPG's samples lie far outside both the posterior's and the prior's scale\n";
  if (prior_mean.all <= sampled.all)
    s += "  reading: z = 0 decodes at least as well as the LPG's sample: the LPG adds nothing to the decoder\n";
  if (wrong_obs.all <= sampled.all * 1.1)
    s += "  reading: the wrong observation does (about) as well as the right one: the LPG ignores its observation\n";
  for (const auto& n : notes) s += "  note: " + n + "\n";
  return s;
}

}  // namespace rold::eval
