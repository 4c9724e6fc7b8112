#include "rold/normalize/stats.h"

#include <gtest/gtest.h>

namespace rold::normalize {
namespace {

TEST(Normalization, PerDimensionNotPerRow) {
  // 200 steps; dim 0 in [0, 1], dim 1 in [-10, 10], dim 2 constant, dims 3..5 absent, gripper +-1.
  const int T = 200;
  std::vector<float> a(T * 7, 0.f);
  std::vector<uint8_t> m(T * 7, 0);
  for (int t = 0; t < T; ++t) {
    a[t * 7 + 0] = t / float(T - 1);
    a[t * 7 + 1] = -10 + 20 * t / float(T - 1);
    a[t * 7 + 2] = 0.25f;
    a[t * 7 + 6] = t % 2 ? 1.f : -1.f;
    for (int d : {0, 1, 2, 6}) m[t * 7 + d] = 1;
  }
  ActionStats stats;
  stats.add(a.data(), m.data(), T);
  NormalizationOptions opt;
  opt.low_quantile = 0.0;
  opt.high_quantile = 1.0;
  Normalization n = compute_normalization(stats, opt);
  EXPECT_TRUE(n.dims[0].real);
  EXPECT_TRUE(n.dims[1].real);
  EXPECT_FALSE(n.dims[2].real);  // constant
  EXPECT_FALSE(n.dims[3].real);  // absent
  EXPECT_TRUE(n.dims[6].real);
  std::vector<float> b = a;
  std::vector<uint8_t> mb = m;
  n.apply(b.data(), mb.data(), T);
  // Step 0 (first row) and the last row hit -1 and +1 in each real dimension separately.
  EXPECT_FLOAT_EQ(b[0], -1);
  EXPECT_FLOAT_EQ(b[1], -1);
  EXPECT_FLOAT_EQ(b[(T - 1) * 7 + 0], 1);
  EXPECT_FLOAT_EQ(b[(T - 1) * 7 + 1], 1);
  EXPECT_NEAR(b[100 * 7 + 1], (-10 + 20 * 100 / 199.0) / 10, 1e-5);  // range [-10, 10] -> x / 10
  EXPECT_EQ(b[50 * 7 + 2], 0.f);
  EXPECT_EQ(mb[50 * 7 + 2], 0);
  EXPECT_EQ(b[7 * 7 + 6], 1.f);
  // Inverse.
  n.invert(b.data(), T);
  for (int t = 0; t < T; ++t) {
    EXPECT_NEAR(b[t * 7 + 0], a[t * 7 + 0], 1e-5);
    EXPECT_NEAR(b[t * 7 + 1], a[t * 7 + 1], 1e-4);
  }
}

TEST(Normalization, OutliersAreClippedAtQuantiles) {
  const int T = 10000;
  std::vector<float> a(T * 7, 0.f);
  std::vector<uint8_t> m(T * 7, 0);
  for (int t = 0; t < T; ++t) {
    a[t * 7] = (t % 100) / 100.0f;  // uniform on [0, 0.99]
    if (t == 5) a[t * 7] = 1000.f;  // a glitch
    m[t * 7] = 1;
  }
  ActionStats s;
  s.add(a.data(), m.data(), T);
  Normalization n = compute_normalization(s, {});
  EXPECT_NEAR(n.dims[0].low, 0.01, 0.011);
  EXPECT_NEAR(n.dims[0].high, 0.98, 0.011);
  EXPECT_GT(n.dims[0].clipped_share, 0.005);
  EXPECT_LT(n.dims[0].clipped_share, 0.04);
  std::vector<float> glitch = {1000.f, 0, 0, 0, 0, 0, 0};
  std::vector<uint8_t> gm = {1, 0, 0, 0, 0, 0, 0};
  n.apply(glitch.data(), gm.data(), 1);
  EXPECT_FLOAT_EQ(glitch[0], 1.f);
}

TEST(Normalization, DownstreamKeepsDistributionAndJsonRoundTrips) {
  std::vector<float> a = {0.5f, 0, 0, 0, 0, 0, 1, -0.5f, 0, 0, 0, 0, 0, -1};
  std::vector<uint8_t> m = {1, 0, 0, 0, 0, 0, 1, 1, 0, 0, 0, 0, 0, 1};
  ActionStats s;
  s.add(a.data(), m.data(), 2);
  NormalizationOptions opt;
  opt.downstream = true;
  Normalization n = compute_normalization(s, opt);
  auto b = a;
  n.apply(b.data(), nullptr, 2);
  EXPECT_EQ(b, a);
  auto j = n.to_json();
  EXPECT_EQ(j["mode"], "downstream");
  auto back = Normalization::from_json(j);
  ASSERT_TRUE(back.ok());
  EXPECT_EQ(back->to_json(), j);
}

TEST(ActionStats, MergeMatchesSinglePass) {
  std::vector<float> a(70), b(70);
  std::vector<uint8_t> m(70, 1);
  for (int i = 0; i < 70; ++i) {
    a[i] = static_cast<float>(i);
    b[i] = static_cast<float>(-i);
  }
  ActionStats one, x, y;
  one.add(a.data(), m.data(), 10);
  one.add(b.data(), m.data(), 10);
  x.add(a.data(), m.data(), 10);
  y.add(b.data(), m.data(), 10);
  x.merge(y);
  EXPECT_EQ(x.steps(), 20u);
  for (int d = 0; d < 7; ++d) {
    EXPECT_EQ(x.dim(d).count, one.dim(d).count);
    EXPECT_DOUBLE_EQ(x.dim(d).mean(), one.dim(d).mean());
    EXPECT_EQ(x.dim(d).min, one.dim(d).min);
    EXPECT_EQ(x.dim(d).max, one.dim(d).max);
  }
}

}  // namespace
}  // namespace rold::normalize
