#include "rold/trainer/data.h"

#include <algorithm>
#include <tuple>
#include <condition_variable>
#include <cstring>
#include <mutex>
#include <optional>
#include <string_view>
#include <thread>

#include "rold/normalize/observation.h"
#include "rold/normalize/sections.h"
#include "rold/normalize/stats.h"
#include "rold/shards/reader.h"
#include "rold/trainer/tensor.h"

namespace rold::trainer {

namespace {

using nlohmann::json;
constexpr int kA = 7;  // the unified action

bool is_validation(uint64_t subset_hash, uint64_t k, double val_fraction) {
  return static_cast<double>(splitmix64(subset_hash ^ k)) * 0x1.0p-64 < val_fraction;
}

// Uniform integer in [0, n), n > 0.
uint64_t uniform_below(Rng& rng, uint64_t n) { return rng.next_u64() % n; }

Status subset_error(const std::string& subset, const std::string& what) {
  return data_error("subset '" + subset + "': " + what);
}

}  // namespace

bool is_validation_episode(const std::string& subset, uint64_t k, double val_fraction) {
  return is_validation(shards::fnv1a64(subset), k, val_fraction);
}

// ---- Batch / SamplerPosition ----------------------------------------------------------------

Inputs<float> Batch::inputs() const {
  Inputs<float> in;
  in.B = B;
  in.actions = actions.data();
  in.mask = mask.data();
  in.img = img.data();
  in.state = S > 0 ? state.data() : nullptr;
  in.lang = T > 0 ? lang.data() : nullptr;
  return in;
}

nlohmann::json SamplerPosition::to_json() const { return {{"block", block}, {"offset", offset}}; }

Result<SamplerPosition> SamplerPosition::from_json(const nlohmann::json& j) {
  if (!j.is_object() || !j.contains("block") || !j.contains("offset") || !j["block"].is_number_unsigned() ||
      !j["offset"].is_number_unsigned())
    return invalid_argument("sampler position: expected {\"block\": uint, \"offset\": uint}, got " + j.dump());
  SamplerPosition p;
  p.block = j["block"].get<uint64_t>();
  p.offset = j["offset"].get<uint64_t>();
  return p;
}


std::string shard_roots_text(const std::vector<std::string>& roots) {
  std::string s;
  for (const auto& r : roots) s += (s.empty() ? "" : ", ") + r;
  return s;
}

// ---- the sampler ------------------------------------------------------------------------------

struct WindowSampler::Impl {
  struct Subset {
    std::string name;
    size_t set = 0;                     // index into sets: the root it is read from
    uint64_t hash = 0;                  // fnv1a64(name)
    normalize::Normalization norm;
    int E = 0;                          // 0: no embedding
    std::vector<std::string> views;     // candidate views (with features), in key order
    std::vector<uint32_t> steps;        // T of episode k
    std::vector<uint64_t> train, val;   // episode indices k
    std::vector<uint64_t> train_cum;    // cumulative T over `train`
    // image_shift > 0: the ingest's transform, which encodes the shifted stored JPEGs.
    std::unique_ptr<normalize::ObservationTransform> shift_transform;
  };
  // A planned window: episode `k` of subset `s`, start step, view index; with image_shift,
  // the seed of its images' shifts (0: the stored features).
  struct Plan {
    int s = 0;
    uint64_t k = 0;
    int64_t start = 0;
    int view = 0;
    uint64_t shift_seed = 0;
  };
  // Windows, materialized (the only thing kept of the episodes read).
  struct Block {
    uint64_t index = 0;
    int n = 0;
    std::vector<float> actions, mask, img, state, lang;  // [n, h, A] x2, [n, F], [n, S], [n, E]
    std::vector<int> subset;
    std::vector<uint64_t> episode;
    std::vector<int64_t> start;
    std::vector<std::string> instruction, skill;
  };
  struct Built {
    uint64_t index = 0;
    Status status;
    std::unique_ptr<Block> block;
  };

  WindowOptions opt;
  std::vector<std::shared_ptr<shards::ShardSet>> sets;  // one per root, in opt.shards order
  int h = 0, F = 0, E = 0, S = 0, V = 1;
  std::vector<Subset> subs;
  mutable std::mutex shift_mu;  // the subsets' shift_transform
  std::vector<SubsetStats> stats;
  std::vector<double> weight_cum;
  json skipped = json::array();
  uint64_t block_windows = 0;

