// Small shard sets for the training tests: smooth 7-D action trajectories (6 continuous
// dimensions and a +-1 gripper), one feature view, instruction embeddings, optional state,
// and the normalization section ingest would write.
#pragma once

#include <cmath>
#include <string>
#include <vector>

#include "rold/normalize/stats.h"
#include "rold/shards/writer.h"

namespace rold::trainer::testing_support {

struct SubsetSpec {
  std::string name;
  int episodes = 4;
  int steps = 20;
};

inline Status write_window_set(const std::string& root, const std::vector<SubsetSpec>& subsets, int F, int E,
                               int S, bool downstream = false) {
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
      const int T = spec.steps + (k % 3);
      e.num_steps = T;
      e.action.resize(size_t(T) * 7);
      e.action_mask.assign(size_t(T) * 7, 1);
      const double phase = 0.7 * k + 1.3 * double(si);
      for (int t = 0; t < T; ++t) {
        for (int d = 0; d < 6; ++d) e.action[t * 7 + d] = float(0.05 * std::sin(0.25 * t + phase + d));
        e.action[t * 7 + 6] = (t / 6 + k) % 2 ? 1.f : -1.f;
      }
      shards::EpisodeView v;
      v.name = "image";
      v.feature_dim = F;
      v.feature.resize(size_t(T) * F);
      for (int t = 0; t < T; ++t)
        for (int f = 0; f < F; ++f)
          v.feature[size_t(t) * F + f] = shards::float_to_half(float(std::cos(0.2 * t + 0.5 * f + phase)));
      e.views.push_back(std::move(v));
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

}  // namespace rold::trainer::testing_support
