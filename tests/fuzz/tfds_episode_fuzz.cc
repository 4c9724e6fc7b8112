// libFuzzer target: decode_tfds_episode, the serialized Example -> typed, shaped episode
// decoder, with the dict family's spec (tfds_seeds.cc). Beyond "no crash": an error is a
// DataError or DataLoss naming file and offset (and the key, for a DataError); a decoded
// episode has every declared leaf, per-step leaves of the same step count with exactly
// steps x per-step-size numbers or steps byte strings, episode-level leaves of one step,
// bools in {0, 1}; decoding again into the used buffers gives the same episode.
#include <cstdint>
#include <string>
#include <string_view>

#include "fuzz_check.h"
#include "rold/ingest/tfds.h"
#include "tfds_seeds.h"

namespace {

bool same(const rold::ingest::RawEpisode& a, const rold::ingest::RawEpisode& b) {
  if (a.num_steps != b.num_steps || a.leaves.size() != b.leaves.size()) return false;
  for (const auto& [k, v] : a.leaves) {
    const rold::ingest::LeafValue* w = b.find(k);
    if (!w || w->steps != v.steps || w->bytes != v.bytes || w->numbers.size() != v.numbers.size()) return false;
    for (size_t i = 0; i < v.numbers.size(); ++i)  // NaN payloads compare by bits
      if (std::string_view(reinterpret_cast<const char*>(&v.numbers[i]), 8) !=
          std::string_view(reinterpret_cast<const char*>(&w->numbers[i]), 8))
        return false;
  }
  return true;
}

}  // namespace

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  using namespace rold::ingest;
  const FeatureSpec& spec = rold::fuzz::tfds_episode_spec();
  FUZZ_CHECK(!spec.leaves.empty());
  const std::string_view input(reinterpret_cast<const char*>(data), size);
  rold::shards::ExampleView view;
  RawEpisode ep;
  rold::Status st = decode_tfds_episode(spec, input, "fuzz/shard.tfrecord", 123, &ep, &view);
  if (!st.ok()) {
    FUZZ_CHECK(st.code() == rold::StatusCode::kDataError || st.code() == rold::StatusCode::kDataLoss);
    FUZZ_CHECK(st.file() == "fuzz/shard.tfrecord" && st.offset() == 123u);
    if (st.code() == rold::StatusCode::kDataError) FUZZ_CHECK(spec.find(st.key()) != nullptr);
    return 0;
  }
  FUZZ_CHECK(ep.leaves.size() == spec.leaves.size() && ep.num_steps >= 0);
  for (const FeatureLeaf& leaf : spec.leaves) {
    const LeafValue* v = ep.find(leaf.path);
    FUZZ_CHECK(v != nullptr && v->spec == &leaf);
    FUZZ_CHECK(v->steps == (leaf.per_step ? ep.num_steps : 1));
    if (leaf.is_numeric()) {
      FUZZ_CHECK(static_cast<int64_t>(v->numbers.size()) == v->steps * leaf.elements_per_step());
      if (leaf.dtype == "bool")
        for (double x : v->numbers) FUZZ_CHECK(x == 0.0 || x == 1.0);
    } else {
      FUZZ_CHECK(static_cast<int64_t>(v->bytes.size()) == v->steps);
    }
  }
  RawEpisode again = ep;  // used buffers
  FUZZ_CHECK(decode_tfds_episode(spec, input, "fuzz/shard.tfrecord", 123, &again, &view).ok());
  FUZZ_CHECK(same(ep, again));
  return 0;
}
