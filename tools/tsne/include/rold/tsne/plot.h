// Plots written as PNG with OpenCV: the t-SNE scatter plot (one colour per label, the 19
// most frequent labels, the rest grouped as "other", a legend with counts) and line curves
// (training losses over steps).
#pragma once

#include <string>
#include <vector>

#include "rold/shards/status.h"

namespace rold::tsne {

struct PlotOptions {
  int width = 1400, height = 1000;
  std::string title;
  int point_radius = 3;
  // Scatter: the labels coloured in this order first (the same colour for a label across
  // plots), then the others by frequency.
  std::vector<std::string> label_order;
};

Status write_scatter_png(const std::string& path, const std::vector<double>& y, const std::vector<std::string>& labels,
                         const PlotOptions& options = {});

// The PNGs, all of one size, side by side, `columns` per row, as one PNG.
Status write_tiled_png(const std::string& path, const std::vector<std::string>& pngs, int columns);

struct Curve {
  std::string name;
  std::vector<double> x, y;
  bool dashed = false;  // drawn as points joined by thin lines
};

// Curves over a shared x axis, y on a log10 scale when log_y (non-positive values skipped),
// axis ticks, a legend.
Status write_curves_png(const std::string& path, const std::vector<Curve>& curves, bool log_y,
                        const PlotOptions& options = {});

// Grouped bars: one group per `groups` entry, one bar per series in each (values[series][group],
// NaN = no bar), with optional whiskers (lo/hi, the same shape, or empty), a zero line, y
// ticks from y_min to y_max, the series in a legend.
struct BarSeries {
  std::string name;
  std::vector<double> values, lo, hi;
};
Status write_bars_png(const std::string& path, const std::vector<std::string>& groups,
                      const std::vector<BarSeries>& series, double y_min, double y_max,
                      const PlotOptions& options = {});

}  // namespace rold::tsne
