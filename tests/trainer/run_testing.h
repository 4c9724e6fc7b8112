// Small shard sets for the training tests: smooth 7-D action trajectories (6 continuous
// dimensions and a +-1 gripper), feature views (one by default), instruction embeddings, optional state,
// and the normalization section ingest would write.
#pragma once

#include <cmath>
#include <fstream>
#include <string>
#include <vector>

#include "rold/normalize/stats.h"
#include "rold/shards/writer.h"
#include "rold/trainer/run.h"

namespace rold::trainer::testing_support {

struct SubsetSpec {
  std::string name;
  int episodes = 4;
  int steps = 20;
  std::string skill;  // non-empty: episode k's skill is "<skill>_<k % 3>"
  int views = 1;      // camera views: "image", then "image2", "image3", ... (view v's feature shifted by v)
};

inline Status write_window_set(const std::string& root, const std::vector<SubsetSpec>& subsets, int F, int E, int S,
                               bool downstream = false) {
  ROLD_ASSIGN_OR_RETURN(auto writer, shards::ShardSetWriter::create(root));
  for (size_t si = 0; si < subsets.size(); ++si) {
    const auto& spec = subsets[si];
    normalize::ActionStats stats;
    for (int k = 0; k < spec.episodes; ++k) {
      shards::Episode e;
      e.subset = spec.name;
      e.source_file = spec.name + ".tfrecord";
      e.source_episode_index = k;
      e.embodiment = "test_arm";
      if (!spec.skill.empty()) e.skill = spec.skill + "_" + std::to_string(k % 3);
      const int T = spec.steps + (k % 3);
      e.num_steps = T;
      e.action.resize(size_t(T) * 7);
      e.action_mask.assign(size_t(T) * 7, 1);
      const double phase = 0.7 * k + 1.3 * double(si);
      for (int t = 0; t < T; ++t) {
        for (int d = 0; d < 6; ++d) e.action[t * 7 + d] = float(0.05 * std::sin(0.25 * t + phase + d));
        e.action[t * 7 + 6] = (t / 6 + k) % 2 ? 1.f : -1.f;
      }
      for (int view = 0; view < spec.views; ++view) {
        shards::EpisodeView v;
        v.name = view == 0 ? "image" : "image" + std::to_string(view + 1);
        v.feature_dim = F;
        v.feature.resize(size_t(T) * F);
        for (int t = 0; t < T; ++t)
          for (int f = 0; f < F; ++f)
            v.feature[size_t(t) * F + f] = shards::float_to_half(float(std::cos(0.2 * t + 0.5 * f + phase) + view));
        e.views.push_back(std::move(v));
      }
      if (E > 0) {
        e.language_instruction.assign(T, "task " + std::to_string(k % 2));
        e.language_embedding_dim = E;
        e.language_embedding.assign(size_t(T) * E, 0.f);
        for (int t = 0; t < T; ++t) e.language_embedding[size_t(t) * E + (k % 2)] = 1.f;
      }
      if (S > 0) {
        e.state_dim = S;
        e.state.resize(size_t(T) * S);
        for (int t = 0; t < T; ++t)
          for (int s = 0; s < S; ++s) e.state[size_t(t) * S + s] = float(std::sin(0.1 * t + s + phase));
      }
      stats.add(e.action.data(), e.action_mask.data(), T);
      ROLD_RETURN_IF_ERROR(writer->add(e));
    }
    normalize::NormalizationOptions no;
    no.downstream = downstream;
    nlohmann::json nj = normalize::compute_normalization(stats, no).to_json();
    writer->set_section(spec.name, "normalization", nj);
    writer->set_section(spec.name, "filter_report", {{"excluded", false}});
  }
  return writer->finish();
}

// A small model and a short schedule for the daemon's tests: a few hundred steps run in
// seconds.
inline RunConfig small_run(const std::string& run_dir, const std::string& shards, const std::string& stage = "ata") {
  RunConfig c;
  c.run_dir = run_dir;
  c.stage = stage;
  c.data.shards = {shards};
  c.data.horizon = 8;
  c.data.val_fraction = 0.2;
  c.data.block_episodes = 8;
  c.data.windows_per_episode = 4;
  c.model = {{"preset", "tiny"}, {"d", 32},         {"heads", 2}, {"enc_layers", 1}, {"cond_layers", 1},
             {"dec_layers", 1},  {"den_layers", 2}, {"dz", 8},    {"dropout", 0.0}};
  c.batch = 16;
  c.steps = 60;
  c.optim.peak_lr = 2e-3;
  c.optim.warmup = 10;
  c.log_every = 5;
  c.validate_every = 20;
  c.val_windows = 32;
  c.checkpoint_every = 20;
  c.checkpoint_minutes = 1e9;
  c.keep = 2;
  c.seed = 3;
  return c;
}

// The lines of a run's metrics.jsonl.
inline std::vector<nlohmann::json> metrics_of(const std::string& run_dir) {
  std::vector<nlohmann::json> out;
  std::ifstream in(run_dir + "/metrics.jsonl");
  std::string line;
  while (std::getline(in, line)) out.push_back(nlohmann::json::parse(line));
  return out;
}

}  // namespace rold::trainer::testing_support
