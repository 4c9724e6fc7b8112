#include "rold/shards/synthetic.h"

#include <gtest/gtest.h>

#include "testing.h"

namespace rold::shards {
namespace {

TEST(Synthetic, ValuesEncodeTheirIds) {
  Episode e;
  SyntheticOptions o = testing::small_options("s");
  make_synthetic_episode(123, o, &e);
  ASSERT_TRUE(e.validate().ok());
  EXPECT_EQ(e.source_episode_index, 123);
  EXPECT_GE(e.num_steps, o.min_steps);
  EXPECT_LE(e.num_steps, o.max_steps);
  EXPECT_EQ(e.action[1 * 7 + 0], 123 * 1000 + 1);   // step 1, dim 0
  EXPECT_EQ(e.action[2 * 7 + 3], 123 * 1000 + 2 + 0.375f);
  EXPECT_TRUE(check_synthetic_episode(e, o).ok());
}

TEST(Synthetic, CheckFindsEveryKindOfDifference) {
  SyntheticOptions o = testing::small_options("s");
  std::vector<std::pair<std::function<void(Episode&)>, std::string>> cases = {
      {[](Episode& e) { e.action[3] += 1; }, "steps/action"},
      {[](Episode& e) { e.action_mask[0] ^= 1; }, "steps/action_mask"},
      {[](Episode& e) { e.state[0] = 0; }, "steps/observation/state"},
      {[](Episode& e) { e.views[1].jpeg[1][5] ^= 1; }, "steps/observation/wrist_image/jpeg"},
      {[](Episode& e) { e.views[0].feature[2] ^= 1; }, "steps/observation/image/feature"},
      {[](Episode& e) { e.source_episode_index = 10; }, "episode_metadata/num_steps"},
      {[](Episode& e) { e.subset = "t"; }, "episode_metadata/subset"},
  };
  for (auto& [damage, key] : cases) {
    Episode e;
    make_synthetic_episode(7, o, &e);
    damage(e);
    Status s = check_synthetic_episode(e, o);
    ASSERT_FALSE(s.ok()) << key;
    EXPECT_EQ(s.key(), key) << s.to_string();
  }
}

}  // namespace
}  // namespace rold::shards
