#include "rold/shards/synthetic.h"

#include <cstring>

namespace rold::shards {
namespace {

// Exactly representable: (id mod 1000) * 1000 + t needs < 2^21 with 3 fraction bits.
float action_value(uint64_t id, int64_t t, int d) {
  return static_cast<float>((id % 1000) * 1000 + static_cast<uint64_t>(t % 1000)) + 0.125f * static_cast<float>(d);
}
float state_value(uint64_t id, int64_t t, int d) { return -action_value(id, t, d); }
float embedding_value(uint64_t id, int k) { return static_cast<float>(id % 100000) + 0.5f * static_cast<float>(k % 2); }
uint16_t feature_value(int view, int64_t t, int f) {
  return float_to_half(static_cast<float>(t % 256) + 0.25f * static_cast<float>(f % 4) + 256.0f * static_cast<float>(view % 4));
}
int real_dims(uint64_t id, int action_dim) { return 1 + static_cast<int>(id % static_cast<uint64_t>(action_dim)); }

std::string filler_image(uint64_t id, int view, int64_t t, int bytes) {
  std::string s = "ep" + std::to_string(id) + "/v" + std::to_string(view) + "/t" + std::to_string(t) + "/";
  size_t head = s.size();
  s.resize(std::max<size_t>(head, static_cast<size_t>(bytes)));
  for (size_t i = head; i < s.size(); ++i) s[i] = static_cast<char>((id * 31 + static_cast<uint64_t>(t) * 7 + i) & 0xFF);
  return s;
}

std::string instruction(uint64_t id, const std::string& subset) {
  static const char* kTasks[] = {"pick up the red block", "open the drawer", "push the button", "stack the cubes"};
  return std::string(kTasks[id % 4]) + " (episode " + std::to_string(id) + " of " + subset + ")";
}

Status mismatch(const std::string& key, const std::string& where) {
  return data_error("synthetic value differs at " + where).at_key(key);
}

}  // namespace

void make_synthetic_episode(uint64_t id, const SyntheticOptions& o, Episode* e) {
  const int64_t span = std::max(1, o.max_steps - o.min_steps + 1);
  const int64_t T = o.min_steps + static_cast<int64_t>((id * 7919) % static_cast<uint64_t>(span));
  e->subset = o.subset;
  e->source_file = "synthetic://" + o.subset + "/" + std::to_string(id / 100);
  e->source_episode_index = static_cast<int64_t>(id);
  e->embodiment = "synthetic_arm_" + std::to_string(id % 3);
  e->num_steps = T;
  e->action_dim = 7;
  e->action.resize(T * 7);
  e->action_mask.resize(T * 7);
  const int real = real_dims(id, 7);
  for (int64_t t = 0; t < T; ++t)
    for (int d = 0; d < 7; ++d) {
      e->action[t * 7 + d] = d < real ? action_value(id, t, d) : 0.0f;
      e->action_mask[t * 7 + d] = d < real ? 1 : 0;
    }
  e->state_dim = o.state_dim;
  e->state.resize(T * o.state_dim);
  for (int64_t t = 0; t < T; ++t)
    for (int d = 0; d < o.state_dim; ++d) e->state[t * o.state_dim + d] = state_value(id, t, d);
  e->reward.assign(T, 0.0f);
  e->reward[T - 1] = 1.0f;
  e->language_instruction.assign(T, instruction(id, o.subset));
  e->language_embedding_dim = o.language_embedding_dim;
  e->language_embedding.resize(T * o.language_embedding_dim);
  for (int64_t t = 0; t < T; ++t)
    for (int k = 0; k < o.language_embedding_dim; ++k) e->language_embedding[t * o.language_embedding_dim + k] = embedding_value(id, k);
  e->views.resize(o.views);
  for (int v = 0; v < o.views; ++v) {
    EpisodeView& view = e->views[v];
    view.name = v == 0 ? "image" : "wrist_image" + (v == 1 ? std::string() : std::to_string(v));
    view.jpeg.resize(o.images ? T : 0);
    for (int64_t t = 0; o.images && t < T; ++t)
      view.jpeg[t] = o.image_encoder ? o.image_encoder(id, v, t) : filler_image(id, v, t, o.image_bytes);
    view.feature_dim = o.feature_dim;
    view.feature.resize(T * o.feature_dim);
    for (int64_t t = 0; t < T; ++t)
      for (int f = 0; f < o.feature_dim; ++f) view.feature[t * o.feature_dim + f] = feature_value(v, t, f);
  }
}

Status check_synthetic_episode(const Episode& e, const SyntheticOptions& o) {
  if (e.source_episode_index < 0) return mismatch(std::string(keys::kSourceEpisodeIndex), "episode metadata");
  Episode want;
  make_synthetic_episode(static_cast<uint64_t>(e.source_episode_index), o, &want);
  auto step_dim = [](size_t i, int dim) {
    return "step " + std::to_string(i / std::max(dim, 1)) + ", dimension " + std::to_string(i % std::max(dim, 1));
  };
  if (e.subset != want.subset) return mismatch(std::string(keys::kSubset), "'" + e.subset + "'");
  if (e.source_file != want.source_file) return mismatch(std::string(keys::kSourceFile), "'" + e.source_file + "'");
  if (e.embodiment != want.embodiment) return mismatch(std::string(keys::kEmbodiment), "'" + e.embodiment + "'");
  if (e.num_steps != want.num_steps)
    return mismatch(std::string(keys::kNumSteps), std::to_string(e.num_steps) + " steps, expected " + std::to_string(want.num_steps));
  if (e.action_dim != want.action_dim) return mismatch(std::string(keys::kAction), "the action dimension");
  for (size_t i = 0; i < want.action.size(); ++i) {
    if (e.action[i] != want.action[i]) return mismatch(std::string(keys::kAction), step_dim(i, 7));
    if (e.action_mask[i] != want.action_mask[i]) return mismatch(std::string(keys::kActionMask), step_dim(i, 7));
  }
  if (e.state != want.state) return mismatch(std::string(keys::kState), "some step");
  if (e.reward != want.reward) return mismatch(std::string(keys::kReward), "some step");
  if (e.language_instruction != want.language_instruction) return mismatch(std::string(keys::kLanguageInstruction), "some step");
  if (e.language_embedding != want.language_embedding) return mismatch(std::string(keys::kLanguageEmbedding), "some step");
  if (e.views.size() != want.views.size()) return mismatch("steps/observation", "the number of views");
  for (size_t v = 0; v < want.views.size(); ++v) {
    const EpisodeView& a = e.views[v];
    const EpisodeView& b = want.views[v];
    if (a.name != b.name) return mismatch("steps/observation/" + a.name, "view " + std::to_string(v));
    for (size_t t = 0; t < b.jpeg.size(); ++t)
      if (t >= a.jpeg.size() || a.jpeg[t] != b.jpeg[t]) return mismatch(keys::view_jpeg(a.name), "step " + std::to_string(t));
    if (a.feature_dim != b.feature_dim || a.feature != b.feature) return mismatch(keys::view_feature(a.name), "some step");
  }
  return {};
}

}  // namespace rold::shards
