// The t-SNE scatter plot: one colour per label (the 19 most frequent labels, the rest
// grouped as "other"), a legend with counts, written as PNG with OpenCV.
#pragma once

#include <string>
#include <vector>

#include "rold/shards/status.h"

namespace rold::tsne {

struct PlotOptions {
  int width = 1400, height = 1000;
  std::string title;
  int point_radius = 3;
};

Status write_scatter_png(const std::string& path, const std::vector<double>& y,
                         const std::vector<std::string>& labels, const PlotOptions& options = {});

}  // namespace rold::tsne