  // Consumer state (next/seek/position; one caller at a time).
  SamplerPosition pos;
  std::unique_ptr<Block> current;

  // Prefetch: the worker builds block `want` while `ready` is empty; `gen` invalidates work
  // started before a seek.
  std::mutex mu;
  std::condition_variable cv;
  bool stop = false;
  uint64_t gen = 0, want = 0;
  std::optional<Built> ready;
  std::thread worker;

  ~Impl() {
    {
      std::lock_guard<std::mutex> lk(mu);
      stop = true;
    }
    cv.notify_all();
    if (worker.joinable()) worker.join();
  }

  // The windows of block b: a pure function of (seed, b) and the index.
  std::vector<Plan> plan_block(uint64_t b) const {
    Rng rng(splitmix64(splitmix64(opt.seed) ^ b));
    std::vector<Plan> plan;
    plan.reserve(block_windows);
    const double total_w = weight_cum.back();
    for (int slot = 0; slot < opt.block_episodes; ++slot) {
      double u = rng.uniform() * total_w;
      int s = static_cast<int>(std::upper_bound(weight_cum.begin(), weight_cum.end(), u) - weight_cum.begin());
      s = std::min(s, static_cast<int>(subs.size()) - 1);
      while (stats[s].weight <= 0) --s;  // only at u rounding onto the very end
      const Subset& sub = subs[s];
      uint64_t r = uniform_below(rng, sub.train_cum.back());
      size_t i = std::upper_bound(sub.train_cum.begin(), sub.train_cum.end(), r) - sub.train_cum.begin();
      uint64_t k = sub.train[i];
      const uint64_t T = sub.steps[k];
      for (int w = 0; w < opt.windows_per_episode; ++w) {
        Plan p;
        p.s = s;
        p.k = k;
        p.start = static_cast<int64_t>(uniform_below(rng, T));
        p.view = static_cast<int>(uniform_below(rng, sub.views.size()));
        if (opt.image_shift > 0) p.shift_seed = rng.next_u64() | 1;
        plan.push_back(p);
      }
    }
    for (size_t i = plan.size(); i > 1; --i) std::swap(plan[i - 1], plan[uniform_below(rng, i)]);
    return plan;
  }

  // Reads the planned episodes (each once) and cuts the windows out of them.
  Status materialize(const std::vector<Plan>& plan, Block* out) const {
    const int n = static_cast<int>(plan.size());
    out->n = n;
    out->actions.assign(size_t(n) * h * kA, 0.f);
    out->mask.assign(size_t(n) * h * kA, 0.f);
    out->img.assign(size_t(n) * V * F, 0.f);
    out->state.assign(size_t(n) * S, 0.f);
    out->lang.assign(size_t(n) * E, 0.f);
    out->subset.assign(n, 0);
    out->episode.assign(n, 0);
    out->start.assign(n, 0);
    out->instruction.assign(n, std::string());
    out->skill.assign(n, std::string());
    std::vector<int> order(n);
    for (int i = 0; i < n; ++i) order[i] = i;
    std::sort(order.begin(), order.end(), [&](int a, int b) {
      return std::tie(plan[a].s, plan[a].k) < std::tie(plan[b].s, plan[b].k);
    });
    shards::Episode e;
    std::vector<const shards::EpisodeView*> views;
    for (size_t i = 0; i < order.size();) {
      const Plan& first = plan[order[i]];
      const Subset& sub = subs[first.s];
      ROLD_RETURN_IF_ERROR(prepare_episode(sub, first.k, &e, &views));
      for (; i < order.size() && plan[order[i]].s == first.s && plan[order[i]].k == first.k; ++i)
        ROLD_RETURN_IF_ERROR(cut_window(sub, e, views, plan[order[i]], order[i], out));
    }
    return {};
  }

