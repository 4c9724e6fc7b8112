#include "rold/normalize/encoder.h"

#include <algorithm>
#include <cctype>
#include <cmath>
#include <cstdio>
#include <cstring>

#include <immintrin.h>

#include <Eigen/Core>
#include <nlohmann/json.hpp>
#include <opencv2/dnn.hpp>
#include <opencv2/imgproc.hpp>

#include "rold/shards/episode.h"
#include "rold/shards/file_io.h"
#include "rold/shards/hash.h"

namespace rold::normalize {
namespace {

using RowMat = Eigen::Matrix<float, Eigen::Dynamic, Eigen::Dynamic, Eigen::RowMajor>;

// c (m x n) = max(a (m x k) w (k x n), 0), row-major, n a multiple of 16. Every output is
// a[i][0] w[0][j], then fma(a[i][p], w[p][j], sum) for p = 1 .. k - 1 in order, and negative
// sums, zeros and NaN become +0: the portable, AVX2 and AVX-512 versions give the same bits.
void matmul_relu_portable(const float* a, int m, int k, const float* w, int n, float* c) {
  for (int i = 0; i < m; ++i)
    for (int j = 0; j < n; ++j) {
      const float* ai = a + static_cast<size_t>(i) * k;
      float s = ai[0] * w[j];
      for (int p = 1; p < k; ++p) s = std::fma(ai[p], w[static_cast<size_t>(p) * n + j], s);
      c[static_cast<size_t>(i) * n + j] = s > 0 ? s : 0.0f;
    }
}

// Four rows by R vectors of columns: 4 R independent sums per step.
template <int R>
__attribute__((target("avx512f"), always_inline)) inline void tile_avx512(const float* a, int k, const float* w, int n,
                                                                          float* c) {
  __m512 s[4][R];
  for (int r = 0; r < R; ++r) {
    const __m512 w0 = _mm512_loadu_ps(w + 16 * r);
    for (int i = 0; i < 4; ++i) s[i][r] = _mm512_mul_ps(_mm512_set1_ps(a[static_cast<size_t>(i) * k]), w0);
  }
  for (int p = 1; p < k; ++p)
    for (int r = 0; r < R; ++r) {
      const __m512 wp = _mm512_loadu_ps(w + static_cast<size_t>(p) * n + 16 * r);
      for (int i = 0; i < 4; ++i)
        s[i][r] = _mm512_fmadd_ps(_mm512_set1_ps(a[static_cast<size_t>(i) * k + p]), wp, s[i][r]);
    }
  for (int i = 0; i < 4; ++i)
    for (int r = 0; r < R; ++r)
      _mm512_storeu_ps(c + static_cast<size_t>(i) * n + 16 * r, _mm512_max_ps(s[i][r], _mm512_setzero_ps()));
}
__attribute__((target("avx512f"))) void matmul_relu_avx512(const float* a, int m, int k, const float* w, int n,
                                                           float* c) {
  int i = 0;
  for (; i + 4 <= m; i += 4) {
    int j = 0;
    for (; j + 32 <= n; j += 32)
      tile_avx512<2>(a + static_cast<size_t>(i) * k, k, w + j, n, c + static_cast<size_t>(i) * n + j);
    for (; j < n; j += 16)
      tile_avx512<1>(a + static_cast<size_t>(i) * k, k, w + j, n, c + static_cast<size_t>(i) * n + j);
  }
  if (i < m) matmul_relu_portable(a + static_cast<size_t>(i) * k, m - i, k, w, n, c + static_cast<size_t>(i) * n);
}

template <int R>
__attribute__((target("avx2,fma"), always_inline)) inline void tile_avx2(const float* a, int k, const float* w, int n,
                                                                         float* c) {
  __m256 s[4][R];
  for (int r = 0; r < R; ++r) {
    const __m256 w0 = _mm256_loadu_ps(w + 8 * r);
    for (int i = 0; i < 4; ++i) s[i][r] = _mm256_mul_ps(_mm256_set1_ps(a[static_cast<size_t>(i) * k]), w0);
  }
  for (int p = 1; p < k; ++p)
    for (int r = 0; r < R; ++r) {
      const __m256 wp = _mm256_loadu_ps(w + static_cast<size_t>(p) * n + 8 * r);
      for (int i = 0; i < 4; ++i)
        s[i][r] = _mm256_fmadd_ps(_mm256_set1_ps(a[static_cast<size_t>(i) * k + p]), wp, s[i][r]);
    }
  for (int i = 0; i < 4; ++i)
    for (int r = 0; r < R; ++r)
      _mm256_storeu_ps(c + static_cast<size_t>(i) * n + 8 * r, _mm256_max_ps(s[i][r], _mm256_setzero_ps()));
}
__attribute__((target("avx2,fma"))) void matmul_relu_avx2(const float* a, int m, int k, const float* w, int n,
                                                          float* c) {
  int i = 0;
  for (; i + 4 <= m; i += 4)
    for (int j = 0; j < n; j += 16)
      tile_avx2<2>(a + static_cast<size_t>(i) * k, k, w + j, n, c + static_cast<size_t>(i) * n + j);
  if (i < m) matmul_relu_portable(a + static_cast<size_t>(i) * k, m - i, k, w, n, c + static_cast<size_t>(i) * n);
}

using MatmulRelu = void (*)(const float*, int, int, const float*, int, float*);
MatmulRelu pick_matmul_relu(int level) {
  if (level >= 2 && __builtin_cpu_supports("avx512f")) return matmul_relu_avx512;
  if (level >= 1 && __builtin_cpu_supports("avx2") && __builtin_cpu_supports("fma")) return matmul_relu_avx2;
  return matmul_relu_portable;
}
MatmulRelu g_matmul_relu = pick_matmul_relu(2);

struct Conv {
  int k, stride, cin, cout;
  RowMat w;  // (k*k*cin) x cout
};

class BuiltinCnn final : public ImageEncoder {
 public:
  explicit BuiltinCnn(uint64_t seed) : seed_(seed) {
    const int spec[4][4] = {{3, 2, 3, 16}, {3, 2, 16, 32}, {3, 2, 32, 64}, {1, 1, 64, 512}};
    uint64_t state = seed;
    for (const auto& s : spec) {
      Conv c{s[0], s[1], s[2], s[3], RowMat(s[0] * s[0] * s[2], s[3])};
      float bound = std::sqrt(6.0f / static_cast<float>(c.k * c.k * c.cin));
      for (int i = 0; i < c.w.rows(); ++i)
        for (int j = 0; j < c.w.cols(); ++j) {
          double u = static_cast<double>(shards::splitmix64_next(&state) >> 11) * (1.0 / 9007199254740992.0);  // [0, 1)
          c.w(i, j) = static_cast<float>((2.0 * u - 1.0) * bound);
        }
      layers_.push_back(std::move(c));
    }
  }
  int dim() const override { return 512; }
  std::string name() const override { return "builtin-cnn:seed=" + std::to_string(seed_); }

