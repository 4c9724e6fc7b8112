#include "rold/shards/clock.h"

#include <cstdlib>
#include <ctime>

namespace rold::shards {

std::string utc_iso8601(int64_t unix_seconds) {
  const std::time_t t = static_cast<std::time_t>(unix_seconds);
  std::tm tm{};
  gmtime_r(&t, &tm);
  char buf[32];
  std::strftime(buf, sizeof buf, "%Y-%m-%dT%H:%M:%SZ", &tm);
  return buf;
}

// SOURCE_DATE_EPOCH (reproducible-builds.org), when set, stands for the current time: two
// runs of one command then write byte-identical manifests (tests/reliability compares them).
std::string utc_now() {
  if (const char* fixed = std::getenv("SOURCE_DATE_EPOCH"); fixed && *fixed)
    return utc_iso8601(std::strtoll(fixed, nullptr, 10));
  return utc_iso8601(static_cast<int64_t>(std::time(nullptr)));
}

}  // namespace rold::shards
