#include "rold/normalize/image.h"

#include <unistd.h>

#include <algorithm>
#include <cstdio>
#include <cstdlib>
#include <fstream>

#include <jpeglib.h>

#include <gtest/gtest.h>
#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>

#include "rold/normalize/encoder.h"

namespace rold::normalize {
namespace {

TEST(Image, CenterCropGeometry) {
  EXPECT_EQ(center_crop_rect(320, 256), (CropRect{32, 0, 256}));
  EXPECT_EQ(center_crop_rect(256, 320), (CropRect{0, 32, 256}));
  EXPECT_EQ(center_crop_rect(640, 480), (CropRect{80, 0, 480}));
  EXPECT_EQ(center_crop_rect(5, 2), (CropRect{1, 0, 2}));
  EXPECT_EQ(center_crop_rect(7, 7), (CropRect{0, 0, 7}));
}

TEST(Image, CropKeepsTheCenterUndistorted) {
  // 40 x 20 image: left quarter red, middle half green, right quarter blue.
  cv::Mat img(20, 40, CV_8UC3, cv::Scalar(0, 0, 255));
  img(cv::Rect(10, 0, 20, 20)).setTo(cv::Scalar(0, 255, 0));
  img(cv::Rect(30, 0, 10, 20)).setTo(cv::Scalar(255, 0, 0));
  cv::Mat out = center_crop_resize(img, 10);
  ASSERT_EQ(out.rows, 10);
  ASSERT_EQ(out.cols, 10);
  for (int y = 0; y < 10; ++y)
    for (int x = 0; x < 10; ++x) EXPECT_EQ(out.at<cv::Vec3b>(y, x), cv::Vec3b(0, 255, 0));
}

// Output pixel (x, y) is input (x - dx, y - dy), clamped to the image (the border replicated).
TEST(Image, ShiftImageMovesThePixelsAndReplicatesTheBorder) {
  cv::Mat img(6, 8, CV_8UC3);
  for (int y = 0; y < img.rows; ++y)
    for (int x = 0; x < img.cols; ++x) img.at<cv::Vec3b>(y, x) = cv::Vec3b(uint8_t(x), uint8_t(y), uint8_t(10 * x + y));
  for (auto [dx, dy] : std::vector<std::pair<int, int>>{{0, 0}, {2, 0}, {0, -3}, {-4, 5}, {7, -5}}) {
    cv::Mat out = shift_image(img, dx, dy);
    ASSERT_EQ(out.size(), img.size());
    ASSERT_EQ(out.type(), img.type());
    for (int y = 0; y < img.rows; ++y)
      for (int x = 0; x < img.cols; ++x) {
        const int sx = std::clamp(x - dx, 0, img.cols - 1), sy = std::clamp(y - dy, 0, img.rows - 1);
        ASSERT_EQ(out.at<cv::Vec3b>(y, x), img.at<cv::Vec3b>(sy, sx)) << dx << "," << dy << " at " << x << "," << y;
      }
  }
}

TEST(Image, AreaDownscaleMatchesOpenCv) {
  cv::Mat img(256, 320, CV_8UC3);
  cv::randu(img, 0, 255);
  cv::GaussianBlur(img, img, cv::Size(5, 5), 1.5);
  for (auto [w, h] : {std::pair{224, 224}, {100, 37}, {319, 255}, {160, 128}, {90, 70}, {40, 30}, {1, 1}}) {
    cv::Mat ours = area_downscale(img, w, h), ref;
    cv::resize(img, ref, cv::Size(w, h), 0, 0, cv::INTER_AREA);
    cv::Mat diff;
    cv::absdiff(ours, ref, diff);
    double mx = 0;
    cv::minMaxLoc(diff.reshape(1), nullptr, &mx);
    EXPECT_LE(mx, 1.0) << w << "x" << h;
  }
}

// Against the definition computed in double: every output is the overlap-weighted mean of
// the input pixels its box covers, rounded to the nearest level (float sums may only differ
// where the exact value is within 1e-3 of a rounding tie). Covers the AVX-512 permute path
// (ratios up to ~1.6, 16-value blocks), the gather path and more taps.
TEST(Image, AreaDownscaleIsTheAreaMean) {
  cv::Mat img(256, 320, CV_8UC3);
  cv::randu(img, 0, 255);
  auto weight = [](int j, double a, double b) {
    return std::max(0.0, std::min<double>(b, j + 1) - std::max<double>(a, j));
  };
  for (auto [w, h] : {std::pair{224, 224}, {256, 200}, {100, 37}, {301, 255}, {50, 64}}) {
    cv::Mat ours = area_downscale(img, w, h);
    const double sx = 320.0 / w, sy = 256.0 / h;
    int off = 0;
    for (int y = 0; y < h; ++y)
      for (int x = 0; x < w; ++x)
        for (int c = 0; c < 3; ++c) {
          double sum = 0;
          for (int iy = static_cast<int>(y * sy); iy < std::min(256.0, (y + 1) * sy); ++iy)
            for (int ix = static_cast<int>(x * sx); ix < std::min(320.0, (x + 1) * sx); ++ix)
              sum += weight(iy, y * sy, (y + 1) * sy) * weight(ix, x * sx, (x + 1) * sx) * img.at<cv::Vec3b>(iy, ix)[c];
          const double exact = sum / (sx * sy);
          if (std::abs(exact - std::floor(exact) - 0.5) < 1e-3) continue;
          off += ours.at<cv::Vec3b>(y, x)[c] != static_cast<int>(std::lround(exact));
        }
    EXPECT_EQ(off, 0) << w << "x" << h;
  }
}

TEST(Image, DecodeAndErrors) {
  cv::Mat img(6, 8, CV_8UC3, cv::Scalar(10, 20, 30));
  std::vector<uint8_t> png;
  cv::imencode(".png", img, png);
  std::string s(png.begin(), png.end());
  auto d = decode_image(s, "png", 6, 8);
  ASSERT_TRUE(d.ok());
  EXPECT_EQ(d->at<cv::Vec3b>(2, 2), cv::Vec3b(10, 20, 30));
  EXPECT_EQ(decode_image(s, "png", 5, 8).status().message(), "image is 6x8, features.json says 5x8");
  EXPECT_EQ(decode_image("\xff\xd8\xff garbage", "jpeg").status().message(),
            "undecodable image (11 bytes, declared jpeg)");
  std::string raw = {1, 2, 3, 4, 5, 6};  // 1 x 2 RGB
  auto r = decode_image(raw, "raw", 1, 2, 3);
  ASSERT_TRUE(r.ok());
  EXPECT_EQ(r->at<cv::Vec3b>(0, 1), cv::Vec3b(6, 5, 4));  // stored RGB -> BGR
  auto j = encode_jpeg(*d, 90);
  ASSERT_TRUE(j.ok());
  EXPECT_EQ(static_cast<uint8_t>((*j)[0]), 0xFF);
}

// The libjpeg fast path gives exactly cv::imdecode's pixels: colour, grey, progressive, optimized
// Huffman tables with restart markers,
// odd sizes, and the part before the cut of a truncated file (accepted, as OpenCV does); and
// encode_jpeg's bytes are a JPEG that OpenCV reads back close to the original.
TEST(Image, JpegFastPathEqualsOpenCv) {
  cv::Mat img(61, 97, CV_8UC3);
  cv::randu(img, 0, 255);
  cv::GaussianBlur(img, img, cv::Size(7, 7), 2);
  cv::Mat grey;
  cv::cvtColor(img, grey, cv::COLOR_BGR2GRAY);
  struct Case {
    const char* name;
    cv::Mat image;
    std::vector<int> params;
    bool truncate = false;  // to two thirds of its bytes
  };
  const Case cases[] = {
      {"colour", img, {cv::IMWRITE_JPEG_QUALITY, 90}},
      {"grey", grey, {cv::IMWRITE_JPEG_QUALITY, 75}},
      {"progressive", img, {cv::IMWRITE_JPEG_PROGRESSIVE, 1}},
      {"optimized, restarts", img, {cv::IMWRITE_JPEG_OPTIMIZE, 1, cv::IMWRITE_JPEG_RST_INTERVAL, 3}},
      {"truncated", img, {cv::IMWRITE_JPEG_QUALITY, 90}, true},
  };
  for (const Case& c : cases) {
    std::vector<uint8_t> buf;
    ASSERT_TRUE(cv::imencode(".jpg", c.image, buf, c.params)) << c.name;
    if (c.truncate) buf.resize(buf.size() * 2 / 3);
    cv::Mat ref = cv::imdecode(buf, cv::IMREAD_COLOR);
    ASSERT_FALSE(ref.empty()) << c.name;
    auto ours = decode_image(std::string(buf.begin(), buf.end()), "jpeg", 61, 97);
    ASSERT_TRUE(ours.ok()) << c.name << ": " << ours.status().to_string();
    ASSERT_EQ(ours->type(), CV_8UC3) << c.name;
    // A truncated file: both accept it; the part before the cut is the same (what fills the
    // rest differs: libjpeg's grey vs OpenCV's source manager).
    const cv::Rect part(0, 0, 97, c.truncate ? 16 : 61);
    EXPECT_EQ(cv::norm((*ours)(part), ref(part), cv::NORM_INF), 0.0) << c.name;
  }
  auto j = encode_jpeg(img, 95);
  ASSERT_TRUE(j.ok());
  cv::Mat back = cv::imdecode(std::vector<uint8_t>(j->begin(), j->end()), cv::IMREAD_COLOR);
  ASSERT_EQ(back.size(), img.size());
  EXPECT_GT(cv::PSNR(back, img), 35.0);
  EXPECT_EQ(encode_jpeg(grey, 90).status().code(), StatusCode::kInvalidArgument);
}

// A smooth test picture with edges, as a camera would see it.
cv::Mat test_picture(int h, int w) {
  cv::Mat img(h, w, CV_8UC3);
  for (int y = 0; y < h; ++y)
    for (int x = 0; x < w; ++x)
      img.at<cv::Vec3b>(y, x) = cv::Vec3b(static_cast<uint8_t>(x * 255 / w), static_cast<uint8_t>(y * 255 / h),
                                          static_cast<uint8_t>((x + y) % 200));
  cv::circle(img, cv::Point(w / 3, h / 2), h / 5, cv::Scalar(20, 200, 240), -1);
  cv::rectangle(img, cv::Rect(w / 2, h / 4, w / 4, h / 3), cv::Scalar(250, 30, 60), -1);
  cv::Mat noise(h, w, CV_8UC3);
  cv::randn(noise, cv::Scalar::all(0), cv::Scalar::all(6));
  return img + noise;
}
std::string jpeg_of(const cv::Mat& img, std::vector<int> params) {
  std::vector<uint8_t> buf;
  EXPECT_TRUE(cv::imencode(".jpg", img, buf, params));
  return std::string(buf.begin(), buf.end());
}

// A YCbCr JPEG with 4:4:4 sampling (OpenCV 4.6 cannot ask for it).
std::string jpeg_444(const cv::Mat& bgr) {
  jpeg_compress_struct c;
  jpeg_error_mgr err;
  c.err = jpeg_std_error(&err);
  jpeg_create_compress(&c);
  unsigned char* buf = nullptr;
  unsigned long size = 0;
  jpeg_mem_dest(&c, &buf, &size);
  c.image_width = static_cast<JDIMENSION>(bgr.cols);
  c.image_height = static_cast<JDIMENSION>(bgr.rows);
  c.input_components = 3;
  c.in_color_space = JCS_EXT_BGR;
  jpeg_set_defaults(&c);
  c.comp_info[0].h_samp_factor = c.comp_info[0].v_samp_factor = 1;
  jpeg_start_compress(&c, TRUE);
  while (c.next_scanline < c.image_height) {
    JSAMPROW row = const_cast<uint8_t*>(bgr.ptr<uint8_t>(static_cast<int>(c.next_scanline)));
    jpeg_write_scanlines(&c, &row, 1);
  }
  jpeg_finish_compress(&c);
  jpeg_destroy_compress(&c);
  std::string out(reinterpret_cast<const char*>(buf), size);
  std::free(buf);
  return out;
}

// libjpeg's own decoded planes of a 4:2:0 JPEG (its IDCT, no upsampling), as doubles.
void decoded_planes(const std::string& jpg, cv::Mat* Y, cv::Mat* Cb, cv::Mat* Cr) {
  jpeg_decompress_struct d;
  jpeg_error_mgr err;
  d.err = jpeg_std_error(&err);
  jpeg_create_decompress(&d);
  jpeg_mem_src(&d, reinterpret_cast<const unsigned char*>(jpg.data()), static_cast<unsigned long>(jpg.size()));
  jpeg_read_header(&d, TRUE);
  d.raw_data_out = TRUE;
  jpeg_start_decompress(&d);
  const int w = static_cast<int>(d.image_width), h = static_cast<int>(d.image_height);
  const int rows_out = static_cast<int>(d.total_iMCU_rows) * 16;  // libjpeg writes whole iMCU rows
  auto padded = [&](int c, int rows) {
    return cv::Mat(rows, static_cast<int>(d.comp_info[c].width_in_blocks) * 8, CV_8UC1);
  };
  cv::Mat y8 = padded(0, rows_out), cb8 = padded(1, rows_out / 2), cr8 = padded(2, rows_out / 2);
  JSAMPROW rows[3][16];
  JSAMPARRAY planes[3] = {rows[0], rows[1], rows[2]};
  while (d.output_scanline < d.output_height) {
    const int y0 = static_cast<int>(d.output_scanline);
    for (int i = 0; i < 16; ++i) rows[0][i] = y8.ptr<uint8_t>(y0 + i);
    for (int i = 0; i < 8; ++i) rows[1][i] = cb8.ptr<uint8_t>(y0 / 2 + i), rows[2][i] = cr8.ptr<uint8_t>(y0 / 2 + i);
    jpeg_read_raw_data(&d, planes, 16);
  }
  jpeg_finish_decompress(&d);
  jpeg_destroy_decompress(&d);
  y8(cv::Rect(0, 0, w, h)).convertTo(*Y, CV_64F);
  cb8(cv::Rect(0, 0, (w + 1) / 2, (h + 1) / 2)).convertTo(*Cb, CV_64F);
  cr8(cv::Rect(0, 0, (w + 1) / 2, (h + 1) / 2)).convertTo(*Cr, CV_64F);
}

// Full-range YCbCr of 8-bit BGR, in double.
void to_ycbcr(const cv::Mat& bgr, cv::Mat* Y, cv::Mat* Cb, cv::Mat* Cr) {
  *Y = cv::Mat(bgr.size(), CV_64F), *Cb = cv::Mat(bgr.size(), CV_64F), *Cr = cv::Mat(bgr.size(), CV_64F);
  for (int y = 0; y < bgr.rows; ++y)
    for (int x = 0; x < bgr.cols; ++x) {
      const cv::Vec3b p = bgr.at<cv::Vec3b>(y, x);
      const double b = p[0], g = p[1], r = p[2];
      Y->at<double>(y, x) = 0.299 * r + 0.587 * g + 0.114 * b;
      Cb->at<double>(y, x) = 128 - 0.168736 * r - 0.331264 * g + 0.5 * b;
      Cr->at<double>(y, x) = 128 + 0.5 * r - 0.418688 * g - 0.081312 * b;
    }
}
// Exact INTER_AREA (the area mean) of a double image by an integer-free ratio.
cv::Mat area_mean(const cv::Mat& in, int out) {
  cv::Mat o(out, out, CV_64F);
  const double s = static_cast<double>(in.rows) / out;
  auto overlap = [&](int i, int j) {
    return std::max(0.0, std::min<double>((i + 1) * s, j + 1) - std::max<double>(i * s, j));
  };
  for (int oy = 0; oy < out; ++oy)
    for (int ox = 0; ox < out; ++ox) {
      double sum = 0;
      for (int y = static_cast<int>(oy * s); y < std::min<int>(in.rows, static_cast<int>(std::ceil((oy + 1) * s))); ++y)
        for (int x = static_cast<int>(ox * s); x < std::min<int>(in.cols, static_cast<int>(std::ceil((ox + 1) * s)));
             ++x)
          sum += overlap(oy, y) * overlap(ox, x) * in.at<double>(y, x);
      o.at<double>(oy, ox) = sum / (s * s);
    }
  return o;
}
cv::Mat plane(const std::vector<uint8_t>& v, int n) {
  cv::Mat m;
  cv::Mat(n, n, CV_8UC1, const_cast<uint8_t*>(v.data())).convertTo(m, CV_64F);
  return m;
}

double max_abs(const cv::Mat& m) {
  double v;
  cv::minMaxLoc(cv::abs(m), nullptr, &v);
  return v;
}

// The DCT-domain path against independent computations: (1) the exact area mean of libjpeg's
// own decoded planes, on a picture whose decoded values stay inside 0..255 (so libjpeg clamps
// nothing): the two differ by the rounding of its integer IDCT and ours; (2) the pixel path
// (decode with chroma upsampling, convert back, crop, area mean) on a picture with saturated
// colours: on average within a level. Every block kernel gives the same bytes.
TEST(Image, CropResizeJpegIsTheAreaMeanOfTheDecodedImage) {
  cv::Mat mid;
  test_picture(256, 320).convertTo(mid, CV_8UC3, 0.75, 32);
  const cv::Mat saturated = test_picture(256, 320);
  for (int size : {224, 128, 64}) {
    const std::string jpg = jpeg_of(mid, {cv::IMWRITE_JPEG_QUALITY, 95});
    YCbCr420 p;
    ASSERT_TRUE(crop_resize_jpeg(jpg, 256, 320, size, &p)) << size;
    ASSERT_EQ(p.size, size);
    cv::Mat Y, Cb, Cr;
    decoded_planes(jpg, &Y, &Cb, &Cr);
    EXPECT_LE(max_abs(plane(p.y, size) - area_mean(Y(cv::Rect(32, 0, 256, 256)), size)), 1.0) << size;
    EXPECT_LE(max_abs(plane(p.cb, size / 2) - area_mean(Cb(cv::Rect(16, 0, 128, 128)), size / 2)), 1.0) << size;
    EXPECT_LE(max_abs(plane(p.cr, size / 2) - area_mean(Cr(cv::Rect(16, 0, 128, 128)), size / 2)), 1.0) << size;

    const std::string sat = jpeg_of(saturated, {cv::IMWRITE_JPEG_QUALITY, 95});
    ASSERT_TRUE(crop_resize_jpeg(sat, 256, 320, size, &p)) << size;
    auto decoded = decode_image(sat, "jpeg");
    ASSERT_TRUE(decoded.ok());
    to_ycbcr((*decoded)(cv::Rect(32, 0, 256, 256)), &Y, &Cb, &Cr);
    EXPECT_LT(cv::mean(cv::abs(plane(p.y, size) - area_mean(Y, size)))[0], 0.5) << size;
    EXPECT_LT(cv::mean(cv::abs(plane(p.cb, size / 2) - area_mean(Cb, size / 2)))[0], 1.0) << size;
    EXPECT_LT(cv::mean(cv::abs(plane(p.cr, size / 2) - area_mean(Cr, size / 2)))[0], 1.0) << size;

    const int was = set_jpeg_block_kernel(2);
    for (int level : {0, 1, 2}) {
      set_jpeg_block_kernel(level);
      YCbCr420 q;
      ASSERT_TRUE(crop_resize_jpeg(sat, 0, 0, size, &q));
      EXPECT_EQ(q.y, p.y) << size << " kernel " << level;
      EXPECT_EQ(q.cb, p.cb) << size << " kernel " << level;
      EXPECT_EQ(q.cr, p.cr) << size << " kernel " << level;
    }
    set_jpeg_block_kernel(was);
  }
  // Portrait: the square is cut from the middle rows.
  cv::Mat t;
  cv::transpose(mid, t);
  const std::string jpg = jpeg_of(t, {cv::IMWRITE_JPEG_QUALITY, 95});
  YCbCr420 p;
  ASSERT_TRUE(crop_resize_jpeg(jpg, 320, 256, 128, &p));
  cv::Mat Y, Cb, Cr;
  decoded_planes(jpg, &Y, &Cb, &Cr);
  EXPECT_LE(max_abs(plane(p.y, 128) - area_mean(Y(cv::Rect(0, 32, 256, 256)), 128)), 1.0);
}

TEST(Image, AreaDownscalePlaneIsTheAreaMean) {
  cv::Mat img(224, 224, CV_8UC1);
  cv::randu(img, 0, 255);
  cv::Mat d;
  img.convertTo(d, CV_64F);
  for (auto [n, out] : {std::pair{224, 32}, {112, 32}, {224, 224}, {112, 17}}) {
    std::vector<float> ours(static_cast<size_t>(out) * out);
    const cv::Mat square = img(cv::Rect(0, 0, n, n)).clone();  // rows contiguous
    area_downscale_plane(square.data, n, out, ours.data());
    const cv::Mat exact = area_mean(d(cv::Rect(0, 0, n, n)), out);
    double worst = 0;
    for (int i = 0; i < out * out; ++i) worst = std::max(worst, std::abs(ours[i] - exact.at<double>(i / out, i % out)));
    EXPECT_LT(worst, 1e-3) << n << " -> " << out;
  }
}

// Off the block grid (480x640 -> 224, a square at x = 36, 3.5 pixels per block) the planes
// come from libjpeg's decoded planes (no upsampling, no colour conversion), each resized at
// its own resolution: within a rounding of their exact area mean.
TEST(Image, CropResizeJpegOffTheBlockGrid) {
  struct Case {
    int h, w, size, x, y;
  };
  for (const Case& c : {Case{480, 640, 224, 80, 0}, Case{256, 328, 224, 36, 0}, Case{256, 320, 112, 32, 0},
                        Case{330, 250, 160, 0, 40}}) {
    const std::string jpg = jpeg_of(test_picture(c.h, c.w), {cv::IMWRITE_JPEG_QUALITY, 92});
    YCbCr420 p;
    ASSERT_TRUE(crop_resize_jpeg(jpg, c.h, c.w, c.size, &p)) << c.w;
    cv::Mat Y, Cb, Cr;
    decoded_planes(jpg, &Y, &Cb, &Cr);
    const int s = std::min(c.h, c.w);
    const cv::Mat dy = plane(p.y, c.size) - area_mean(Y(cv::Rect(c.x, c.y, s, s)), c.size);
    const cv::Mat dcb = plane(p.cb, c.size / 2) - area_mean(Cb(cv::Rect(c.x / 2, c.y / 2, s / 2, s / 2)), c.size / 2);
    const cv::Mat dcr = plane(p.cr, c.size / 2) - area_mean(Cr(cv::Rect(c.x / 2, c.y / 2, s / 2, s / 2)), c.size / 2);
    EXPECT_LE(max_abs(dy), 0.5 + 1e-3) << c.w;
    EXPECT_LE(max_abs(dcb), 0.5 + 1e-3) << c.w;
    EXPECT_LE(max_abs(dcr), 0.5 + 1e-3) << c.w;
  }
}

// What it leaves to the pixel path: not 4:2:0 YCbCr, a square at an odd offset or of odd
// side, a size that is not a multiple of 16, upscaling, another size than declared, and
// anything libjpeg refuses.
TEST(Image, CropResizeJpegDeclines) {
  const cv::Mat img = test_picture(256, 320);
  cv::Mat grey;
  cv::cvtColor(img, grey, cv::COLOR_BGR2GRAY);
  const std::string good = jpeg_of(img, {cv::IMWRITE_JPEG_QUALITY, 90});
  YCbCr420 p;
  EXPECT_TRUE(crop_resize_jpeg(good, 256, 320, 224, &p));
  EXPECT_FALSE(crop_resize_jpeg(jpeg_of(grey, {}), 256, 320, 224, &p));
  const std::string full_chroma = jpeg_444(img);
  ASSERT_TRUE(decode_image(full_chroma, "jpeg", 256, 320).ok());
  EXPECT_FALSE(crop_resize_jpeg(full_chroma, 256, 320, 224, &p));
  EXPECT_FALSE(crop_resize_jpeg(jpeg_of(test_picture(256, 322), {}), 256, 322, 224, &p));  // square at x = 33
  EXPECT_FALSE(crop_resize_jpeg(jpeg_of(test_picture(255, 320), {}), 255, 320, 224, &p));  // side 255
  EXPECT_FALSE(crop_resize_jpeg(good, 256, 320, 200, &p));                                 // not a multiple of 16
  EXPECT_FALSE(crop_resize_jpeg(good, 256, 320, 512, &p));                                 // upscaling
  EXPECT_FALSE(crop_resize_jpeg(good, 240, 320, 224, &p));                                 // not the declared size
  EXPECT_FALSE(crop_resize_jpeg(good.substr(0, 100), 256, 320, 224, &p));
  EXPECT_FALSE(crop_resize_jpeg("\x89PNG\r\n\x1a\n", 0, 0, 224, &p));
}

// Damaged JPEGs (bit flips, cut, bytes dropped or repeated, in the headers and in the entropy
// data): crop_resize_jpeg either declines or fills planes of the asked size; never crashes or
// reads outside the data (the ASan build checks the latter).
TEST(Image, CropResizeJpegSurvivesDamagedData) {
  std::vector<std::string> seeds = {jpeg_of(test_picture(256, 320), {cv::IMWRITE_JPEG_QUALITY, 90}),
                                    jpeg_of(test_picture(64, 96), {cv::IMWRITE_JPEG_PROGRESSIVE, 1}),
                                    jpeg_of(test_picture(32, 32), {cv::IMWRITE_JPEG_RST_INTERVAL, 1}),
                                    jpeg_of(test_picture(96, 136), {})};  // off the block grid at 32
  uint64_t state = 12345;
  auto next = [&] {
    state = state * 6364136223846793005ull + 1442695040888963407ull;
    return static_cast<uint32_t>(state >> 33);
  };
  int accepted = 0, declined = 0;
  YCbCr420 p;
  for (int i = 0; i < 3000; ++i) {
    std::string d = seeds[i % seeds.size()];
    const int edits = 1 + static_cast<int>(next() % 4);
    for (int e = 0; e < edits && !d.empty(); ++e) {
      // Half the edits in the first 700 bytes (markers, tables, frame header).
      const size_t at = (next() % 2 ? next() % std::min<size_t>(700, d.size()) : next() % d.size());
      switch (next() % 4) {
        case 0:
          d[at] = static_cast<char>(d[at] ^ (1 << (next() % 8)));
          break;
        case 1:
          d.resize(at);
          break;
        case 2:
          d.erase(at, 1 + next() % 16);
          break;
        default:
          d.insert(at, d.substr(at, 1 + next() % 16));
          break;
      }
    }
    for (int size : {224, 32}) {
      if (crop_resize_jpeg(d, 0, 0, size, &p)) {
        ++accepted;
        ASSERT_EQ(p.size, size);
        ASSERT_EQ(p.y.size(), static_cast<size_t>(size) * size);
        ASSERT_EQ(p.cb.size(), p.y.size() / 4);
      } else {
        ++declined;
      }
    }
  }
  EXPECT_GT(accepted, 100);  // damaged but decodable data is taken, as libjpeg takes it
  EXPECT_GT(declined, 100);
}

// encode_jpeg of planes writes what to_bgr shows; the built-in encoder's features from planes
// are those of their pixels up to rounding.
TEST(Image, PlanesEncodeAndFeatures) {
  YCbCr420 p;
  ASSERT_TRUE(crop_resize_jpeg(jpeg_of(test_picture(256, 320), {cv::IMWRITE_JPEG_QUALITY, 95}), 256, 320, 224, &p));
  auto j = encode_jpeg(p, 95);
  ASSERT_TRUE(j.ok());
  YCbCr420 back;  // 224 -> 224: every block maps onto itself
  ASSERT_TRUE(crop_resize_jpeg(*j, 224, 224, 224, &back));
  EXPECT_GT(cv::PSNR(plane(back.y, 224), plane(p.y, 224)), 40.0);
  EXPECT_GT(cv::PSNR(plane(back.cb, 112), plane(p.cb, 112)), 40.0);
  EXPECT_GT(cv::PSNR(plane(back.cr, 112), plane(p.cr, 112)), 40.0);
  const cv::Mat bgr = to_bgr(p);
  cv::Mat pixels = cv::imdecode(std::vector<uint8_t>(j->begin(), j->end()), cv::IMREAD_COLOR);
  ASSERT_EQ(pixels.size(), cv::Size(224, 224));
  EXPECT_GT(cv::PSNR(pixels, bgr), 33.0);  // lower: libjpeg's chroma upsampling vs to_bgr's repetition
  YCbCr420 odd = p;
  odd.size = 200;
  EXPECT_EQ(encode_jpeg(odd, 90).status().code(), StatusCode::kInvalidArgument);
  EXPECT_EQ(encode_jpeg(p, 0).status().code(), StatusCode::kInvalidArgument);

  auto e = make_builtin_image_encoder();
  std::vector<float> from_planes(512), from_pixels(512);
  ASSERT_TRUE(e->encode_planes(p, from_planes.data()).ok());
  ASSERT_TRUE(e->encode(bgr, from_pixels.data()).ok());
  double num = 0, den = 0;
  for (int i = 0; i < 512; ++i) {
    num += (from_planes[i] - from_pixels[i]) * (from_planes[i] - from_pixels[i]);
    den += from_pixels[i] * from_pixels[i];
  }
  std::printf("features from planes vs pixels: relative L2 difference %.4f\n", std::sqrt(num / den));
  EXPECT_LT(std::sqrt(num / den), 0.02);
}

TEST(Encoder, BuiltinIsDeterministicAndDiscriminative) {
  auto e1 = make_builtin_image_encoder();
  auto e2 = make_builtin_image_encoder();
  auto e3 = make_builtin_image_encoder(99);
  cv::Mat a(224, 224, CV_8UC3), b(224, 224, CV_8UC3);
  cv::randu(a, 0, 255);
  cv::randu(b, 0, 255);
  cv::GaussianBlur(b, b, cv::Size(9, 9), 3);
  std::vector<float> fa1(512), fa2(512), fb(512), fa3(512);
  ASSERT_TRUE(e1->encode(a, fa1.data()).ok());
  ASSERT_TRUE(e2->encode(a, fa2.data()).ok());
  ASSERT_TRUE(e1->encode(b, fb.data()).ok());
  ASSERT_TRUE(e3->encode(a, fa3.data()).ok());
  EXPECT_EQ(fa1, fa2);
  EXPECT_NE(fa1, fb);
  EXPECT_NE(fa1, fa3);
  EXPECT_EQ(e1->dim(), 512);
  EXPECT_EQ(e1->name(), "builtin-cnn:seed=1380928580");
  int nonzero = 0;
  for (float v : fa1) nonzero += v > 0;
  EXPECT_GT(nonzero, 100);
}

// The built-in CNN as its header documents it, in double, computed directly (no im2col):
// splitmix64 weights, He-uniform, row-major (ky, kx, cin) x cout, zero padding k / 2, ReLU,
// mean over the 4 x 4 grid.
std::vector<double> reference_cnn(const cv::Mat& bgr, uint64_t seed) {
  cv::Mat small;
  cv::resize(bgr, small, cv::Size(32, 32), 0, 0, cv::INTER_AREA);
  int h = 32, w = 32, cin = 3;
  std::vector<double> act(32 * 32 * 3);
  for (int y = 0; y < 32; ++y)
    for (int x = 0; x < 32; ++x)
      for (int c = 0; c < 3; ++c) act[(y * 32 + x) * 3 + c] = (small.at<cv::Vec3b>(y, x)[2 - c] / 255.0 - 0.5) * 4.0;
  uint64_t state = seed;
  auto next = [&] {
    uint64_t z = (state += 0x9e3779b97f4a7c15ull);
    z = (z ^ (z >> 30)) * 0xbf58476d1ce4e5b9ull;
    z = (z ^ (z >> 27)) * 0x94d049bb133111ebull;
    return z ^ (z >> 31);
  };
  const int spec[4][4] = {{3, 2, 3, 16}, {3, 2, 16, 32}, {3, 2, 32, 64}, {1, 1, 64, 512}};
  for (const auto& l : spec) {
    const int k = l[0], stride = l[1], cout = l[3], pad = k / 2;
    const float bound = std::sqrt(6.0f / static_cast<float>(k * k * cin));
    std::vector<float> wt(static_cast<size_t>(k) * k * cin * cout);
    for (float& v : wt)
      v = static_cast<float>((2.0 * (static_cast<double>(next() >> 11) / 9007199254740992.0) - 1.0) * bound);
    const int ho = (h + 2 * pad - k) / stride + 1, wo = (w + 2 * pad - k) / stride + 1;
    std::vector<double> o(static_cast<size_t>(ho) * wo * cout, 0.0);
    for (int oy = 0; oy < ho; ++oy)
      for (int ox = 0; ox < wo; ++ox)
        for (int co = 0; co < cout; ++co) {
          double sum = 0;
          for (int ky = 0; ky < k; ++ky)
            for (int kx = 0; kx < k; ++kx) {
              const int iy = oy * stride + ky - pad, ix = ox * stride + kx - pad;
              if (iy < 0 || iy >= h || ix < 0 || ix >= w) continue;
              for (int ci = 0; ci < cin; ++ci)
                sum += act[(iy * w + ix) * cin + ci] * wt[((ky * k + kx) * cin + ci) * cout + co];
            }
          o[(oy * wo + ox) * cout + co] = std::max(sum, 0.0);
        }
    act = std::move(o), h = ho, w = wo, cin = cout;
  }
  std::vector<double> pooled(512, 0.0);
  for (int i = 0; i < h * w; ++i)
    for (int c = 0; c < 512; ++c) pooled[c] += act[i * 512 + c] / (h * w);
  return pooled;
}

TEST(Encoder, BuiltinIsTheDocumentedNetwork) {
  cv::Mat img = test_picture(224, 224);
  for (uint64_t seed : {kBuiltinImageSeed, uint64_t{7}}) {
    auto e = make_builtin_image_encoder(seed);
    std::vector<float> ours(512);
    ASSERT_TRUE(e->encode(img, ours.data()).ok());
    const std::vector<double> ref = reference_cnn(img, seed);
    double worst = 0, scale = 0;
    for (int i = 0; i < 512; ++i)
      worst = std::max(worst, std::abs(ours[i] - ref[i])), scale = std::max(scale, std::abs(ref[i]));
    EXPECT_GT(scale, 0.1);
    EXPECT_LT(worst, 1e-5 * scale) << seed;
    const int was = set_builtin_encoder_kernel(2);
    for (int level : {0, 1, 2}) {  // every kernel, the same bits
      set_builtin_encoder_kernel(level);
      std::vector<float> again(512);
      ASSERT_TRUE(e->encode(img, again.data()).ok());
      EXPECT_EQ(again, ours) << "kernel " << level;
    }
    set_builtin_encoder_kernel(was);
  }
}

TEST(Encoder, HashedText) {
  auto t = make_hashed_text_encoder();
  std::vector<float> a(768), b(768), c(768);
  ASSERT_TRUE(t->encode("Pick up the red block", a.data()).ok());
  ASSERT_TRUE(t->encode("pick up the red  block!", b.data()).ok());
  ASSERT_TRUE(t->encode("open the drawer", c.data()).ok());
  EXPECT_EQ(a, b);  // case and punctuation do not matter
  double norm = 0, dot = 0;
  for (int i = 0; i < 768; ++i) {
    norm += a[i] * a[i];
    dot += a[i] * c[i];
  }
  EXPECT_NEAR(norm, 1.0, 1e-5);
  EXPECT_LT(dot, 0.5);
  EXPECT_EQ(make_text_encoder("bert").status().message(),
            "unknown text encoder 'bert' (expected hashed, hashed:DIM, table:PATH or source)");
}

TEST(Encoder, TableText) {
  std::string path = "/tmp/rold_table_" + std::to_string(::getpid()) + ".json";
  std::ofstream(path) << R"({"dim": 3, "embeddings": {"open the drawer": [0.5, -1, 2], "pick": [1, 0, 0]}})";
  auto t = make_text_encoder("table:" + path);
  ASSERT_TRUE(t.ok()) << t.status().to_string();
  EXPECT_EQ((*t)->dim(), 3);
  std::vector<float> v(3);
  ASSERT_TRUE((*t)->encode("open the drawer", v.data()).ok());
  EXPECT_EQ(v, (std::vector<float>{0.5f, -1.f, 2.f}));
  EXPECT_EQ((*t)->encode("close the drawer", v.data()).to_string(),
            path + ": instruction 'close the drawer' is not in the embedding table");
  std::ofstream(path, std::ios::trunc) << R"({"embeddings": {"a": [1, 2], "b": [1]}})";
  EXPECT_EQ(make_text_encoder("table:" + path).status().to_string(),
            path + ": key 'b': embedding table: vector has 1 values, expected 2");
  std::remove(path.c_str());
}

TEST(Encoders, RecordedNamesRebuildTheSameEncoders) {
  for (uint64_t seed : {kBuiltinImageSeed, uint64_t{99}}) {
    auto e = make_builtin_image_encoder(seed);
    auto spec = image_encoder_spec(e->name());
    ASSERT_TRUE(spec.ok()) << spec.status().to_string();
    EXPECT_EQ(make_image_encoder(spec.value()).value()->name(), e->name());
  }
  auto t = make_hashed_text_encoder(512);
  auto spec = text_encoder_spec(t->name());
  ASSERT_TRUE(spec.ok()) << spec.status().to_string();
  EXPECT_EQ(make_text_encoder(spec.value()).value()->name(), t->name());
  EXPECT_EQ(text_encoder_spec("source").value(), "source");
  EXPECT_FALSE(image_encoder_spec("resnet?").ok());
  EXPECT_FALSE(text_encoder_spec("bert").ok());
}

}  // namespace
}  // namespace rold::normalize