  Status encode(const cv::Mat& bgr, float* out) override {
    if (bgr.empty() || bgr.type() != CV_8UC3) return invalid_argument("builtin encoder needs an 8-bit BGR image");
    cv::resize(bgr, small_, cv::Size(kInput, kInput), 0, 0, cv::INTER_AREA);
    act_.resize(kInput * kInput, 3);
    for (int y = 0; y < kInput; ++y) {
      const auto* row = small_.ptr<cv::Vec3b>(y);
      for (int x = 0; x < kInput; ++x)
        for (int c = 0; c < 3; ++c) act_(y * kInput + x, c) = scaled(row[x][2 - c]);  // RGB order
    }
    run(out);
    return {};
  }

  Status encode_planes(const YCbCr420& p, float* out) override {
    const int half = p.size / 2;
    if (p.size < 2 || p.y.size() != static_cast<size_t>(p.size) * p.size ||
        p.cb.size() != static_cast<size_t>(half) * half || p.cr.size() != p.cb.size())
      return invalid_argument("builtin encoder: planes do not match their size");
    constexpr int n = kInput * kInput;
    float* planes = small_planes_;
    area_downscale_plane(p.y.data(), p.size, kInput, planes);
    area_downscale_plane(p.cb.data(), half, kInput, planes + n);
    area_downscale_plane(p.cr.data(), half, kInput, planes + 2 * n);
    act_.resize(n, 3);
    for (int i = 0; i < n; ++i) {
      float rgb[3];
      ycbcr_to_rgb(planes[i], planes[n + i], planes[2 * n + i], rgb);
      for (int c = 0; c < 3; ++c) act_(i, c) = scaled(std::min(std::max(rgb[c], 0.f), 255.f));
    }
    run(out);
    return {};
  }

