// Camera images: decode (JPEG through libjpeg-turbo, PNG and the rest through OpenCV, or raw
// H x W x C pixels), center-crop to the shorter edge (no distortion), resize with INTER_AREA,
// re-encode as JPEG. BGR 8-bit.
#pragma once

#include <string>
#include <string_view>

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

// JPEG bytes of an 8-bit BGR image at the given quality (1..100; libjpeg's defaults otherwise:
// 4:2:0 chroma, baseline, standard Huffman tables).
Result<std::string> encode_jpeg(const cv::Mat& image, int quality);

}  // namespace rold::normalize
