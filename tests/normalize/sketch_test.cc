#include "rold/normalize/sketch.h"

#include <algorithm>
#include <random>

#include <gtest/gtest.h>

namespace rold::normalize {
namespace {

// Percentile rank of value v in sorted data (fraction of values <= v, midpoint for ties).
double rank_of(const std::vector<double>& sorted, double v) {
  auto lo = std::lower_bound(sorted.begin(), sorted.end(), v) - sorted.begin();
  auto hi = std::upper_bound(sorted.begin(), sorted.end(), v) - sorted.begin();
  return (static_cast<double>(lo) + static_cast<double>(hi)) / 2.0 / static_cast<double>(sorted.size());
}

void check_tails(const QuantileSketch& s, std::vector<double> data, const char* what) {
  std::sort(data.begin(), data.end());
  for (double q : {0.001, 0.01, 0.05, 0.5, 0.95, 0.99, 0.999}) {
    double v = s.quantile(q);
    double r = rank_of(data, v);
    double tol = (q == 0.01 || q == 0.99) ? 0.001 : 0.003;
    EXPECT_NEAR(r, q, tol) << what << " q=" << q << " value " << v;
  }
}

TEST(QuantileSketch, ExactWhenSmall) {
  QuantileSketch s;
  for (int i = 1; i <= 100; ++i) s.add(i);
  EXPECT_EQ(s.count(), 100u);
  EXPECT_EQ(s.centroid_count(), 100u);
  EXPECT_EQ(s.quantile(0), 1);
  EXPECT_EQ(s.quantile(1), 100);
  EXPECT_NEAR(s.quantile(0.5), 50.5, 1.0);
  EXPECT_NEAR(s.cdf(50.5), 0.5, 0.01);
}

TEST(QuantileSketch, TailAccuracyOnSkewedData) {
  std::mt19937_64 rng(42);
  std::lognormal_distribution<double> ln(0, 1.5);
  std::normal_distribution<double> n(0, 1);
  std::vector<double> data;
  QuantileSketch s;
  for (int i = 0; i < 300000; ++i) {
    double v = i % 3 == 0 ? ln(rng) : n(rng) * 0.01;  // a mixture with a heavy tail
    if (i % 997 == 0) v = 1e4;                          // sensor glitches
    data.push_back(v);
    s.add(v);
  }
  EXPECT_LT(s.centroid_count(), 4000u);
  check_tails(s, data, "single");
}

TEST(QuantileSketch, MergeEqualsWhole) {
  std::mt19937_64 rng(5);
  std::uniform_real_distribution<double> u(-3, 7);
  std::vector<double> data;
  std::vector<QuantileSketch> parts(5);
  for (int i = 0; i < 200000; ++i) {
    double v = u(rng) * u(rng);
    data.push_back(v);
    parts[i % 5].add(v);
  }
  QuantileSketch merged;
  for (const auto& p : parts) merged.merge(p);
  EXPECT_EQ(merged.count(), 200000u);
  check_tails(merged, data, "merged");
  // And through JSON (how ranks will exchange them).
  auto back = QuantileSketch::from_json(merged.to_json());
  ASSERT_TRUE(back.ok());
  EXPECT_DOUBLE_EQ(back->quantile(0.01), merged.quantile(0.01));
  EXPECT_DOUBLE_EQ(back->quantile(0.99), merged.quantile(0.99));
}

TEST(QuantileSketch, DeterministicAndIgnoresNonFinite) {
  QuantileSketch a, b;
  for (int i = 0; i < 50000; ++i) {
    double v = std::sin(i * 0.37) * 3;
    a.add(v);
    b.add(v);
  }
  a.add(std::numeric_limits<double>::quiet_NaN());
  a.add(std::numeric_limits<double>::infinity());
  EXPECT_EQ(a.count(), b.count());
  EXPECT_EQ(a.quantile(0.01), b.quantile(0.01));
}

}  // namespace
}  // namespace rold::normalize
