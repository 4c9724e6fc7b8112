// libFuzzer target: tsne::parse_latents_csv (latents.csv, docs/server.md), read by `rold
// tsne` and the experiment's horizon study. Beyond "no crash": an error is a DataError
// naming the file (and line:column for a row's problem); a parsed table has at least one
// row, parallel columns and rows x dim finite latents; and format_latents_csv of it parses
// back to the same table, which formats to the same text.
#include <cmath>
#include <cstdint>
#include <string>

#include "fuzz_check.h"
#include "rold/tsne/latents_csv.h"

namespace {

bool same(const rold::tsne::LatentsTable& a, const rold::tsne::LatentsTable& b) {
  return a.dim == b.dim && a.subset == b.subset && a.skill == b.skill && a.instruction == b.instruction &&
         a.episode == b.episode && a.step == b.step && a.z == b.z;
}

}  // namespace

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  using namespace rold::tsne;
  const std::string input(reinterpret_cast<const char*>(data), size);
  auto r = parse_latents_csv(input, "fuzz/latents.csv");
  if (!r.ok()) {
    FUZZ_CHECK(r.status().code() == rold::StatusCode::kDataError);
    FUZZ_CHECK(r.status().message().rfind("fuzz/latents.csv:", 0) == 0);
    return 0;
  }
  const LatentsTable& t = *r;
  FUZZ_CHECK(t.rows() >= 1 && t.dim >= 1);
  FUZZ_CHECK(t.episode.size() == t.rows() && t.step.size() == t.rows() && t.skill.size() == t.rows() &&
             t.instruction.size() == t.rows());
  FUZZ_CHECK(t.z.size() == t.rows() * t.dim);
  for (float x : t.z) FUZZ_CHECK(std::isfinite(x));
  const std::string text = format_latents_csv(t);
  auto again = parse_latents_csv(text, "fuzz/again.csv");
  FUZZ_CHECK(again.ok());
  FUZZ_CHECK(same(t, *again));
  FUZZ_CHECK(format_latents_csv(*again) == text);
  return 0;
}
