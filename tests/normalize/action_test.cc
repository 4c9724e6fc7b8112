#include "rold/normalize/action.h"

#include <cmath>

#include <gtest/gtest.h>

namespace rold::normalize {
namespace {

using K = GripperConvention::Kind;

std::vector<float> grip(const GripperConvention& g, std::vector<double> raw) {
  std::vector<float> out(raw.size());
  map_gripper(g, raw.data(), static_cast<int64_t>(raw.size()), out.data(), 1);
  return out;
}

TEST(Gripper, ConventionTable) {
  struct Case {
    const char* name;
    GripperConvention g;
    std::vector<double> raw;
    std::vector<float> want;
  };
  const Case cases[] = {
      // Binary 0/1, raw 1 = close (stanford_hydra, austin_*).
      {"binary close+", {K::kBinary, true, 0.5, 0, 1}, {0, 1, 1, 0}, {-1, 1, 1, -1}},
      // bridge open_gripper: True = open.
      {"binary open+", {K::kBinary, false, 0.5, 0, 1}, {1, 0, 0, 1}, {-1, 1, 1, -1}},
      // +-1 binary, raw +1 = close (viola).
      {"binary +-1", {K::kBinary, true, 0.0, -1, 1}, {-1, 1, -1}, {-1, 1, -1}},
      // Continuous width in [0, 0.08] where high = open.
      {"continuous open+", {K::kContinuous, false, 0.04, 0, 0.08}, {0.08, 0.05, 0.01, 0.0}, {-1, -1, 1, 1}},
      // Relative +1 close / -1 open / 0 no change (fractal, threshold 0.1 as Octo).
      {"relative", {K::kRelative, true, 0.1, -1, 1}, {0, 0.05, 1, 0, 0, -1, 0}, {-1, -1, 1, 1, 1, -1, -1}},
      // Relative with the opposite sign.
      {"relative flipped", {K::kRelative, false, 0.1, -1, 1}, {-1, 0, 1}, {1, 1, -1}},
      {"none", {K::kNone, true, 0.5, 0, 1}, {5, 6}, {0, 0}},
  };
  for (const auto& c : cases) EXPECT_EQ(grip(c.g, c.raw), c.want) << c.name;
}

TEST(Gripper, Violations) {
  GripperConvention bin{K::kBinary, true, 0.5, 0, 1};
  std::vector<double> ok = {0, 1, 1, 0}, bad = {0, 0.5, 1, 2, NAN};
  EXPECT_EQ(gripper_violations(bin, ok.data(), 4), 0);
  EXPECT_EQ(gripper_violations(bin, bad.data(), 5), 3);
  GripperConvention cont{K::kContinuous, true, 0.5, 0, 1};
  EXPECT_EQ(gripper_violations(cont, bad.data(), 5), 2);
}

TEST(ActionMapping, FlatDeltaWithPadding) {
  // language_table style: 2-D planar action.
  ActionMapping m;
  m.index = {0, 1, -1, -1, -1, -1, -1};
  std::vector<double> src = {0.1, 0.2, 0.3, 0.4};
  std::vector<float> a;
  std::vector<uint8_t> mask;
  ASSERT_TRUE(map_action(m, src, 2, 2, &a, &mask).ok());
  EXPECT_EQ(a, (std::vector<float>{0.1f, 0.2f, 0, 0, 0, 0, 0, 0.3f, 0.4f, 0, 0, 0, 0, 0}));
  EXPECT_EQ(mask, (std::vector<uint8_t>{1, 1, 0, 0, 0, 0, 0, 1, 1, 0, 0, 0, 0, 0}));
}

TEST(ActionMapping, AbsoluteQuaternionToDeltaEuler) {
  // [x, y, z, qx, qy, qz, qw, gripper]: yaw grows 0.1 rad per step, x by 2 cm.
  ActionMapping m;
  m.index = {0, 1, 2, -1, -1, -1, 7};
  m.rotation = RotationRepr::kQuaternionXyzw;
  m.rotation_offset = 3;
  m.absolute = true;
  m.gripper = {K::kBinary, false, 0.5, 0, 1};  // 1 = open
  std::vector<double> src;
  for (int t = 0; t < 3; ++t) {
    double yaw = 0.1 * t;
    std::vector<double> row = {0.5 + 0.02 * t, 0.0, 0.1, 0, 0, std::sin(yaw / 2), std::cos(yaw / 2),
                               t == 0 ? 1.0 : 0.0};
    src.insert(src.end(), row.begin(), row.end());
  }
  std::vector<float> a;
  std::vector<uint8_t> mask;
  ASSERT_TRUE(map_action(m, src, 8, 3, &a, &mask).ok());
  for (int t = 0; t < 2; ++t) {
    EXPECT_NEAR(a[t * 7 + 0], 0.02, 1e-6);
    EXPECT_NEAR(a[t * 7 + 5], 0.1, 1e-6);
    EXPECT_NEAR(a[t * 7 + 3], 0.0, 1e-6);
  }
  for (int d = 0; d < 6; ++d) EXPECT_EQ(a[14 + d], 0.f);  // the last step has no successor
  EXPECT_EQ(a[6], -1.f);
  EXPECT_EQ(a[13], 1.f);
  EXPECT_EQ(std::vector<uint8_t>(mask.begin(), mask.begin() + 7), (std::vector<uint8_t>{1, 1, 1, 1, 1, 1, 1}));
}

TEST(ActionMapping, ScaleAndDegrees) {
  ActionMapping m;  // ucsd_kitchen style: millimetres and degrees
  m.index = {0, 1, 2, 3, 4, 5, -1};
  m.rotation = RotationRepr::kEulerDegrees;
  m.scale = {0.001, 0.001, 0.001, 1, 1, 1, 1};
  std::vector<double> src = {10, 20, 30, 90, 0, -45};
  std::vector<float> a;
  std::vector<uint8_t> mask;
  ASSERT_TRUE(map_action(m, src, 6, 1, &a, &mask).ok());
  EXPECT_NEAR(a[0], 0.01, 1e-7);
  EXPECT_NEAR(a[2], 0.03, 1e-7);
  EXPECT_NEAR(a[3], M_PI / 2, 1e-6);
  EXPECT_NEAR(a[5], -M_PI / 4, 1e-6);
  EXPECT_EQ(mask[6], 0);
}

TEST(ActionMapping, MappingThatDoesNotFit) {
  ActionMapping m;
  m.index = {0, 1, 2, -1, -1, -1, 7};
  m.gripper.kind = K::kBinary;
  EXPECT_EQ(m.check(7).message(), "slot gripper maps source dimension 7, but the source action has 7 dimensions");
  m.rotation = RotationRepr::kQuaternionXyzw;
  m.rotation_offset = 5;
  EXPECT_EQ(m.check(8).message(),
            "rotation quaternion_xyzw needs 4 source dimensions from offset 5, but the source action has 8");
  ActionMapping g;
  g.index = {0, -1, -1, -1, -1, -1, 1};
  EXPECT_EQ(g.check(2).message(), "the gripper slot and the gripper convention must be declared together");
}

}  // namespace
}  // namespace rold::normalize
