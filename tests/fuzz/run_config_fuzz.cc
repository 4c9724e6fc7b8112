// libFuzzer target: trainer::RunConfig::from_yaml_text (the training configuration,
// docs/training.md). Beyond "no crash": an error is an InvalidArgument whose message starts
// with the configuration's name; a parsed configuration validates, has phases of > 0 steps,
// and its run.json form (to_json, written with dump as rold train does) reads back as YAML to
// a configuration with the same JSON and the same resume fingerprint.
#include <cstdint>
#include <string>

#include "fuzz_check.h"
#include "rold/trainer/run.h"

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  using rold::trainer::RunConfig;
  const std::string input(reinterpret_cast<const char*>(data), size);
  auto r = RunConfig::from_yaml_text(input, "fuzz/train.yaml");
  if (!r.ok()) {
    FUZZ_CHECK(r.status().code() == rold::StatusCode::kInvalidArgument);
    FUZZ_CHECK(r.status().message().rfind("fuzz/train.yaml: ", 0) == 0);
    return 0;
  }
  const RunConfig& c = *r;
  FUZZ_CHECK(c.validate().ok());
  const auto phases = c.phases();
  FUZZ_CHECK(!phases.empty());
  for (const auto& p : phases) FUZZ_CHECK(p.steps > 0);
  const std::string written = c.to_json().dump(2);  // run.json
  auto again = RunConfig::from_yaml_text(written, "fuzz/run.json");
  FUZZ_CHECK(again.ok());
  FUZZ_CHECK(again->to_json() == c.to_json());
  FUZZ_CHECK(again->fingerprint() == c.fingerprint());
  return 0;
}