  // Reads episode k of sub, normalizes its actions in place and finds its candidate views.
  Status prepare_episode(const Subset& sub, uint64_t k, shards::Episode* e,
                         std::vector<const shards::EpisodeView*>* views) const {
    ROLD_RETURN_IF_ERROR(sets[sub.set]->read_episode(sub.name, k, e));
    const std::string where = "subset '" + sub.name + "' episode " + std::to_string(k) + ": ";
    if (e->num_steps != static_cast<int64_t>(sub.steps[k]) || e->action_dim != kA)
      return data_error(where + "steps or action dimension differ from the index and schema");
    if (S > 0 && e->state_dim != S) return data_error(where + "state dimension differs from the schema");
    if (sub.E > 0 && e->language_embedding_dim != sub.E)
      return data_error(where + "language embedding dimension differs from the schema");
    sub.norm.apply(e->action.data(), e->action_mask.data(), e->num_steps);
    views->clear();
    for (const std::string& name : sub.views) {
      const shards::EpisodeView* found = nullptr;
      for (const auto& v : e->views)
        if (v.name == name) found = &v;
      if (!found || found->feature_dim != F)
        return data_error(where + "view '" + name + "' has no features of dimension " + std::to_string(F));
      views->push_back(found);
    }
    return {};
  }

  Status cut_window(const Subset& sub, const shards::Episode& e, const std::vector<const shards::EpisodeView*>& views,
                    const Plan& p, int row, Block* out) const {
    const int s = p.s;
    const uint64_t k = p.k;
    const int64_t start = p.start, T = e.num_steps;
    float* act = out->actions.data() + size_t(row) * h * kA;
    float* msk = out->mask.data() + size_t(row) * h * kA;
    for (int j = 0; j < h; ++j) {
      const int64_t t = std::min<int64_t>(start + j, T - 1);
      const bool real_step = start + j < T;
      for (int d = 0; d < kA; ++d) {
        act[j * kA + d] = e.action[t * kA + d];
        msk[j * kA + d] = real_step && e.action_mask[t * kA + d] ? 1.f : 0.f;
      }
    }
    float* img = out->img.data() + size_t(row) * V * F;
    for (int v = 0; v < V; ++v) {  // V == 1: the drawn view; else every view in order
      const shards::EpisodeView& ev = *views[V == 1 ? p.view : v];
      if (p.shift_seed != 0) {
        ROLD_RETURN_IF_ERROR(shifted_feature(sub, k, ev, start, splitmix64(p.shift_seed + v), img + size_t(v) * F));
        continue;
      }
      const uint16_t* feat = ev.feature.data() + size_t(start) * F;
      for (int f = 0; f < F; ++f) img[size_t(v) * F + f] = shards::half_to_float(feat[f]);
    }
    if (S > 0) std::memcpy(&out->state[size_t(row) * S], &e.state[size_t(start) * S], sizeof(float) * S);
    if (sub.E > 0)
      std::memcpy(&out->lang[size_t(row) * E], &e.language_embedding[size_t(start) * E], sizeof(float) * E);
    out->subset[row] = s;
    out->episode[row] = k;
    out->start[row] = start;
    if (!e.language_instruction.empty())
      out->instruction[row] = e.language_instruction[std::min<size_t>(size_t(start), e.language_instruction.size() - 1)];
    out->skill[row] = e.skill;
    return {};
  }

  // The feature of step t's stored JPEG of view ev moved by the shift that r draws.
  Status shifted_feature(const Subset& sub, uint64_t k, const shards::EpisodeView& ev, int64_t t, uint64_t r,
                         float* out) const {
    const uint64_t n = 2 * static_cast<uint64_t>(opt.image_shift) + 1;
    const int dx = static_cast<int>(r % n) - opt.image_shift, dy = static_cast<int>((r >> 32) % n) - opt.image_shift;
    auto error = [&](const std::string& what) {
      return data_error("subset '" + sub.name + "' episode " + std::to_string(k) + " view '" + ev.name + "' step " +
                        std::to_string(t) + ": " + what)
          .at_key(shards::keys::view_jpeg(ev.name));
    };
    if (static_cast<size_t>(t) >= ev.jpeg.size()) return error("no stored JPEG to shift (data.image_shift)");
    normalize::ObservationTransform& tr = *sub.shift_transform;
    std::lock_guard<std::mutex> lk(shift_mu);  // one transform per subset, not thread-safe
    normalize::SourceImage src;
    src.bytes = ev.jpeg[static_cast<size_t>(t)];
    src.format = "jpeg";
    if (Status st = tr.load_image(src); !st.ok()) return error(st.message());
    if (dx != 0 || dy != 0) tr.shift(dx, dy);
    return tr.feature(out);
  }

