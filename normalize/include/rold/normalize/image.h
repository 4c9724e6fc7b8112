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

// Detects "jpeg" or "png" from magic bytes, "" when neither.
std::string sniff_image_format(std::string_view data);

struct CropRect {
  int x = 0, y = 0, size = 0;  // the centered square of side min(width, height)
  bool operator==(const CropRect&) const = default;
};
CropRect center_crop_rect(int width, int height);

// Center-crops to the shorter edge, then resizes to size x size (INTER_AREA).
cv::Mat center_crop_resize(const cv::Mat& image, int size);

// The image moved by (dx, dy) pixels (positive: right, down), the uncovered border replicated
// from the edge, the same size: the random-shift augmentation of training (DrQ's pad-and-crop,
// robomimic's crop randomizer). |dx| and |dy| must be below the image's sides.
cv::Mat shift_image(const cv::Mat& image, int dx, int dy);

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

// decode_image + center_crop_resize for a YCbCr 4:2:0 JPEG of height x width (0 = any) and a
// size that is a multiple of 16, no larger than the centre square, in the JPEG's own planes:
// never forming full-size BGR pixels, so without the chroma upsampling and both colour
// conversions; luma and chroma are resized at their own resolutions.
//  * Block-aligned (the square starts on a 16-pixel boundary and each of its 8-pixel blocks
//    maps onto k whole output pixels, k = 8 size / square; 256 -> 224 is k = 7): INTER_AREA
//    stays within each block, so per 8x8 block of dequantized coefficients F the k x k output
//    is A F A^T + 128, A = M B^T (M the k x 8 area weights, B the IDCT basis), in float,
//    rounded once; no full-size IDCT either.
//  * Otherwise, for a square at even offsets with an even side (e.g. 480x640 -> 224):
//    libjpeg's decoded planes (its IDCT), then INTER_AREA of each.
// Against the pixel path the values differ by rounding, by the chroma filter, and (first way)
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

// The JFIF conversion of one full-range YCbCr sample to RGB, unrounded and unclamped.
inline void ycbcr_to_rgb(float y, float cb, float cr, float rgb[3]) {
  const float b = cb - 128.f, r = cr - 128.f;
  rgb[0] = y + 1.402f * r;
  rgb[1] = y - 0.344136f * b - 0.714136f * r;
  rgb[2] = y + 1.772f * b;
}

// The planes as 8-bit BGR (chroma repeated 2 x 2, the JFIF conversion), for consumers of
// pixels.
cv::Mat to_bgr(const YCbCr420& planes);

}  // namespace rold::normalize
