#include "rold/shards/yaml_tree.h"

#include <string>

#include <yaml-cpp/yaml.h>

#include "rold/shards/utf8.h"

namespace rold::shards {
namespace {

Status at(const YAML::Node& n, const std::string& what) {
  const YAML::Mark m = n.Mark();
  return invalid_argument("line " + std::to_string(m.line + 1) + ", column " + std::to_string(m.column + 1) + ": " +
                          what);
}

Status walk(const YAML::Node& n, int depth, int64_t* visited) {
  if (++*visited > kYamlMaxNodes)
    return at(n, "more than " + std::to_string(kYamlMaxNodes) +
                     " nodes once its aliases are expanded (aliases of aliases multiply)");
  if (n.IsScalar()) {
    if (utf8_invalid_at(n.Scalar()) != std::string::npos)
      return at(n,
                "the scalar is not UTF-8 once its escapes are decoded (\\N and \\_ are not supported; write the "
                "character itself)");
    return Status::ok_status();
  }
  if (!n.IsMap() && !n.IsSequence()) return Status::ok_status();
  if (depth >= kYamlMaxDepth)
    return at(n, "nested deeper than " + std::to_string(kYamlMaxDepth) + " levels (an alias inside its own anchor?)");
  for (auto it = n.begin(); it != n.end(); ++it) {
    if (n.IsMap()) {
      ROLD_RETURN_IF_ERROR(walk(it->first, depth + 1, visited));
      ROLD_RETURN_IF_ERROR(walk(it->second, depth + 1, visited));
    } else {
      ROLD_RETURN_IF_ERROR(walk(*it, depth + 1, visited));
    }
  }
  return Status::ok_status();
}

}  // namespace

Status check_yaml_tree(const YAML::Node& root) {
  int64_t visited = 0;
  return walk(root, 0, &visited);
}

}  // namespace rold::shards