  Built build(uint64_t b) const {
    Built r;
    r.index = b;
    r.block = std::make_unique<Block>();
    r.block->index = b;
    r.status = materialize(plan_block(b), r.block.get());
    if (!r.status.ok()) r.block.reset();
    return r;
  }

  void worker_loop() {
    std::unique_lock<std::mutex> lk(mu);
    for (;;) {
      cv.wait(lk, [&] { return stop || !ready.has_value(); });
      if (stop) return;
      const uint64_t b = want, g = gen;
      lk.unlock();
      Built built = build(b);
      lk.lock();
      if (g != gen) continue;  // a seek came in meanwhile
      ready = std::move(built);
      want = b + 1;
      cv.notify_all();
    }
  }

  // Caller holds mu: forget prefetched work, build block b next.
  void restart_locked(uint64_t b) {
    ++gen;
    ready.reset();
    want = b;
    cv.notify_all();
  }

  // Makes `current` block b (from the worker), or returns the error building it gave.
  Status acquire(uint64_t b) {
    if (current && current->index == b) return {};
    current.reset();
    std::unique_lock<std::mutex> lk(mu);
    for (;;) {
      if (ready.has_value()) {
        if (ready->index == b) {
          Built got = std::move(*ready);
          ready.reset();
          cv.notify_all();
          if (!got.status.ok()) return got.status;
          current = std::move(got.block);
          return {};
        }
        restart_locked(b);
      } else if (want != b) {
        restart_locked(b);
      }
      cv.wait(lk, [&] { return ready.has_value(); });
    }
  }

  Status next(int B, Batch* out) {
    if (B <= 0) return invalid_argument("next: batch size must be positive, got " + std::to_string(B));
    prepare_batch(B, out);
    SamplerPosition p = pos;
    for (int i = 0; i < B; ++i) {
      ROLD_RETURN_IF_ERROR(acquire(p.block));  // pos stays where it was
      copy_row(*current, static_cast<int>(p.offset), i, out);
      if (++p.offset == block_windows) {
        ++p.block;
        p.offset = 0;
      }
    }
    pos = p;
    return {};
  }

  void prepare_batch(int B, Batch* out) const {
    out->B = B;
    out->h = h;
    out->A = kA;
    out->F = F;
    out->V = V;
    out->T = E;
    out->S = S;
    out->actions.resize(size_t(B) * h * kA);
    out->mask.resize(size_t(B) * h * kA);
    out->img.resize(size_t(B) * V * F);
    out->state.resize(size_t(B) * S);
    out->lang.resize(size_t(B) * E);
    out->subset.resize(B);
    out->episode.resize(B);
    out->start.resize(B);
    out->instruction.resize(B);
    out->skill.resize(B);
  }

  void copy_row(const Block& blk, int from, int to, Batch* out) const {
    const size_t w = size_t(h) * kA;
    std::memcpy(&out->actions[to * w], &blk.actions[from * w], sizeof(float) * w);
    std::memcpy(&out->mask[to * w], &blk.mask[from * w], sizeof(float) * w);
    std::memcpy(&out->img[size_t(to) * V * F], &blk.img[size_t(from) * V * F], sizeof(float) * V * F);
    if (S > 0) std::memcpy(&out->state[size_t(to) * S], &blk.state[size_t(from) * S], sizeof(float) * S);
    if (E > 0) std::memcpy(&out->lang[size_t(to) * E], &blk.lang[size_t(from) * E], sizeof(float) * E);
    out->subset[to] = blk.subset[from];
    out->episode[to] = blk.episode[from];
    out->start[to] = blk.start[from];
    out->instruction[to] = blk.instruction[from];
    out->skill[to] = blk.skill[from];
  }

  Status seek(const SamplerPosition& p) {
    if (p.offset >= block_windows)
      return invalid_argument("seek: offset " + std::to_string(p.offset) + " is past a block of " +
                              std::to_string(block_windows) + " windows");
    current.reset();
    {
      std::lock_guard<std::mutex> lk(mu);
      restart_locked(p.block);
    }
    pos = p;
    return {};
  }

