// trainer/src/encoder_net.cc: the whole encoder + each objective's head against finite
// differences (double), the batch split into threads, and the trainer's forward against the
// normalize encoder that runs the saved weights (image_encoder: trained:PATH).
#include "encoder_net.h"

#include <gtest/gtest.h>

#include <cmath>
#include <vector>

#include <opencv2/core.hpp>
#include <opencv2/imgproc.hpp>

#include "rold/normalize/encoder.h"
#include "rold/shards/crc32c.h"
#include "rold/shards/file_io.h"
#include "rold/shards/safetensors.h"
#include "shards/testing.h"
#include "trainer/grad_check.h"

namespace rold::trainer {
namespace {

using testing::check_params;
using testing::GradCheck;
using testing::random_vec;

EncoderArch tiny_arch() {
  EncoderArch a;
  a.input = 8;
  a.c1 = 3;
  a.c2 = 3;
  a.keypoints = 2;
  a.grid = 2;
  return a;
}

template <class T>
typename EncoderModel<T>::Batch random_batch(Rng& rng, const EncoderArch& a, int n, int text_dim) {
  typename EncoderModel<T>::Batch b;
  b.n = n;
  for (double v : random_vec(rng, size_t(n) * a.input * a.input * 3)) b.images.push_back(T(v));
  if (text_dim > 0) {
    for (double v : random_vec(rng, size_t(n / 3) * text_dim)) b.text.push_back(T(v));
    for (int i = 0; i < n / 3; ++i) b.text_group.push_back(i % 2);  // anchors 0 and 2 share an instruction
  }
  return b;
}

TEST(EncoderNet, FeatureDimAndKeypointRange) {
  const EncoderArch a = EncoderArch{};
  EXPECT_EQ(a.feature_dim(), 2 * 16 + 4 * 4 * 16);  // 288
  EncoderModel<float> m(a, EncoderObjective::kAutoencoder, 0);
  Rng rng(3);
  m.init(rng);
  EncoderActs<float> acts;
  acts.resize(a, 2);
  for (auto& v : acts.x) v = float(rng.normal());
  m.net().forward(m.params(), acts);
  for (int i = 0; i < 2; ++i)
    for (int j = 0; j < 2 * a.keypoints; ++j) {
      const float v = acts.feature[size_t(i) * a.feature_dim() + j];
      EXPECT_GE(v, -1.f);
      EXPECT_LE(v, 1.f);
    }
}

TEST(EncoderNet, AutoencoderGradientMatchesFiniteDifferences) {
  const EncoderArch a = tiny_arch();
  EncoderModel<double> m(a, EncoderObjective::kAutoencoder, 0);
  Rng rng(41);
  m.init(rng);
  const auto b = random_batch<double>(rng, a, 3, 0);
  m.step(b, 1);
  GradCheck g;
  check_params(g, m.params(), [&] { return m.step(b, 1); }, 40);
  EXPECT_GT(g.checked, 100);
  EXPECT_LT(g.max_err, 1e-5) << g.worst;
}

TEST(EncoderNet, TimeContrastiveAndLanguageGradientMatchesFiniteDifferences) {
  const EncoderArch a = tiny_arch();
  EncoderModel<double> m(a, EncoderObjective::kTcn, 5);
  Rng rng(42);
  m.init(rng);
  const auto b = random_batch<double>(rng, a, 9, 5);
  m.step(b, 1);
  GradCheck g;
  check_params(g, m.params(), [&] { return m.step(b, 1); }, 40);
  EXPECT_GT(g.checked, 100);
  EXPECT_LT(g.max_err, 1e-5) << g.worst;
}

TEST(EncoderNet, ThreadsSplitTheBatchWithoutChangingTheGradient) {
  const EncoderArch a = tiny_arch();
  EncoderModel<double> m(a, EncoderObjective::kTcn, 5);
  Rng rng(43);
  m.init(rng);
  const auto b = random_batch<double>(rng, a, 9, 5);
  const double l1 = m.step(b, 1);
  const std::vector<double> g1(m.params().grads().begin(), m.params().grads().end());
  const double l3 = m.step(b, 3);
  EXPECT_NEAR(l1, l3, 1e-12);
  for (size_t i = 0; i < g1.size(); ++i) ASSERT_NEAR(g1[i], m.params().grads()[i], 1e-12) << i;
}

// The file the normalize encoder reads, from a freshly initialized model.
std::string save_random_encoder(const std::string& path, const EncoderArch& a, uint64_t seed) {
  EncoderModel<float> m(a, EncoderObjective::kAutoencoder, 0);
  Rng rng(seed);
  m.init(rng);
  // Make the maps' logits larger than the initial ones, so that the softmax is peaked.
  *m.params().value(m.net().ids.alpha) = 3.f;
  EXPECT_TRUE(save_image_encoder(path, m, {{"objective", "autoencoder"}}).ok());
  return path;
}

// The normalize encoder's features equal the trainer's forward of the same pixels: both
// are float im2col + matrix products, in different libraries (BLAS or Eigen), so they agree
// within float rounding: |a - b| <= 1e-4 (1 + |b|).
TEST(TrainedEncoder, NormalizeForwardMatchesTheTrainer) {
  shards::testing::ScratchDir dir;
  const EncoderArch a{};
  const std::string path = save_random_encoder(dir / "enc.safetensors", a, 7);
  auto enc = normalize::make_image_encoder("trained:" + path);
  ASSERT_TRUE(enc.ok()) << enc.status().to_string();
  ASSERT_EQ((*enc)->dim(), a.feature_dim());

  EncoderModel<float> m(a, EncoderObjective::kAutoencoder, 0);
  Rng rng(7);
  m.init(rng);
  *m.params().value(m.net().ids.alpha) = 3.f;
  cv::Mat bgr(90, 120, CV_8UC3);
  cv::randu(bgr, cv::Scalar::all(0), cv::Scalar::all(255));
  cv::rectangle(bgr, cv::Rect(20, 30, 25, 15), cv::Scalar(10, 200, 40), cv::FILLED);
  std::vector<float> ours(a.feature_dim());
  ASSERT_TRUE((*enc)->encode(bgr, ours.data()).ok());

  EncoderActs<float> acts;
  acts.resize(a, 1);
  std::vector<uint8_t> px(size_t(a.input) * a.input * 3);
  normalize::trained_encoder_pixels(bgr, a.input, px.data());
  for (size_t i = 0; i < px.size(); ++i) acts.x[i] = normalize::trained_encoder_input_value(px[i]);
  m.net().forward(m.params(), acts);
  double worst = 0;
  for (int j = 0; j < a.feature_dim(); ++j) {
    const double d = std::abs(ours[j] - acts.feature[j]) / (1 + std::abs(acts.feature[j]));
    worst = std::max(worst, d);
  }
  EXPECT_LE(worst, 1e-4);
  EXPECT_GT(worst, -1.0);
}

TEST(TrainedEncoder, NameCarriesTheChecksumAndAChangedFileIsRefused) {
  shards::testing::ScratchDir dir;
  const std::string path = save_random_encoder(dir / "enc.safetensors", EncoderArch{}, 8);
  auto enc = normalize::make_image_encoder("trained:" + path);
  ASSERT_TRUE(enc.ok()) << enc.status().to_string();
  const std::string name = (*enc)->name();
  auto bytes = shards::read_file(path);
  ASSERT_TRUE(bytes.ok());
  char crc[9];
  std::snprintf(crc, sizeof crc, "%08x", shards::crc32c(*bytes));
  EXPECT_EQ(name, "trained:" + path + "#crc32c=" + crc);
  auto spec = normalize::image_encoder_spec(name);
  ASSERT_TRUE(spec.ok());
  EXPECT_EQ(*spec, name);
  ASSERT_TRUE(normalize::make_image_encoder(*spec).ok());

  // Another encoder written to the same path: the recorded name no longer rebuilds.
  save_random_encoder(path, EncoderArch{}, 9);
  auto again = normalize::make_image_encoder(*spec);
  ASSERT_FALSE(again.ok());
  const std::string msg = again.status().to_string();
  EXPECT_NE(msg.find(path), std::string::npos) << msg;
  EXPECT_NE(msg.find(crc), std::string::npos) << msg;
  auto now = shards::read_file(path);
  char crc2[9];
  std::snprintf(crc2, sizeof crc2, "%08x", shards::crc32c(*now));
  EXPECT_NE(msg.find(crc2), std::string::npos) << msg;
}

TEST(TrainedEncoder, BadFilesNameTheFileAndKey) {
  shards::testing::ScratchDir dir;
  const std::string path = dir / "bad.safetensors";
  std::vector<float> w(32 * 75, 0.f);
  const std::string_view data(reinterpret_cast<const char*>(w.data()), w.size() * 4);
  std::map<std::string, std::string> meta = {{"format", "rold-image-encoder"}, {"architecture", "rold-ssm-v1"},
                                             {"input_size", "64"},          {"c1", "32"},
                                             {"c2", "32"},                   {"keypoints", "16"},
                                             {"grid", "4"},                  {"output_dim", "288"}};
  // conv1.w of the wrong shape.
  ASSERT_TRUE(shards::write_safetensors(path, {{"conv1.w", "F32", {75, 32}, data}}, meta).ok());
  auto r = normalize::make_image_encoder("trained:" + path);
  ASSERT_FALSE(r.ok());
  EXPECT_NE(r.status().to_string().find("conv1.w"), std::string::npos) << r.status().to_string();
  EXPECT_NE(r.status().to_string().find(path), std::string::npos) << r.status().to_string();
  // Metadata missing.
  meta.erase("keypoints");
  ASSERT_TRUE(shards::write_safetensors(path, {{"conv1.w", "F32", {32, 75}, data}}, meta).ok());
  r = normalize::make_image_encoder("trained:" + path);
  ASSERT_FALSE(r.ok());
  EXPECT_NE(r.status().to_string().find("keypoints"), std::string::npos) << r.status().to_string();
  // Not a file at all.
  r = normalize::make_image_encoder("trained:" + dir / "missing.safetensors");
  ASSERT_FALSE(r.ok());
  EXPECT_NE(r.status().to_string().find("missing.safetensors"), std::string::npos);
  // A malformed checksum in the spec.
  EXPECT_FALSE(normalize::make_image_encoder("trained:" + path + "#crc32c=xyz").ok());
}

}  // namespace
}  // namespace rold::trainer
