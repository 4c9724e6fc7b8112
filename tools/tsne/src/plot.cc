// Scatter plot and line curves with a legend, drawn with OpenCV.
#include "rold/tsne/plot.h"

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <map>

#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>

namespace rold::tsne {
namespace {

// Tableau 20 without the two greys (kept for "other"), as BGR.
const cv::Scalar kPalette[] = {{180, 119, 31},  {14, 127, 255},  {44, 160, 44},   {40, 39, 214},   {189, 103, 148},
                               {75, 86, 140},   {194, 119, 227}, {34, 189, 188},  {207, 190, 23},  {232, 199, 174},
                               {120, 187, 255}, {138, 223, 152}, {150, 152, 255}, {213, 176, 197}, {148, 156, 196},
                               {210, 182, 247}, {141, 219, 219}, {229, 218, 158}, {0, 0, 0}};
constexpr int kColors = sizeof(kPalette) / sizeof(kPalette[0]);
const cv::Scalar kOther(160, 160, 160);

Status write_png(const std::string& path, const cv::Mat& img) {
  try {
    if (!cv::imwrite(path, img)) return io_error("cannot write " + path);
  } catch (const cv::Exception& e) {
    return io_error("cannot write " + path + ": " + e.what());
  }
  return Status::ok_status();
}

}  // namespace

Status write_scatter_png(const std::string& path, const std::vector<double>& y, const std::vector<std::string>& labels,
                         const PlotOptions& o) {
  const size_t n = labels.size();
  if (y.size() != 2 * n || n == 0) return invalid_argument("plot: need one label per 2-D point");
  // Labels by frequency; the kColors most frequent get colours, the rest are "other".
  std::map<std::string, size_t> count;
  for (const auto& l : labels) count[l]++;
  std::vector<std::pair<std::string, size_t>> order(count.begin(), count.end());
  std::stable_sort(order.begin(), order.end(), [](const auto& a, const auto& b) { return a.second > b.second; });
  if (!o.label_order.empty()) {  // the caller's order (the same colours across plots), then the rest
    auto pos = [&](const std::string& l) {
      return std::find(o.label_order.begin(), o.label_order.end(), l) - o.label_order.begin();
    };
    std::stable_sort(order.begin(), order.end(), [&](const auto& a, const auto& b) { return pos(a.first) < pos(b.first); });
  }
  std::map<std::string, int> color_of;
  size_t other = 0;
  for (size_t k = 0; k < order.size(); ++k) {
    if (k < static_cast<size_t>(kColors))
      color_of[order[k].first] = static_cast<int>(k);
    else
      other += order[k].second;
  }
  const int legend_w = 360, margin = 40, title_h = o.title.empty() ? 0 : 40;
  cv::Mat img(o.height, o.width, CV_8UC3, cv::Scalar(255, 255, 255));
  const int plot_w = o.width - legend_w - 2 * margin, plot_h = o.height - 2 * margin - title_h;
  double minx = 1e300, maxx = -1e300, miny = 1e300, maxy = -1e300;
  for (size_t i = 0; i < n; ++i) {
    minx = std::min(minx, y[2 * i]);
    maxx = std::max(maxx, y[2 * i]);
    miny = std::min(miny, y[2 * i + 1]);
    maxy = std::max(maxy, y[2 * i + 1]);
  }
  double span = std::max({maxx - minx, maxy - miny, 1e-12});
  double scale = std::min(plot_w, plot_h) / span;
  double ox = margin + (plot_w - (maxx - minx) * scale) / 2,
         oy = margin + title_h + (plot_h - (maxy - miny) * scale) / 2;
  cv::rectangle(img, cv::Point(margin - 8, margin + title_h - 8),
                cv::Point(margin + plot_w + 8, margin + title_h + plot_h + 8), cv::Scalar(200, 200, 200), 1,
                cv::LINE_AA);
  // "other" first, then the coloured labels from the rarest up, so small groups stay visible.
  std::vector<size_t> idx(n);
  for (size_t i = 0; i < n; ++i) idx[i] = i;
  auto rank = [&](size_t i) {
    auto it = color_of.find(labels[i]);
    return it == color_of.end() ? -1 : kColors - it->second;
  };
  std::stable_sort(idx.begin(), idx.end(), [&](size_t a, size_t b) { return rank(a) < rank(b); });
  for (size_t i : idx) {
    auto it = color_of.find(labels[i]);
    cv::Scalar c = it == color_of.end() ? kOther : kPalette[it->second];
    cv::Point p(static_cast<int>(std::lround(ox + (y[2 * i] - minx) * scale)),
                static_cast<int>(std::lround(oy + (maxy - y[2 * i + 1]) * scale)));
    cv::circle(img, p, o.point_radius, c, cv::FILLED, cv::LINE_AA);
  }
  if (!o.title.empty())
    cv::putText(img, o.title, cv::Point(margin, margin + 8), cv::FONT_HERSHEY_SIMPLEX, 0.8, cv::Scalar(30, 30, 30), 2,
                cv::LINE_AA);
  int lx = o.width - legend_w + 10, ly = margin + title_h + 10;
  const int row = std::clamp((o.height - ly - margin) / (static_cast<int>(color_of.size()) + 2), 14, 30);
  double font = row >= 24 ? 0.55 : 0.42;
  for (size_t k = 0; k < order.size() && k < static_cast<size_t>(kColors); ++k) {
    cv::circle(img, cv::Point(lx + 8, ly + row / 2), 7, kPalette[k], cv::FILLED, cv::LINE_AA);
    // The label and its count must fit beside the swatch: a smaller font, then a shorter name.
    std::string name = order[k].first.empty() ? "(empty)" : order[k].first;
    const std::string count = " (" + std::to_string(order[k].second) + ")";
    const int avail = legend_w - 24 - 10;
    double f = font;
    auto width = [&](const std::string& t) {
      int base = 0;
      return cv::getTextSize(t, cv::FONT_HERSHEY_SIMPLEX, f, 1, &base).width;
    };
    while (f > 0.36 && width(name + count) > avail) f -= 0.02;
    while (name.size() > 4 && width(name + count) > avail) name = name.substr(0, name.size() - 4) + "...";
    cv::putText(img, name + count, cv::Point(lx + 24, ly + row / 2 + 5), cv::FONT_HERSHEY_SIMPLEX, f,
                cv::Scalar(30, 30, 30), 1, cv::LINE_AA);
    ly += row;
  }
  if (other > 0) {
    cv::circle(img, cv::Point(lx + 8, ly + row / 2), 7, kOther, cv::FILLED, cv::LINE_AA);
    cv::putText(img, "other (" + std::to_string(other) + ")", cv::Point(lx + 24, ly + row / 2 + 5),
                cv::FONT_HERSHEY_SIMPLEX, font, cv::Scalar(30, 30, 30), 1, cv::LINE_AA);
  }
  return write_png(path, img);
}

Status write_tiled_png(const std::string& path, const std::vector<std::string>& pngs, int columns) {
  if (pngs.empty() || columns < 1) return invalid_argument("plot: nothing to tile");
  std::vector<cv::Mat> tiles;
  for (const auto& p : pngs) {
    cv::Mat m = cv::imread(p, cv::IMREAD_COLOR);
    if (m.empty()) return io_error("cannot read " + p + " as an image");
    if (!tiles.empty() && m.size() != tiles[0].size())
      return invalid_argument("plot: " + p + " is not the size of " + pngs[0]);
    tiles.push_back(m);
  }
  const int cols = std::min<int>(columns, static_cast<int>(tiles.size()));
  const int rows = (static_cast<int>(tiles.size()) + cols - 1) / cols;
  const int w = tiles[0].cols, h = tiles[0].rows;
  cv::Mat img(rows * h, cols * w, CV_8UC3, cv::Scalar(255, 255, 255));
  for (size_t i = 0; i < tiles.size(); ++i)
    tiles[i].copyTo(img(cv::Rect(static_cast<int>(i % cols) * w, static_cast<int>(i / cols) * h, w, h)));
  return write_png(path, img);
}

Status write_curves_png(const std::string& path, const std::vector<Curve>& curves, bool log_y, const PlotOptions& o) {
  auto ty = [&](double v) { return log_y ? std::log10(v) : v; };
  double minx = 1e300, maxx = -1e300, miny = 1e300, maxy = -1e300;
  for (const auto& c : curves) {
    if (c.x.size() != c.y.size())
      return invalid_argument("plot: curve '" + c.name + "' has x and y of different lengths");
    for (size_t i = 0; i < c.x.size(); ++i) {
      if (!std::isfinite(c.y[i]) || (log_y && c.y[i] <= 0)) continue;
      minx = std::min(minx, c.x[i]);
      maxx = std::max(maxx, c.x[i]);
      miny = std::min(miny, ty(c.y[i]));
      maxy = std::max(maxy, ty(c.y[i]));
    }
  }
  if (minx > maxx) return invalid_argument("plot: no finite points to draw");
  if (maxx - minx < 1e-12) maxx = minx + 1;
  if (maxy - miny < 1e-12) maxy = miny + 1;
  const int margin_l = 90, margin_r = 30, margin_b = 60, title_h = o.title.empty() ? 20 : 50;
  cv::Mat img(o.height, o.width, CV_8UC3, cv::Scalar(255, 255, 255));
  const int plot_w = o.width - margin_l - margin_r, plot_h = o.height - title_h - margin_b;
  auto px = [&](double x) { return margin_l + static_cast<int>(std::lround((x - minx) / (maxx - minx) * plot_w)); };
  auto py = [&](double y) { return title_h + static_cast<int>(std::lround((maxy - ty(y)) / (maxy - miny) * plot_h)); };
  const cv::Scalar axis(90, 90, 90), grid(225, 225, 225), text(30, 30, 30);
  cv::rectangle(img, cv::Point(margin_l, title_h), cv::Point(margin_l + plot_w, title_h + plot_h), axis, 1);
  char buf[64];
  for (int k = 0; k <= 5; ++k) {  // ticks: 6 on each axis
    double x = minx + (maxx - minx) * k / 5, yv = miny + (maxy - miny) * k / 5;
    int X = px(x), Y = title_h + static_cast<int>(std::lround((maxy - yv) / (maxy - miny) * plot_h));
    cv::line(img, cv::Point(X, title_h), cv::Point(X, title_h + plot_h), grid, 1);
    cv::line(img, cv::Point(margin_l, Y), cv::Point(margin_l + plot_w, Y), grid, 1);
    std::snprintf(buf, sizeof buf, "%.0f", x);
    cv::putText(img, buf, cv::Point(X - 20, title_h + plot_h + 22), cv::FONT_HERSHEY_SIMPLEX, 0.45, text, 1,
                cv::LINE_AA);
    std::snprintf(buf, sizeof buf, "%.3g", log_y ? std::pow(10.0, yv) : yv);
    cv::putText(img, buf, cv::Point(8, Y + 5), cv::FONT_HERSHEY_SIMPLEX, 0.45, text, 1, cv::LINE_AA);
  }
  cv::putText(img, "step", cv::Point(margin_l + plot_w / 2 - 20, o.height - 15), cv::FONT_HERSHEY_SIMPLEX, 0.55, text,
              1, cv::LINE_AA);
  if (!o.title.empty())
    cv::putText(img, o.title, cv::Point(margin_l, 32), cv::FONT_HERSHEY_SIMPLEX, 0.7, text, 2, cv::LINE_AA);
  const int legend_x = margin_l + plot_w - 300, legend_y = title_h + 8;
  for (size_t k = 0; k < curves.size(); ++k) {
    const auto& c = curves[k];
    const cv::Scalar col = kPalette[k % kColors];
    cv::Point prev(-1, -1);
    for (size_t i = 0; i < c.x.size(); ++i) {
      if (!std::isfinite(c.y[i]) || (log_y && c.y[i] <= 0)) continue;
      cv::Point p(px(c.x[i]), py(c.y[i]));
      if (prev.x >= 0) cv::line(img, prev, p, col, c.dashed ? 1 : 2, cv::LINE_AA);
      if (c.dashed) cv::circle(img, p, 3, col, cv::FILLED, cv::LINE_AA);
      prev = p;
    }
  }
  // The legend last, on a white box, so that no curve hides it.
  cv::rectangle(img, cv::Point(legend_x - 8, legend_y),
                cv::Point(margin_l + plot_w - 4, legend_y + 10 + 22 * static_cast<int>(curves.size())),
                cv::Scalar(255, 255, 255), cv::FILLED);
  cv::rectangle(img, cv::Point(legend_x - 8, legend_y),
                cv::Point(margin_l + plot_w - 4, legend_y + 10 + 22 * static_cast<int>(curves.size())), grid, 1);
  for (size_t k = 0; k < curves.size(); ++k) {
    const int ly = legend_y + 22 + 22 * static_cast<int>(k);
    cv::line(img, cv::Point(legend_x, ly - 5), cv::Point(legend_x + 30, ly - 5), kPalette[k % kColors], 3, cv::LINE_AA);
    cv::putText(img, curves[k].name, cv::Point(legend_x + 38, ly), cv::FONT_HERSHEY_SIMPLEX, 0.5, text, 1, cv::LINE_AA);
  }
  return write_png(path, img);
}

Status write_bars_png(const std::string& path, const std::vector<std::string>& groups,
                      const std::vector<BarSeries>& series, double y_min, double y_max, const PlotOptions& o) {
  if (groups.empty() || series.empty() || !(y_max > y_min)) return invalid_argument("plot: no bars to draw");
  for (const auto& s : series)
    if (s.values.size() != groups.size() ||
        (!s.lo.empty() && (s.lo.size() != groups.size() || s.hi.size() != groups.size())))
      return invalid_argument("plot: series '" + s.name + "' does not have one value per group");
  const int legend_w = 300, margin_l = 70, margin_r = 20, margin_b = 60, title_h = o.title.empty() ? 20 : 50;
  const int plot_w = o.width - legend_w - margin_l - margin_r, plot_h = o.height - title_h - margin_b;
  cv::Mat img(o.height, o.width, CV_8UC3, cv::Scalar(255, 255, 255));
  const cv::Scalar grid(215, 215, 215), text(40, 40, 40);
  auto py = [&](double v) {
    v = std::clamp(v, y_min, y_max);
    return title_h + static_cast<int>(std::lround((y_max - v) / (y_max - y_min) * plot_h));
  };
  for (int k = 0; k <= 10; ++k) {  // y ticks
    const double v = y_min + (y_max - y_min) * k / 10;
    cv::line(img, cv::Point(margin_l, py(v)), cv::Point(margin_l + plot_w, py(v)), grid, 1);
    char b[32];
    std::snprintf(b, sizeof b, "%.2f", v);
    cv::putText(img, b, cv::Point(8, py(v) + 5), cv::FONT_HERSHEY_SIMPLEX, 0.45, text, 1, cv::LINE_AA);
  }
  if (y_min < 0 && y_max > 0) cv::line(img, cv::Point(margin_l, py(0)), cv::Point(margin_l + plot_w, py(0)), text, 1);
  const double group_w = double(plot_w) / groups.size();
  const double bar_w = group_w * 0.8 / series.size();
  for (size_t g = 0; g < groups.size(); ++g) {
    const int gx = margin_l + static_cast<int>(group_w * g);
    cv::putText(img, groups[g], cv::Point(gx + 6, title_h + plot_h + 30), cv::FONT_HERSHEY_SIMPLEX, 0.55, text, 1,
                cv::LINE_AA);
    for (size_t k = 0; k < series.size(); ++k) {
      const double v = series[k].values[g];
      if (!std::isfinite(v)) continue;
      const int x0 = gx + static_cast<int>(group_w * 0.1 + bar_w * k), x1 = x0 + std::max(1, int(bar_w) - 2);
      cv::rectangle(img, cv::Point(x0, std::min(py(v), py(std::max(0.0, y_min)))),
                    cv::Point(x1, std::max(py(v), py(std::max(0.0, y_min)))), kPalette[k % kColors], cv::FILLED);
      if (!series[k].lo.empty() && std::isfinite(series[k].lo[g])) {
        const int xm = (x0 + x1) / 2;
        cv::line(img, cv::Point(xm, py(series[k].lo[g])), cv::Point(xm, py(series[k].hi[g])), text, 1, cv::LINE_AA);
        cv::line(img, cv::Point(xm - 3, py(series[k].lo[g])), cv::Point(xm + 3, py(series[k].lo[g])), text, 1);
        cv::line(img, cv::Point(xm - 3, py(series[k].hi[g])), cv::Point(xm + 3, py(series[k].hi[g])), text, 1);
      }
    }
  }
  cv::rectangle(img, cv::Point(margin_l, title_h), cv::Point(margin_l + plot_w, title_h + plot_h), grid, 1);
  if (!o.title.empty())
    cv::putText(img, o.title, cv::Point(margin_l, 32), cv::FONT_HERSHEY_SIMPLEX, 0.7, text, 2, cv::LINE_AA);
  const int lx = o.width - legend_w + 10;
  for (size_t k = 0; k < series.size(); ++k) {
    const int ly = title_h + 20 + 26 * static_cast<int>(k);
    cv::rectangle(img, cv::Point(lx, ly - 12), cv::Point(lx + 22, ly + 2), kPalette[k % kColors], cv::FILLED);
    cv::putText(img, series[k].name, cv::Point(lx + 30, ly), cv::FONT_HERSHEY_SIMPLEX, 0.5, text, 1, cv::LINE_AA);
  }
  return write_png(path, img);
}

}  // namespace rold::tsne
