// Seed inputs for the fuzz targets, made by code from the synthetic generator (no blobs in
// the repository): valid inputs the mutations start from.
#pragma once

#include <string>
#include <vector>

namespace rold::fuzz {

// Serialized tf.train.Examples: small synthetic episodes of several shapes, and valid but
// unusual wire forms (unpacked numbers, split lists, unknown fields, repeated keys).
std::vector<std::string> example_seeds();

// TFRecord streams: 0..4 framed records of the example seeds, an empty payload, formats.md's
// "hello" record.
std::vector<std::string> record_seeds();

}  // namespace rold::fuzz
