// Running episodes: the scripted expert in closed loop, recorded as RLDS-style steps
// (step i pairs observation o_i with the action a_i applied to it).
#pragma once

#include <cstdint>
#include <string>
#include <vector>

#include "rold/sim/env.h"

namespace rold::sim {

struct EpisodeRecord {
  std::vector<Observation> observations;  // one per step (empty when not kept)
  std::vector<std::vector<float>> actions;
  std::vector<std::vector<double>> states;  // flat physics state per step (when kept)
  std::vector<uint8_t> success_at;          // per step: task solved after the step's action
  std::string instruction;
  bool success = false;
  int steps = 0;
};

struct RolloutOptions {
  ExpertNoise noise;
  bool keep_observations = true;
  bool keep_states = false;
  double linger_s = 0.3;  // keep stepping this long after the first success
  int min_steps = 0;       // and at least this many steps in all (the expert holds still)
};

// One expert episode from reset(seed) until success + linger, the script's end, or the limit.
Result<EpisodeRecord> run_expert_episode(Env& env, uint64_t seed, const RolloutOptions& options);

struct SuccessStats {
  int episodes = 0, successes = 0;
  double mean_steps = 0;
  double rate() const { return episodes ? static_cast<double>(successes) / episodes : 0.0; }
};
// Expert success over `episodes` seeded episodes (seeds derived from seed).
Result<SuccessStats> expert_success(Env& env, int episodes, uint64_t seed, const ExpertNoise& noise);

}  // namespace rold::sim
