// latents.csv (docs/server.md): a header `subset,episode,step,skill,instruction,z0,...,zK-1`
// then one row per latent; RFC 4180 quoting for text fields. Errors name line and column.
#pragma once

#include <cstdint>
#include <string>
#include <vector>

#include "rold/shards/status.h"

namespace rold::tsne {

struct LatentsTable {
  std::vector<std::string> subset, skill, instruction;
  std::vector<uint64_t> episode;
  std::vector<uint32_t> step;
  size_t dim = 0;
  std::vector<float> z;  // [rows, dim]
  size_t rows() const { return subset.size(); }
};

Result<LatentsTable> parse_latents_csv(const std::string& text, const std::string& name = "latents.csv");
Result<LatentsTable> read_latents_csv(const std::string& path);
std::string format_latents_csv(const LatentsTable& t);

}  // namespace rold::tsne