  // The view of a window that is not drawn at random (validation, episode_windows).
  static int hashed_view(const Subset& sub, uint64_t k, int64_t start) {
    return static_cast<int>(splitmix64(sub.hash ^ splitmix64(k) ^ static_cast<uint64_t>(start)) % sub.views.size());
  }

  Status episode_windows(int s, uint64_t k, Batch* out) const {
    if (s < 0 || s >= static_cast<int>(subs.size()))
      return invalid_argument("episode_windows: subset index " + std::to_string(s) + " out of range");
    const Subset& sub = subs[s];
    if (k >= sub.steps.size())
      return not_found("subset '" + sub.name + "' has no episode " + std::to_string(k) + " (" +
                       std::to_string(sub.steps.size()) + " episodes)");
    std::vector<Plan> plan(sub.steps[k]);
    for (size_t t = 0; t < plan.size(); ++t) {
      plan[t].s = s;
      plan[t].k = k;
      plan[t].start = static_cast<int64_t>(t);
      plan[t].view = hashed_view(sub, k, plan[t].start);
    }
    Block blk;
    ROLD_RETURN_IF_ERROR(materialize(plan, &blk));
    prepare_batch(blk.n, out);
    for (int i = 0; i < blk.n; ++i) copy_row(blk, i, i, out);
    return {};
  }

  Result<std::vector<Batch>> validation(int B, int max_windows) const {
    if (B <= 0 || max_windows <= 0)
      return invalid_argument("validation: batch size and max_windows must be positive");
    // Every validation step in a row (subset order, then k); M evenly spaced positions on it.
    struct Ep {
      int s;
      uint64_t k, first;
    };
    std::vector<Ep> eps;
    uint64_t L = 0;
    for (size_t s = 0; s < subs.size(); ++s)
      for (uint64_t k : subs[s].val) {
        eps.push_back({static_cast<int>(s), k, L});
        L += subs[s].steps[k];
      }
    std::vector<Batch> out;
    if (L == 0) return out;
    const uint64_t M = std::min<uint64_t>(static_cast<uint64_t>(max_windows), L);
    std::vector<Plan> plan;
    plan.reserve(M);
    size_t e = 0;
    for (uint64_t i = 0; i < M; ++i) {
      const uint64_t p = static_cast<uint64_t>((static_cast<double>(i) + 0.5) * static_cast<double>(L) /
                                               static_cast<double>(M));
      while (e + 1 < eps.size() && eps[e + 1].first <= p) ++e;
      const Subset& sub = subs[eps[e].s];
      Plan w;
      w.s = eps[e].s;
      w.k = eps[e].k;
      w.start = static_cast<int64_t>(p - eps[e].first);
      w.view = hashed_view(sub, w.k, w.start);
      plan.push_back(w);
    }
    Block blk;
    ROLD_RETURN_IF_ERROR(materialize(plan, &blk));
    for (int first = 0; first < blk.n; first += B) {
      const int n = std::min(B, blk.n - first);
      Batch b;
      prepare_batch(n, &b);
      for (int i = 0; i < n; ++i) copy_row(blk, first + i, i, &b);
      out.push_back(std::move(b));
    }
    return out;
  }