 private:
  static constexpr int kInput = 32;
  static float scaled(float v) { return (v / 255.0f - 0.5f) * 4.0f; }  // (v / 255 - 0.5) / 0.25

  // The layers on act_ (kInput^2 x 3), then the pool into out.
  void run(float* out) {
    int h = kInput, w = kInput;
    for (const Conv& c : layers_) {
      int pad = c.k / 2;
      int ho = (h + 2 * pad - c.k) / c.stride + 1, wo = (w + 2 * pad - c.k) / c.stride + 1;
      next_.resize(ho * wo, c.cout);
      if (c.k == 1 && c.stride == 1) {
        g_matmul_relu(act_.data(), ho * wo, c.cin, c.w.data(), c.cout, next_.data());
      } else {
        // im2col: each output position's k x k x cin window, zeros where it leaves the image.
        col_.resize(ho * wo, c.k * c.k * c.cin);
        auto copy_cin = [cin = c.cin](float* dst, const float* src) {
          switch (cin) {  // fixed sizes: inlined moves, not a library call per tap
            case 3: std::memcpy(dst, src, 3 * sizeof(float)); break;
            case 16: std::memcpy(dst, src, 16 * sizeof(float)); break;
            case 32: std::memcpy(dst, src, 32 * sizeof(float)); break;
            default: std::memcpy(dst, src, static_cast<size_t>(cin) * sizeof(float));
          }
        };
        for (int oy = 0; oy < ho; ++oy)
          for (int ox = 0; ox < wo; ++ox) {
            float* dst = col_.row(oy * wo + ox).data();
            for (int ky = 0; ky < c.k; ++ky) {
              const int iy = oy * c.stride + ky - pad;
              for (int kx = 0; kx < c.k; ++kx) {
                const int ix = ox * c.stride + kx - pad;
                float* tap = dst + (ky * c.k + kx) * c.cin;
                if (iy < 0 || iy >= h || ix < 0 || ix >= w)
                  std::fill(tap, tap + c.cin, 0.0f);
                else
                  copy_cin(tap, act_.row(iy * w + ix).data());
              }
            }
          }
        g_matmul_relu(col_.data(), ho * wo, c.k * c.k * c.cin, c.w.data(), c.cout, next_.data());
      }
      std::swap(act_, next_);
      h = ho;
      w = wo;
    }
    Eigen::RowVectorXf pooled = act_.colwise().mean();
    std::memcpy(out, pooled.data(), sizeof(float) * 512);
  }

