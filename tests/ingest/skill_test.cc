#include "skill.h"

#include <gtest/gtest.h>

namespace rold::ingest {
namespace {

TEST(InstructionVerb, FirstWordLettersOnlyLowercased) {
  const struct {
    const char* instruction;
    const char* verb;
  } cases[] = {
      {"Pick up the red block.", "pick"},
      {"pick", "pick"},
      {"", ""},
      {"   \t", ""},
      {"  ...Open, the drawer", "open"},
      {"PUSH the button", "push"},
      {"\"Stack\" the cubes", "stack"},
      {"1. Lift the can", "lift"},
      {"don't move", "dont"},
      {"42 !!", ""},
      {"\xc3\x96" "ffne die T\xc3\xbcr", "\xc3\x96" "ffne"},  // non-ASCII letters kept as they are
  };
  for (const auto& c : cases) EXPECT_EQ(instruction_verb(c.instruction), c.verb) << '"' << c.instruction << '"';
}

FeatureLeaf skill_leaf(FeatureLeaf::Kind kind, const std::string& dtype) {
  FeatureLeaf l;
  l.path = std::string(kSkillLeaf);
  l.kind = kind;
  l.dtype = dtype;
  return l;
}

TEST(EpisodeSkill, TheSourceLabelFirstThenTheVerb) {
  const std::vector<std::string> instruction = {"Open the drawer", "Open the drawer"};
  RawEpisode raw;
  EXPECT_EQ(episode_skill(raw, instruction).value(), "open");
  EXPECT_EQ(episode_skill(raw, {}).value(), "");
  raw.skill = "open_drawer";  // robomimic's attribute
  EXPECT_EQ(episode_skill(raw, instruction).value(), "open_drawer");
  raw.skill.clear();
  const FeatureLeaf text = skill_leaf(FeatureLeaf::Kind::kText, "string");
  LeafValue v;
  v.spec = &text;
  v.steps = 1;
  v.bytes = {"lift"};
  raw.leaves.emplace(std::string(kSkillLeaf), v);
  EXPECT_EQ(episode_skill(raw, instruction).value(), "lift");
  raw.leaves.at(std::string(kSkillLeaf)).bytes = {""};  // an empty label: the verb
  EXPECT_EQ(episode_skill(raw, instruction).value(), "open");
}

TEST(EpisodeSkill, ASourceLabelThatIsNotOneStringNamesTheLeaf) {
  const FeatureLeaf number = skill_leaf(FeatureLeaf::Kind::kTensor, "int64");
  RawEpisode raw;
  LeafValue v;
  v.spec = &number;
  v.steps = 1;
  v.numbers = {3};
  raw.leaves.emplace(std::string(kSkillLeaf), v);
  auto r = episode_skill(raw, {"pick"});
  ASSERT_FALSE(r.ok());
  EXPECT_EQ(r.status().code(), StatusCode::kDataError);
  EXPECT_EQ(r.status().key(), kSkillLeaf);
  EXPECT_EQ(r.status().message(), "expected one string per episode (a Text feature), got 1 numbers");
}

}  // namespace
}  // namespace rold::ingest
