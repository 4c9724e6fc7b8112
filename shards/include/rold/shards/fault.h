// Test-only fault injection for the reliability campaign (docs/reliability.md, "Faults
// injected"): named points in the write protocols (shards, ingest commits, checkpoints) at
// which a test can make the process die exactly as a crash there would.
//
//   ROLD_FAULT=<point>[@<n>]   the n-th pass (1 by default) of the process through
//                              fault_point("<point>") raises SIGKILL
//
// Without ROLD_FAULT (every normal run) a point costs one comparison. The points are listed
// where they are passed: grep for fault_point.
#pragma once

#include <string_view>

namespace rold::shards {

// SIGKILL of the process when ROLD_FAULT names this point and this is its n-th pass.
void fault_point(std::string_view point);

}  // namespace rold::shards