  uint64_t seed_;
  std::vector<Conv> layers_;
  cv::Mat small_;
  float small_planes_[3 * kInput * kInput];
  RowMat act_, next_, col_;
};

}  // namespace

int set_builtin_encoder_kernel(int level) {
  const int was = g_matmul_relu == matmul_relu_avx512 ? 2 : g_matmul_relu == matmul_relu_avx2 ? 1 : 0;
  g_matmul_relu = pick_matmul_relu(level);
  return was;
}

Status ImageEncoder::encode_planes(const YCbCr420& planes, float* out) {
  return encode(to_bgr(planes), out);
}

namespace {

// How an ONNX net wants its input: side x side pixels (resized, not cropped), in the given
// channel order, each value (pixel / 255 * range - mean[c]) / std[c], NCHW.
struct OnnxPreprocess {
  int size = 224;
  double mean[3] = {0, 0, 0}, std[3] = {1, 1, 1};
  bool bgr = false;
  double range = 1;  // 1: pixels in [0, 1]; 255: in [0, 255]

  bool is_default() const {
    const OnnxPreprocess d;
    return size == d.size && bgr == d.bgr && range == d.range && std::equal(mean, mean + 3, d.mean) &&
           std::equal(std, std + 3, d.std);
  }
  // "size=S&mean=a,b,c&std=a,b,c&order=rgb&range=1", every key, shortest round-trip numbers.
  std::string to_query() const {
    auto num = [](double v) {
      char b[32];
      std::snprintf(b, sizeof b, "%.9g", v);
      return std::string(b);
    };
    auto three = [&](const double* v) { return num(v[0]) + "," + num(v[1]) + "," + num(v[2]); };
    return "size=" + std::to_string(size) + "&mean=" + three(mean) + "&std=" + three(std) +
           "&order=" + (bgr ? "bgr" : "rgb") + "&range=" + num(range);
  }
  static Result<OnnxPreprocess> parse(const std::string& query, const std::string& spec) {
    OnnxPreprocess p;
    auto bad = [&](const std::string& what) {
      return invalid_argument("image encoder '" + spec + "': " + what +
                              " (expected onnx:PATH?size=S&mean=a,b,c&std=a,b,c&order=rgb|bgr&range=1|255)");
    };
    auto number = [](const std::string& t, double* v) {
      char* end = nullptr;
      *v = std::strtod(t.c_str(), &end);
      return !t.empty() && *end == '\0' && std::isfinite(*v);
    };
    size_t pos = 0;
    while (pos <= query.size()) {
      size_t amp = query.find('&', pos);
      if (amp == std::string::npos) amp = query.size();
      const std::string item = query.substr(pos, amp - pos);
      pos = amp + 1;
      const size_t eq = item.find('=');
      if (eq == std::string::npos) return bad("'" + item + "' is not key=value");
      const std::string key = item.substr(0, eq), value = item.substr(eq + 1);
      if (key == "size") {
        double v;
        if (!number(value, &v) || v < 1 || v > 4096 || v != std::floor(v)) return bad("size '" + value + "'");
        p.size = static_cast<int>(v);
      } else if (key == "mean" || key == "std") {
        double* dst = key == "mean" ? p.mean : p.std;
        size_t a = 0;
        for (int c = 0; c < 3; ++c) {
          size_t comma = value.find(',', a);
          if ((c < 2) != (comma != std::string::npos)) return bad(key + " '" + value + "' is not three numbers");
          if (!number(value.substr(a, c < 2 ? comma - a : std::string::npos), &dst[c]))
            return bad(key + " '" + value + "' is not three numbers");
          a = comma + 1;
        }
        if (key == "std" && (p.std[0] <= 0 || p.std[1] <= 0 || p.std[2] <= 0)) return bad("std must be positive");
      } else if (key == "order") {
        if (value != "rgb" && value != "bgr") return bad("order '" + value + "'");
        p.bgr = value == "bgr";
      } else if (key == "range") {
        if (value != "1" && value != "255") return bad("range '" + value + "'");
        p.range = value == "1" ? 1 : 255;
      } else {
        return bad("unknown option '" + key + "'");
      }
    }
    return p;
  }
};

class OnnxEncoder final : public ImageEncoder {
 public:
  OnnxEncoder(cv::dnn::Net net, std::string path, OnnxPreprocess pre, int dim)
      : net_(std::move(net)), path_(std::move(path)), pre_(pre), dim_(dim) {}
  int dim() const override { return dim_; }
  // The path alone with the default preprocessing (as before the options existed), else the
  // path and every option: the manifest's record rebuilds the same encoder.
  std::string name() const override {
    std::string n = "onnx:" + path_;
    if (!pre_.is_default()) n.append(1, '?').append(pre_.to_query());
    return n;
  }
  Status encode(const cv::Mat& bgr, float* out) override {
    std::vector<float> v;
    ROLD_RETURN_IF_ERROR(run(net_, pre_, bgr, &v));
    if (static_cast<int>(v.size()) != dim_)
      return data_error("ONNX encoder output has " + std::to_string(v.size()) + " values, expected " +
                        std::to_string(dim_));
    std::copy(v.begin(), v.end(), out);
    return {};
  }
  static Status run(cv::dnn::Net& net, const OnnxPreprocess& pre, const cv::Mat& bgr, std::vector<float>* out) {
    try {
      cv::Mat blob = cv::dnn::blobFromImage(bgr, 1.0, cv::Size(pre.size, pre.size), cv::Scalar(), /*swapRB=*/!pre.bgr,
                                            /*crop=*/false, CV_32F);
      const int plane = pre.size * pre.size;
      float* px = blob.ptr<float>();
      for (int c = 0; c < 3; ++c) {
        const float a = static_cast<float>(pre.range / 255.0 / pre.std[c]), b = static_cast<float>(pre.mean[c] / pre.std[c]);
        for (int i = 0; i < plane; ++i) px[c * plane + i] = px[c * plane + i] * a - b;
      }
      net.setInput(blob);
      cv::Mat o = net.forward();
      out->clear();
      if (o.dims == 4) {  // N x C x H x W -> average over H x W
        int c = o.size[1], hw = o.size[2] * o.size[3];
        const float* p = o.ptr<float>();
        for (int i = 0; i < c; ++i) {
          double s = 0;
          for (int j = 0; j < hw; ++j) s += p[i * hw + j];
          out->push_back(static_cast<float>(s / hw));
        }
      } else {
        cv::Mat flat = o.reshape(1, 1);
        out->assign(flat.ptr<float>(), flat.ptr<float>() + flat.total());
      }
    } catch (const cv::Exception& e) {
      return data_error(std::string("ONNX encoder failed: ") + e.what());
    }
    return {};
  }

