// "trained:PATH": the forward pass of the encoder `rold encoder train` writes
// (trainer/src/encoder_net.h, architecture rold-ssm-v1), on the weights of its .safetensors:
// conv1 5x5/2 -> ReLU -> conv2 3x3/1 -> ReLU -> conv3 3x3/1 -> [spatial softmax keypoints |
// G x G average pool]. NHWC, im2col + one matrix product per convolution, float. The
// trainer's own forward gives the same features within float rounding
// (tests/normalize/trained_encoder_test.cc).
#include <algorithm>
#include <cmath>
#include <cstring>
#include <filesystem>

#include <Eigen/Core>
#include <opencv2/imgproc.hpp>

#include "rold/normalize/encoder.h"
#include "rold/shards/crc32c.h"
#include "rold/shards/file_io.h"
#include "rold/shards/safetensors.h"

namespace rold::normalize {

void trained_encoder_pixels(const cv::Mat& bgr, int size, uint8_t* rgb) {
  cv::Mat small;
  cv::resize(bgr, small, cv::Size(size, size), 0, 0, cv::INTER_AREA);
  for (int y = 0; y < size; ++y) {
    const auto* row = small.ptr<cv::Vec3b>(y);
    for (int x = 0; x < size; ++x)
      for (int c = 0; c < 3; ++c) rgb[(static_cast<size_t>(y) * size + x) * 3 + c] = row[x][2 - c];
  }
}

namespace {

using RowMat = Eigen::Matrix<float, Eigen::Dynamic, Eigen::Dynamic, Eigen::RowMajor>;

struct TrainedConv {
  int k, stride, pad, cin, cout;
  RowMat w;  // [cout, k*k*cin], columns in (ky, kx, c) order
  Eigen::RowVectorXf b;
};

class TrainedCnn final : public ImageEncoder {
 public:
  TrainedCnn(std::string name, int input, int keypoints, int grid, std::vector<TrainedConv> convs, float alpha)
      : name_(std::move(name)), input_(input), k_(keypoints), grid_(grid), convs_(std::move(convs)), alpha_(alpha) {
    pixels_.resize(static_cast<size_t>(input) * input * 3);
  }
  int dim() const override { return 2 * k_ + grid_ * grid_ * k_; }
  std::string name() const override { return name_; }

  Status encode(const cv::Mat& bgr, float* out) override {
    if (bgr.empty() || bgr.type() != CV_8UC3) return invalid_argument("trained encoder needs an 8-bit BGR image");
    trained_encoder_pixels(bgr, input_, pixels_.data());
    act_.resize(static_cast<Eigen::Index>(input_) * input_, 3);
    for (size_t i = 0; i < pixels_.size(); ++i) act_.data()[i] = trained_encoder_input_value(pixels_[i]);
    int side = input_;
    for (size_t l = 0; l < convs_.size(); ++l) {
      const TrainedConv& c = convs_[l];
      const int so = (side + 2 * c.pad - c.k) / c.stride + 1;
      col_.resize(static_cast<Eigen::Index>(so) * so, c.k * c.k * c.cin);
      for (int oy = 0; oy < so; ++oy)
        for (int ox = 0; ox < so; ++ox) {
          float* dst = col_.row(oy * so + ox).data();
          for (int ky = 0; ky < c.k; ++ky) {
            const int iy = oy * c.stride + ky - c.pad;
            for (int kx = 0; kx < c.k; ++kx) {
              const int ix = ox * c.stride + kx - c.pad;
              float* tap = dst + (ky * c.k + kx) * c.cin;
              if (iy < 0 || iy >= side || ix < 0 || ix >= side)
                std::fill(tap, tap + c.cin, 0.0f);
              else
                std::memcpy(tap, act_.row(iy * side + ix).data(), sizeof(float) * c.cin);
            }
          }
        }
      next_.noalias() = col_ * c.w.transpose();
      next_.rowwise() += c.b;
      if (l + 1 < convs_.size()) next_ = next_.cwiseMax(0.0f);
      std::swap(act_, next_);
      side = so;
    }
    // act_: [side*side, K], the maps' logits.
    const int hw = side * side;
    for (int c = 0; c < k_; ++c) {
      const float top = act_.col(c).maxCoeff();
      float sum = 0, ex = 0, ey = 0;
      for (int i = 0; i < hw; ++i) sum += std::exp(alpha_ * (act_(i, c) - top));
      const float inv = 1.0f / sum;
      for (int h = 0; h < side; ++h) {
        const float yh = side > 1 ? 2.0f * static_cast<float>(h) / static_cast<float>(side - 1) - 1.0f : 0.0f;
        for (int w = 0; w < side; ++w) {
          const float p = std::exp(alpha_ * (act_(h * side + w, c) - top)) * inv;
          ex += p * (side > 1 ? 2.0f * static_cast<float>(w) / static_cast<float>(side - 1) - 1.0f : 0.0f);
          ey += p * yh;
        }
      }
      out[2 * c] = ex;
      out[2 * c + 1] = ey;
    }
    float* pool = out + 2 * k_;
    std::fill(pool, pool + grid_ * grid_ * k_, 0.0f);
    const int cell = side / grid_;
    const float inv = 1.0f / static_cast<float>(cell * cell);
    for (int y = 0; y < side; ++y)
      for (int x = 0; x < side; ++x) {
        float* dst = pool + ((y / cell) * grid_ + x / cell) * k_;
        for (int c = 0; c < k_; ++c) dst[c] += act_(y * side + x, c) * inv;
      }
    return {};
  }