  // ---- open ----
  Status load() {
    const WindowOptions& o = opt;
    if (o.horizon < 1) return invalid_argument("horizon must be at least 1");
    if (o.block_episodes < 1 || o.windows_per_episode < 1)
      return invalid_argument("block_episodes and windows_per_episode must be at least 1");
    if (!(o.val_fraction >= 0 && o.val_fraction <= 1)) return invalid_argument("val_fraction must be in [0, 1]");
    if (o.image_shift < 0)
      return invalid_argument("image_shift must be 0 (off) or a number of pixels, got " + std::to_string(o.image_shift))
          .at_key("data.image_shift");
    h = o.horizon;
    block_windows = static_cast<uint64_t>(o.block_episodes) * static_cast<uint64_t>(o.windows_per_episode);
    if (o.shards.empty()) return invalid_argument("no shard set to sample (data.shards is empty)");
    // Every root's subsets by name; a name in two roots is refused.
    std::map<std::string, std::pair<size_t, const shards::SubsetInfo*>> all;
    for (size_t r = 0; r < o.shards.size(); ++r) {
      ROLD_ASSIGN_OR_RETURN(std::shared_ptr<shards::ShardSet> set, shards::ShardSet::open(o.shards[r]));
      sets.push_back(set);
      for (const auto& [name, info] : set->manifest().subsets) {
        auto [it, fresh] = all.try_emplace(name, r, &info);
        if (!fresh)
          return invalid_argument("subset '" + name + "' is in two shard sets, " + o.shards[it->second.first] +
                                  " and " + o.shards[r] + ": merge them into one with rold merge, or give one of them")
              .at_key("data.shards");
      }
    }
    std::vector<std::string> names = o.subsets;
    if (names.empty())
      for (const auto& [name, where] : all) names.push_back(name);
    std::sort(names.begin(), names.end());
    names.erase(std::unique(names.begin(), names.end()), names.end());
    for (const auto& [name, w] : o.weights)
      if (!all.count(name)) return not_found("weights: unknown subset '" + name + "'");

    std::string f_from, e_from, s_from, V_from;  // the subset that set each dimension first
    for (const std::string& name : names) {
      auto it = all.find(name);
      if (it == all.end()) return not_found("subsets: unknown subset '" + name + "'");
      const shards::SubsetInfo& info = *it->second.second;
      auto sections = normalize::SubsetSections::from_json(info.sections);
      if (!sections.ok()) return subset_error(name, sections.status().message()).at_key(sections.status().key());
      if (sections->excluded()) {
        const normalize::FilterReport& fr = *sections->filter_report;
        skipped.push_back({{"name", name},
                           {"reason", "excluded by filter_report" + (fr.exclude_kind.empty() ? "" : " (" + fr.exclude_kind + ")") +
                                          (fr.reason.empty() ? "" : ": " + fr.reason)}});
        continue;
      }
      if (info.episodes == 0) {
        skipped.push_back({{"name", name}, {"reason", "no episodes"}});
        continue;
      }
      Subset sub;
      sub.name = name;
      sub.set = it->second.first;
      sub.hash = shards::fnv1a64(name);
      if (!sections->normalization)
        return subset_error(name, "no normalization section in the manifest").at_key("sections.normalization");
      sub.norm = sections->normalization->normalization;
      int sub_f = 0, sub_s = 0;
      for (const shards::KeySpec& ks : info.schema) {
        const int64_t dim = ks.shape.size() == 1 ? ks.shape[0] : 0;
        if (ks.key == shards::keys::kAction && dim != kA)
          return subset_error(name, "action dimension " + std::to_string(dim) + ", expected 7")
              .at_key(ks.key);
        if (ks.key == shards::keys::kLanguageEmbedding) sub.E = static_cast<int>(dim);
        if (ks.key == shards::keys::kState) sub_s = static_cast<int>(dim);
        std::string view = shards::keys::feature_key_view(ks.key);
        if (view.empty() || dim <= 0) continue;
        if (sub_f != 0 && dim != sub_f)
          return subset_error(name, "view '" + view + "' has feature dimension " + std::to_string(dim) +
                                        ", other views " + std::to_string(sub_f))
              .at_key(ks.key);
        sub_f = static_cast<int>(dim);
      }
      sub.views = shards::feature_views(info.schema);  // all_views: the image tokens' order
      if (sub.views.empty())
        return subset_error(name, "no view with features (steps/observation/<view>/feature)");
      if (o.image_shift > 0) ROLD_RETURN_IF_ERROR(open_shift_transform(name, *sections, info.schema, sub_f, &sub));
      if (o.all_views) {
        if (V_from.empty()) {
          V = static_cast<int>(sub.views.size());
          V_from = name;
        } else if (static_cast<int>(sub.views.size()) != V) {
          return subset_error(name, "all_views: " + std::to_string(sub.views.size()) + " views, subset '" + V_from +
                                        "' has " + std::to_string(V))
              .at_key("data.all_views");
        }
      }
      if (F == 0) {
        F = sub_f;
        f_from = name;
      } else if (sub_f != F) {
        return subset_error(name, "feature dimension " + std::to_string(sub_f) + " differs from " +
                                      std::to_string(F) + " of subset '" + f_from + "'");
      }
      if (sub.E > 0) {
        if (E == 0) {
          E = sub.E;
          e_from = name;
        } else if (sub.E != E) {
          return subset_error(name, "language embedding dimension " + std::to_string(sub.E) + " differs from " +
                                        std::to_string(E) + " of subset '" + e_from + "'")
              .at_key(std::string(shards::keys::kLanguageEmbedding));
        }
      }
      if (o.use_state) {
        if (sub_s <= 0)
          return subset_error(name, "use_state, but the subset has no state")
              .at_key(std::string(shards::keys::kState));
        if (S == 0) {
          S = sub_s;
          s_from = name;
        } else if (sub_s != S) {
          return subset_error(name, "state dimension " + std::to_string(sub_s) + " differs from " +
                                        std::to_string(S) + " of subset '" + s_from + "'")
              .at_key(std::string(shards::keys::kState));
        }
      }
      // Episode lengths from the indexes, and the split.
      for (size_t shard = 0; shard < info.shards.size(); ++shard) {
        ROLD_ASSIGN_OR_RETURN(const shards::ShardIndex* index, sets[sub.set]->index(name, shard));
        for (const auto& entry : index->entries) sub.steps.push_back(entry.num_steps);
      }
      SubsetStats st;
      st.name = name;
      uint64_t cum = 0;
      for (uint64_t k = 0; k < sub.steps.size(); ++k) {
        if (is_validation(sub.hash, k, o.val_fraction)) {
          sub.val.push_back(k);
          ++st.val_episodes;
          st.val_steps += sub.steps[k];
        } else {
          sub.train.push_back(k);
          cum += sub.steps[k];
          sub.train_cum.push_back(cum);
          ++st.train_episodes;
          st.train_steps += sub.steps[k];
        }
      }
      subs.push_back(std::move(sub));
      stats.push_back(st);
    }
    if (subs.empty()) return not_found("no subset left to sample in " + shard_roots_text(o.shards));

    // Weights: train steps, or configured (others 0); then normalized.
    for (const auto& [name, w] : o.weights) {
      if (!(w >= 0)) return invalid_argument("weights: subset '" + name + "' has a negative weight");
      bool used = false;
      for (const auto& st : stats) used |= st.name == name;
      if (!used && w > 0) return invalid_argument("weights: subset '" + name + "' is not sampled (skipped or not selected)");
    }
    double total = 0;
    for (auto& st : stats) {
      if (o.weights.empty()) {
        st.weight = static_cast<double>(st.train_steps);
      } else {
        auto it = o.weights.find(st.name);
        st.weight = it == o.weights.end() ? 0.0 : it->second;
        if (st.weight > 0 && st.train_steps == 0)
          return invalid_argument("weights: subset '" + st.name + "' has a weight but no train episodes");
      }
      total += st.weight;
    }
    if (!(total > 0)) return invalid_argument("no train episodes to sample (every weight is 0)");
    double cum = 0;
    for (auto& st : stats) {
      st.weight /= total;
      cum += st.weight;
      weight_cum.push_back(cum);
    }
    return {};
  }

