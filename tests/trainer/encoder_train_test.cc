// trainer/src/encoder_train.cc: training on a shard set's stored JPEGs, the output's
// metadata, and exact resume (a run stopped at a step and continued ends with the same
// bytes as one that never stopped).
#include "rold/trainer/encoder_train.h"

#include <gtest/gtest.h>

#include <filesystem>

#include <opencv2/imgproc.hpp>

#include "rold/normalize/encoder.h"
#include "rold/normalize/image.h"
#include "rold/shards/file_io.h"
#include "rold/shards/safetensors.h"
#include "rold/shards/synthetic.h"
#include "rold/shards/writer.h"
#include "shards/testing.h"

namespace rold::trainer {
namespace {

// A square that moves with the step, its colour set by the episode; 40x40 JPEGs.
std::string frame_jpeg(uint64_t episode, int view, int64_t step) {
  cv::Mat img(40, 40, CV_8UC3, cv::Scalar(30 + 20 * view, 40, 50));
  const int x = static_cast<int>((step * 3 + episode * 5) % 30), y = static_cast<int>((episode * 7) % 30);
  cv::rectangle(img, cv::Rect(x, y, 10, 10), cv::Scalar(200, 60 + 20 * double(episode % 5), 90), cv::FILLED);
  auto j = normalize::encode_jpeg(img, 90);
  return j.ok() ? *j : std::string();
}

void write_set(const std::string& root) {
  auto w = shards::ShardSetWriter::create(root, shards::WriterOptions{});
  ASSERT_TRUE(w.ok()) << w.status().to_string();
  shards::SyntheticOptions o;
  o.subset = "moving";
  o.min_steps = 6;
  o.max_steps = 14;
  o.views = 2;
  o.feature_dim = 0;
  o.language_embedding_dim = 8;
  o.image_encoder = frame_jpeg;
  shards::Episode e;
  for (uint64_t i = 0; i < 6; ++i) {
    shards::make_synthetic_episode(i, o, &e);
    ASSERT_TRUE((*w)->add(e).ok());
  }
  ASSERT_TRUE((*w)->finish().ok());
}

EncoderTrainOptions small(const std::string& root, const std::string& out, EncoderObjective obj) {
  EncoderTrainOptions o;
  o.shards = root;
  o.output = out;
  o.objective = obj;
  o.arch.input = 16;
  o.arch.c1 = 4;
  o.arch.c2 = 4;
  o.arch.keypoints = 4;
  o.arch.grid = 2;
  o.steps = 7;
  o.batch = 9;
  o.checkpoint_every = 2;
  o.threads = 2;
  return o;
}

void expect_resume_is_exact(EncoderObjective obj) {
  shards::testing::ScratchDir dir;
  write_set(dir / "set");
  auto whole = train_image_encoder(small(dir / "set", dir / "a.safetensors", obj));
  ASSERT_TRUE(whole.ok()) << whole.status().to_string();
  EXPECT_TRUE(whole->finished);
  EXPECT_EQ(whole->step, 7);
  EXPECT_TRUE(std::isfinite(whole->loss));

  EncoderTrainOptions stop = small(dir / "set", dir / "b.safetensors", obj);
  stop.stop_after = 3;  // between checkpoints 2 and 4: the stop writes its own
  auto first = train_image_encoder(stop);
  ASSERT_TRUE(first.ok()) << first.status().to_string();
  EXPECT_FALSE(first->finished);
  EXPECT_EQ(first->step, 3);
  EXPECT_FALSE(std::filesystem::exists(dir / "b.safetensors"));
  auto rest = train_image_encoder(small(dir / "set", dir / "b.safetensors", obj));
  ASSERT_TRUE(rest.ok()) << rest.status().to_string();
  EXPECT_TRUE(rest->resumed);
  EXPECT_EQ(rest->resumed_from, 3);
  EXPECT_TRUE(rest->finished);
  auto a = shards::read_file(dir / "a.safetensors");
  auto b = shards::read_file(dir / "b.safetensors");
  ASSERT_TRUE(a.ok() && b.ok());
  // Same weights; the metadata differs only where it names nothing of the run (none here).
  auto fa = shards::SafetensorsFile::parse(*a), fb = shards::SafetensorsFile::parse(*b);
  ASSERT_TRUE(fa.ok() && fb.ok());
  for (const auto& t : fa->tensors()) {
    const auto* u = fb->find(t.name);
    ASSERT_NE(u, nullptr) << t.name;
    EXPECT_EQ(fa->data(t), fb->data(*u)) << t.name;
  }
  EXPECT_EQ(fa->metadata(), fb->metadata());
  EXPECT_EQ(fa->metadata().at("objective"), encoder_objective_name(obj));
  EXPECT_EQ(fa->metadata().at("output_dim"), std::to_string(2 * 4 + 2 * 2 * 4));
  EXPECT_EQ(fa->metadata().at("subsets"), "moving");
  EXPECT_EQ(fa->metadata().at("steps"), "7");
  // The normalize encoder opens it.
  auto enc = normalize::make_image_encoder("trained:" + dir / "a.safetensors");
  ASSERT_TRUE(enc.ok()) << enc.status().to_string();
  EXPECT_EQ((*enc)->dim(), 24);
}

TEST(EncoderTrain, AutoencoderResumesExactly) { expect_resume_is_exact(EncoderObjective::kAutoencoder); }
TEST(EncoderTrain, TimeContrastiveResumesExactly) { expect_resume_is_exact(EncoderObjective::kTcn); }

TEST(EncoderTrain, TrainingLowersTheAutoencoderLoss) {
  shards::testing::ScratchDir dir;
  write_set(dir / "set");
  EncoderTrainOptions o = small(dir / "set", dir / "e.safetensors", EncoderObjective::kAutoencoder);
  o.steps = 1;
  auto one = train_image_encoder(o);
  ASSERT_TRUE(one.ok());
  o.output = dir / "f.safetensors";
  o.steps = 150;
  o.checkpoint_every = 1000;
  auto many = train_image_encoder(o);
  ASSERT_TRUE(many.ok());
  EXPECT_LT(many->loss, 0.5 * one->loss);
}

TEST(EncoderTrain, ResumeWithOtherOptionsIsRefused) {
  shards::testing::ScratchDir dir;
  write_set(dir / "set");
  EncoderTrainOptions o = small(dir / "set", dir / "c.safetensors", EncoderObjective::kAutoencoder);
  o.stop_after = 2;
  ASSERT_TRUE(train_image_encoder(o).ok());
  o.stop_after = 0;
  o.lr = 5e-4;
  auto r = train_image_encoder(o);
  ASSERT_FALSE(r.ok());
  EXPECT_NE(r.status().to_string().find("state.safetensors"), std::string::npos) << r.status().to_string();
}

TEST(EncoderTrain, BadInputsNameWhatIsWrong) {
  shards::testing::ScratchDir dir;
  write_set(dir / "set");
  EncoderTrainOptions o = small(dir / "set", dir / "d.safetensors", EncoderObjective::kAutoencoder);
  o.view = "nope";
  auto r = train_image_encoder(o);
  ASSERT_FALSE(r.ok());
  EXPECT_NE(r.status().to_string().find("nope"), std::string::npos);
  o.view = "all";
  o.subsets = {"absent"};
  r = train_image_encoder(o);
  ASSERT_FALSE(r.ok());
  EXPECT_NE(r.status().to_string().find("absent"), std::string::npos);
  o.subsets = {};
  o.arch.input = 15;
  EXPECT_FALSE(train_image_encoder(o).ok());
}

}  // namespace
}  // namespace rold::trainer
