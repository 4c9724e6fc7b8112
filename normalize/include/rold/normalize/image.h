// Camera images: decode (JPEG through libjpeg-turbo, PNG and the rest through OpenCV, or raw
// H x W x C pixels), center-crop to the shorter edge (no distortion), resize with INTER_AREA,
// re-encode as JPEG. BGR 8-bit; the common JPEG case also has a path in the JPEG's own
// YCbCr 4:2:0 planes that never forms the full-size pixels (crop_resize_jpeg).
#pragma once

#include <cstdint>
#include <string>
#include <string_view>
#include <vector>

#include <opencv2/core.hpp>

#include "rold/shards/status.h"

namespace rold::normalize {

// Decodes an encoded image (format "jpeg", "png" or "" = by its bytes) or, for format
// "raw", wraps height x width x channels pixels (RGB order, as HDF5/numpy store them).
// The result is 8-bit BGR with 3 channels (grey images are expanded).
Result<cv::Mat> decode_image(std::string_view data, std::string_view format, int height = 0, int width = 0,
                             int channels = 3);

struct CropRect {
  int x = 0, y = 0, size = 0;  // the centered square of side min(width, height)
  bool operator==(const CropRect&) const = default;
};
CropRect center_crop_rect(int width, int height);

// Center-crops to the shorter edge, then resizes to size x size (INTER_AREA).
cv::Mat center_crop_resize(const cv::Mat& image, int size);

// INTER_AREA downscaling of an 8-bit 3-channel image (each output pixel the overlap-weighted
// mean of the input pixels it covers), separable; matches cv::resize(INTER_AREA) within 1
// level and is several times faster for non-integer ratios such as 256 -> 224.
cv::Mat area_downscale(const cv::Mat& src, int out_w, int out_h);

// INTER_AREA of a square 8-bit plane (n x n) to out x out floats, not rounded: each output
// the overlap-weighted mean of the input pixels its box covers (for out > n, mostly one
// pixel, repeated).
void area_downscale_plane(const uint8_t* src, int n, int out, float* dst);

// JPEG bytes of an 8-bit BGR image at the given quality (1..100; libjpeg's defaults otherwise:
// 4:2:0 chroma, baseline, standard Huffman tables).
Result<std::string> encode_jpeg(const cv::Mat& image, int quality);

// ---- the JPEG path in YCbCr planes -----------------------------------------------

// A square image as full-range (JFIF) YCbCr 4:2:0 planes, rows contiguous: y is size x size,
// cb and cr (size / 2) x (size / 2). Reused across images (the vectors keep their memory).
struct YCbCr420 {
  int size = 0;
  std::vector<uint8_t> y, cb, cr;
};

// decode_image + center_crop_resize for the common JPEG, from its DCT coefficients: a YCbCr
// 4:2:0 JPEG of height x width (0 = any) whose centre square starts on a 16-pixel boundary,
// with a size that is a multiple of 16 and maps each 8-pixel block of the square onto k whole
// output pixels (k = 8 size / square, e.g. 256 -> 224 is k = 7). INTER_AREA then stays within
// each block: per 8x8 block of dequantized coefficients F, the k x k output is A F A^T + 128,
// A = M B^T (M the k x 8 area weights, B the IDCT basis), computed in float and rounded once.
// The full-size IDCT, the chroma upsampling, the colour conversion and the pixel-domain
// resize are never done, and the chroma is resized at its own resolution. Against the pixel
// path (decode, crop, resize, re-encode converting back) the values differ by rounding, and
// where libjpeg would have clamped decoded values outside 0..255 before the resize.
// False when the image does not qualify or libjpeg refuses it: use the pixel path, which
// also gives the error.
bool crop_resize_jpeg(std::string_view data, int height, int width, int size, YCbCr420* out);

// Which block kernel crop_resize_jpeg uses: 0 portable, 1 AVX2, 2 AVX-512 (capped at what the
// CPU has, which is the default). All give the same bytes. Returns the previous level. For
// tests; not thread-safe.
int set_jpeg_block_kernel(int level);

// JPEG bytes of the planes (size a multiple of 16), with encode_jpeg's settings.
Result<std::string> encode_jpeg(const YCbCr420& planes, int quality);

// The planes as 8-bit BGR (chroma repeated 2 x 2, the JFIF conversion), for consumers of
// pixels.
cv::Mat to_bgr(const YCbCr420& planes);

}  // namespace rold::normalize