 private:
  std::string name_;
  int input_, k_, grid_;
  std::vector<TrainedConv> convs_;
  float alpha_;
  std::vector<uint8_t> pixels_;
  RowMat act_, next_, col_;
};

std::string hex32(uint32_t v) {
  char b[9];
  std::snprintf(b, sizeof b, "%08x", v);
  return b;
}

}  // namespace

Result<std::unique_ptr<ImageEncoder>> load_trained_image_encoder(const std::string& path,
                                                                 const std::string& expected_crc32c) {
  std::error_code ec;
  const std::string abs = std::filesystem::absolute(path, ec).lexically_normal().string();
  ROLD_ASSIGN_OR_RETURN(std::string bytes, shards::read_file(abs));
  const std::string actual = hex32(shards::crc32c(bytes));
  if (!expected_crc32c.empty() && expected_crc32c != actual)
    return data_error("trained image encoder file has CRC-32C " + actual + ", the ingest recorded " +
                      expected_crc32c + " (the file was changed or replaced since)")
        .at_file(abs);
  ROLD_ASSIGN_OR_RETURN(shards::SafetensorsFile f, shards::SafetensorsFile::parse(std::move(bytes), abs));
  auto meta = [&](const std::string& key) -> Result<std::string> {
    auto it = f.metadata().find(key);
    if (it == f.metadata().end()) return data_error("trained image encoder lacks metadata").at_file(abs).at_key(key);
    return it->second;
  };
  auto meta_int = [&](const std::string& key) -> Result<int> {
    ROLD_ASSIGN_OR_RETURN(std::string v, meta(key));
    char* end = nullptr;
    const long x = std::strtol(v.c_str(), &end, 10);
    if (v.empty() || *end != '\0' || x < 1 || x > 4096)
      return data_error("trained image encoder: bad value '" + v + "'").at_file(abs).at_key(key);
    return static_cast<int>(x);
  };
  ROLD_ASSIGN_OR_RETURN(std::string format, meta("format"));
  if (format != "rold-image-encoder")
    return data_error("not a rold image encoder (format '" + format + "')").at_file(abs).at_key("format");
  ROLD_ASSIGN_OR_RETURN(std::string arch, meta("architecture"));
  if (arch != "rold-ssm-v1")
    return data_error("unknown encoder architecture '" + arch + "' (expected rold-ssm-v1)")
        .at_file(abs)
        .at_key("architecture");
  ROLD_ASSIGN_OR_RETURN(int input, meta_int("input_size"));
  ROLD_ASSIGN_OR_RETURN(int c1, meta_int("c1"));
  ROLD_ASSIGN_OR_RETURN(int c2, meta_int("c2"));
  ROLD_ASSIGN_OR_RETURN(int k, meta_int("keypoints"));
  ROLD_ASSIGN_OR_RETURN(int grid, meta_int("grid"));
  ROLD_ASSIGN_OR_RETURN(int dim, meta_int("output_dim"));
  if (input % (2 * grid) != 0)
    return data_error("input_size " + std::to_string(input) + " is not a multiple of 2 x grid").at_file(abs).at_key(
        "input_size");
  if (dim != 2 * k + grid * grid * k)
    return data_error("output_dim " + std::to_string(dim) + " is not 2 keypoints + grid^2 keypoints")
        .at_file(abs)
        .at_key("output_dim");
  auto tensor = [&](const std::string& name, std::vector<int64_t> shape, float* dst) -> Status {
    const shards::TensorInfo* t = f.find(name);
    if (!t) return data_error("trained image encoder lacks a tensor").at_file(abs).at_key(name);
    if (t->dtype != "F32" || t->shape != shape) {
      std::string want, got;
      for (auto s : shape) want += (want.empty() ? "" : ",") + std::to_string(s);
      for (auto s : t->shape) got += (got.empty() ? "" : ",") + std::to_string(s);
      return data_error("tensor is " + t->dtype + " [" + got + "], expected F32 [" + want + "]").at_file(abs).at_key(
          name);
    }
    std::memcpy(dst, f.data(*t).data(), f.data(*t).size());
    return {};
  };
  const int spec[3][5] = {{5, 2, 2, 3, c1}, {3, 1, 1, c1, c2}, {3, 1, 1, c2, k}};
  std::vector<TrainedConv> convs;
  for (int l = 0; l < 3; ++l) {
    TrainedConv c{spec[l][0], spec[l][1], spec[l][2], spec[l][3], spec[l][4], RowMat(), Eigen::RowVectorXf()};
    c.w.resize(c.cout, c.k * c.k * c.cin);
    c.b.resize(c.cout);
    const std::string n = "conv" + std::to_string(l + 1);
    ROLD_RETURN_IF_ERROR(tensor(n + ".w", {c.cout, int64_t(c.k) * c.k * c.cin}, c.w.data()));
    ROLD_RETURN_IF_ERROR(tensor(n + ".b", {c.cout}, c.b.data()));
    convs.push_back(std::move(c));
  }
  float alpha = 0;
  ROLD_RETURN_IF_ERROR(tensor("ssm.alpha", {1}, &alpha));
  if (!std::isfinite(alpha)) return data_error("ssm.alpha is not finite").at_file(abs).at_key("ssm.alpha");
  return std::unique_ptr<ImageEncoder>(
      new TrainedCnn("trained:" + abs + "#crc32c=" + actual, input, k, grid, std::move(convs), alpha));
}

}  // namespace rold::normalize
