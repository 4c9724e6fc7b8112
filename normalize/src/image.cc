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
    if (channels == 1)
      cv::cvtColor(m, out, cv::COLOR_GRAY2BGR);
    else if (channels == 3)
      cv::cvtColor(m, out, cv::COLOR_RGB2BGR);
    else
      cv::cvtColor(m, out, cv::COLOR_RGBA2BGR);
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
    return data_error("image is " + std::to_string(out.rows) + "x" + std::to_string(out.cols) +
                      ", features.json says " + std::to_string(height) + "x" + std::to_string(width));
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

// 1-D area (box) weights: output i averages input [i*s, (i+1)*s), s = in / out >= 1, each
// input pixel weighted by its overlap -- the definition of INTER_AREA. Every output gets
// the same number of taps k (zero weights pad the short ones), starting at first[i].
struct Taps {
  int k = 1;
  std::vector<int> first;
  std::vector<float> w;  // out x k
};
Taps area_taps(int in, int out) {
  const double s = static_cast<double>(in) / out;
  std::vector<std::vector<float>> ws(out);
  std::vector<int> f(out);
  Taps t;
  for (int i = 0; i < out; ++i) {
    const double a = i * s, b = (i + 1) * s;
    f[i] = static_cast<int>(std::floor(a));
    const int last = std::min(in - 1, static_cast<int>(std::ceil(b)) - 1);
    for (int j = f[i]; j <= last; ++j)
      ws[i].push_back(static_cast<float>(std::max(0.0, std::min<double>(b, j + 1) - std::max<double>(a, j)) / s));
    t.k = std::max(t.k, static_cast<int>(ws[i].size()));
  }
  t.first.resize(out);
  t.w.assign(static_cast<size_t>(out) * t.k, 0.f);
  for (int i = 0; i < out; ++i) {
    t.first[i] = std::min(f[i], in - t.k);  // shifted left at the end, so k taps stay inside
    const int shift = f[i] - t.first[i];
    for (size_t j = 0; j < ws[i].size(); ++j) t.w[i * t.k + shift + j] = ws[i][j];
  }
  return t;
}

// The two passes. Vertical first, on contiguous rows (uint8 -> float); then horizontal on
// one float row, element by element of the interleaved channels (gathers). Compiled for
// AVX-512, AVX2 and plain x86-64 with run-time dispatch; the sums are formed in the same
// order in every version (ISO C++ mode: no FMA contraction), so all give the same bytes.
__attribute__((target_clones("avx512f", "avx2", "default"))) void vertical_pass(const uint8_t* const* rows,
                                                                                const float* w, int k, int n,
                                                                                float* out) {
  for (int i = 0; i < n; ++i) out[i] = w[0] * rows[0][i];
  for (int j = 1; j < k; ++j)
    for (int i = 0; i < n; ++i) out[i] += w[j] * rows[j][i];
}

template <int K>
__attribute__((target_clones("avx512f", "avx2", "default"))) void horizontal_pass(const float* row, const int* index,
                                                                                  const float* w, int n, uint8_t* out) {
  for (int i = 0; i < n; ++i) {
    float a = 0.f;
    for (int j = 0; j < K; ++j) a += w[i * K + j] * row[index[i] + 3 * j];
    out[i] = static_cast<uint8_t>(static_cast<int>(std::clamp(a + 0.5f, 0.f, 255.f)));
  }
}

}  // namespace

cv::Mat area_downscale(const cv::Mat& src, int out_w, int out_h) {
  CV_Assert(src.type() == CV_8UC3 && out_w <= src.cols && out_h <= src.rows);
  const Taps tx = area_taps(src.cols, out_w), ty = area_taps(src.rows, out_h);
  // Per output value (x, channel): where its first tap reads in the float row, its weights.
  const int n = out_w * 3;
  thread_local std::vector<int> index;  // reused: no fresh pages per image
  thread_local std::vector<float> wx, row;
  index.resize(n);
  wx.resize(static_cast<size_t>(n) * tx.k);
  row.resize(static_cast<size_t>(src.cols) * 3);
  for (int x = 0; x < out_w; ++x)
    for (int c = 0; c < 3; ++c) {
      index[3 * x + c] = 3 * tx.first[x] + c;
      for (int j = 0; j < tx.k; ++j) wx[(3 * x + c) * tx.k + j] = tx.w[x * tx.k + j];
    }
  cv::Mat dst(out_h, out_w, CV_8UC3);
  std::vector<const uint8_t*> rows(ty.k);
  for (int y = 0; y < out_h; ++y) {
    for (int j = 0; j < ty.k; ++j) rows[j] = src.ptr<uint8_t>(ty.first[y] + j);
    vertical_pass(rows.data(), &ty.w[static_cast<size_t>(y) * ty.k], ty.k, src.cols * 3, row.data());
    uint8_t* d = dst.ptr<uint8_t>(y);
    switch (tx.k) {
      case 1:
        horizontal_pass<1>(row.data(), index.data(), wx.data(), n, d);
        break;
      case 2:
        horizontal_pass<2>(row.data(), index.data(), wx.data(), n, d);
        break;
      case 3:
        horizontal_pass<3>(row.data(), index.data(), wx.data(), n, d);
        break;
      case 4:
        horizontal_pass<4>(row.data(), index.data(), wx.data(), n, d);
        break;
      default:  // ratios above 3: few outputs, the generic loop is fine
        for (int i = 0; i < n; ++i) {
          float a = 0.f;
          for (int j = 0; j < tx.k; ++j) a += wx[i * tx.k + j] * row[index[i] + 3 * j];
          d[i] = static_cast<uint8_t>(static_cast<int>(std::clamp(a + 0.5f, 0.f, 255.f)));
        }
    }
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
