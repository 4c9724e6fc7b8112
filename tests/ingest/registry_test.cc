#include "rold/ingest/registry.h"

#include <cstdlib>

#include <gtest/gtest.h>

namespace rold::ingest {
namespace {

std::string source_dir() {
  const char* d = std::getenv("ROLD_SOURCE_DIR");
  return d ? d : ROLD_TEST_SOURCE_DIR;
}

TEST(Registry, OxeRegistryCoversRoLDsSelection) {
  auto r = load_registry(source_dir() + "/configs/oxe.yaml");
  ASSERT_TRUE(r.ok()) << r.status().to_string();
  int included = 0;
  std::map<std::string, int> kinds;
  for (const auto& s : r->subsets) {
    if (s.include) {
      ++included;
      EXPECT_FALSE(s.views.empty()) << s.name;
      EXPECT_FALSE(s.canonical_view.empty()) << s.name;
    } else {
      kinds[s.exclude_kind]++;
      EXPECT_FALSE(s.exclude_reason.empty()) << s.name;
    }
  }
  EXPECT_EQ(included, 24);
  EXPECT_GE(kinds["navigation"], 1);
  EXPECT_GE(kinds["bimanual"], 1);
  EXPECT_GE(kinds["ambiguous_action"], 1);
  const SubsetConfig* bridge = r->find("bridge");
  ASSERT_NE(bridge, nullptr);
  EXPECT_FALSE(bridge->mapping.gripper.close_is_positive);  // open_gripper: True = open
  const SubsetConfig* iam = r->find("iamlab_cmu_pickup_insert_converted_externally_to_rlds");
  ASSERT_NE(iam, nullptr);
  EXPECT_EQ(iam->mapping.rotation, normalize::RotationRepr::kQuaternionXyzw);
  EXPECT_TRUE(iam->mapping.absolute);
  EXPECT_EQ(r->defaults.checks.min_steps, 16);
}

TEST(Registry, RobomimicRegistryIsDownstream) {
  auto r = load_registry(source_dir() + "/configs/robomimic.yaml");
  ASSERT_TRUE(r.ok()) << r.status().to_string();
  // robomimic's lift ph+mh+ph_object, can ph+mh, square ph+mh; the simulated suite's
  // insertion, button, drawer, assembly, hammer and bin ph+mh.
  EXPECT_EQ(r->subsets.size(), 19u);
  for (const auto& s : r->subsets) {
    EXPECT_EQ(s.format, "robomimic");
    EXPECT_TRUE(s.downstream);
  }
}

// The gap run_config_fuzz found, in the registry (registry_fuzz checks it since): its strings
// go into manifest.json, whose writer throws on bytes that are not UTF-8; such a registry is
// refused at parse time with the offset.
TEST(Registry, TextThatIsNotUtf8IsRefusedWithItsOffset) {
  auto r = parse_registry("subsets:\n  a: {include: false, exclude_kind: other, reason: caf\xe9}\n", "r.yaml");
  ASSERT_FALSE(r.ok());
  EXPECT_EQ(r.status().code(), StatusCode::kInvalidArgument);
  EXPECT_EQ(r.status().file(), "r.yaml");
  EXPECT_EQ(r.status().offset(), std::optional<uint64_t>(63));
  EXPECT_EQ(r.status().message(), "registry: not UTF-8 text (byte 63)");
  // UTF-8 text whose escapes (\_ and \N) yaml-cpp decodes to single bytes that are not UTF-8.
  auto esc = parse_registry("subsets:\n  a: {include: false, exclude_kind: other, reason: \"x\\_\"}\n", "r.yaml");
  ASSERT_FALSE(esc.ok());
  EXPECT_EQ(esc.status().file(), "r.yaml");
  EXPECT_EQ(esc.status().message(),
            "registry: line 2, column 52: the scalar is not UTF-8 once its escapes are decoded (\\N and \\_ are not "
            "supported; write the character itself)");
  auto key = parse_registry("subsets:\n  \"a\\N\": {include: false, exclude_kind: other, reason: x}\n", "r.yaml");
  ASSERT_FALSE(key.ok());
  EXPECT_NE(key.status().message().find("registry: line 2, column 3: "), std::string::npos) << key.status().to_string();
}

TEST(Registry, Errors) {
  struct Case {
    const char* text;
    const char* error;
  };
  const Case cases[] = {
      {"subsets: {a: {include: false}}",
       "r.yaml: key 'exclude_kind': registry: subset 'a': an excluded subset needs exclude_kind: navigation, "
       "bimanual, ambiguous_action, erratic or other"},
      {"subsets: {a: {action: {keys: [x], index: [0, 1]}}}",
       "r.yaml: key 'action.index': registry: subset 'a': needs 7 entries (x, y, z, roll, pitch, yaw, gripper), -1 "
       "or null = absent"},
      {"subsets: {a: {action: {keys: [x], index: [0, 1, 2, -1, -1, -1, -1], rotatoin: euler}}}",
       "r.yaml: key 'action.rotatoin': registry: subset 'a': unknown field (expected one of: absolute, index, keys, "
       "rotation, rotation_offset, scale)"},
      {"subsets: {a: {action: {keys: [x], index: [0, 1, 2, -1, -1, -1, 3]}}}",
       "r.yaml: key 'action': registry: subset 'a': the gripper slot and the gripper convention must be declared "
       "together"},
      {"subsets: {a: {action: {keys: [x], index: [0, 1, 2, -1, -1, -1, -1]}, views: {Front: observation/image}}}",
       "r.yaml: key 'views.Front': registry: subset 'a': view names must match [a-z0-9_]+ (not 'state')"},
      {"defaults: {jpeg_quality: 0}\nsubsets: {a: {include: false, exclude_kind: other, reason: r}}",
       "r.yaml: key 'defaults.jpeg_quality': registry: defaults: must be in 1..100"},
      {"version: 2\nsubsets: {}", "r.yaml: key 'version': registry: top level: only version 1 is supported"},
      {"subsets: [", nullptr},
  };
  for (const auto& c : cases) {
    auto r = parse_registry(c.text, "r.yaml");
    ASSERT_FALSE(r.ok()) << c.text;
    if (c.error) EXPECT_EQ(r.status().to_string(), c.error) << c.text;
    else EXPECT_EQ(r.status().message().rfind("registry: not valid YAML", 0), 0u) << r.status().to_string();
  }
}

}  // namespace
}  // namespace rold::ingest
