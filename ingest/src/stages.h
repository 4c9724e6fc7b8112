// The staged worker pipeline of the ingest: one reader thread turns units into jobs (a TFDS
// record, a robomimic demo, a read error, the end of a unit), N workers process episodes
// (episode.h), and the calling thread receives every outcome in reading order, so that the
// output does not depend on the worker count. The queue of jobs in flight is bounded, so
// memory is flat in the input size.
#pragma once

#include <cstddef>
#include <functional>
#include <vector>

#include "episode.h"
#include "units.h"

namespace rold::ingest {

struct StageOptions {
  int workers = 1;
  size_t queue_episodes = 4;  // jobs in flight, at least 1
};

// Runs units [first, last) of the plan through the stages and hands each outcome, in
// order, to sink on the calling thread (a kUnitEnd outcome after the last of its unit).
// Returns the first error: the reader's (a source that cannot be opened), an outcome's
// fatal status, or sink's; the threads are joined before it returns.
Status run_stages(const IngestPlan& plan, size_t first, size_t last, const StageOptions& options,
                  const std::function<Status(Out& outcome)>& sink);
// The same over a list of units, in the list's order (a partitioned ingest's share).
Status run_stages(const IngestPlan& plan, const std::vector<size_t>& units, const StageOptions& options,
                  const std::function<Status(Out& outcome)>& sink);

// An episode's or a read error's outcome (not kUnitEnd) into its subset's counts and its
// unit's statistics (an episode that is kept: its actions); true when the episode is kept,
// to be written. The one accounting of the ingest, whichever process writes the unit.
bool account_outcome(Out& outcome, normalize::EpisodeCounts* counts, normalize::ActionStats* unit_stats);

}  // namespace rold::ingest
