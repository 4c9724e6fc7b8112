// The windows rold diagnose (diagnose.cc) cuts from a subset's shards, and the model input
// rows built from them: as the window sampler cuts them (trainer/data.h), from one view or
// from every view side by side. Inside tools/eval and its white-box test only.
#pragma once

#include <cstdint>
#include <string>
#include <vector>

#include "rold/normalize/stats.h"
#include "rold/shards/status.h"
#include "rold/trainer/models.h"

namespace rold::eval {

// ---- the subset's episodes, as the window sampler reads them -------------------------------

struct StoredEpisode {
  uint64_t k = 0;
  bool validation = false;
  std::string source_file;
  int64_t source_index = 0;
  int T = 0;
  std::vector<float> raw;      // [T, 7] the stored unified actions
  std::vector<float> actions;  // [T, 7] normalized (Normalization::apply, as the sampler)
  std::vector<float> mask;     // [T, 7] 1 = real dimension
  std::vector<float> feature;  // [T, V, F] the views' frozen features, side by side per step
  std::vector<float> state;    // [T, S]
  std::vector<float> lang;     // [T, E], empty when the subset has no embedding
};

struct SubsetData {
  std::string name;
  std::vector<std::string> views;  // in the order of the model's image tokens
  std::string view;                // their names joined by '+': "agentview+eye_in_hand"
  normalize::Normalization norm;
  int V = 0, F = 0, S = 0, E = 0;       // F: per view
  std::vector<StoredEpisode> episodes;  // every episode k, in order
};

// Every episode of a subset of the shard set at root (the "robomimic_" prefix may be left
// out), split by is_validation_episode at val_fraction. view "" = the subset's canonical
// view, "all" = every view with stored features in the manifest schema's key order (the
// window sampler's all_views), else that view. Errors name the subset, episode and view.
Result<SubsetData> load_subset(const std::string& root, const std::string& subset, const std::string& view,
                               double val_fraction);

// ---- windows -----------------------------------------------------------------------------

struct WindowRef {
  int episode = 0;  // index into SubsetData::episodes
  int start = 0;
};

// Model input rows: [B, h, 7] actions and mask, [B, V, F] image features, [B, S], [B, T].
struct Rows {
  int B = 0, h = 0, img_values = 0, S = 0, T = 0;  // img_values: V * F
  std::vector<float> actions, mask, img, state, lang;
  Rows(int B_, const trainer::ModelConfig& c, const SubsetData& d);
  trainer::Inputs<float> inputs(int b0, int b1) const;
};

// Row b's actions: the episode's from `start`, past its end the last action with mask 0 (the
// window sampler's padding).
void put_actions(const StoredEpisode& e, int start, Rows& r, int b);
// Row b's observation: the stored one of step t (lang: zeros when the subset has none).
void put_obs(const SubsetData& d, const StoredEpisode& e, int t, Rows& r, int b);
// The rows of windows w.
Rows make_rows(const SubsetData& d, const trainer::ModelConfig& c, const std::vector<WindowRef>& w);

}  // namespace rold::eval
