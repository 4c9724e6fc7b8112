// The downstream suite: 9 tasks analogous to the paper's benchmarks (lift, pick-place can,
// insertion, press button, open drawer, square nut on a peg, round ring on a peg (assembly),
// hammer a nail, bin picking) on the Panda, with proficient (PH) and mixed (MH)
// expert demonstrations written as robomimic HDF5 (formats.md 6.1):
//   data/demo_N/{actions, rewards, dones, states, obs/<key>} + attrs, mask/train|valid.
// Actions are robosuite-like OSC deltas normalized to [-1, 1]: [dpos/0.025 m, drot/0.15 rad,
// gripper -1 open / +1 close] at 10 Hz.
#pragma once

#include <string>
#include <vector>

#include "rold/sim/env.h"

namespace rold::sim {

// The downstream task names ("lift", "can", "insertion", "button", "drawer", "square",
// "assembly", "hammer", "bin").
const std::vector<std::string>& downstream_tasks();
// Env configuration of a downstream task (observation cameras included when images is true).
Result<EnvConfig> downstream_env_config(const std::string& task, bool images);

enum class DemoQuality { kProficient, kMixed };  // robomimic PH / MH

struct DownstreamOptions {
  std::string output;              // writes <output>/<task>/{ph,mh}/image.hdf5
  std::vector<std::string> tasks;  // empty: all of downstream_tasks()
  int demos = 20;                  // per file (PH, and MH unless demos_mh says otherwise)
  int demos_mh = -1;               // per MH file; -1: demos
  uint64_t seed = 0;
  bool images = true;  // agentview_image + robot0_eye_in_hand_image, 84x84
};

struct DownstreamFileReport {
  std::string path;
  int demos = 0, samples = 0, expert_successes = 0, attempts = 0;
};

// Writes successful demonstrations only (as robomimic does); MH mixes three operator
// qualities (noise levels and pauses). Deterministic for a seed.
Result<std::vector<DownstreamFileReport>> write_downstream(const DownstreamOptions& options);

}  // namespace rold::sim