  // The ingest's transform of subset `name` for data.image_shift, checked against its shards:
  // the JPEG of every view stored, the encoder's dimension the stored one's.
  Status open_shift_transform(const std::string& name, const normalize::SubsetSections& sections,
                              const shards::Schema& schema, int sub_f, Subset* sub) const {
    if (!sections.ingest) return subset_error(name, "data.image_shift: no ingest section in the manifest").at_key("data.image_shift");
    ROLD_ASSIGN_OR_RETURN(normalize::ObservationSettings settings, sections.ingest->observation());
    if (settings.image_encoder == "none")
      return subset_error(name, "data.image_shift: ingested without an image encoder").at_key("data.image_shift");
    if (2 * opt.image_shift >= settings.image_size)
      return subset_error(name, "data.image_shift " + std::to_string(opt.image_shift) + " is not below half the " +
                                    std::to_string(settings.image_size) + "-pixel stored image")
          .at_key("data.image_shift");
    for (const std::string& view : sub->views) {
      const std::string key = shards::keys::view_jpeg(view);
      bool stored = false;
      for (const shards::KeySpec& ks : schema) stored |= ks.key == key;
      if (!stored)
        return subset_error(name, "data.image_shift needs the stored JPEGs, and view '" + view +
                                      "' has none (ingested with keep_jpeg: false)")
            .at_key(key);
    }
    settings.text_encoder = "source";  // images only
    auto tr = normalize::ObservationTransform::create(settings);
    if (!tr.ok()) return subset_error(name, "data.image_shift: " + tr.status().message()).at_key("data.image_shift");
    if ((*tr)->feature_dim() != sub_f)
      return subset_error(name, "data.image_shift: image encoder " + settings.image_encoder + " gives " +
                                    std::to_string((*tr)->feature_dim()) + " values, the shards store " + std::to_string(sub_f))
          .at_key("data.image_shift");
    sub->shift_transform = std::move(*tr);
    return {};
  }

