// Seed inputs for the TFDS fuzz targets, made by code (no blobs in the repository):
// features.json texts of both OXE schema families as TfdsWriter writes them plus forms it
// does not write, and serialized episodes of the dict family with the spec they follow.
#pragma once

#include <string>
#include <vector>

#include "rold/ingest/tfds.h"

namespace rold::fuzz {

std::vector<std::string> features_json_seeds();

// The spec tfds_episode_fuzz decodes with (the dict family), and episodes that follow it.
const ingest::FeatureSpec& tfds_episode_spec();
std::vector<std::string> tfds_episode_seeds();

}  // namespace rold::fuzz
