// check_yaml_tree: untrusted YAML refused before a reader walks it (cycles, alias bombs,
// nesting, bytes that are not UTF-8), with where the problem is.
#include "rold/shards/yaml_tree.h"

#include <gtest/gtest.h>

#include <string>

#include <yaml-cpp/yaml.h>

namespace rold::shards {
namespace {

std::string check(const std::string& text) {
  Status s = check_yaml_tree(YAML::Load(text));
  if (s.ok()) return "ok";
  EXPECT_EQ(s.code(), StatusCode::kInvalidArgument);
  return s.message();
}

TEST(YamlTree, OrdinaryDocumentsPass) {
  EXPECT_EQ(check("a: 1\nb: [x, \"y\", {c: caf\xc3\xa9}]\nd: &d {e: 2}\nf: *d\n"), "ok");
  EXPECT_EQ(check(""), "ok");
}

// Found by registry_fuzz: an alias inside its own anchor is a cycle in yaml-cpp's tree, and
// every recursive reader (the registry's UTF-8 walk, the configuration's YAML -> JSON, the
// emitter of rold train's --set) overflowed the stack on it.
TEST(YamlTree, AnAliasInsideItsOwnAnchorIsRefused) {
  const std::string m = check("version: 1\nsubsets:\n  a: &entry\n    b: *entry\n");
  EXPECT_NE(m.find(": nested deeper than 64 levels (an alias inside its own anchor?)"), std::string::npos) << m;
  EXPECT_EQ(m.rfind("line ", 0), 0u) << m;
  EXPECT_NE(check("a: &x [1, *x]\n").find("nested deeper than 64"), std::string::npos);
}

TEST(YamlTree, AliasesOfAliasesThatMultiplyAreRefused) {
  // ten levels of ten aliases: 10^10 nodes to a reader, a few hundred bytes of text
  std::string text = "l0: &l0 [a, a, a, a, a, a, a, a, a, a]\n";
  for (int i = 1; i < 10; ++i) {
    text += "l" + std::to_string(i) + ": &l" + std::to_string(i) + " [";
    for (int k = 0; k < 10; ++k) text += (k ? ", *l" : "*l") + std::to_string(i - 1);
    text += "]\n";
  }
  const std::string m = check(text);
  EXPECT_NE(m.find("more than 100000 nodes once its aliases are expanded"), std::string::npos) << m;
  // four levels (10^4 nodes) are a document like another
  EXPECT_EQ(check(text.substr(0, text.find("l4:"))), "ok");
}

TEST(YamlTree, NestingIsBounded) {
  EXPECT_EQ(check(std::string(64, '[') + std::string(64, ']')), "ok");
  const std::string m = check(std::string(65, '[') + std::string(65, ']'));
  EXPECT_EQ(m, "line 1, column 65: nested deeper than 64 levels (an alias inside its own anchor?)");
}

TEST(YamlTree, ScalarsThatAreNotUtf8OnceDecodedAreRefusedWhereTheyStand) {
  EXPECT_EQ(check("a: 1\nb: \"x\\_\"\n"),
            "line 2, column 4: the scalar is not UTF-8 once its escapes are decoded (\\N and \\_ are not "
            "supported; write the character itself)");
  EXPECT_EQ(check("a: 1\n\"k\\N\": 2\n").rfind("line 2, column 1: the scalar is not UTF-8", 0), 0u);
  EXPECT_EQ(check("a: \"caf\\xe9\"\n"), "ok");  // \x escapes are code points, written as UTF-8
}

}  // namespace
}  // namespace rold::shards
