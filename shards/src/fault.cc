#include "rold/shards/fault.h"

#include <csignal>

#include <atomic>
#include <cstdlib>
#include <string>

namespace rold::shards {
namespace {

// ROLD_FAULT, parsed once: the point and which pass of it kills.
struct FaultSpec {
  std::string point;  // empty: no fault injected
  long pass = 1;
  std::atomic<long> seen{0};
};

FaultSpec* parse_fault_spec() {
  auto* s = new FaultSpec;  // never freed: read until the process ends
  const char* env = std::getenv("ROLD_FAULT");
  if (!env || !*env) return s;
  std::string v(env);
  const size_t at = v.rfind('@');
  if (at != std::string::npos) {
    s->pass = std::strtol(v.c_str() + at + 1, nullptr, 10);
    v.resize(at);
  }
  s->point = v;
  return s;
}

}  // namespace

void fault_point(std::string_view point) {
  static FaultSpec& s = *parse_fault_spec();
  if (s.point.empty() || point != s.point) return;
  if (s.seen.fetch_add(1) + 1 == s.pass) ::raise(SIGKILL);
}

}  // namespace rold::shards
