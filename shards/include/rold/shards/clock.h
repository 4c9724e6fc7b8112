// Wall-clock time as text, for the records people read (manifests, checkpoint states, status
// files): ISO 8601 in UTC to the second, "2026-12-20T12:00:00Z".
#pragma once

#include <cstdint>
#include <string>

namespace rold::shards {

std::string utc_iso8601(int64_t unix_seconds);
std::string utc_now();  // utc_iso8601 of the current time, or of $SOURCE_DATE_EPOCH when set

}  // namespace rold::shards
