#include "rold/shards/episode.h"

#include <algorithm>
#include <bit>
#include <cmath>
#include <cstring>
#include <limits>
#include <map>

namespace rold::shards {

namespace keys {
std::string view_jpeg(std::string_view view) {
  return "steps/observation/" + std::string(view) + "/jpeg";
}
std::string view_feature(std::string_view view) {
  return "steps/observation/" + std::string(view) + "/feature";
}
std::string feature_key_view(std::string_view key) {
  static constexpr std::string_view kPrefix = "steps/observation/", kSuffix = "/feature";
  if (key.size() <= kPrefix.size() + kSuffix.size() || key.substr(0, kPrefix.size()) != kPrefix ||
      key.substr(key.size() - kSuffix.size()) != kSuffix)
    return "";
  return std::string(key.substr(kPrefix.size(), key.size() - kPrefix.size() - kSuffix.size()));
}
}  // namespace keys

namespace {

bool valid_view_name(std::string_view s) {
  if (s.empty() || s == "state") return false;
  return std::all_of(s.begin(), s.end(), [](char c) {
    return (c >= 'a' && c <= 'z') || (c >= '0' && c <= '9') || c == '_';
  });
}

bool valid_subset_name(std::string_view s) {
  if (s.empty() || s == "." || s == "..") return false;
  return std::all_of(s.begin(), s.end(), [](char c) {
    return (c >= 'a' && c <= 'z') || (c >= 'A' && c <= 'Z') || (c >= '0' && c <= '9') ||
           c == '_' || c == '-' || c == '.';
  });
}

Status size_error(std::string_view key, size_t got, uint64_t want, const char* what) {
  return data_error("holds " + std::to_string(got) + " values, expected " + std::to_string(want) +
                    " (" + what + ")")
      .at_key(std::string(key));
}

constexpr std::string_view kObsPrefix = "steps/observation/";

}  // namespace

// ---- validation -----------------------------------------------------------------

Status Episode::validate() const {
  const uint64_t T = static_cast<uint64_t>(num_steps);
  if (!valid_subset_name(subset))
    return data_error("subset name '" + subset + "' must be non-empty [A-Za-z0-9_.-]")
        .at_key(std::string(keys::kSubset));
  if (num_steps < 1) return data_error("an episode needs at least one step").at_key(std::string(keys::kNumSteps));
  if (action_dim < 1) return data_error("action dimension must be >= 1").at_key(std::string(keys::kAction));
  if (action.size() != T * action_dim) return size_error(keys::kAction, action.size(), T * action_dim, "T x A");
  if (action_mask.size() != T * action_dim)
    return size_error(keys::kActionMask, action_mask.size(), T * action_dim, "T x A");
  if (state_dim < 0 || state.size() != T * state_dim)
    return size_error(keys::kState, state.size(), T * std::max(state_dim, 0), "T x S");
  if (!reward.empty() && reward.size() != T) return size_error(keys::kReward, reward.size(), T, "T");
  if (!language_instruction.empty() && language_instruction.size() != T)
    return size_error(keys::kLanguageInstruction, language_instruction.size(), T, "one per step");
  if (language_embedding_dim < 0 || language_embedding.size() != T * language_embedding_dim)
    return size_error(keys::kLanguageEmbedding, language_embedding.size(),
                      T * std::max(language_embedding_dim, 0), "T x E");
  for (size_t i = 0; i < views.size(); ++i) {
    const EpisodeView& v = views[i];
    if (!valid_view_name(v.name))
      return data_error("view name '" + v.name + "' must be [a-z0-9_]+ and not 'state'")
          .at_key(std::string(kObsPrefix) + v.name);
    for (size_t j = 0; j < i; ++j)
      if (views[j].name == v.name)
        return data_error("view appears twice").at_key(std::string(kObsPrefix) + v.name);
    if (!v.jpeg.empty() && v.jpeg.size() != T)
      return size_error(keys::view_jpeg(v.name), v.jpeg.size(), T, "one image per step");
    if (v.feature_dim < 0 || v.feature.size() != T * v.feature_dim)
      return size_error(keys::view_feature(v.name), v.feature.size(),
                        T * std::max(v.feature_dim, 0), "T x F");
    if (v.jpeg.empty() && v.feature_dim == 0)
      return data_error("view has neither images nor features").at_key(std::string(kObsPrefix) + v.name);
  }
  return {};
}

// ---- schema -----------------------------------------------------------------------

Schema episode_schema(const Episode& e) {
  Schema s;
  auto add = [&](std::string_view key, const char* dtype, FeatureKind kind,
                 std::vector<int64_t> shape, bool per_step) {
    s.push_back({std::string(key), dtype, kind, std::move(shape), per_step});
  };
  add(keys::kSubset, "string", FeatureKind::kBytes, {}, false);
  add(keys::kSourceFile, "string", FeatureKind::kBytes, {}, false);
  add(keys::kSourceEpisodeIndex, "int64", FeatureKind::kInt64, {}, false);
  add(keys::kEmbodiment, "string", FeatureKind::kBytes, {}, false);
  if (!e.skill.empty()) add(keys::kSkill, "string", FeatureKind::kBytes, {}, false);
  add(keys::kNumSteps, "int64", FeatureKind::kInt64, {}, false);
  add(keys::kIsFirst, "bool", FeatureKind::kInt64, {}, true);
  add(keys::kIsLast, "bool", FeatureKind::kInt64, {}, true);
  add(keys::kIsTerminal, "bool", FeatureKind::kInt64, {}, true);
  add(keys::kAction, "float32", FeatureKind::kFloat, {e.action_dim}, true);
  add(keys::kActionMask, "bool", FeatureKind::kInt64, {e.action_dim}, true);
  if (e.state_dim > 0) add(keys::kState, "float32", FeatureKind::kFloat, {e.state_dim}, true);
  if (!e.reward.empty()) add(keys::kReward, "float32", FeatureKind::kFloat, {}, true);
  if (!e.language_instruction.empty())
    add(keys::kLanguageInstruction, "string", FeatureKind::kBytes, {}, true);
  if (e.language_embedding_dim > 0)
    add(keys::kLanguageEmbedding, "float32", FeatureKind::kFloat, {e.language_embedding_dim}, true);
  for (const EpisodeView& v : e.views) {
    if (!v.jpeg.empty()) add(keys::view_jpeg(v.name), "jpeg", FeatureKind::kBytes, {}, true);
    if (v.feature_dim > 0)
      add(keys::view_feature(v.name), "float16", FeatureKind::kBytes, {v.feature_dim}, true);
  }
  std::sort(s.begin(), s.end(), [](const KeySpec& a, const KeySpec& b) { return a.key < b.key; });
  return s;
}

nlohmann::json schema_to_json(const Schema& s) {
  nlohmann::json keys = nlohmann::json::array();
  for (const KeySpec& k : s)
    keys.push_back({{"key", k.key}, {"dtype", k.dtype}, {"feature", feature_kind_name(k.kind)},
                    {"shape", k.shape}, {"per_step", k.per_step}});
  return keys;
}

Result<Schema> schema_from_json(const nlohmann::json& j) {
  if (!j.is_array()) return data_error("schema must be an array of keys");
  Schema s;
  for (const auto& k : j) {
    if (!k.is_object() || !k.contains("key") || !k["key"].is_string() || !k.contains("dtype") ||
        !k["dtype"].is_string() || !k.contains("feature") || !k.contains("shape") ||
        !k["shape"].is_array() || !k.contains("per_step") || !k["per_step"].is_boolean())
      return data_error("schema entry needs key, dtype, feature, shape and per_step: " + k.dump());
    KeySpec spec;
    spec.key = k["key"].get<std::string>();
    spec.dtype = k["dtype"].get<std::string>();
    std::string feature = k["feature"].is_string() ? k["feature"].get<std::string>() : "";
    if (feature == "bytes_list") spec.kind = FeatureKind::kBytes;
    else if (feature == "float_list") spec.kind = FeatureKind::kFloat;
    else if (feature == "int64_list") spec.kind = FeatureKind::kInt64;
    else return data_error("schema feature '" + feature + "' is not a tf.train.Feature list").at_key(spec.key);
    for (const auto& d : k["shape"]) {
      if (!d.is_number_integer() || d.get<int64_t>() < 0)
        return data_error("schema shape dimensions must be non-negative integers").at_key(spec.key);
      spec.shape.push_back(d.get<int64_t>());
    }
    spec.per_step = k["per_step"].get<bool>();
    s.push_back(std::move(spec));
  }
  std::sort(s.begin(), s.end(), [](const KeySpec& a, const KeySpec& b) { return a.key < b.key; });
  return s;
}

std::string schema_difference(const Schema& a, const Schema& b) {
  auto shape_str = [](const std::vector<int64_t>& v) {
    std::string s = "[";
    for (size_t i = 0; i < v.size(); ++i) s += (i ? "," : "") + std::to_string(v[i]);
    return s + "]";
  };
  size_t i = 0, j = 0;
  while (i < a.size() || j < b.size()) {
    if ((j == b.size() || (i < a.size() && a[i].key < b[j].key)) && a[i].key == keys::kSkill) {
      ++i;  // optional per episode
      continue;
    }
    if (j == b.size() || (i < a.size() && a[i].key < b[j].key)) return "key '" + a[i].key + "' is missing";
    if (i == a.size() || b[j].key < a[i].key) return "key '" + b[j].key + "' is not in the schema";
    if (a[i].dtype != b[j].dtype || a[i].kind != b[j].kind)
      return "key '" + a[i].key + "' is " + b[j].dtype + ", the schema says " + a[i].dtype;
    if (a[i].shape != b[j].shape)
      return "key '" + a[i].key + "' has shape " + shape_str(b[j].shape) + ", the schema says " +
             shape_str(a[i].shape);
    ++i;
    ++j;
  }
  return "";
}

void add_optional_keys(const Schema& b, Schema* a) {
  auto by_key = [](const KeySpec& x, std::string_view key) { return x.key < key; };
  auto in_b = std::lower_bound(b.begin(), b.end(), keys::kSkill, by_key);
  if (in_b == b.end() || in_b->key != keys::kSkill) return;
  auto at = std::lower_bound(a->begin(), a->end(), keys::kSkill, by_key);
  if (at == a->end() || at->key != keys::kSkill) a->insert(at, *in_b);
}

std::vector<std::string> feature_views(const Schema& s) {
  std::vector<std::string> views;
  for (const KeySpec& ks : s)
    if (std::string v = keys::feature_key_view(ks.key); !v.empty() && ks.shape.size() == 1 && ks.shape[0] > 0)
      views.push_back(std::move(v));
  return views;
}

// ---- encoding ------------------------------------------------------------------------

void EpisodeEncoder::encode(const Episode& e, std::string* out) {
  assert(e.validate().ok());
  const size_t T = static_cast<size_t>(e.num_steps);
  ExampleBuilder& b = builder_;
  b.clear();
  // Stable storage for everything the builder references.
  scalars_ = {e.source_episode_index, e.num_steps};
  strings_ = {e.subset, e.source_file, e.embodiment, e.skill};
  first_.assign(T, 0);
  first_[0] = 1;
  last_.assign(T, 0);
  last_[T - 1] = 1;
  mask_.assign(e.action_mask.begin(), e.action_mask.end());

  b.add_bytes(keys::kSubset, std::span(&strings_[0], 1));
  b.add_bytes(keys::kSourceFile, std::span(&strings_[1], 1));
  b.add_bytes(keys::kEmbodiment, std::span(&strings_[2], 1));
  if (!e.skill.empty()) b.add_bytes(keys::kSkill, std::span(&strings_[3], 1));
  b.add_int64s(keys::kSourceEpisodeIndex, std::span(&scalars_[0], 1));
  b.add_int64s(keys::kNumSteps, std::span(&scalars_[1], 1));
  b.add_int64s(keys::kIsFirst, first_);
  b.add_int64s(keys::kIsLast, last_);
  b.add_int64s(keys::kIsTerminal, last_);  // demonstrations end in a terminal step
  b.add_floats(keys::kAction, e.action);
  b.add_int64s(keys::kActionMask, mask_);
  if (e.state_dim > 0) b.add_floats(keys::kState, e.state);
  if (!e.reward.empty()) b.add_floats(keys::kReward, e.reward);
  if (!e.language_instruction.empty()) b.add_bytes(keys::kLanguageInstruction, e.language_instruction);
  if (e.language_embedding_dim > 0) b.add_floats(keys::kLanguageEmbedding, e.language_embedding);

  // View keys are built here; keep them alive in a per-call vector of strings.
  view_keys_.clear();
  view_keys_.reserve(2 * e.views.size());
  blobs_.clear();
  for (const EpisodeView& v : e.views)
    if (v.feature_dim > 0) blobs_.reserve(blobs_.size() + T);
  size_t blob_begin = 0;
  for (const EpisodeView& v : e.views) {
    if (!v.jpeg.empty()) {
      view_keys_.push_back(keys::view_jpeg(v.name));
      b.add_bytes(view_keys_.back(), v.jpeg);
    }
    if (v.feature_dim > 0) {
      const char* base = reinterpret_cast<const char*>(v.feature.data());
      const size_t step_bytes = 2 * static_cast<size_t>(v.feature_dim);
      for (size_t t = 0; t < T; ++t) blobs_.emplace_back(base + t * step_bytes, step_bytes);
      view_keys_.push_back(keys::view_feature(v.name));
      b.add_bytes(view_keys_.back(), std::span(blobs_.data() + blob_begin, T));
      blob_begin += T;
    }
  }
  b.serialize(out);
}

// ---- decoding ------------------------------------------------------------------------

namespace {

Result<const FeatureView*> lookup(const ExampleView& ex, std::string_view key, FeatureKind kind,
                                  bool required) {
  const FeatureView* f = ex.find(key);
  if (f == nullptr) {
    if (required) return data_error("required key is missing").at_key(std::string(key));
    return static_cast<const FeatureView*>(nullptr);
  }
  if (f->kind != kind)
    return data_error(std::string("stored as ") + feature_kind_name(f->kind) + ", expected " +
                      feature_kind_name(kind))
        .at_key(std::string(key));
  return f;
}

Result<int64_t> one_int(const ExampleView& ex, std::string_view key) {
  ROLD_ASSIGN_OR_RETURN(const FeatureView* f, lookup(ex, key, FeatureKind::kInt64, true));
  if (f->count != 1) return size_error(key, f->count, 1, "one value per episode");
  return ex.int64s(*f)[0];
}

// A per-episode string; an absent optional key reads as "".
Status one_string(const ExampleView& ex, std::string_view key, std::string* out, bool required = true) {
  ROLD_ASSIGN_OR_RETURN(const FeatureView* f, lookup(ex, key, FeatureKind::kBytes, required));
  if (f == nullptr) {
    out->clear();
    return {};
  }
  if (f->count != 1) return size_error(key, f->count, 1, "one value per episode");
  out->assign(ex.bytes(*f)[0]);
  return {};
}

// A per-step float array: its length must be T times a whole dimension.
Status step_floats(const ExampleView& ex, std::string_view key, uint64_t T, bool required,
                   std::vector<float>* out, int* dim) {
  ROLD_ASSIGN_OR_RETURN(const FeatureView* f, lookup(ex, key, FeatureKind::kFloat, required));
  if (f == nullptr) {
    out->clear();
    if (dim) *dim = 0;
    return {};
  }
  if (f->count % T != 0 || (dim == nullptr && f->count != T))
    return data_error("holds " + std::to_string(f->count) + " values, not a multiple of the " +
                      std::to_string(T) + " steps")
        .at_key(std::string(key));
  auto v = ex.floats(*f);
  out->assign(v.begin(), v.end());
  if (dim) *dim = static_cast<int>(f->count / T);
  return {};
}

Status step_flags(const ExampleView& ex, std::string_view key, uint64_t T) {
  ROLD_ASSIGN_OR_RETURN(const FeatureView* f, lookup(ex, key, FeatureKind::kInt64, true));
  if (f->count != T) return size_error(key, f->count, T, "one per step");
  return {};
}

}  // namespace

Status decode_episode_skill(const ExampleView& ex, std::string* skill) {
  return one_string(ex, keys::kSkill, skill, /*required=*/false);
}

Status decode_episode(const ExampleView& ex, Episode* e) {
  ROLD_RETURN_IF_ERROR(one_string(ex, keys::kSubset, &e->subset));
  ROLD_RETURN_IF_ERROR(one_string(ex, keys::kSourceFile, &e->source_file));
  ROLD_RETURN_IF_ERROR(one_string(ex, keys::kEmbodiment, &e->embodiment));
  ROLD_RETURN_IF_ERROR(decode_episode_skill(ex, &e->skill));
  ROLD_ASSIGN_OR_RETURN(e->source_episode_index, one_int(ex, keys::kSourceEpisodeIndex));
  ROLD_ASSIGN_OR_RETURN(e->num_steps, one_int(ex, keys::kNumSteps));
  if (e->num_steps < 1 || e->num_steps > (int64_t{1} << 32))
    return data_error("episode length " + std::to_string(e->num_steps) + " is not in [1, 2^32]")
        .at_key(std::string(keys::kNumSteps));
  const uint64_t T = static_cast<uint64_t>(e->num_steps);
  ROLD_RETURN_IF_ERROR(step_flags(ex, keys::kIsFirst, T));
  ROLD_RETURN_IF_ERROR(step_flags(ex, keys::kIsLast, T));
  ROLD_RETURN_IF_ERROR(step_flags(ex, keys::kIsTerminal, T));

  ROLD_RETURN_IF_ERROR(step_floats(ex, keys::kAction, T, true, &e->action, &e->action_dim));
  if (e->action_dim < 1) return data_error("action has no dimensions").at_key(std::string(keys::kAction));
  {
    ROLD_ASSIGN_OR_RETURN(const FeatureView* f, lookup(ex, keys::kActionMask, FeatureKind::kInt64, true));
    if (f->count != e->action.size())
      return size_error(keys::kActionMask, f->count, e->action.size(), "same shape as steps/action");
    auto m = ex.int64s(*f);
    e->action_mask.resize(m.size());
    for (size_t i = 0; i < m.size(); ++i) {
      if (m[i] != 0 && m[i] != 1)
        return data_error("value " + std::to_string(m[i]) + " at " + std::to_string(i) + " is not 0 or 1")
            .at_key(std::string(keys::kActionMask));
      e->action_mask[i] = static_cast<uint8_t>(m[i]);
    }
  }
  ROLD_RETURN_IF_ERROR(step_floats(ex, keys::kState, T, false, &e->state, &e->state_dim));
  ROLD_RETURN_IF_ERROR(step_floats(ex, keys::kReward, T, false, &e->reward, nullptr));
  ROLD_RETURN_IF_ERROR(step_floats(ex, keys::kLanguageEmbedding, T, false, &e->language_embedding,
                                   &e->language_embedding_dim));
  {
    ROLD_ASSIGN_OR_RETURN(const FeatureView* f,
                          lookup(ex, keys::kLanguageInstruction, FeatureKind::kBytes, false));
    e->language_instruction.resize(f ? f->count : 0);
    if (f) {
      if (f->count != T) return size_error(keys::kLanguageInstruction, f->count, T, "one per step");
      auto v = ex.bytes(*f);
      for (size_t t = 0; t < T; ++t) e->language_instruction[t].assign(v[t]);
    }
  }

  // Views: every steps/observation/<view>/{jpeg,feature}. Keys are sorted, so the two keys
  // of a view are adjacent and views come out in name order.
  size_t nviews = 0;
  for (const FeatureView& f : ex.features()) {
    if (!f.key.starts_with(kObsPrefix)) continue;
    std::string_view rest = f.key.substr(kObsPrefix.size());
    size_t slash = rest.find('/');
    if (slash == std::string_view::npos) continue;  // steps/observation/state
    std::string_view name = rest.substr(0, slash), leaf = rest.substr(slash + 1);
    if (leaf != "jpeg" && leaf != "feature") continue;
    std::string key(f.key);
    if (f.kind != FeatureKind::kBytes)
      return data_error(std::string("stored as ") + feature_kind_name(f.kind) + ", expected bytes_list").at_key(key);
    if (f.count != T) return size_error(key, f.count, T, "one per step");
    if (nviews == 0 || e->views[nviews - 1].name != name) {
      if (e->views.size() <= nviews) e->views.emplace_back();
      EpisodeView& v = e->views[nviews++];
      v.name.assign(name);
      v.jpeg.clear();
      v.feature.clear();
      v.feature_dim = 0;
    }
    EpisodeView& v = e->views[nviews - 1];
    auto values = ex.bytes(f);
    if (leaf == "jpeg") {
      v.jpeg.resize(T);
      for (size_t t = 0; t < T; ++t) v.jpeg[t].assign(values[t]);
    } else {
      size_t bytes = values[0].size();
      if (bytes == 0 || bytes % 2 != 0)
        return data_error("feature blob of " + std::to_string(bytes) + " bytes is not float16 values").at_key(key);
      v.feature_dim = static_cast<int>(bytes / 2);
      v.feature.resize(T * v.feature_dim);
      char* dst = reinterpret_cast<char*>(v.feature.data());
      for (size_t t = 0; t < T; ++t) {
        if (values[t].size() != bytes)
          return data_error("step " + std::to_string(t) + " has " + std::to_string(values[t].size()) +
                            " feature bytes, step 0 has " + std::to_string(bytes))
              .at_key(key);
        std::memcpy(dst + t * bytes, values[t].data(), bytes);
      }
    }
  }
  e->views.resize(nviews);
  return e->validate();
}

// ---- description ---------------------------------------------------------------------

namespace {

template <typename T>
nlohmann::json summarize(const char* dtype, std::vector<int64_t> shape, std::span<const T> v,
                         int preview) {
  nlohmann::json j = {{"dtype", dtype}, {"shape", shape}};
  if (v.empty()) return j;
  double lo = std::numeric_limits<double>::infinity(), hi = -lo, sum = 0;
  size_t nonfinite = 0;
  for (T x : v) {
    double d = static_cast<double>(x);
    if (!std::isfinite(d)) {
      ++nonfinite;
      continue;
    }
    lo = std::min(lo, d);
    hi = std::max(hi, d);
    sum += d;
  }
  if (nonfinite < v.size()) {
    j["min"] = lo;
    j["max"] = hi;
    j["mean"] = sum / static_cast<double>(v.size() - nonfinite);
  }
  if (nonfinite) j["nonfinite"] = nonfinite;
  std::vector<double> head;
  for (size_t i = 0; i < v.size() && i < static_cast<size_t>(preview); ++i) head.push_back(static_cast<double>(v[i]));
  j["first"] = head;
  return j;
}

}  // namespace

nlohmann::json describe_episode(const Episode& e, int preview) {
  const int64_t T = e.num_steps;
  nlohmann::json j;
  j["episode_metadata"] = {{"subset", e.subset},
                           {"source_file", e.source_file},
                           {"source_episode_index", e.source_episode_index},
                           {"embodiment", e.embodiment},
                           {"num_steps", T}};
  if (!e.skill.empty()) j["episode_metadata"]["skill"] = e.skill;
  nlohmann::json steps;
  steps["action"] = summarize<float>("float32", {T, e.action_dim}, e.action, preview);
  steps["action_mask"] = summarize<uint8_t>("bool", {T, e.action_dim}, e.action_mask, preview);
  if (e.state_dim > 0) steps["observation/state"] = summarize<float>("float32", {T, e.state_dim}, e.state, preview);
  if (!e.reward.empty()) steps["reward"] = summarize<float>("float32", {T}, e.reward, preview);
  if (!e.language_instruction.empty()) {
    std::map<std::string, int> distinct;
    for (const auto& s : e.language_instruction) ++distinct[s];
    nlohmann::json texts = nlohmann::json::array();
    for (const auto& [text, n] : distinct) texts.push_back({{"text", text}, {"steps", n}});
    steps["language_instruction"] = texts;
  }
  if (e.language_embedding_dim > 0)
    steps["language_embedding"] =
        summarize<float>("float32", {T, e.language_embedding_dim}, e.language_embedding, preview);
  for (const EpisodeView& v : e.views) {
    if (!v.jpeg.empty()) {
      size_t lo = SIZE_MAX, hi = 0, total = 0;
      for (const auto& img : v.jpeg) {
        lo = std::min(lo, img.size());
        hi = std::max(hi, img.size());
        total += img.size();
      }
      steps["observation/" + v.name + "/jpeg"] = {
          {"dtype", "jpeg"}, {"count", v.jpeg.size()}, {"bytes_min", lo}, {"bytes_max", hi}, {"bytes_total", total}};
    }
    if (v.feature_dim > 0) {
      std::vector<float> f(v.feature.size());
      for (size_t i = 0; i < f.size(); ++i) f[i] = half_to_float(v.feature[i]);
      steps["observation/" + v.name + "/feature"] = summarize<float>("float16", {T, v.feature_dim}, f, preview);
    }
  }
  j["steps"] = steps;
  return j;
}

// ---- float16 ---------------------------------------------------------------------------

uint16_t float_to_half(float f) {
  uint32_t x = std::bit_cast<uint32_t>(f);
  uint32_t sign = (x >> 16) & 0x8000u;
  uint32_t exp = (x >> 23) & 0xFFu;
  uint32_t mant = x & 0x7FFFFFu;
  if (exp == 0xFF) return static_cast<uint16_t>(sign | 0x7C00u | (mant ? 0x200u : 0u));  // inf/nan
  int e = static_cast<int>(exp) - 127 + 15;
  if (e >= 0x1F) return static_cast<uint16_t>(sign | 0x7C00u);  // overflow -> inf
  if (e <= 0) {                                                  // subnormal or zero
    if (e < -10) return static_cast<uint16_t>(sign);
    mant |= 0x800000u;
    uint32_t shift = static_cast<uint32_t>(14 - e);
    uint32_t half = mant >> shift;
    uint32_t rem = mant & ((1u << shift) - 1), mid = 1u << (shift - 1);
    if (rem > mid || (rem == mid && (half & 1u))) ++half;
    return static_cast<uint16_t>(sign | half);
  }
  uint32_t half = (static_cast<uint32_t>(e) << 10) | (mant >> 13);
  uint32_t rem = mant & 0x1FFFu;
  if (rem > 0x1000u || (rem == 0x1000u && (half & 1u))) ++half;  // may carry into inf: correct
  return static_cast<uint16_t>(sign | half);
}

float half_to_float(uint16_t h) {
  uint32_t sign = static_cast<uint32_t>(h & 0x8000u) << 16;
  uint32_t exp = (h >> 10) & 0x1Fu;
  uint32_t mant = h & 0x3FFu;
  uint32_t x;
  if (exp == 0) {
    if (mant == 0) {
      x = sign;
    } else {  // subnormal: normalize
      int e = -1;
      do {
        mant <<= 1;
        ++e;
      } while ((mant & 0x400u) == 0);
      x = sign | (static_cast<uint32_t>(127 - 15 - e) << 23) | ((mant & 0x3FFu) << 13);
    }
  } else if (exp == 0x1F) {
    x = sign | 0x7F800000u | (mant << 13);
  } else {
    x = sign | ((exp - 15 + 127) << 23) | (mant << 13);
  }
  return std::bit_cast<float>(x);
}

}  // namespace rold::shards
