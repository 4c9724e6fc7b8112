#include "rold/normalize/image.h"

#include <immintrin.h>
#include <jpeglib.h>
#ifndef JCS_EXTENSIONS
#error "rold needs libjpeg-turbo's extended colour spaces (JCS_EXT_BGR)"
#endif

#include <algorithm>
#include <cmath>
#include <csetjmp>
#include <cstdlib>
#include <cstring>
#include <vector>

#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>

namespace rold::normalize {

namespace {

// ---- JPEG through libjpeg(-turbo) directly ---------------------------------------
// Straight into BGR (JCS_EXT_BGR), without OpenCV's copy and channel swap: the same pixels as
// cv::imdecode (the same library and settings), about 13% less CPU per decode. libjpeg
// reports fatal errors by longjmp; the functions below hold no C++ object that a jump would
// skip. Warnings (corrupt but decodable data) are accepted silently, as cv::imdecode does.

struct JpegError {
  jpeg_error_mgr mgr;
  std::jmp_buf jump;
};
[[noreturn]] void jpeg_fail(j_common_ptr c) {
  std::longjmp(reinterpret_cast<JpegError*>(c->err)->jump, 1);
}
void jpeg_quiet(j_common_ptr, int) {}
// The error manager of both functions: fatal errors jump to err->jump, warnings are silent.
jpeg_error_mgr* jump_on_error(JpegError* err) {
  jpeg_std_error(&err->mgr);
  err->mgr.error_exit = jpeg_fail;
  err->mgr.emit_message = jpeg_quiet;
  return &err->mgr;
}

// Larger JPEGs go to OpenCV's path and its limits.
constexpr uint64_t kMaxJpegPixels = uint64_t{1} << 26;  // 64 Mpx

// After the caller's setjmp: a decompressor over data, its header read.
void open_jpeg(jpeg_decompress_struct* d, std::string_view data) {
  jpeg_create_decompress(d);
  jpeg_mem_src(d, reinterpret_cast<const unsigned char*>(data.data()), static_cast<unsigned long>(data.size()));
  jpeg_read_header(d, TRUE);
}

// False when libjpeg refuses the data or its colour space (e.g. CMYK): the caller falls back
// to cv::imdecode.
bool decode_jpeg_bgr(std::string_view data, cv::Mat* out) {
  jpeg_decompress_struct d;
  JpegError err;
  d.err = jump_on_error(&err);
  if (setjmp(err.jump)) {
    jpeg_destroy_decompress(&d);
    return false;
  }
  open_jpeg(&d, data);
  d.out_color_space = JCS_EXT_BGR;
  if (static_cast<uint64_t>(d.image_width) * d.image_height > kMaxJpegPixels) {
    jpeg_destroy_decompress(&d);
    return false;
  }
  jpeg_start_decompress(&d);
  out->create(static_cast<int>(d.output_height), static_cast<int>(d.output_width), CV_8UC3);
  while (d.output_scanline < d.output_height) {
    JSAMPROW row = out->ptr<uint8_t>(static_cast<int>(d.output_scanline));
    jpeg_read_scanlines(&d, &row, 1);
  }
  jpeg_finish_decompress(&d);
  jpeg_destroy_decompress(&d);
  return true;
}

// The JPEG bytes libjpeg writes for a width x height image of colour space `space` (3
// components) at `quality`, libjpeg's defaults otherwise (4:2:0, baseline, standard Huffman
// tables); write(c) hands it the pixels (scanlines or, with raw, planes). An internal error
// when libjpeg fails.
template <class Write>
Result<std::string> compress_jpeg(int width, int height, J_COLOR_SPACE space, bool raw, int quality, Write write) {
  unsigned char* buf = nullptr;
  unsigned long size = 0;
  jpeg_compress_struct c;
  JpegError err;
  c.err = jump_on_error(&err);
  if (setjmp(err.jump)) {
    jpeg_destroy_compress(&c);
    std::free(buf);
    return internal_error("JPEG encoding failed");
  }
  jpeg_create_compress(&c);
  jpeg_mem_dest(&c, &buf, &size);
  c.image_width = static_cast<JDIMENSION>(width);
  c.image_height = static_cast<JDIMENSION>(height);
  c.input_components = 3;
  c.in_color_space = space;
  jpeg_set_defaults(&c);
  jpeg_set_quality(&c, quality, TRUE);
  c.raw_data_in = raw ? TRUE : FALSE;
  jpeg_start_compress(&c, TRUE);
  write(&c);
  jpeg_finish_compress(&c);
  jpeg_destroy_compress(&c);
  std::string out(reinterpret_cast<const char*>(buf), size);
  std::free(buf);
  return out;
}

bool is_jpeg(std::string_view data) {
  return data.size() >= 3 && data.substr(0, 3) == "\xff\xd8\xff";
}

}  // namespace

std::string sniff_image_format(std::string_view d) {
  if (is_jpeg(d)) return "jpeg";
  static const char kPng[8] = {'\x89', 'P', 'N', 'G', '\r', '\n', '\x1a', '\n'};
  if (d.size() >= 8 && std::memcmp(d.data(), kPng, 8) == 0) return "png";
  return "";
}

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
  if (!is_jpeg(data) || !decode_jpeg_bgr(data, &out)) {
    out.release();
    cv::Mat buf(1, static_cast<int>(data.size()), CV_8UC1, const_cast<char*>(data.data()));
    try {
      out = cv::imdecode(buf, cv::IMREAD_COLOR);
    } catch (const cv::Exception& e) {
      return data_error(std::string("undecodable image: ") + e.what());
    }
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
// one float row, value by value of the interleaved channels (gathers), tap by tap so that
// the loops vectorize. Compiled for AVX-512, AVX2 and plain x86-64 with run-time dispatch;
// every version forms the same sums in the same order without FMA contraction
// (normalize/CMakeLists.txt), so all give the same bytes.
__attribute__((target_clones("avx512f", "avx2", "default"))) void vertical_pass(const uint8_t* const* rows,
                                                                                const float* w, int k, int n,
                                                                                float* __restrict out) {
  for (int i = 0; i < n; ++i) out[i] = w[0] * rows[0][i];
  for (int j = 1; j < k; ++j) {
    const uint8_t* __restrict r = rows[j];
    for (int i = 0; i < n; ++i) out[i] += w[j] * r[i];
  }
}

// w is k x n (tap-major): out[i] = sum_j w[j][i] * row[index[i] + step j], rounded to uint8
// (step: the channels interleaved in the row).
__attribute__((target_clones("avx512f", "avx2", "default"))) void horizontal_pass(
    const float* __restrict row, const int* __restrict index, const float* __restrict w, int k, int n, int step,
    float* __restrict acc, uint8_t* __restrict out) {
  for (int i = 0; i < n; ++i) acc[i] = w[i] * row[index[i]];
  for (int j = 1; j < k; ++j) {
    const float* __restrict wj = w + static_cast<size_t>(j) * n;
    for (int i = 0; i < n; ++i) acc[i] += wj[i] * row[index[i] + step * j];
  }
  for (int i = 0; i < n; ++i)
    out[i] = static_cast<uint8_t>(static_cast<int>(std::min(std::max(acc[i] + 0.5f, 0.f), 255.f)));
}

// The horizontal pass with AVX-512 permutes instead of gathers, for ratios up to about 1.6
// (256 -> 224 is 8/7): the 16 values of a block read their taps from a window of 32 floats
// of the row starting at the block's first index, picked with one vpermt2ps per tap. The
// same products and sums as horizontal_pass, so the same bytes.
struct PermutePlan {
  int blocks = 0;
  std::vector<int> base;  // per block: the window's first float
  std::vector<int> perm;  // blocks x k x 16 positions in the window
};
bool plan_permutes(const std::vector<int>& index, int k, int n, int step, PermutePlan* p) {
  if (n % 16 != 0) return false;
  p->blocks = n / 16;
  p->base.resize(p->blocks);
  p->perm.resize(static_cast<size_t>(p->blocks) * k * 16);
  for (int b = 0; b < p->blocks; ++b) {
    p->base[b] = index[b * 16];
    for (int j = 0; j < k; ++j)
      for (int l = 0; l < 16; ++l) {
        int rel = index[b * 16 + l] + step * j - p->base[b];
        if (rel < 0 || rel >= 32) return false;
        p->perm[(static_cast<size_t>(b) * k + j) * 16 + l] = rel;
      }
  }
  return true;
}
__attribute__((target("avx512f"))) void horizontal_pass_avx512(const float* row, const PermutePlan& p, const float* w,
                                                               int k, int n, uint8_t* out) {
  const __m512 half = _mm512_set1_ps(0.5f), zero = _mm512_setzero_ps(), top = _mm512_set1_ps(255.f);
  for (int b = 0; b < p.blocks; ++b) {
    const float* win = row + p.base[b];
    const __m512 lo = _mm512_loadu_ps(win), hi = _mm512_loadu_ps(win + 16);
    const int* perm = &p.perm[static_cast<size_t>(b) * k * 16];
    __m512 acc = _mm512_mul_ps(_mm512_loadu_ps(w + b * 16), _mm512_permutex2var_ps(lo, _mm512_loadu_si512(perm), hi));
    for (int j = 1; j < k; ++j)
      acc = _mm512_add_ps(acc, _mm512_mul_ps(_mm512_loadu_ps(w + static_cast<size_t>(j) * n + b * 16),
                                             _mm512_permutex2var_ps(lo, _mm512_loadu_si512(perm + j * 16), hi)));
    acc = _mm512_min_ps(_mm512_max_ps(_mm512_add_ps(acc, half), zero), top);
    _mm_storeu_si128(reinterpret_cast<__m128i*>(out + b * 16), _mm512_cvtepi32_epi8(_mm512_cvttps_epi32(acc)));
  }
}

// Everything area_resize derives from the sizes alone: the taps, each output value's first
// read in the float row and its weights (tap-major), the permute plan. Made once per thread
// and size (four kept: e.g. luma and chroma planes alternately), reused for every image.
struct AreaPlan {
  int in_w = -1, in_h = -1, out_w = -1, out_h = -1, channels = 0;
  Taps tx, ty;
  std::vector<int> index;
  std::vector<float> wx;
  PermutePlan permutes;
  bool permute = false;
  bool is(int iw, int ih, int ow, int oh, int ch) const {
    return in_w == iw && in_h == ih && out_w == ow && out_h == oh && channels == ch;
  }
  void make(int iw, int ih, int ow, int oh, int ch) {
    in_w = iw, in_h = ih, out_w = ow, out_h = oh, channels = ch;
    tx = area_taps(iw, ow);
    ty = area_taps(ih, oh);
    const int n = ow * ch;
    index.resize(n);
    wx.assign(static_cast<size_t>(n) * tx.k, 0.f);
    for (int x = 0; x < ow; ++x)
      for (int c = 0; c < ch; ++c) {
        index[ch * x + c] = ch * tx.first[x] + c;
        for (int j = 0; j < tx.k; ++j) wx[static_cast<size_t>(j) * n + ch * x + c] = tx.w[x * tx.k + j];
      }
    static const bool avx512 = __builtin_cpu_supports("avx512f");
    permute = avx512 && plan_permutes(index, tx.k, n, ch, &permutes);
  }
};

// INTER_AREA downscaling of 8-bit pixels with `ch` interleaved channels, rows `src_step` and
// `dst_step` bytes apart.
// This thread's plan for the sizes (made when none of the last four made fits).
const AreaPlan& area_plan(int in_w, int in_h, int out_w, int out_h, int ch) {
  thread_local AreaPlan plans[4];
  thread_local int oldest = 0;
  for (const AreaPlan& p : plans)
    if (p.is(in_w, in_h, out_w, out_h, ch)) return p;
  AreaPlan& p = plans[oldest];
  oldest = (oldest + 1) % 4;
  p.make(in_w, in_h, out_w, out_h, ch);
  return p;
}

void area_resize(const uint8_t* src, size_t src_step, int in_w, int in_h, int ch, uint8_t* dst, size_t dst_step,
                 int out_w, int out_h) {
  const AreaPlan& plan = area_plan(in_w, in_h, out_w, out_h, ch);
  thread_local std::vector<float> row, acc;  // reused: no fresh pages per image
  const int n = out_w * ch;
  row.resize(static_cast<size_t>(in_w) * ch + 32);  // + the last permute window's overhang
  acc.resize(n);
  std::vector<const uint8_t*> rows(plan.ty.k);
  for (int y = 0; y < out_h; ++y) {
    for (int j = 0; j < plan.ty.k; ++j) rows[j] = src + static_cast<size_t>(plan.ty.first[y] + j) * src_step;
    vertical_pass(rows.data(), &plan.ty.w[static_cast<size_t>(y) * plan.ty.k], plan.ty.k, in_w * ch, row.data());
    uint8_t* out = dst + static_cast<size_t>(y) * dst_step;
    if (plan.permute)
      horizontal_pass_avx512(row.data(), plan.permutes, plan.wx.data(), plan.tx.k, n, out);
    else
      horizontal_pass(row.data(), plan.index.data(), plan.wx.data(), plan.tx.k, n, ch, acc.data(), out);
  }
}

}  // namespace

cv::Mat area_downscale(const cv::Mat& src, int out_w, int out_h) {
  CV_Assert(src.type() == CV_8UC3 && out_w <= src.cols && out_h <= src.rows);
  cv::Mat dst(out_h, out_w, CV_8UC3);
  area_resize(src.ptr<uint8_t>(), src.step, src.cols, src.rows, 3, dst.ptr<uint8_t>(), dst.step, out_w, out_h);
  return dst;
}

void area_downscale_plane(const uint8_t* src, int n, int out, float* dst) {
  if (n % out == 0 && n / out <= 257) {  // an integer ratio: box sums, exact in uint16
    const int r = n / out;
    const float inv = 1.0f / static_cast<float>(r * r);
    thread_local std::vector<uint16_t> col;
    col.resize(n);
    for (int y = 0; y < out; ++y) {
      const uint8_t* s0 = src + static_cast<size_t>(y) * r * n;
      for (int x = 0; x < n; ++x) col[x] = s0[x];
      for (int j = 1; j < r; ++j)
        for (int x = 0; x < n; ++x) col[x] = static_cast<uint16_t>(col[x] + s0[static_cast<size_t>(j) * n + x]);
      for (int x = 0; x < out; ++x) {
        uint32_t sum = 0;
        for (int i = 0; i < r; ++i) sum += col[x * r + i];
        dst[static_cast<size_t>(y) * out + x] = static_cast<float>(sum) * inv;
      }
    }
    return;
  }
  const AreaPlan& plan = area_plan(n, n, out, out, 1);
  const Taps &tx = plan.tx, &ty = plan.ty;
  thread_local std::vector<float> row;
  row.resize(n);
  std::vector<const uint8_t*> rows(ty.k);
  for (int y = 0; y < out; ++y) {
    for (int j = 0; j < ty.k; ++j) rows[j] = src + static_cast<size_t>(ty.first[y] + j) * n;
    vertical_pass(rows.data(), &ty.w[static_cast<size_t>(y) * ty.k], ty.k, n, row.data());
    for (int x = 0; x < out; ++x) {  // not rounded, so not horizontal_pass
      const float* w = &tx.w[static_cast<size_t>(x) * tx.k];
      const float* r = &row[tx.first[x]];
      float s = w[0] * r[0];
      for (int j = 1; j < tx.k; ++j) s += w[j] * r[j];
      dst[static_cast<size_t>(y) * out + x] = s;
    }
  }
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

cv::Mat shift_image(const cv::Mat& image, int dx, int dy) {
  const int px = std::abs(dx), py = std::abs(dy);
  cv::Mat padded;
  cv::copyMakeBorder(image, padded, py, py, px, px, cv::BORDER_REPLICATE);
  // Output pixel (x, y) is input (x - dx, y - dy): padded (x - dx + px, y - dy + py).
  return padded(cv::Rect(px - dx, py - dy, image.cols, image.rows)).clone();
}

// ---- the JPEG path in YCbCr planes -----------------------------------------------

namespace {

// A = M B^T for one k (M the k x 8 INTER_AREA weights of 8 -> k, B[u][x] = c(u)/2
// cos((2x + 1) u pi / 16) the IDCT basis), padded to 8 x 8 with zeros; at is its transpose.
struct BlockMap {
  int k = 0;
  alignas(32) float a[8][8] = {};   // a[i][v]
  alignas(32) float at[8][8] = {};  // at[u][x] = a[x][u]
};
const BlockMap& block_map(int k) {
  static const std::vector<BlockMap> maps = [] {
    std::vector<BlockMap> v(9);
    const double pi = std::acos(-1.0);
    for (int k = 1; k <= 8; ++k) {
      Taps t = area_taps(8, k);
      double m[8][8] = {};
      for (int i = 0; i < k; ++i)
        for (int j = 0; j < t.k; ++j) m[i][t.first[i] + j] += t.w[i * t.k + j];
      v[k].k = k;
      for (int i = 0; i < k; ++i)
        for (int f = 0; f < 8; ++f) {
          double s = 0;
          for (int x = 0; x < 8; ++x)
            s += m[i][x] * 0.5 * (f == 0 ? std::sqrt(0.5) : 1.0) * std::cos((2 * x + 1) * f * pi / 16);
          v[k].a[i][f] = static_cast<float>(s);
          v[k].at[f][i] = static_cast<float>(s);
        }
    }
    return v;
  }();
  return maps[k];
}

inline uint8_t to_u8(float v) {
  return static_cast<uint8_t>(static_cast<int>(std::min(std::max(v, 0.f), 255.f)));
}

// One 8x8 block of quantized coefficients (natural order) -> its k x k output pixels:
// F = coef * q; Z = A F; out = Z A^T + 128, rounded. Two versions forming the same sums in
// the same order (no FMA contraction in this file), so they give the same bytes.
void block_pixels(const JCOEF* coef, const float* q, const BlockMap& m, uint8_t* dst, int stride) {
  float f[8][8], z[8][8];
  for (int i = 0; i < 64; ++i) f[i / 8][i % 8] = static_cast<float>(coef[i]) * q[i];
  for (int y = 0; y < m.k; ++y)
    for (int u = 0; u < 8; ++u) {
      float s = m.a[y][0] * f[0][u];
      for (int v = 1; v < 8; ++v) s += m.a[y][v] * f[v][u];
      z[y][u] = s;
    }
  for (int y = 0; y < m.k; ++y)
    for (int x = 0; x < m.k; ++x) {
      float s = z[y][0] * m.at[0][x];
      for (int u = 1; u < 8; ++u) s += z[y][u] * m.at[u][x];
      dst[y * stride + x] = to_u8(s + 128.5f);
    }
}
// spill: the 8 - k bytes after each output row may be written (they are inside the row, and the
// blocks to the right overwrite them).
__attribute__((target("avx2"))) void block_pixels_avx2(const JCOEF* coef, const float* q, const BlockMap& m,
                                                       uint8_t* dst, int stride, bool spill) {
  __m256 f[8];
  for (int v = 0; v < 8; ++v)
    f[v] = _mm256_mul_ps(
        _mm256_cvtepi32_ps(_mm256_cvtepi16_epi32(_mm_loadu_si128(reinterpret_cast<const __m128i*>(coef + 8 * v)))),
        _mm256_loadu_ps(q + 8 * v));
  alignas(32) float z[8][8];
  for (int y = 0; y < m.k; ++y) {
    __m256 s = _mm256_mul_ps(_mm256_set1_ps(m.a[y][0]), f[0]);
    for (int v = 1; v < 8; ++v) s = _mm256_add_ps(s, _mm256_mul_ps(_mm256_set1_ps(m.a[y][v]), f[v]));
    _mm256_store_ps(z[y], s);
  }
  const __m256 bias = _mm256_set1_ps(128.5f), zero = _mm256_setzero_ps(), top = _mm256_set1_ps(255.f);
  for (int y = 0; y < m.k; ++y) {
    __m256 s = _mm256_mul_ps(_mm256_set1_ps(z[y][0]), _mm256_load_ps(m.at[0]));
    for (int u = 1; u < 8; ++u) s = _mm256_add_ps(s, _mm256_mul_ps(_mm256_set1_ps(z[y][u]), _mm256_load_ps(m.at[u])));
    __m256i i32 = _mm256_cvttps_epi32(_mm256_min_ps(_mm256_max_ps(_mm256_add_ps(s, bias), zero), top));
    __m128i w16 = _mm_packus_epi32(_mm256_castsi256_si128(i32), _mm256_extracti128_si256(i32, 1));
    const __m128i px = _mm_packus_epi16(w16, w16);
    if (spill) {
      _mm_storel_epi64(reinterpret_cast<__m128i*>(dst + y * stride), px);
    } else {
      alignas(8) uint8_t row[8];
      _mm_storel_epi64(reinterpret_cast<__m128i*>(row), px);
      for (int x = 0; x < m.k; ++x) dst[y * stride + x] = row[x];
    }
  }
}

// Two horizontally adjacent blocks at once, one per half of each 16-float register: the same
// products and sums as block_pixels. room: the bytes of the output row from dst on (8-byte
// stores where they fit). The masked forms with an all-ones mask avoid GCC 12's false
// -Wuninitialized inside the unmasked intrinsics.
__attribute__((target("avx512f,avx512bw,avx512dq"))) void block_pair_pixels_avx512(const JCOEF* c0, const JCOEF* c1,
                                                                                   const float* q, const BlockMap& m,
                                                                                   uint8_t* dst, int stride, int room) {
  constexpr __mmask16 all = 0xFFFF;
  // Rows (vertical frequencies) and columns past the last nonzero coefficient of both blocks
  // add only zeros: skipping them changes no output byte (at most the sign of a zero sum).
  __m256i both[8], any = _mm256_setzero_si256();
  int rows = 1;
  for (int v = 0; v < 8; ++v) {
    both[v] =
        _mm256_inserti128_si256(_mm256_castsi128_si256(_mm_loadu_si128(reinterpret_cast<const __m128i*>(c0 + 8 * v))),
                                _mm_loadu_si128(reinterpret_cast<const __m128i*>(c1 + 8 * v)), 1);
    if (!_mm256_testz_si256(both[v], both[v])) rows = v + 1;
    any = _mm256_or_si256(any, both[v]);
  }
  const __m128i cols8 = _mm_or_si128(_mm256_castsi256_si128(any), _mm256_extracti128_si256(any, 1));
  const unsigned nonzero =
      ~static_cast<unsigned>(_mm_movemask_epi8(_mm_cmpeq_epi16(cols8, _mm_setzero_si128()))) & 0xFFFFu;
  const int cols = nonzero ? (32 - __builtin_clz(nonzero)) / 2 : 1;
  __m512 f[8];
  for (int v = 0; v < rows; ++v)
    f[v] = _mm512_mul_ps(_mm512_maskz_cvtepi32_ps(all, _mm512_maskz_cvtepi16_epi32(all, both[v])),
                         _mm512_maskz_broadcast_f32x8(all, _mm256_loadu_ps(q + 8 * v)));
  __m512 z[8];
  for (int y = 0; y < m.k; ++y) {
    __m512 s = _mm512_mul_ps(_mm512_set1_ps(m.a[y][0]), f[0]);
    for (int v = 1; v < rows; ++v) s = _mm512_add_ps(s, _mm512_mul_ps(_mm512_set1_ps(m.a[y][v]), f[v]));
    z[y] = s;
  }
  const __m512 bias = _mm512_set1_ps(128.5f), zero = _mm512_setzero_ps(), top = _mm512_set1_ps(255.f);
  __m512 at[8];
  __m512i pick[8];  // lanes 0-7 take lane u, lanes 8-15 lane 8 + u
  for (int u = 0; u < 8; ++u) {
    at[u] = _mm512_maskz_broadcast_f32x8(all, _mm256_load_ps(m.at[u]));
    pick[u] = _mm512_maskz_inserti64x4(0xFF, _mm512_set1_epi32(u), _mm256_set1_epi32(8 + u), 1);
  }
  for (int y = 0; y < m.k; ++y) {
    __m512 s = _mm512_mul_ps(_mm512_permutexvar_ps(pick[0], z[y]), at[0]);
    for (int u = 1; u < cols; ++u) s = _mm512_add_ps(s, _mm512_mul_ps(_mm512_permutexvar_ps(pick[u], z[y]), at[u]));
    const __m128i px =
        _mm512_cvtepi32_epi8(_mm512_cvttps_epi32(_mm512_min_ps(_mm512_max_ps(_mm512_add_ps(s, bias), zero), top)));
    uint8_t* row = dst + y * stride;
    alignas(16) uint8_t b[16];
    _mm_store_si128(reinterpret_cast<__m128i*>(b), px);
    if (room >= 8)  // its spill lands where the right block writes next
      _mm_storel_epi64(reinterpret_cast<__m128i*>(row), px);
    else
      for (int x = 0; x < m.k; ++x) row[x] = b[x];
    if (room - m.k >= 8)
      _mm_storel_epi64(reinterpret_cast<__m128i*>(row + m.k), _mm_srli_si128(px, 8));
    else
      for (int x = 0; x < m.k; ++x) row[m.k + x] = b[8 + x];
  }
}

// 0 = portable, 1 = AVX2, 2 = AVX-512 (the best the CPU has by default).
int cpu_block_kernel() {
  return __builtin_cpu_supports("avx512f") && __builtin_cpu_supports("avx512bw") && __builtin_cpu_supports("avx512dq")
             ? 2
         : __builtin_cpu_supports("avx2") ? 1
                                          : 0;
}
int g_block_kernel = cpu_block_kernel();

void size_planes(YCbCr420* p, int size) {
  p->size = size;
  p->y.resize(static_cast<size_t>(size) * size);
  p->cb.resize(static_cast<size_t>(size / 2) * (size / 2));
  p->cr.resize(p->cb.size());
}

}  // namespace

namespace {

// The two ways to the planes, on a decompressor whose header is read. Errors jump to the
// caller's setjmp (no C++ object of these frames needs destroying).

// Block-aligned: each output block from its source block's coefficients.
bool planes_from_coefficients(jpeg_decompress_struct* d, const CropRect& r, int size, YCbCr420* out) {
  const int kernel = g_block_kernel;
  const BlockMap& m = block_map(8 * size / r.size);
  jvirt_barray_ptr* coefs = jpeg_read_coefficients(d);
  size_planes(out, size);
  for (int c = 0; c < 3; ++c) {
    const jpeg_component_info& ci = d->comp_info[c];
    const JQUANT_TBL* qt = ci.quant_table ? ci.quant_table : d->quant_tbl_ptrs[ci.quant_tbl_no];
    if (!qt) return false;
    alignas(32) float q[64];
    for (int i = 0; i < 64; ++i) q[i] = static_cast<float>(qt->quantval[i]);
    const int px = c == 0 ? 8 : 16;  // image pixels per block
    const int bx0 = r.x / px, by0 = r.y / px, n = r.size / px, stride = c == 0 ? size : size / 2;
    uint8_t* plane = (c == 0 ? out->y : c == 1 ? out->cb : out->cr).data();
    for (int by = 0; by < n; ++by) {
      JBLOCKARRAY row = (*d->mem->access_virt_barray)(reinterpret_cast<j_common_ptr>(d), coefs[c],
                                                      static_cast<JDIMENSION>(by0 + by), 1, FALSE);
      uint8_t* dst = plane + static_cast<size_t>(by) * m.k * stride;
      int bx = 0;
      if (kernel == 2)
        for (; bx + 2 <= n; bx += 2)
          block_pair_pixels_avx512(row[0][bx0 + bx], row[0][bx0 + bx + 1], q, m, dst + bx * m.k, stride,
                                   (n - bx) * m.k);
      for (; bx < n; ++bx) {
        if (kernel >= 1)
          block_pixels_avx2(row[0][bx0 + bx], q, m, dst + bx * m.k, stride, bx * m.k + 8 <= n * m.k);
        else
          block_pixels(row[0][bx0 + bx], q, m, dst + bx * m.k, stride);
      }
    }
  }
  jpeg_finish_decompress(d);
  return true;
}

// Any even crop: libjpeg's decoded planes (its IDCT; no upsampling, no colour conversion),
// then INTER_AREA of each plane at its own resolution.
bool planes_from_samples(jpeg_decompress_struct* d, const CropRect& r, int size, YCbCr420* out) {
  d->raw_data_out = TRUE;
  jpeg_start_decompress(d);
  thread_local std::vector<uint8_t> full[3];  // reused: no fresh pages per image
  size_t step[3];
  int lines[3];
  for (int c = 0; c < 3; ++c) {
    const jpeg_component_info& ci = d->comp_info[c];
    step[c] = static_cast<size_t>(ci.width_in_blocks) * DCTSIZE;
    lines[c] = ci.v_samp_factor * DCTSIZE;  // per iMCU row: 16 luma, 8 chroma
    full[c].resize(step[c] * lines[c] * d->total_iMCU_rows);
  }
  JSAMPROW rows[3][16];
  JSAMPARRAY three[3] = {rows[0], rows[1], rows[2]};
  for (JDIMENSION imcu = 0; d->output_scanline < d->output_height; ++imcu) {
    for (int c = 0; c < 3; ++c)
      for (int i = 0; i < lines[c]; ++i) rows[c][i] = full[c].data() + (imcu * lines[c] + i) * step[c];
    jpeg_read_raw_data(d, three, 16);
  }
  jpeg_finish_decompress(d);
  size_planes(out, size);
  area_resize(full[0].data() + r.y * step[0] + r.x, step[0], r.size, r.size, 1, out->y.data(), size, size, size);
  const int half = size / 2;
  for (int c = 1; c < 3; ++c)
    area_resize(full[c].data() + (r.y / 2) * step[c] + r.x / 2, step[c], r.size / 2, r.size / 2, 1,
                (c == 1 ? out->cb : out->cr).data(), half, half, half);
  return true;
}

}  // namespace

bool crop_resize_jpeg(std::string_view data, int height, int width, int size, YCbCr420* out) {
  if (!is_jpeg(data) || size <= 0 || size % 16 != 0) return false;
  jpeg_decompress_struct d;
  JpegError err;
  d.err = jump_on_error(&err);
  if (setjmp(err.jump)) {
    jpeg_destroy_decompress(&d);
    return false;
  }
  open_jpeg(&d, data);
  const int W = static_cast<int>(d.image_width), H = static_cast<int>(d.image_height);
  const CropRect r = center_crop_rect(W, H);
  const jpeg_component_info* ci = d.comp_info;
  const bool ycc420 = d.num_components == 3 && d.jpeg_color_space == JCS_YCbCr && d.data_precision == 8 &&
                      ci[0].h_samp_factor == 2 && ci[0].v_samp_factor == 2 && ci[1].h_samp_factor == 1 &&
                      ci[1].v_samp_factor == 1 && ci[2].h_samp_factor == 1 && ci[2].v_samp_factor == 1;
  const bool blocks = r.x % 16 == 0 && r.y % 16 == 0 && r.size % 16 == 0 && (8 * size) % r.size == 0;
  const bool even = r.x % 2 == 0 && r.y % 2 == 0 && r.size % 2 == 0;
  const bool fits = ycc420 && (height <= 0 || H == height) && (width <= 0 || W == width) &&
                    static_cast<uint64_t>(W) * H <= kMaxJpegPixels && size <= r.size && (blocks || even);
  const bool done =
      fits && (blocks ? planes_from_coefficients(&d, r, size, out) : planes_from_samples(&d, r, size, out));
  jpeg_destroy_decompress(&d);
  return done;
}

int set_jpeg_block_kernel(int level) {
  const int was = g_block_kernel;
  g_block_kernel = std::clamp(level, 0, cpu_block_kernel());
  return was;
}

Result<std::string> encode_jpeg(const YCbCr420& planes, int quality) {
  if (quality < 1 || quality > 100) return invalid_argument("JPEG quality must be in 1..100");
  const int n = planes.size, half = n / 2;
  if (n <= 0 || n % 16 != 0 || planes.y.size() != static_cast<size_t>(n) * n ||
      planes.cb.size() != static_cast<size_t>(half) * half || planes.cr.size() != planes.cb.size())
    return invalid_argument("JPEG encoding of planes needs a size that is a multiple of 16 and planes of that size");
  return compress_jpeg(n, n, JCS_YCbCr, /*raw=*/true, quality, [&](jpeg_compress_struct* c) {
    JSAMPROW rows[3][16];
    JSAMPARRAY three[3] = {rows[0], rows[1], rows[2]};
    for (int y0 = 0; y0 < n; y0 += 16) {  // one iMCU row: 16 luma rows, 8 of each chroma plane
      for (int i = 0; i < 16; ++i) rows[0][i] = const_cast<uint8_t*>(&planes.y[static_cast<size_t>(y0 + i) * n]);
      for (int i = 0; i < 8; ++i) {
        rows[1][i] = const_cast<uint8_t*>(&planes.cb[static_cast<size_t>(y0 / 2 + i) * half]);
        rows[2][i] = const_cast<uint8_t*>(&planes.cr[static_cast<size_t>(y0 / 2 + i) * half]);
      }
      jpeg_write_raw_data(c, three, 16);
    }
  });
}

cv::Mat to_bgr(const YCbCr420& p) {
  cv::Mat out(p.size, p.size, CV_8UC3);
  const int half = p.size / 2;
  for (int y = 0; y < p.size; ++y) {
    uint8_t* row = out.ptr<uint8_t>(y);
    const uint8_t* Y = &p.y[static_cast<size_t>(y) * p.size];
    const uint8_t* cb = &p.cb[static_cast<size_t>(y / 2) * half];
    const uint8_t* cr = &p.cr[static_cast<size_t>(y / 2) * half];
    for (int x = 0; x < p.size; ++x) {
      float rgb[3];
      ycbcr_to_rgb(Y[x], cb[x / 2], cr[x / 2], rgb);
      for (int c = 0; c < 3; ++c) row[3 * x + 2 - c] = to_u8(rgb[c] + 0.5f);
    }
  }
  return out;
}

Result<std::string> encode_jpeg(const cv::Mat& image, int quality) {
  if (quality < 1 || quality > 100) return invalid_argument("JPEG quality must be in 1..100");
  if (image.empty() || image.type() != CV_8UC3) return invalid_argument("JPEG encoding needs an 8-bit BGR image");
  return compress_jpeg(image.cols, image.rows, JCS_EXT_BGR, /*raw=*/false, quality, [&](jpeg_compress_struct* c) {
    while (c->next_scanline < c->image_height) {
      JSAMPROW row = const_cast<uint8_t*>(image.ptr<uint8_t>(static_cast<int>(c->next_scanline)));
      jpeg_write_scanlines(c, &row, 1);
    }
  });
}

}  // namespace rold::normalize
