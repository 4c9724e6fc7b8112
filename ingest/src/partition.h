// The partitioned ingest (`mpirun -np N rold ingest ...`): the plan's units split between
// the ranks of a process group (unit i is rank i mod N's), each rank running the ingest's
// own stages over its share and writing each unit's shards under names of that unit
// (<subset>/unit-IIIIII-NNNNN.tfrecord), then the unit's record
// (<output>/ingest-state/units/unit-IIIIII.json: its shards, schema, statistics with their
// sketches, counts), written last, atomically: a unit is done when its record is. No
// manifest exists before the end, so a killed job leaves nothing a reader would see; the
// same command skips the units whose records are there.
//
// At the end every rank sends rank 0 the records of its units (Comm::gather); rank 0 merges
// the statistics and counts in unit order (the merges a one-process ingest makes, in the same
// order: the same bits), adopts every unit's shards as the subsets' shard-NNNNN in unit order
// (the names and boundaries a one-process ingest gives them), and writes the state, the one
// manifest and the report through the Committer. Rank 0 holds the output's lock throughout.
#pragma once

#include <nlohmann/json.hpp>

#include "rold/ingest/pipeline.h"
#include "rold/shards/status.h"

namespace rold::ingest {

// Every rank calls it with the same options; rank 0 returns the report, the others a short
// one ({"rank", "units_written", "episodes_this_run"}). Errors are the same on every rank
// when they are the plan's or rank 0's, and the failing rank's own otherwise (rank 0 then
// names the rank).
Result<nlohmann::json> run_partitioned_ingest(const IngestOptions& options);

}  // namespace rold::ingest
