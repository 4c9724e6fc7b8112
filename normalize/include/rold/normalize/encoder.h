// Frozen encoders run at ingest. Image: a built-in deterministic CNN (fixed weights drawn
// from a documented seed, spatially pooled to 512 floats) or a user's ONNX export through
// OpenCV cv::dnn ("onnx:PATH"). Text: a built-in hashed n-gram embedding (768-D,
// L2-normalized) or a table file (instruction -> vector). Outputs are stored as float16.
// An encoder object is not thread-safe: make one per worker.
#pragma once

#include <cstdint>
#include <map>
#include <memory>
#include <string>
#include <string_view>
#include <vector>

#include <opencv2/core.hpp>

#include "rold/normalize/image.h"
#include "rold/shards/status.h"

namespace rold::normalize {

// ---- images -----------------------------------------------------------------------

inline constexpr uint64_t kBuiltinImageSeed = 0x524f4c44;  // "ROLD"

class ImageEncoder {
 public:
  virtual ~ImageEncoder() = default;
  virtual int dim() const = 0;
  virtual std::string name() const = 0;  // recorded in the manifest, e.g. "builtin-cnn:seed=1380928580"
  // Encodes one 8-bit BGR image (any size) into dim() float values.
  virtual Status encode(const cv::Mat& bgr, float* out) = 0;
  // The same from YCbCr 4:2:0 planes (crop_resize_jpeg's output); by default through
  // to_bgr(planes).
  virtual Status encode_planes(const YCbCr420& planes, float* out);
};

// The built-in CNN: input resized to 32x32 (INTER_AREA; from planes, each plane resized, then
// the JFIF conversion to RGB in float), RGB scaled to [-2, 2];
// conv3x3/2 3->16, ReLU; conv3x3/2 16->32, ReLU; conv3x3/2 32->64, ReLU; conv1x1 64->512,
// ReLU; global average pool over the 4x4 grid -> 512. Weights He-uniform from
// splitmix64(seed) in layer order (row-major (k*k*cin) x cout), biases 0. About 1.2 M
// multiply-adds per image, so that it never bounds ingest (JPEG decode does).
std::unique_ptr<ImageEncoder> make_builtin_image_encoder(uint64_t seed = kBuiltinImageSeed);

// Which kernel the built-in CNN's products use: 0 portable (std::fma), 1 AVX2+FMA, 2 AVX-512
// (capped at what the CPU has, the default). All give the same bits. Returns the previous
// level. For tests; not thread-safe.
int set_builtin_encoder_kernel(int level);

// A trained encoder (`rold encoder train`; the network is trainer/src/encoder_net.h's, run
// forward only in normalize/src/trained_encoder.cc): its input is the image resized
// (INTER_AREA, cv::resize) to S x S, RGB bytes in (y, x, c) order, each value scaled by
// trained_encoder_input_value. Training reads its frames through the same two functions.
inline float trained_encoder_input_value(uint8_t v) { return (static_cast<float>(v) / 255.0f - 0.5f) * 4.0f; }
void trained_encoder_pixels(const cv::Mat& bgr, int size, uint8_t* rgb);  // size*size*3 bytes

// Opens a trained encoder's .safetensors (metadata, tensor names, dtypes and shapes checked;
// errors name the file and key). expected_crc32c (8 hex digits, or "" for any) must be the
// CRC-32C of the whole file: a different one is an error naming the file, the expected and
// the actual checksum. name() is "trained:<absolute path>#crc32c=<8 hex digits>".
Result<std::unique_ptr<ImageEncoder>> load_trained_image_encoder(const std::string& path,
                                                                 const std::string& expected_crc32c = "");

// "builtin", "builtin:SEED", "trained:PATH[#crc32c=HEX]" or "onnx:PATH[?OPTIONS]" (the net's output is flattened; a 4-D
// output is average-pooled over its spatial dimensions). Input to ONNX nets: the image
// resized to size x size, NCHW, each value (pixel / 255 * range - mean[c]) / std[c] in the
// given channel order. OPTIONS: size=S&mean=a,b,c&std=a,b,c&order=rgb|bgr&range=1|255, any
// subset; the defaults (224, mean 0, std 1, rgb, range 1: RGB in [0, 1]) are those of
// "onnx:PATH". ImageNet-normalized nets such as R3M's ResNet export:
// "onnx:r3m.onnx?mean=0.485,0.456,0.406&std=0.229,0.224,0.225". name() records every option.
Result<std::unique_ptr<ImageEncoder>> make_image_encoder(const std::string& spec);

// ---- text -------------------------------------------------------------------------

class TextEncoder {
 public:
  virtual ~TextEncoder() = default;
  virtual int dim() const = 0;
  virtual std::string name() const = 0;
  virtual Status encode(std::string_view text, float* out) = 0;
};

// Lower-cased word unigrams, word bigrams and character trigrams, signed-hashed (FNV-1a 64)
// into dim buckets, then L2-normalized; empty text gives the zero vector.
std::unique_ptr<TextEncoder> make_hashed_text_encoder(int dim = 768);

// A JSON table {"dim": D, "embeddings": {"<instruction>": [D floats], ...}}; an instruction
// missing from the table is an error naming it.
Result<std::unique_ptr<TextEncoder>> load_table_text_encoder(const std::string& path);

// "hashed", "hashed:DIM" or "table:PATH". ("source", the dataset's own embedding, is
// handled by the caller.)
Result<std::unique_ptr<TextEncoder>> make_text_encoder(const std::string& spec);

// The spec that rebuilds an encoder from the name() a manifest recorded:
// "builtin-cnn:seed=N" -> "builtin:N", "onnx:PATH" and "trained:PATH#crc32c=HEX" as they are; "hashed-ngrams:dim=N" ->
// "hashed:N", "table:PATH", "source" and "none" as they are. Other names are data errors.
Result<std::string> image_encoder_spec(const std::string& name);
Result<std::string> text_encoder_spec(const std::string& name);

// float -> IEEE binary16 bits for a whole vector.
void to_half(const float* in, size_t n, uint16_t* out);

}  // namespace rold::normalize
