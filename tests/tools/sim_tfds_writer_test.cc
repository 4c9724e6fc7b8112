#include "rold/sim/tfds_writer.h"

#include <unistd.h>

#include <filesystem>
#include <string>
#include <vector>

#include <gtest/gtest.h>
#include <nlohmann/json.hpp>

#include "ingest/tfds_example.h"
#include "rold/shards/example.h"
#include "rold/shards/file_io.h"
#include "rold/shards/record.h"

namespace rold::sim {
namespace {

namespace fs = std::filesystem;
using shards::ExampleBuilder;

std::string temp_dir(const std::string& name) {
  auto d = fs::temp_directory_path() / ("rold_tfds_writer_" + name + "_" + std::to_string(::getpid()));
  fs::remove_all(d);
  return d.string();
}

std::vector<TfdsLeaf> leaves() {
  return {
      {"steps/action", TfdsLeaf::Type::kTensor, "float32", {7}, "none", "action"},
      {"steps/is_first", TfdsLeaf::Type::kScalar, "bool", {}, "", ""},
      {"steps/observation/image", TfdsLeaf::Type::kImage, "uint8", {4, 6, 3}, "jpeg", ""},
      {"steps/language_instruction", TfdsLeaf::Type::kText, "string", {}, "", ""},
      {"episode_metadata/file_path", TfdsLeaf::Type::kText, "string", {}, "", ""},
  };
}

std::string episode(int e, int steps) {
  testing::EpisodeExample ex(leaves());
  for (int t = 0; t < steps; ++t) {
    for (int d = 0; d < 7; ++d) ex.floats("steps/action").push_back(e * 1000 + t * 10 + d);
    ex.int64s("steps/is_first").push_back(t == 0);
    ex.bytes("steps/observation/image").push_back("img" + std::to_string(t));
    ex.bytes("steps/language_instruction").push_back("pick");
  }
  ex.bytes("episode_metadata/file_path").push_back("ep" + std::to_string(e));
  return ex.serialize();
}

TEST(TfdsWriter, WritesTfdsLayout) {
  std::string root = temp_dir("layout");
  std::string dir = root + "/toy/0.1.0";
  TfdsWriterOptions opt;
  opt.target_shard_bytes = 1;  // every episode starts a new shard
  auto w = TfdsWriter::create(dir, "toy", "0.1.0", leaves(), opt);
  ASSERT_TRUE(w.ok()) << w.status().to_string();
  for (int e = 0; e < 3; ++e) ASSERT_TRUE((*w)->write_episode("train", episode(e, 2 + e)).ok());
  ASSERT_TRUE((*w)->write_episode("test", episode(9, 1)).ok());
  ASSERT_TRUE((*w)->finish().ok());

  EXPECT_TRUE(fs::exists(dir + "/toy-train.tfrecord-00000-of-00003"));
  EXPECT_TRUE(fs::exists(dir + "/toy-train.tfrecord-00002-of-00003"));
  EXPECT_TRUE(fs::exists(dir + "/toy-test.tfrecord-00000-of-00001"));
  size_t files = 0;
  for (auto& p : fs::directory_iterator(dir)) files += p.is_regular_file();
  EXPECT_EQ(files, 6u);  // 4 shards + 2 json, no temporary left

  auto info = nlohmann::json::parse(*shards::read_file(dir + "/dataset_info.json"));
  EXPECT_EQ(info["name"], "toy");
  EXPECT_EQ(info["version"], "0.1.0");
  EXPECT_EQ(info["fileFormat"], "tfrecord");
  ASSERT_EQ(info["splits"].size(), 2u);
  const auto& test_split = info["splits"][0];
  const auto& train = info["splits"][1];
  EXPECT_EQ(test_split["name"], "test");
  EXPECT_EQ(train["name"], "train");
  EXPECT_EQ(train["shardLengths"], nlohmann::json({"1", "1", "1"}));
  EXPECT_EQ(train["filepathTemplate"], "{DATASET}-{SPLIT}.{FILEFORMAT}-{SHARD_X_OF_Y}");
  uint64_t bytes = 0;
  for (int i = 0; i < 3; ++i)
    bytes += fs::file_size(dir + "/toy-train.tfrecord-0000" + std::to_string(i) + "-of-00003");
  EXPECT_EQ(train["numBytes"], std::to_string(bytes));

  auto f = nlohmann::json::parse(*shards::read_file(dir + "/features.json"));
  EXPECT_EQ(f["pythonClassName"], "tensorflow_datasets.core.features.features_dict.FeaturesDict");
  const auto& steps = f["featuresDict"]["features"]["steps"];
  EXPECT_EQ(steps["pythonClassName"], "tensorflow_datasets.core.features.dataset_feature.Dataset");
  EXPECT_EQ(steps["sequence"]["length"], "-1");
  const auto& sf = steps["sequence"]["feature"]["featuresDict"]["features"];
  EXPECT_EQ(sf["action"]["tensor"]["shape"]["dimensions"], nlohmann::json({"7"}));
  EXPECT_EQ(sf["action"]["tensor"]["dtype"], "float32");
  EXPECT_EQ(sf["action"]["tensor"]["encoding"], "none");
  EXPECT_EQ(sf["action"]["description"], "action");
  EXPECT_EQ(sf["is_first"]["pythonClassName"], "tensorflow_datasets.core.features.scalar.Scalar");
  EXPECT_EQ(sf["is_first"]["tensor"]["shape"], nlohmann::json::object());
  const auto& img = sf["observation"]["featuresDict"]["features"]["image"];
  EXPECT_EQ(img["image"]["shape"]["dimensions"], nlohmann::json({"4", "6", "3"}));
  EXPECT_EQ(img["image"]["encodingFormat"], "jpeg");
  EXPECT_EQ(sf["language_instruction"]["text"], nlohmann::json::object());
  const auto& meta = f["featuresDict"]["features"]["episode_metadata"]["featuresDict"]["features"];
  EXPECT_EQ(meta["file_path"]["pythonClassName"], "tensorflow_datasets.core.features.text_feature.Text");

  // The records are the episodes, framed as TFRecord.
  auto in = shards::InputFile::open(dir + "/toy-train.tfrecord-00001-of-00003");
  ASSERT_TRUE(in.ok());
  shards::RecordReader r(&*in);
  std::string_view payload;
  auto got = r.next(&payload);
  ASSERT_TRUE(got.ok() && *got);
  EXPECT_EQ(std::string(payload), episode(1, 3));
  got = r.next(&payload);
  ASSERT_TRUE(got.ok());
  EXPECT_FALSE(*got);
  fs::remove_all(root);
}

TEST(TfdsWriter, RejectsUndeclaredKeyAndWrongKind) {
  std::string root = temp_dir("reject");
  auto w = TfdsWriter::create(root + "/toy/1.0.0", "toy", "1.0.0",
                              {{"steps/action", TfdsLeaf::Type::kTensor, "float32", {2}, "none", ""}});
  ASSERT_TRUE(w.ok());
  ExampleBuilder b;
  std::vector<float> a = {1, 2};
  b.add_floats("steps/actoin", a);
  std::string ex;
  b.serialize(&ex);
  Status st = (*w)->write_episode("train", ex);
  EXPECT_EQ(st.to_string(), "key 'steps/actoin': TfdsWriter: key is not a declared leaf");
  b.clear();
  std::vector<int64_t> i = {1, 2};
  b.add_int64s("steps/action", i);
  b.serialize(&ex);
  st = (*w)->write_episode("train", ex);
  EXPECT_EQ(st.to_string(),
            "key 'steps/action': TfdsWriter: leaf of dtype float32 must be a float_list, got a int64_list");
  fs::remove_all(root);
}

TEST(TfdsWriter, RejectsBadLeaves) {
  std::string root = temp_dir("badleaves");
  auto w = TfdsWriter::create(root, "toy", "1.0.0",
                              {{"steps/a", TfdsLeaf::Type::kTensor, "float32", {2}, "", ""},
                               {"steps/a/b", TfdsLeaf::Type::kTensor, "float32", {2}, "", ""}});
  EXPECT_FALSE(w.ok());
  w = TfdsWriter::create(root, "toy", "1.0.0", {{"steps/a", TfdsLeaf::Type::kTensor, "complex7", {2}, "", ""}});
  EXPECT_EQ(w.status().to_string(), "key 'steps/a': TfdsWriter: unknown dtype 'complex7'");
  fs::remove_all(root);
}

}  // namespace
}  // namespace rold::sim
