#include "seed_corpus.h"

#include <cstdint>

#include "rold/shards/episode.h"
#include "rold/shards/record.h"
#include "rold/shards/synthetic.h"
#include "shards/proto_wire.h"

namespace rold::fuzz {

using testing::entry;  // the hand-written wire forms, for what rold's encoder never emits
using testing::Wire;

std::vector<std::string> example_seeds() {
  std::vector<std::string> seeds;
  shards::EpisodeEncoder encoder;
  shards::Episode e;
  for (uint64_t id = 0; id < 6; ++id) {
    shards::SyntheticOptions o;
    o.min_steps = 1;
    o.max_steps = 3;
    o.views = static_cast<int>(id % 3);
    o.images = id % 2 == 0;
    o.image_bytes = 6;
    o.feature_dim = o.images ? static_cast<int>(id % 2) * 2 : 2;
    o.state_dim = static_cast<int>(id % 3);
    o.language_embedding_dim = static_cast<int>(id % 2) * 2;
    shards::make_synthetic_episode(id, o, &e);
    encoder.encode(e, &seeds.emplace_back());
  }
  // Unpacked floats and int64s, split lists, unknown fields, a repeated key, value first.
  const std::string unpacked =
      Wire()
          .len(1, Wire()
                      .len(1, entry("steps/action", Wire().len(2, Wire().f32(1, 1.0f).f32(1, 2.0f).s).s))
                      .len(1, entry("episode_metadata/num_steps", Wire().len(3, Wire().field_varint(1, 1).s).s))
                      .len(1, Wire()
                                  .len(2, Wire()
                                              .len(3, Wire()
                                                          .field_varint(1, static_cast<uint64_t>(-1))
                                                          .len(1, std::string("\x01", 1))
                                                          .s)
                                              .s)
                                  .len(1, "steps/is_first")
                                  .s)
                      .len(1, entry("episode_metadata/num_steps", Wire().len(3, Wire().field_varint(1, 2).s).s))
                      .field_varint(9, 7)
                      .s)
          .len(3, "unknown")
          .s;
  seeds.push_back(unpacked);
  seeds.push_back("");  // the empty Example
  // An empty packed FloatList as the first float values: valid (libprotobuf accepts it); once
  // made UBSan report memcpy(nullptr, ..., 0) in parse_list (found by example_parser_fuzz).
  seeds.push_back(Wire().len(1, Wire().len(1, entry("a", Wire().len(2, Wire().len(1, "").s).s)).s).s);
  // The same for int64s and bytes, and an empty Feature.
  seeds.push_back(Wire()
                      .len(1, Wire()
                                  .len(1, entry("i", Wire().len(3, Wire().len(1, "").s).s))
                                  .len(1, entry("b", Wire().len(1, Wire().len(1, "").s).s))
                                  .len(1, entry("n", ""))
                                  .s)
                      .s);
  return seeds;
}

std::vector<std::string> record_seeds() {
  std::vector<std::string> examples = example_seeds();
  std::vector<std::string> seeds;
  seeds.emplace_back();  // an empty file: zero records
  std::string s;
  shards::append_record("", &s);  // empty payload
  seeds.push_back(s);
  s.clear();
  shards::append_record("hello", &s);  // formats.md 1.2
  seeds.push_back(s);
  for (size_t n = 1; n <= 4; ++n) {
    s.clear();
    for (size_t i = 0; i < n; ++i) shards::append_record(examples[(n + i) % examples.size()], &s);
    seeds.push_back(s);
  }
  return seeds;
}

}  // namespace rold::fuzz