 private:
  cv::dnn::Net net_;
  std::string path_;
  OnnxPreprocess pre_;
  int dim_;
};

// The hashed embedding was defined with this basis (one digit short of FNV's own offset
// basis); kept, so that stored embeddings stay reproducible.
constexpr uint64_t kHashedTextBasis = 1469598103934665603ull;

class HashedText final : public TextEncoder {
 public:
  explicit HashedText(int dim) : dim_(dim) {}
  int dim() const override { return dim_; }
  std::string name() const override { return "hashed-ngrams:dim=" + std::to_string(dim_); }
  Status encode(std::string_view text, float* out) override {
    std::fill(out, out + dim_, 0.f);
    std::vector<std::string> words;
    std::string cur;
    for (char ch : text) {
      unsigned char c = static_cast<unsigned char>(ch);
      if (std::isalnum(c) || c >= 0x80) {
        cur.push_back(static_cast<char>(std::tolower(c)));
      } else if (!cur.empty()) {
        words.push_back(std::move(cur));
        cur.clear();
      }
    }
    if (!cur.empty()) words.push_back(std::move(cur));
    auto add = [&](std::string_view feature, uint64_t salt, float weight) {
      uint64_t h = shards::fnv1a64(feature, kHashedTextBasis ^ salt);
      out[h % static_cast<uint64_t>(dim_)] += (h >> 63) ? -weight : weight;
    };
    for (size_t i = 0; i < words.size(); ++i) {
      add(words[i], 1, 1.0f);
      if (i + 1 < words.size()) add(words[i] + " " + words[i + 1], 2, 0.7f);
      std::string padded = "#" + words[i] + "#";
      for (size_t j = 0; j + 3 <= padded.size(); ++j) add(std::string_view(padded).substr(j, 3), 3, 0.5f);
    }
    double n = 0;
    for (int i = 0; i < dim_; ++i) n += static_cast<double>(out[i]) * out[i];
    if (n > 0) {
      float inv = static_cast<float>(1.0 / std::sqrt(n));
      for (int i = 0; i < dim_; ++i) out[i] *= inv;
    }
    return {};
  }

