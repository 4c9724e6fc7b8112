#include "rold/normalize/image.h"

#include <unistd.h>

#include <cstdio>
#include <fstream>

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
