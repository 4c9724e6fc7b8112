#include "rold/normalize/image.h"

#include <algorithm>
#include <vector>

#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>

namespace rold::normalize {

Result<cv::Mat> decode_image(std::string_view data, std::string_view format, int height, int width, int channels) {
  cv::Mat out;
  if (format == "raw") {
    if (height <= 0 || width <= 0 || (channels != 1 && channels != 3 && channels != 4))
      return invalid_argument("raw image needs a positive height and width and 1, 3 or 4 channels");
    size_t need = static_cast<size_t>(height) * width * channels;
    if (data.size() != need)
      return data_error("raw image has " + std::to_string(data.size()) + " bytes, expected " + std::to_string(need) +
                        " (" + std::to_string(height) + "x" + std::to_string(width) + "x" + std::to_string(channels) +
                        ")");
    cv::Mat m(height, width, CV_8UC(channels), const_cast<char*>(data.data()));
    if (channels == 1) cv::cvtColor(m, out, cv::COLOR_GRAY2BGR);
    else if (channels == 3) cv::cvtColor(m, out, cv::COLOR_RGB2BGR);
    else cv::cvtColor(m, out, cv::COLOR_RGBA2BGR);
    return out;
  }
  if (data.empty()) return data_error("empty image");
  cv::Mat buf(1, static_cast<int>(data.size()), CV_8UC1, const_cast<char*>(data.data()));
  try {
    out = cv::imdecode(buf, cv::IMREAD_COLOR);
  } catch (const cv::Exception& e) {
    return data_error(std::string("undecodable image: ") + e.what());
  }
  if (out.empty())
    return data_error("undecodable image (" + std::to_string(data.size()) + " bytes" +
                      (format.empty() ? std::string() : ", declared " + std::string(format)) + ")");
  if (height > 0 && width > 0 && (out.rows != height || out.cols != width))
    return data_error("image is " + std::to_string(out.rows) + "x" + std::to_string(out.cols) + ", features.json says " +
                      std::to_string(height) + "x" + std::to_string(width));
  return out;
}

CropRect center_crop_rect(int width, int height) {
  CropRect r;
  r.size = std::min(width, height);
  r.x = (width - r.size) / 2;
  r.y = (height - r.size) / 2;
  return r;
}

cv::Mat center_crop_resize(const cv::Mat& image, int size) {
  CropRect r = center_crop_rect(image.cols, image.rows);
  cv::Mat square = image(cv::Rect(r.x, r.y, r.size, r.size));
  if (r.size == size) return square.clone();
  cv::Mat out;
  cv::resize(square, out, cv::Size(size, size), 0, 0, cv::INTER_AREA);
  return out;
}

Result<std::string> encode_jpeg(const cv::Mat& image, int quality) {
  if (quality < 1 || quality > 100) return invalid_argument("JPEG quality must be in 1..100");
  std::vector<uint8_t> buf;
  std::vector<int> params = {cv::IMWRITE_JPEG_QUALITY, quality};
  if (!cv::imencode(".jpg", image, buf, params)) return internal_error("JPEG encoding failed");
  return std::string(buf.begin(), buf.end());
}

}  // namespace rold::normalize
