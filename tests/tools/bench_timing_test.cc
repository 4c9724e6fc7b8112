// The benches' order statistics: the upper median of an even count, nearest-rank quantiles
// (0 for no runs), and clocks that do not run backwards.
#include "timing.h"

#include <vector>

#include <gtest/gtest.h>

namespace rold::bench {
namespace {

TEST(BenchTiming, MedianIsTheUpperMiddleOfTheSortedRuns) {
  EXPECT_EQ(median({3.0}), 3.0);
  EXPECT_EQ(median({5.0, 1.0, 3.0}), 3.0);
  EXPECT_EQ(median({4.0, 1.0, 3.0, 2.0}), 3.0);  // v[n / 2], not the mean of the two middles
}

TEST(BenchTiming, QuantileIsNearestRank) {
  const std::vector<double> v = {9, 1, 5, 3, 7};  // sorted: 1 3 5 7 9
  EXPECT_EQ(quantile(v, 0.0), 1.0);
  EXPECT_EQ(quantile(v, 0.5), 5.0);
  EXPECT_EQ(quantile(v, 0.99), 9.0);
  EXPECT_EQ(quantile(v, 1.0), 9.0);
  EXPECT_EQ(quantile(v, 0.3), 3.0);  // rank 0.3 * 4 + 0.5 = 1.7 -> index 1
  EXPECT_EQ(quantile({}, 0.5), 0.0);
}

TEST(BenchTiming, ClocksAdvance) {
  const Clock::time_point t0 = Clock::now();
  const double wall = now_ms(false), cpu = now_ms(true), cpu_s = cpu_seconds();
  volatile double sink = 0;
  for (int i = 0; i < 1000000; ++i) sink = sink + 1e-9 * i;
  EXPECT_GE(now_ms(false), wall);
  EXPECT_GE(now_ms(true), cpu);
  EXPECT_GE(cpu_seconds(), cpu_s);
  EXPECT_GE(ms_since(t0), 0.0);
  EXPECT_NEAR(ms_since(t0), 1e3 * seconds_since(t0), 50.0);
}

}  // namespace
}  // namespace rold::bench
