#include "rold/sim/rollout.h"

#include <cmath>

namespace rold::sim {

Result<EpisodeRecord> run_expert_episode(Env& env, uint64_t seed, const RolloutOptions& opt) {
  EpisodeRecord rec;
  ROLD_ASSIGN_OR_RETURN(Observation obs, env.reset(seed));
  rec.instruction = env.instruction();
  Rng noise_rng(shards::splitmix64(seed ^ 0x5eedu));
  const int linger = static_cast<int>(std::ceil(opt.linger_s * env.control_hz()));
  int since_success = -1;
  while (!env.done()) {
    bool finished = false;
    std::vector<float> action = env.expert_action(opt.noise, noise_rng, &finished);
    if (opt.keep_states) rec.states.push_back(env.flat_state());
    ROLD_ASSIGN_OR_RETURN(Observation next, env.step(action));
    if (opt.keep_observations) rec.observations.push_back(std::move(obs));
    rec.actions.push_back(std::move(action));
    obs = std::move(next);
    const bool ok = env.success();
    rec.success_at.push_back(ok ? 1 : 0);
    if (ok && since_success < 0) since_success = 0;
    if (since_success >= 0 && (since_success++ >= linger || finished) &&
        static_cast<int>(rec.actions.size()) >= opt.min_steps)
      break;
  }
  rec.steps = static_cast<int>(rec.actions.size());
  rec.success = env.success();
  return rec;
}

Result<SuccessStats> expert_success(Env& env, int episodes, uint64_t seed, const ExpertNoise& noise) {
  SuccessStats s;
  RolloutOptions opt;
  opt.noise = noise;
  opt.keep_observations = false;
  double steps = 0;
  for (int i = 0; i < episodes; ++i) {
    ROLD_ASSIGN_OR_RETURN(EpisodeRecord rec, run_expert_episode(env, derive_seed(seed, "expert", i), opt));
    ++s.episodes;
    s.successes += rec.success ? 1 : 0;
    steps += rec.steps;
  }
  s.mean_steps = episodes ? steps / episodes : 0;
  return s;
}

}  // namespace rold::sim
