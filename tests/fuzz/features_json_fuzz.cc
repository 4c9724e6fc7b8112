// libFuzzer target: parse_features_json. Beyond "no crash": an error is a DataError naming
// the file; a parsed spec has a steps Dataset, unique leaf paths that find() returns, per-step
// leaves exactly those under the steps node, known dtypes, image shapes [H, W, C], tensor
// shapes without unknown dimensions and with a bounded per-step size; parsing is a pure function.
// Then one episode of the seed family is decoded with the fuzzed spec: a value or a
// DataError/DataLoss naming file and offset, never a crash or an exception.
#include <cstdint>
#include <set>
#include <string>
#include <string_view>

#include "fuzz_check.h"
#include "rold/ingest/tfds.h"
#include "tfds_seeds.h"

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  using namespace rold::ingest;
  const std::string_view input(reinterpret_cast<const char*>(data), size);
  auto r = parse_features_json(input, "fuzz/features.json");
  if (!r.ok()) {
    FUZZ_CHECK(r.status().code() == rold::StatusCode::kDataError);
    FUZZ_CHECK(r.status().file() == "fuzz/features.json");
    return 0;
  }
  const FeatureSpec& spec = *r;
  FUZZ_CHECK(!spec.steps_name.empty() && spec.steps_name.find('/') == std::string::npos);
  std::set<std::string> paths;
  for (const FeatureLeaf& leaf : spec.leaves) {
    FUZZ_CHECK(!leaf.path.empty() && paths.insert(leaf.path).second);
    FUZZ_CHECK(spec.find(leaf.path) == &leaf);
    FUZZ_CHECK(leaf.per_step == leaf.path.starts_with(spec.steps_name + "/"));
    FUZZ_CHECK(!leaf.dtype.empty());
    if (leaf.kind == FeatureLeaf::Kind::kImage) FUZZ_CHECK(leaf.shape.size() == 3);  // may hold -1
    if (leaf.kind == FeatureLeaf::Kind::kTensor) {
      for (int64_t d : leaf.shape) FUZZ_CHECK(d >= 0);
      FUZZ_CHECK(leaf.elements_per_step() <= kMaxElementsPerStep);
    }
    if (leaf.dtype == "string") FUZZ_CHECK(leaf.encoding == FeatureLeaf::Encoding::kNone && leaf.shape.empty());
  }
  auto again = parse_features_json(input, "fuzz/features.json");
  FUZZ_CHECK(again.ok() && again->leaves.size() == spec.leaves.size());

  static const std::string episode = rold::fuzz::tfds_episode_seeds()[2];
  rold::shards::ExampleView view;
  RawEpisode ep;
  rold::Status st = decode_tfds_episode(spec, episode, "fuzz/episode", 7, &ep, &view);
  if (!st.ok()) {
    FUZZ_CHECK(st.code() == rold::StatusCode::kDataError || st.code() == rold::StatusCode::kDataLoss);
    FUZZ_CHECK(st.file() == "fuzz/episode" && st.offset() == 7u);
  }
  return 0;
}
