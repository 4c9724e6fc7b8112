// Untrusted YAML (the subset registry, the training and experiment configurations, the
// server's configuration), checked once after yaml-cpp has parsed it and before anything
// walks it. yaml-cpp makes an alias the very node of its anchor, so an alias inside its own
// anchor (`a: &x {b: *x}`) is a cycle on which every recursive reader overflows the stack,
// and aliases of aliases expand exponentially ("billion laughs": ten levels of ten aliases
// are 10^10 nodes to a reader); and it decodes the escapes \N and \_ to the single bytes
// 0x85 and 0xA0, which are not UTF-8 (the JSON rold writes from these texts must be).
#pragma once

#include <cstdint>

#include "rold/shards/status.h"

namespace YAML {
class Node;
}

namespace rold::shards {

constexpr int kYamlMaxDepth = 64;  // nesting of mappings and sequences
constexpr int64_t kYamlMaxNodes =
    100'000;  // nodes a reader visits, aliases expanded (a registry of 70 subsets: ~5,000)

// Walks the tree as a reader does (aliases expanded) and refuses, as an InvalidArgument whose
// message starts with "line L, column C: " (1-based) where the problem is: nesting deeper than
// kYamlMaxDepth, more than kYamlMaxNodes nodes, a key or scalar that is not UTF-8 once decoded.
Status check_yaml_tree(const YAML::Node& root);

}  // namespace rold::shards
