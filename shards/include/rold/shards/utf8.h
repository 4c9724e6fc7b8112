// UTF-8 validation: JSON written by nlohmann's dump() (manifests, run.json, safetensors
// headers) must be UTF-8, or dump throws; so the parsers of text that ends up there (the
// subset registry, the training configuration) refuse other bytes with the offset.
#pragma once

#include <cstddef>
#include <string>
#include <string_view>

namespace rold::shards {

// The offset of the first byte that does not start a well-formed UTF-8 sequence (overlong
// forms, surrogates and code points above U+10FFFF are ill-formed), or npos when s is UTF-8.
size_t utf8_invalid_at(std::string_view s);

}  // namespace rold::shards
