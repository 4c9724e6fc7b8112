// libFuzzer target: parse_example, then decode_episode. Beyond "no crash": a parsed view has
// unique sorted keys and byte values that point into the input; re-encoding the view with
// ExampleBuilder and parsing again gives the same content; parsing again into a used view
// gives the same result; a decoded episode validates, and encoding it, decoding that and
// encoding again gives the same bytes.
#include <bit>
#include <cstdint>
#include <string>
#include <string_view>
#include <vector>

#include "fuzz_check.h"
#include "rold/shards/episode.h"
#include "rold/shards/example.h"

namespace {

using rold::shards::ExampleView;
using rold::shards::FeatureKind;
using rold::shards::FeatureView;

bool inside(std::string_view part, std::string_view whole) {
  return part.empty() || (part.data() >= whole.data() && part.data() + part.size() <= whole.data() + whole.size());
}

bool same_content(const ExampleView& a, const ExampleView& b) {
  if (a.features().size() != b.features().size()) return false;
  for (size_t i = 0; i < a.features().size(); ++i) {
    const FeatureView& x = a.features()[i];
    const FeatureView& y = b.features()[i];
    if (x.key != y.key || x.kind != y.kind || x.count != y.count) return false;
    switch (x.kind) {
      case FeatureKind::kBytes:
        for (uint32_t k = 0; k < x.count; ++k)
          if (a.bytes(x)[k] != b.bytes(y)[k]) return false;
        break;
      case FeatureKind::kFloat:
        for (uint32_t k = 0; k < x.count; ++k)
          if (std::bit_cast<uint32_t>(a.floats(x)[k]) != std::bit_cast<uint32_t>(b.floats(y)[k])) return false;
        break;
      case FeatureKind::kInt64:
        for (uint32_t k = 0; k < x.count; ++k)
          if (a.int64s(x)[k] != b.int64s(y)[k]) return false;
        break;
      case FeatureKind::kNone:
        break;
    }
  }
  return true;
}

}  // namespace

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  using namespace rold::shards;
  const std::string_view input(reinterpret_cast<const char*>(data), size);
  ExampleView view;
  rold::Status s = parse_example(input, &view);
  if (!s.ok()) {
    FUZZ_CHECK(s.code() == rold::StatusCode::kDataLoss);
    FUZZ_CHECK(s.offset().has_value() && *s.offset() <= size);
    return 0;
  }
  const auto& fs = view.features();
  for (size_t i = 0; i < fs.size(); ++i) {
    FUZZ_CHECK(i == 0 || fs[i - 1].key < fs[i].key);  // sorted, a repeated key kept once
    FUZZ_CHECK(inside(fs[i].key, input));
    FUZZ_CHECK(view.find(fs[i].key) == &fs[i]);
    FUZZ_CHECK(fs[i].kind != FeatureKind::kNone || fs[i].count == 0);
    if (fs[i].kind == FeatureKind::kBytes)
      for (std::string_view b : view.bytes(fs[i])) FUZZ_CHECK(inside(b, input));
  }

  // Same input into a used view: same result.
  ExampleView reused = view;
  FUZZ_CHECK(parse_example(input, &reused).ok());
  FUZZ_CHECK(same_content(view, reused));

  // Canonical re-encoding keeps the content.
  ExampleBuilder builder;
  std::vector<std::vector<std::string_view>> byte_lists;
  byte_lists.reserve(fs.size());
  for (const FeatureView& f : fs) {
    switch (f.kind) {
      case FeatureKind::kBytes: {
        auto b = view.bytes(f);
        byte_lists.emplace_back(b.begin(), b.end());
        builder.add_bytes(f.key, std::span<const std::string_view>(byte_lists.back()));
        break;
      }
      case FeatureKind::kFloat:
        builder.add_floats(f.key, view.floats(f));
        break;
      case FeatureKind::kInt64:
        builder.add_int64s(f.key, view.int64s(f));
        break;
      case FeatureKind::kNone:
        break;  // the builder has no "no list" form
    }
  }
  std::string canonical;
  builder.serialize(&canonical);
  ExampleView again;
  FUZZ_CHECK(parse_example(canonical, &again).ok());
  size_t listed = 0;
  for (const FeatureView& f : fs) listed += f.kind != FeatureKind::kNone;
  FUZZ_CHECK(again.features().size() == listed);
  if (listed == fs.size()) FUZZ_CHECK(same_content(view, again));

  Episode episode;
  rold::Status d = decode_episode(view, &episode);
  if (!d.ok()) {
    FUZZ_CHECK(d.code() == rold::StatusCode::kDataError);
    return 0;
  }
  FUZZ_CHECK(episode.validate().ok());
  EpisodeEncoder encoder;
  std::string first, second;
  encoder.encode(episode, &first);
  ExampleView v2;
  FUZZ_CHECK(parse_example(first, &v2).ok());
  Episode back;
  FUZZ_CHECK(decode_episode(v2, &back).ok());
  encoder.encode(back, &second);
  FUZZ_CHECK(first == second);
  return 0;
}
