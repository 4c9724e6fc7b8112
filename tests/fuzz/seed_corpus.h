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

// safetensors files as shards::serialize_safetensors writes them (every dtype, scalars, empty
// tensors, metadata, a checkpoint-like config) and forms it does not (unsorted offsets,
// header padding), for safetensors_fuzz (file_seeds.cc).
std::vector<std::string> safetensors_seeds();

// latents.csv texts as tsne::format_latents_csv writes them and valid forms it does not
// (quoted fields with commas, quotes and newlines, CRLF), for latents_csv_fuzz.
std::vector<std::string> latents_csv_seeds();

// robomimic HDF5 files (formats.md 6.1) as in-memory file images: demos of several lengths,
// images, masks, env_args, fixed and variable-length strings, for robomimic_fuzz
// (robomimic_seeds.cc).
std::vector<std::string> robomimic_seeds();

// Subset registries (docs/registry.md: the TFDS and robomimic forms, exclusions, defaults)
// and training configurations (docs/training.md: every stage) as YAML, for registry_fuzz and
// run_config_fuzz (config_seeds.cc).
std::vector<std::string> registry_seeds();
std::vector<std::string> run_config_seeds();

// Requests of each type the server handles (fetch, encode, latents, act), in
// server_requests_fuzz.cc's byte layout (defined there: that target alone links the server).
std::vector<std::string> server_request_seeds();

}  // namespace rold::fuzz
