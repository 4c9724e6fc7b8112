#include "rold/normalize/image.h"

#include <algorithm>
#include <cmath>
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

namespace {

// 1-D area (box) weights: output i averages input [i*s, (i+1)*s), s = in / out >= 1,
// each input pixel weighted by its overlap -- the definition of INTER_AREA.
struct Tap {
  int first;
  std::vector<float> w;
};
std::vector<Tap> area_taps(int in, int out) {
  std::vector<Tap> taps(out);
  double s = static_cast<double>(in) / out;
  for (int i = 0; i < out; ++i) {
    double a = i * s, b = (i + 1) * s;
    int j0 = static_cast<int>(std::floor(a)), j1 = std::min(in - 1, static_cast<int>(std::ceil(b)) - 1);
    taps[i].first = j0;
    for (int j = j0; j <= j1; ++j) {
      double ov = std::min<double>(b, j + 1) - std::max<double>(a, j);
      taps[i].w.push_back(static_cast<float>(std::max(0.0, ov) / s));
    }
  }
  return taps;
}

}  // namespace

namespace {

// Horizontal pass with a fixed number of taps per output (zero-padded), so the inner loop
// unrolls.
template <int K>
void area_rows(const cv::Mat& src, const std::vector<Tap>& tx, int out_w, float* tmp) {
  std::vector<int> first(out_w);
  std::vector<float> w(static_cast<size_t>(out_w) * K, 0.f);
  for (int x = 0; x < out_w; ++x) {
    first[x] = std::min(tx[x].first, src.cols - K);
    int shift = tx[x].first - first[x];
    for (size_t k = 0; k < tx[x].w.size(); ++k) w[x * K + shift + k] = tx[x].w[k];
  }
  for (int y = 0; y < src.rows; ++y) {
    const uint8_t* row = src.ptr<uint8_t>(y);
    float* t = tmp + static_cast<size_t>(y) * out_w * 3;
    for (int x = 0; x < out_w; ++x) {
      const uint8_t* p = row + first[x] * 3;
      const float* wx = &w[x * K];
      float c0 = 0, c1 = 0, c2 = 0;
      for (int k = 0; k < K; ++k) {
        c0 += wx[k] * p[3 * k];
        c1 += wx[k] * p[3 * k + 1];
        c2 += wx[k] * p[3 * k + 2];
      }
      t[x * 3] = c0;
      t[x * 3 + 1] = c1;
      t[x * 3 + 2] = c2;
    }
  }
}

}  // namespace

cv::Mat area_downscale(const cv::Mat& src, int out_w, int out_h) {
  CV_Assert(src.type() == CV_8UC3 && out_w <= src.cols && out_h <= src.rows);
  auto tx = area_taps(src.cols, out_w), ty = area_taps(src.rows, out_h);
  size_t kmax = 0;
  for (const auto& t : tx) kmax = std::max(kmax, t.w.size());
  thread_local std::vector<float> tmp;  // reused: no fresh pages per image
  tmp.resize(static_cast<size_t>(src.rows) * out_w * 3);
  if (kmax <= 2 && src.cols >= 2) area_rows<2>(src, tx, out_w, tmp.data());
  else if (kmax <= 3 && src.cols >= 3) area_rows<3>(src, tx, out_w, tmp.data());
  else if (kmax <= 4 && src.cols >= 4) area_rows<4>(src, tx, out_w, tmp.data());
  else {
    for (int y = 0; y < src.rows; ++y) {
      const uint8_t* row = src.ptr<uint8_t>(y);
      float* t = tmp.data() + static_cast<size_t>(y) * out_w * 3;
      for (int x = 0; x < out_w; ++x) {
        const Tap& tp = tx[x];
        float c0 = 0, c1 = 0, c2 = 0;
        const uint8_t* p = row + tp.first * 3;
        for (size_t k = 0; k < tp.w.size(); ++k, p += 3) {
          c0 += tp.w[k] * p[0];
          c1 += tp.w[k] * p[1];
          c2 += tp.w[k] * p[2];
        }
        t[x * 3] = c0;
        t[x * 3 + 1] = c1;
        t[x * 3 + 2] = c2;
      }
    }
  }
  cv::Mat dst(out_h, out_w, CV_8UC3);
  const int n = out_w * 3;
  thread_local std::vector<float> acc;
  acc.resize(static_cast<size_t>(n));
  for (int y = 0; y < out_h; ++y) {
    const Tap& tp = ty[y];
    std::fill(acc.begin(), acc.end(), 0.f);
    for (size_t k = 0; k < tp.w.size(); ++k) {
      const float* t = tmp.data() + static_cast<size_t>(tp.first + static_cast<int>(k)) * n;
      const float w = tp.w[k];
      for (int i = 0; i < n; ++i) acc[i] += w * t[i];
    }
    uint8_t* d = dst.ptr<uint8_t>(y);
    for (int i = 0; i < n; ++i) d[i] = cv::saturate_cast<uint8_t>(acc[i]);
  }
  return dst;
}

cv::Mat center_crop_resize(const cv::Mat& image, int size) {
  CropRect r = center_crop_rect(image.cols, image.rows);
  cv::Mat square = image(cv::Rect(r.x, r.y, r.size, r.size));
  if (r.size == size) return square.clone();
  if (r.size > size && r.size % size != 0 && image.type() == CV_8UC3)
    return area_downscale(square, size, size);  // OpenCV's non-integer INTER_AREA path is slow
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