 private:
  int dim_;
};

class TableText final : public TextEncoder {
 public:
  TableText(std::string path, int dim, std::map<std::string, std::vector<float>, std::less<>> table)
      : path_(std::move(path)), dim_(dim), table_(std::move(table)) {}
  int dim() const override { return dim_; }
  std::string name() const override { return "table:" + path_; }
  Status encode(std::string_view text, float* out) override {
    auto it = table_.find(text);
    if (it == table_.end())
      return not_found("instruction '" + std::string(text) + "' is not in the embedding table").at_file(path_);
    std::copy(it->second.begin(), it->second.end(), out);
    return {};
  }

 private:
  std::string path_;
  int dim_;
  std::map<std::string, std::vector<float>, std::less<>> table_;
};

}  // namespace

std::unique_ptr<ImageEncoder> make_builtin_image_encoder(uint64_t seed) { return std::make_unique<BuiltinCnn>(seed); }

Result<std::unique_ptr<ImageEncoder>> make_image_encoder(const std::string& spec) {
  if (spec == "builtin") return make_builtin_image_encoder();
  if (spec.rfind("builtin:", 0) == 0) {
    char* end = nullptr;
    uint64_t seed = std::strtoull(spec.c_str() + 8, &end, 10);
    if (*end != '\0' || spec.size() == 8) return invalid_argument("bad image encoder seed in '" + spec + "'");
    return make_builtin_image_encoder(seed);
  }
  if (spec.rfind("trained:", 0) == 0) {
    std::string path = spec.substr(8), crc;
    const size_t hash = path.rfind("#crc32c=");
    if (hash != std::string::npos) {
      crc = path.substr(hash + 8);
      path.resize(hash);
      if (crc.size() != 8 || crc.find_first_not_of("0123456789abcdef") != std::string::npos)
        return invalid_argument("bad checksum in image encoder '" + spec + "' (expected #crc32c=<8 hex digits>)");
    }
    if (path.empty()) return invalid_argument("image encoder '" + spec + "' names no file");
    return load_trained_image_encoder(path, crc);
  }
  if (spec.rfind("onnx:", 0) == 0) {
    std::string path = spec.substr(5);
    OnnxPreprocess pre;
    if (size_t q = path.rfind('?'); q != std::string::npos) {
      ROLD_ASSIGN_OR_RETURN(pre, OnnxPreprocess::parse(path.substr(q + 1), spec));
      path.resize(q);
    }
    cv::dnn::Net net;
    try {
      net = cv::dnn::readNetFromONNX(path);
    } catch (const cv::Exception& e) {
      return data_error(std::string("cannot load ONNX model: ") + e.what()).at_file(path);
    }
    if (net.empty()) return data_error("cannot load ONNX model").at_file(path);
    // Probe the output size once.
    std::vector<float> probe;
    cv::Mat grey(pre.size, pre.size, CV_8UC3, cv::Scalar(128, 128, 128));
    Status st = OnnxEncoder::run(net, pre, grey, &probe);
    if (!st.ok()) return std::move(st).at_file(path);
    if (probe.empty()) return data_error("ONNX model has an empty output").at_file(path);
    return std::unique_ptr<ImageEncoder>(new OnnxEncoder(std::move(net), path, pre, static_cast<int>(probe.size())));
  }
  return invalid_argument("unknown image encoder '" + spec + "' (expected builtin, builtin:SEED, trained:PATH or onnx:PATH)");
}

std::unique_ptr<TextEncoder> make_hashed_text_encoder(int dim) { return std::make_unique<HashedText>(dim); }

Result<std::unique_ptr<TextEncoder>> load_table_text_encoder(const std::string& path) {
  ROLD_ASSIGN_OR_RETURN(std::string text, shards::read_file(path));
  auto j = nlohmann::json::parse(text, nullptr, false);
  if (j.is_discarded() || !j.is_object() || !j.contains("embeddings") || !j["embeddings"].is_object())
    return data_error("embedding table: expected {\"dim\": D, \"embeddings\": {text: [D floats]}}").at_file(path);
  int dim = j.value("dim", 0);
  std::map<std::string, std::vector<float>, std::less<>> table;
  for (auto it = j["embeddings"].begin(); it != j["embeddings"].end(); ++it) {
    if (!it->is_array()) return data_error("embedding table: value is not an array").at_file(path).at_key(it.key());
    std::vector<float> v;
    for (const auto& x : *it) {
      if (!x.is_number()) return data_error("embedding table: non-number").at_file(path).at_key(it.key());
      v.push_back(x.get<float>());
    }
    if (dim == 0) dim = static_cast<int>(v.size());
    if (static_cast<int>(v.size()) != dim)
      return data_error("embedding table: vector has " + std::to_string(v.size()) + " values, expected " +
                        std::to_string(dim))
          .at_file(path)
          .at_key(it.key());
    table.emplace(it.key(), std::move(v));
  }
  if (dim <= 0) return data_error("embedding table is empty").at_file(path);
  return std::unique_ptr<TextEncoder>(new TableText(path, dim, std::move(table)));
}

Result<std::unique_ptr<TextEncoder>> make_text_encoder(const std::string& spec) {
  if (spec == "hashed") return make_hashed_text_encoder();
  if (spec.rfind("hashed:", 0) == 0) {
    int dim = std::atoi(spec.c_str() + 7);
    if (dim <= 0) return invalid_argument("bad text embedding size in '" + spec + "'");
    return make_hashed_text_encoder(dim);
  }
  if (spec.rfind("table:", 0) == 0) return load_table_text_encoder(spec.substr(6));
  return invalid_argument("unknown text encoder '" + spec + "' (expected hashed, hashed:DIM, table:PATH or source)");
}

void to_half(const float* in, size_t n, uint16_t* out) {
  for (size_t i = 0; i < n; ++i) out[i] = shards::float_to_half(in[i]);
}

// ---- recorded names back to specs (the inverse of the name() methods above) ------------
Result<std::string> image_encoder_spec(const std::string& name) {
  const std::string builtin = "builtin-cnn:seed=";
  if (name.rfind(builtin, 0) == 0) return "builtin:" + name.substr(builtin.size());
  if (name.rfind("onnx:", 0) == 0) return name;
  // The recorded checksum stays in the spec: the rebuilt encoder refuses a changed file.
  if (name.rfind("trained:", 0) == 0) {
    if (name.find("#crc32c=") == std::string::npos)
      return data_error("trained image encoder '" + name + "' was recorded without its #crc32c= checksum");
    return name;
  }
  return data_error("image encoder '" + name + "' recorded by the ingest cannot be rebuilt (builtin-cnn, trained, onnx)");
}

Result<std::string> text_encoder_spec(const std::string& name) {
  const std::string hashed = "hashed-ngrams:dim=";
  if (name.rfind(hashed, 0) == 0) return "hashed:" + name.substr(hashed.size());
  if (name.rfind("table:", 0) == 0) return name;
  if (name == "source" || name == "none") return name;  // the stored embedding is used as is
  return data_error("text encoder '" + name + "' recorded by the ingest cannot be rebuilt (hashed, table, source)");
}

}  // namespace rold::normalize