  json describe() const {
    json subsets = json::array();
    for (size_t s = 0; s < subs.size(); ++s) {
      const SubsetStats& st = stats[s];
      subsets.push_back({{"name", st.name},
                         {"train_episodes", st.train_episodes},
                         {"train_steps", st.train_steps},
                         {"val_episodes", st.val_episodes},
                         {"val_steps", st.val_steps},
                         {"weight", st.weight},
                         {"views", subs[s].views},
                         {"lang_dim", subs[s].E},
                         {"normalization", subs[s].norm.mode}});
    }
    json weights = json::object();
    for (const auto& [name, w] : opt.weights) weights[name] = w;
    json d = {{"shards", shard_roots_json(opt.shards)},
            {"horizon", h},
            {"action_dim", kA},
            {"feature_dim", F},
            {"lang_dim", E},
            {"state_dim", S},
            {"subsets", subsets},
            {"skipped", skipped},
            {"options",
             {{"subsets", opt.subsets},
              {"weights", opt.weights.empty() ? json("train_steps") : weights},
              {"val_fraction", opt.val_fraction},
              {"use_state", opt.use_state},
              {"all_views", opt.all_views},
              {"block_episodes", opt.block_episodes},
              {"windows_per_episode", opt.windows_per_episode},
              {"block_windows", block_windows},
              {"seed", opt.seed}}}};
    if (opt.image_shift > 0) d["options"]["image_shift"] = opt.image_shift;  // (absent: off, as before it existed)
    return d;
  }
};

Result<std::unique_ptr<WindowSampler>> WindowSampler::open(const WindowOptions& opt) {
  auto impl = std::make_unique<Impl>();
  impl->opt = opt;
  ROLD_RETURN_IF_ERROR(impl->load());
  Impl* p = impl.get();
  p->worker = std::thread([p] { p->worker_loop(); });
  return std::unique_ptr<WindowSampler>(new WindowSampler(std::move(impl)));
}

WindowSampler::WindowSampler(std::unique_ptr<Impl> impl) : impl_(std::move(impl)) {}
WindowSampler::~WindowSampler() = default;

int WindowSampler::horizon() const { return impl_->h; }
int WindowSampler::action_dim() const { return kA; }
int WindowSampler::feature_dim() const { return impl_->F; }
int WindowSampler::views_per_sample() const { return impl_->V; }
int WindowSampler::lang_dim() const { return impl_->E; }
int WindowSampler::state_dim() const { return impl_->S; }
const std::vector<SubsetStats>& WindowSampler::subsets() const { return impl_->stats; }
nlohmann::json WindowSampler::describe() const { return impl_->describe(); }
Status WindowSampler::next(int B, Batch* out) { return impl_->next(B, out); }
SamplerPosition WindowSampler::position() const { return impl_->pos; }
Status WindowSampler::seek(const SamplerPosition& p) { return impl_->seek(p); }
Status WindowSampler::episode_windows(int subset, uint64_t k, Batch* out) const {
  return impl_->episode_windows(subset, k, out);
}
Result<std::vector<Batch>> WindowSampler::validation(int B, int max_windows) const {
  return impl_->validation(B, max_windows);
}

}  // namespace rold::trainer
