// t-SNE: the neighbour search against a naive one, the gradient against finite differences
// of the exact KL and the Barnes-Hut one against the exact one; separated Gaussian clusters
// stay separated and the KL falls; the same seed gives the same picture with any thread
// count; bad input is refused; latents.csv errors name line and column.
#include "rold/tsne/tsne.h"

#include <cmath>
#include <filesystem>
#include <random>

#include <gtest/gtest.h>
#include <opencv2/imgcodecs.hpp>

#include "rold/tsne/latents_csv.h"
#include "rold/tsne/plot.h"

namespace rold::tsne {
namespace {

// n points in `clusters` Gaussian blobs (sd 1) whose centres are 12 apart in dim dimensions.
std::vector<float> blobs(size_t n, size_t dim, int clusters, uint64_t seed, std::vector<int>* label) {
  std::mt19937_64 rng(seed);
  std::normal_distribution<float> g(0, 1);
  std::vector<float> centres(clusters * dim);
  for (auto& c : centres) c = 12.0f * g(rng);
  std::vector<float> x(n * dim);
  label->resize(n);
  for (size_t i = 0; i < n; ++i) {
    int c = static_cast<int>(i % clusters);
    (*label)[i] = c;
    for (size_t k = 0; k < dim; ++k) x[i * dim + k] = centres[c * dim + k] + g(rng);
  }
  return x;
}

// Fraction of each point's k nearest 2-D neighbours that share its label.
double knn_purity(const std::vector<double>& y, const std::vector<int>& label, size_t k) {
  size_t n = label.size(), same = 0;
  for (size_t i = 0; i < n; ++i) {
    std::vector<std::pair<double, size_t>> d;
    for (size_t j = 0; j < n; ++j)
      if (j != i) d.push_back({std::hypot(y[2 * i] - y[2 * j], y[2 * i + 1] - y[2 * j + 1]), j});
    std::partial_sort(d.begin(), d.begin() + k, d.end());
    for (size_t m = 0; m < k; ++m) same += label[d[m].second] == label[i];
  }
  return double(same) / double(n * k);
}

TEST(Tsne, NearestNeighboursMatchANaiveSearch) {
  // Small integer coordinates: float distances are exact, so the many ties are real ones and
  // must be broken by index. 700 rows make more than one parallel chunk.
  const size_t n = 700, dim = 5, k = 12;
  std::mt19937_64 rng(7);
  std::vector<float> x(n * dim);
  for (auto& v : x) v = float(rng() % 4);
  const Neighbours nb = nearest_neighbours(x, n, dim, k, 3);
  ASSERT_EQ(nb.index.size(), n * k);
  for (size_t i = 0; i < n; ++i) {
    std::vector<std::pair<double, int>> all;
    for (size_t j = 0; j < n; ++j) {
      if (j == i) continue;
      double s = 0;
      for (size_t d = 0; d < dim; ++d)
        s += (double(x[i * dim + d]) - x[j * dim + d]) * (double(x[i * dim + d]) - x[j * dim + d]);
      all.push_back({s, static_cast<int>(j)});
    }
    std::partial_sort(all.begin(), all.begin() + k, all.end());
    for (size_t m = 0; m < k; ++m) {
      ASSERT_EQ(nb.index[i * k + m], all[m].second) << "row " << i << " neighbour " << m;
      ASSERT_EQ(nb.d2[i * k + m], all[m].first);
    }
  }
}

TEST(Tsne, GradientMatchesFiniteDifferencesOfTheExactKl) {
  std::vector<int> label;
  const size_t n = 150, dim = 6;
  const double perplexity = 10;
  auto x = blobs(n, dim, 3, 8, &label);
  std::mt19937_64 rng(9);
  std::normal_distribution<double> g(0, 3);
  std::vector<double> y(2 * n);
  for (auto& v : y) v = g(rng);
  // theta 0: every pair exactly; checked against central differences of exact_kl.
  const std::vector<double> exact = kl_gradient(x, n, dim, y, perplexity, 0.0);
  const double h = 1e-5;
  for (size_t c : {0, 1, 37, 74, 99, 150, 201, 222, 263, 299}) {
    std::vector<double> up = y, down = y;
    up[c] += h;
    down[c] -= h;
    const double fd = (exact_kl(x, n, dim, up, perplexity) - exact_kl(x, n, dim, down, perplexity)) / (2 * h);
    EXPECT_NEAR(exact[c], fd, 1e-4 * std::fabs(fd) + 1e-8) << "coordinate " << c;
  }
  // Barnes-Hut at theta 0.5 is close to it, and the same with more threads.
  const std::vector<double> bh = kl_gradient(x, n, dim, y, perplexity, 0.5);
  double err = 0, norm = 0;
  for (size_t c = 0; c < 2 * n; ++c) {
    err += (bh[c] - exact[c]) * (bh[c] - exact[c]);
    norm += exact[c] * exact[c];
  }
  EXPECT_LT(std::sqrt(err / norm), 0.02);
  EXPECT_EQ(kl_gradient(x, n, dim, y, perplexity, 0.5, 3), bh);
}

TEST(Tsne, SeparatedClustersStaySeparatedAndTheKlFalls) {
  std::vector<int> label;
  auto x = blobs(600, 16, 5, 3, &label);
  TsneOptions o;
  o.iterations = 500;
  auto r = run_tsne(x, 600, 16, o);
  ASSERT_TRUE(r.ok()) << r.status().to_string();
  double purity = knn_purity(r.value().y, label, 10);
  EXPECT_GT(purity, 0.9);
  // A shuffled labelling is the control: purity near 1/5.
  std::vector<int> shuffled = label;
  std::mt19937_64 rng(1);
  std::shuffle(shuffled.begin(), shuffled.end(), rng);
  EXPECT_LT(knn_purity(r.value().y, shuffled, 10), 0.4);
  // The Barnes-Hut KL is close to the exact KL of the same embedding, which is far below the
  // exact KL of a random start like run_tsne's.
  double exact = exact_kl(x, 600, 16, r.value().y, o.perplexity);
  EXPECT_NEAR(r.value().kl, exact, 0.05 * exact + 0.01);
  EXPECT_GT(exact, 0.0);
  std::normal_distribution<double> g(0.0, 1e-4);
  std::vector<double> start(2 * 600);
  for (auto& v : start) v = g(rng);
  EXPECT_LT(exact, 0.5 * exact_kl(x, 600, 16, start, o.perplexity));
}

TEST(Tsne, SameSeedSameResultWithAnyThreadCount) {
  // 800 points: enough quadtree groups and rows for several parallel chunks.
  std::vector<int> label;
  auto x = blobs(800, 8, 3, 4, &label);
  TsneOptions o;
  o.iterations = 100;
  o.threads = 1;
  auto a = run_tsne(x, 800, 8, o);
  o.threads = 3;  // each point's arithmetic is the same whichever thread does it
  auto b = run_tsne(x, 800, 8, o);
  o.seed = 2;
  auto c = run_tsne(x, 800, 8, o);
  ASSERT_TRUE(a.ok() && b.ok() && c.ok());
  EXPECT_EQ(a.value().y, b.value().y);
  EXPECT_EQ(a.value().kl, b.value().kl);
  EXPECT_NE(a.value().y, c.value().y);
}

TEST(Tsne, RejectsBadInput) {
  std::vector<float> x(20 * 2, 1.0f);
  auto few = run_tsne(x, 20, 2);  // perplexity 30 needs 91 points
  EXPECT_EQ(few.status().code(), StatusCode::kInvalidArgument);
  EXPECT_NE(few.status().to_string().find("needs more than 90 points, got 20"), std::string::npos)
      << few.status().to_string();
  TsneOptions o;
  o.perplexity = 5;
  o.theta = -0.5;
  EXPECT_EQ(run_tsne(x, 20, 2, o).status().code(), StatusCode::kInvalidArgument);
  o.theta = 0.5;
  x[3] = std::nanf("");
  auto r = run_tsne(x, 20, 2, o);
  EXPECT_EQ(r.status().code(), StatusCode::kInvalidArgument);
  EXPECT_NE(r.status().to_string().find("NaN"), std::string::npos);
  // Duplicate points are fine (they share one quadtree leaf).
  std::vector<float> same(40 * 2, 0.5f);
  for (size_t i = 0; i < 20; ++i) same[i] = 3.0f;
  o.iterations = 50;
  EXPECT_TRUE(run_tsne(same, 40, 2, o).ok());
}

TEST(LatentsCsv, ParsesQuotedFieldsAndRoundTrips) {
  std::string text =
      "subset,episode,step,skill,instruction,z0,z1\n"
      "bridge,3,7,pick,\"pick up the \"\"red\"\" block, then stop\",0.5,-1e-3\n"
      "\n"
      "robomimic_lift,4,0,lift,lift,1,2\r\n";
  auto t = parse_latents_csv(text);
  ASSERT_TRUE(t.ok()) << t.status().to_string();
  ASSERT_EQ(t.value().rows(), 2u);
  EXPECT_EQ(t.value().dim, 2u);
  EXPECT_EQ(t.value().instruction[0], "pick up the \"red\" block, then stop");
  EXPECT_EQ(t.value().episode[1], 4u);
  EXPECT_FLOAT_EQ(t.value().z[1], -1e-3f);
  auto again = parse_latents_csv(format_latents_csv(t.value()));
  ASSERT_TRUE(again.ok());
  EXPECT_EQ(again.value().instruction, t.value().instruction);
  EXPECT_EQ(again.value().z, t.value().z);
}

TEST(LatentsCsv, ErrorsNameLineAndColumn) {
  struct Case {
    std::string text, error;
  };
  const std::string h = "subset,episode,step,skill,instruction,z0,z1\n";
  const Case cases[] = {
      {"subset,episode,step,skill,text,z0\n", "latents.csv:1:27: expected column 'instruction', got 'text'"},
      {"subset,episode,step,skill,instruction,z1\n", "latents.csv:1:39: expected column 'z0', got 'z1'"},
      {"subset,episode\n", "latents.csv:1:1: header needs"},
      {h + "a,1,2,s,i,0.5,0.25\na,x1,2,s,i,0.5,0.25\n", "latents.csv:3:3: episode 'x1' is not an unsigned integer"},
      {h + "a,1,-2,s,i,0.5,0.25\n", "latents.csv:2:5: step '-2' is not an unsigned integer"},
      {h + "a,1,2,s,i,0.5,abc\n", "latents.csv:2:15: z1 'abc' is not a number"},
      {h + "a,1,2,s,i,0.5,nan\n", "latents.csv:2:15: z1 is not finite"},
      {h + "a,1,2,s,i,0.5\n", "latents.csv:2:11: expected 7 fields, got 6"},
      {h + "a,1,2,s,\"open,0.5,0.1\n", "latents.csv:2:9: unterminated quoted field"},
      {h + "a,1,2,s,\"x\"y,0.5,0.1\n", "latents.csv:2:12: text after a closing quote"},
      {h + "a,1,2,s,\"two\nlines\",0.5,0.1\nb,1,2,s,i,0.5,zz\n", "latents.csv:4:15: z1 'zz' is not a number"},
      {h, "latents.csv: no rows after the header"},
  };
  for (const auto& c : cases) {
    auto r = parse_latents_csv(c.text);
    ASSERT_FALSE(r.ok()) << c.text;
    EXPECT_EQ(r.status().code(), StatusCode::kDataError);
    EXPECT_NE(r.status().to_string().find(c.error), std::string::npos)
        << "got: " << r.status().to_string() << "\nwant: " << c.error;
  }
}

TEST(Plot, WritesALegiblePng) {
  std::vector<int> label;
  auto x = blobs(200, 4, 4, 5, &label);
  TsneOptions o;
  o.iterations = 250;
  o.perplexity = 20;
  auto r = run_tsne(x, 200, 4, o);
  ASSERT_TRUE(r.ok());
  std::vector<std::string> names;
  // One name longer than the legend is wide (as OXE names are): it must be fitted, not cut.
  for (int l : label)
    names.push_back(l == 1 ? "sim_berkeley_cable_routing_widowx_and_more" : "subset_" + std::to_string(l));
  std::string path = (std::filesystem::temp_directory_path() / "rold_tsne_plot_test.png").string();
  PlotOptions po;
  po.title = "test";
  ASSERT_TRUE(write_scatter_png(path, r.value().y, names, po).ok());
  cv::Mat img = cv::imread(path);
  ASSERT_FALSE(img.empty());
  EXPECT_EQ(img.cols, po.width);
  EXPECT_EQ(img.rows, po.height);
  // The first palette colour (BGR 180,119,31) is drawn both in the plot and in the legend.
  int hits_plot = 0, hits_legend = 0;
  for (int yy = 0; yy < img.rows; ++yy)
    for (int xx = 0; xx < img.cols; ++xx) {
      cv::Vec3b p = img.at<cv::Vec3b>(yy, xx);
      if (p[0] == 180 && p[1] == 119 && p[2] == 31) (xx < img.cols - 360 ? hits_plot : hits_legend)++;
    }
  EXPECT_GT(hits_plot, 100);
  EXPECT_GT(hits_legend, 20);
  int ink_at_right_edge = 0;  // the legend's text stays inside the image
  for (int yy = 0; yy < img.rows; ++yy)
    for (int xx = img.cols - 4; xx < img.cols; ++xx) ink_at_right_edge += img.at<cv::Vec3b>(yy, xx)[0] < 200;
  EXPECT_EQ(ink_at_right_edge, 0);
  EXPECT_FALSE(write_scatter_png(path, {1.0}, names).ok());
}

}  // namespace
}  // namespace rold::tsne
