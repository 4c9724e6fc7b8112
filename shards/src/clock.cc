#include "rold/shards/clock.h"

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

std::string utc_now() { return utc_iso8601(static_cast<int64_t>(std::time(nullptr))); }

}  // namespace rold::shards
