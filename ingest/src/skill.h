// The skill label of an ingested episode (shards' episode_metadata/skill, the t-SNE's colour):
// the source's own label when it has one (the simulator stores the task family), else the
// verb of the instruction.
#pragma once

#include <string>
#include <string_view>

#include "rold/ingest/tfds.h"
#include "rold/shards/status.h"

namespace rold::ingest {

inline constexpr std::string_view kSkillLeaf = "episode_metadata/skill";

// The verb of an instruction: its first word (whitespace-separated) that holds a letter,
// with only its letters kept and ASCII lowercased ("Pick up the red block." -> "pick",
// "1. Open the drawer" -> "open"); bytes of non-ASCII UTF-8 characters count as letters and
// are kept as they are. "" when no word has a letter.
std::string instruction_verb(std::string_view instruction);

// The source's own label: the TFDS leaf episode_metadata/skill (one string per episode) or
// robomimic's per-demo `skill` attribute (RawEpisode::skill); "" when it has none. A leaf
// that is not one string is a DataError naming it.
Result<std::string> source_skill(const RawEpisode& raw);

// The episode's label: the source's own, else the verb of the first step's instruction
// ("" without either).
Result<std::string> episode_skill(const RawEpisode& raw, const std::vector<std::string>& instruction);

}  // namespace rold::ingest
