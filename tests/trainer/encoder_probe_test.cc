// trainer/src/encoder_probe.cc: the ridge probe recovers a linear target (R^2 ~ 1), finds
// nothing in noise (R^2 ~ 0), splits by episode; target parsing.
#include "rold/trainer/encoder_probe.h"

#include <gtest/gtest.h>

#include "rold/trainer/tensor.h"

namespace rold::trainer {
namespace {

ProbeData synthetic(int episodes, int frames, int features, uint64_t seed) {
  Rng rng(seed);
  ProbeData d;
  const int n = episodes * frames;
  d.rows = n;
  d.features = features;
  d.targets = 2;
  std::vector<double> w(features);
  for (int j = 0; j < features; ++j) w[j] = rng.normal();
  for (int i = 0; i < n; ++i) {
    double lin = 3.0;
    for (int j = 0; j < features; ++j) {
      d.x.push_back(rng.normal() * (j + 1));  // unequal scales
      lin += d.x.back() * w[j];
    }
    d.y.push_back(lin + 0.01 * rng.normal());  // linear in the features
    d.y.push_back(rng.normal());               // noise
    d.episode.push_back(i / frames);
  }
  d.target_names = {"linear", "noise"};
  return d;
}

TEST(RidgeProbe, LinearTargetIsRecoveredAndNoiseIsNot) {
  const ProbeData d = synthetic(30, 20, 12, 5);
  auto r = ridge_probe(d, ProbeOptions{});
  ASSERT_TRUE(r.ok()) << r.status().to_string();
  EXPECT_GT(r->r2[0], 0.999);
  EXPECT_LT(std::abs(r->r2[1]), 0.1);
  EXPECT_EQ(r->test_episodes, 6);
  EXPECT_EQ(r->train_episodes, 24);
  EXPECT_EQ(r->test_frames, 6 * 20);
  EXPECT_EQ(r->train_frames + r->test_frames, 600);
}

TEST(RidgeProbe, HeldOutEpisodesAreWholeEpisodes) {
  // The target is the episode's own random constant: frames of a seen episode would let a
  // probe that memorizes episodes score, held-out episodes do not (no feature carries it).
  Rng rng(9);
  ProbeData d;
  const int E = 20, F = 15;
  d.rows = E * F;
  d.features = 3;
  d.targets = 1;
  for (int e = 0; e < E; ++e) {
    const double c = rng.normal();
    for (int f = 0; f < F; ++f) {
      for (int j = 0; j < 3; ++j) d.x.push_back(rng.normal());
      d.y.push_back(c);
      d.episode.push_back(e);
    }
  }
  d.target_names = {"constant"};
  auto r = ridge_probe(d, ProbeOptions{});
  ASSERT_TRUE(r.ok());
  EXPECT_LT(r->r2[0], 0.1);
}

TEST(RidgeProbe, BadInputs) {
  ProbeData d = synthetic(2, 5, 3, 1);
  EXPECT_FALSE(ridge_probe(d, ProbeOptions{}).ok());  // 2 episodes
  d = synthetic(5, 5, 3, 1);
  ProbeOptions o;
  o.holdout = 1.5;
  EXPECT_FALSE(ridge_probe(d, o).ok());
}

TEST(ProbeTarget, Parse) {
  auto t = parse_probe_target("state:9:12");
  ASSERT_TRUE(t.ok());
  EXPECT_EQ(t->key, "state");
  EXPECT_EQ(t->from, 9);
  EXPECT_EQ(t->to, 12);
  t = parse_probe_target("state");
  ASSERT_TRUE(t.ok());
  EXPECT_EQ(t->to, -1);
  EXPECT_FALSE(parse_probe_target("state:3").ok());
  EXPECT_FALSE(parse_probe_target("state:3:2").ok());
  EXPECT_FALSE(parse_probe_target("state:a:2").ok());
  EXPECT_FALSE(parse_probe_target(":1:2").ok());
}

}  // namespace
}  // namespace rold::trainer
