// libFuzzer target: ingest::parse_registry (the subset registry's YAML, docs/registry.md),
// then resolve_subset of every parsed subset against the TFDS dict family's features (the
// spec tfds_episode_fuzz decodes with). Beyond "no crash": an error is an InvalidArgument
// naming the registry file; a parsed registry has uniquely and validly named subsets sorted by
// name, included subsets with source action keys, a mapping whose structural check holds and
// a canonical view among their views, excluded ones with a kind and a reason; a resolution is
// a value or a DataError naming the subset and a key; the subsets' text goes into JSON (as
// the manifest and report do) without an exception; parsing is a pure function.
#include <cstdint>
#include <string>

#include <nlohmann/json.hpp>

#include "fuzz_check.h"
#include "rold/ingest/registry.h"
#include "tfds_seeds.h"

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  using namespace rold::ingest;
  const std::string input(reinterpret_cast<const char*>(data), size);
  auto r = parse_registry(input, "fuzz/registry.yaml");
  if (!r.ok()) {
    FUZZ_CHECK(r.status().code() == rold::StatusCode::kInvalidArgument);
    FUZZ_CHECK(r.status().file() == "fuzz/registry.yaml");
    return 0;
  }
  const Registry& reg = *r;
  FUZZ_CHECK(!reg.subsets.empty() && reg.path == "fuzz/registry.yaml");
  FUZZ_CHECK(reg.defaults.low_quantile < reg.defaults.high_quantile);
  const FeatureSpec& spec = rold::fuzz::tfds_episode_spec();
  for (size_t i = 0; i < reg.subsets.size(); ++i) {
    const SubsetConfig& s = reg.subsets[i];
    if (i) FUZZ_CHECK(reg.subsets[i - 1].name < s.name);
    FUZZ_CHECK(!s.name.empty() && reg.find(s.name) == &s);
    FUZZ_CHECK(s.format == "tfds" || s.format == "robomimic");
    FUZZ_CHECK(s.checks.min_steps >= 1);
    nlohmann::json text = {s.name, s.dataset, s.embodiment, s.exclude_reason, s.instruction, s.canonical_view};
    for (const ViewSpec& v : s.views) text.push_back(v.key);
    for (const std::string& k : s.action_keys) text.push_back(k);
    for (const std::string& k : s.state_keys) text.push_back(k);
    bool dumped = false;
    try {
      dumped = !text.dump().empty();
    } catch (const nlohmann::json::exception&) {
    }
    FUZZ_CHECK(dumped);
    if (!s.include) {
      FUZZ_CHECK(!s.exclude_kind.empty() && !s.exclude_reason.empty());
      continue;
    }
    FUZZ_CHECK(!s.action_keys.empty() && !s.embodiment.empty());
    FUZZ_CHECK(s.mapping.check(1 << 20).ok());
    if (!s.views.empty()) {
      bool found = false;
      for (const ViewSpec& v : s.views) found = found || v.name == s.canonical_view;
      FUZZ_CHECK(found);
    }
    auto res = resolve_subset(s, spec);
    if (!res.ok()) {
      FUZZ_CHECK(res.status().code() == rold::StatusCode::kDataError);
      FUZZ_CHECK(res.status().message().rfind("subset '" + s.name + "': ", 0) == 0 && !res.status().key().empty());
      continue;
    }
    FUZZ_CHECK(res->action.size() == s.action_keys.size() && res->views.size() == s.views.size());
    FUZZ_CHECK(res->state.size() == s.state_keys.size() && res->source_action_dim >= 0 && res->state_dim >= 0);
    FUZZ_CHECK(s.mapping.check(res->source_action_dim).ok());
  }
  auto again = parse_registry(input, "fuzz/registry.yaml");
  FUZZ_CHECK(again.ok() && again->subsets.size() == reg.subsets.size());
  return 0;
}
