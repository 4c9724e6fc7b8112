// The per-step observation transform: its images are exactly the image functions' chain
// (planes for YCbCr JPEGs, pixels for the rest), its float features the stored float16
// ones widened, its instructions the text encoder's; the state is concatenated in order and
// rounded once; the action checks say what they found.
#include "rold/normalize/observation.h"

#include <cmath>
#include <limits>

#include <gtest/gtest.h>

#include "rold/normalize/encoder.h"
#include "rold/shards/episode.h"

namespace rold::normalize {
namespace {

// A 3-channel RGB picture whose pixels encode their position.
std::string raw_rgb(int h, int w) {
  std::string px(static_cast<size_t>(h) * w * 3, '\0');
  for (int y = 0; y < h; ++y)
    for (int x = 0; x < w; ++x)
      for (int c = 0; c < 3; ++c)
        px[(static_cast<size_t>(y) * w + x) * 3 + c] = static_cast<char>((x * 7 + y * 3 + c * 50) % 256);
  return px;
}

std::unique_ptr<ObservationTransform> make(const ObservationSettings& s) {
  auto t = ObservationTransform::create(s);
  EXPECT_TRUE(t.ok()) << t.status().to_string();
  return std::move(t).value();
}

ObservationSettings small_settings() {
  ObservationSettings s;
  s.image_size = 64;
  return s;
}

TEST(Observation, RawImageIsDecodeCropResizeEncode) {
  auto t = make(small_settings());
  ASSERT_EQ(t->feature_dim(), 512);
  const std::string px = raw_rgb(96, 128);
  SourceImage im{px, "raw", 96, 128, 3};
  ASSERT_TRUE(t->load_image(im).ok());
  std::vector<uint16_t> half(512);
  ASSERT_TRUE(t->feature(half.data()).ok());

  auto bgr = decode_image(px, "raw", 96, 128, 3);
  ASSERT_TRUE(bgr.ok());
  cv::Mat sq = center_crop_resize(*bgr, 64);
  auto enc = make_image_encoder("builtin");
  ASSERT_TRUE(enc.ok());
  std::vector<float> f(512);
  ASSERT_TRUE((*enc)->encode(sq, f.data()).ok());
  std::vector<uint16_t> want(512);
  to_half(f.data(), 512, want.data());
  EXPECT_EQ(half, want);

  auto jpg = t->jpeg();
  ASSERT_TRUE(jpg.ok());
  EXPECT_EQ(*jpg, encode_jpeg(sq, 90).value());

  // The float feature is the stored float16, widened.
  std::vector<float> wide(512);
  ASSERT_TRUE(t->feature(wide.data()).ok());
  for (int i = 0; i < 512; ++i) EXPECT_EQ(wide[i], shards::half_to_float(want[i])) << i;
}

TEST(Observation, YCbCrJpegStaysInItsPlanes) {
  auto t = make(small_settings());
  // A 4:2:0 JPEG of 128x160 (encode_jpeg's default subsampling): the plane path.
  auto bgr = decode_image(raw_rgb(128, 160), "raw", 128, 160, 3);
  ASSERT_TRUE(bgr.ok());
  const std::string jpeg = encode_jpeg(*bgr, 95).value();
  YCbCr420 planes;
  ASSERT_TRUE(crop_resize_jpeg(jpeg, 128, 160, 64, &planes));
  // Declared as "" (sniffed) or as png by mistake: the bytes decide.
  for (std::string_view format : {"", "jpeg", "png"}) {
    ASSERT_TRUE(t->load_image({jpeg, format, 128, 160, 3}).ok()) << format;
    EXPECT_EQ(t->jpeg().value(), encode_jpeg(planes, 90).value()) << format;
    std::vector<float> f(512), want(512);
    ASSERT_TRUE(t->feature(f.data()).ok());
    ASSERT_TRUE(make_image_encoder("builtin").value()->encode_planes(planes, want.data()).ok());
    for (int i = 0; i < 512; ++i) ASSERT_EQ(f[i], shards::half_to_float(shards::float_to_half(want[i]))) << i;
  }
}

TEST(Observation, UndecodableImagesAreDataErrors) {
  auto t = make(small_settings());
  const std::string junk = "\xff\xd8\xff not really a jpeg";
  Status st = t->load_image({junk, "jpeg", 0, 0, 3});
  EXPECT_EQ(st.code(), StatusCode::kDataError) << st.to_string();
  const std::string short_raw(10, '\0');
  st = t->load_image({short_raw, "raw", 4, 4, 3});
  EXPECT_FALSE(st.ok());
  EXPECT_NE(st.message().find("raw image has 10 bytes, expected 48"), std::string::npos) << st.to_string();
}

TEST(Observation, InstructionsAreTheTextEncoders) {
  auto t = make(small_settings());
  ASSERT_EQ(t->text_dim(), 768);
  EXPECT_EQ(t->text_encoder_name(), "hashed-ngrams:dim=768");
  EXPECT_EQ(t->image_encoder_name(), "builtin-cnn:seed=1380928580");
  auto enc = make_text_encoder("hashed");
  ASSERT_TRUE(enc.ok());
  std::vector<float> a(768), b(768), want(768);
  ASSERT_TRUE((*enc)->encode("lift the cube", want.data()).ok());
  ASSERT_TRUE(t->instruction("lift the cube", a.data()).ok());
  ASSERT_TRUE(t->instruction("lift the cube", b.data()).ok());  // from the cache
  EXPECT_EQ(a, want);
  EXPECT_EQ(b, want);

  ObservationSettings src = small_settings();
  src.text_encoder = "source";
  src.image_encoder = "none";
  auto s = make(src);
  EXPECT_EQ(s->text_dim(), 0);
  EXPECT_EQ(s->feature_dim(), 0);
  EXPECT_EQ(s->text_encoder_name(), "source");
  EXPECT_EQ(s->image_encoder_name(), "none");
  EXPECT_FALSE(s->instruction("x", a.data()).ok());

  ObservationSettings bad = small_settings();
  bad.image_encoder = "resnet";
  EXPECT_FALSE(ObservationTransform::create(bad).ok());
}

TEST(Observation, StateIsConcatenatedInOrderAndRoundedOnce) {
  const std::vector<double> pos = {0.1, 0.2, 0.3}, grip = {1.0 / 3.0, -2.5};
  const StatePart parts[] = {{"obs/pos", pos}, {"obs/grip", grip}};
  float out[5];
  ASSERT_TRUE(assemble_state(parts, out).ok());
  EXPECT_EQ(out[0], 0.1f);
  EXPECT_EQ(out[2], 0.3f);
  EXPECT_EQ(out[3], static_cast<float>(1.0 / 3.0));
  EXPECT_EQ(out[4], -2.5f);
  const std::vector<double> nan = {0.0, std::numeric_limits<double>::quiet_NaN()};
  const StatePart bad[] = {{"obs/pos", pos}, {"obs/vel", nan}};
  Status st = assemble_state(bad, out);
  EXPECT_EQ(st.code(), StatusCode::kDataError);
  EXPECT_EQ(st.key(), "obs/vel");
}

TEST(Observation, ActionJumpsNameTheDimensionStepAndLimit) {
  // 4 steps; dy jumps by 0.5 between steps 2 and 3; droll is masked out and jumps more.
  std::vector<float> a(4 * 7, 0.f);
  a[3 * 7 + 1] = 0.5f;
  a[1 * 7 + 3] = 9.f;
  uint8_t mask[7] = {1, 1, 1, 0, 1, 1, 1};
  EXPECT_EQ(find_action_jump(a.data(), mask, 4, 0.1, 0.1), "dy jumps by 0.500000 at step 3 (limit 0.100000)");
  EXPECT_EQ(find_action_jump(a.data(), mask, 4, 0.0, 0.1), "");  // position checks off
  mask[3] = 1;
  EXPECT_EQ(find_action_jump(a.data(), mask, 4, 0.0, 1.0), "droll jumps by 9.000000 at step 1 (limit 1.000000)");
}

TEST(Observation, GripperCheckCountsViolations) {
  GripperConvention g;
  g.kind = GripperConvention::Kind::kBinary;
  const double raw[] = {0.0, 1.0, 0.5, 1.0};  // 0.5 is not at an end
  GripperCheck c = check_gripper(g, raw, 4, 0.5);
  EXPECT_EQ(c.values, 4u);
  EXPECT_EQ(c.violations, 1u);
  EXPECT_EQ(c.failure, "");
  c = check_gripper(g, raw, 4, 0.1);
  EXPECT_EQ(c.failure, "1 of 4 gripper values break the binary convention (range [0.000000, 1.000000])");
}

}  // namespace
}  // namespace rold::normalize
