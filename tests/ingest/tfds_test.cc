#include "rold/ingest/tfds.h"

#include <filesystem>
#include <fstream>

#include <gtest/gtest.h>

#include "ingest/oxe_fixture.h"
#include "rold/normalize/image.h"
#include "rold/shards/file_io.h"

namespace rold::ingest {
namespace {

namespace fs = std::filesystem;
using testing::DictFamily;
using testing::FlatFamily;

Status read_all(const TfdsDataset& ds, std::vector<RawEpisode>* out) {
  shards::ExampleView view;
  for (const auto& shard : ds.shards) {
    ROLD_ASSIGN_OR_RETURN(auto r, TfdsShardReader::open(shard));
    std::string_view payload;
    while (true) {
      ROLD_ASSIGN_OR_RETURN(bool got, r->next(&payload));
      if (!got) break;
      RawEpisode ep;
      ROLD_RETURN_IF_ERROR(decode_tfds_episode(ds.features, payload, shard.path, r->record_offset(), &ep, &view));
      ep.source_index = r->index();
      out->push_back(std::move(ep));
    }
  }
  return {};
}

TEST(TfdsReader, DictFamilyRoundTrip) {
  std::string root = testing::fresh_dir("dict");
  DictFamily fam;
  std::string dir = testing::write_dataset(
      root, "toy_dict", fam, 5, [](int e) { return 3 + e; }, 1);
  ASSERT_FALSE(dir.empty());
  auto ds = TfdsDataset::open(dir);
  ASSERT_TRUE(ds.ok()) << ds.status().to_string();
  EXPECT_EQ(ds->shards.size(), 5u);
  EXPECT_EQ(ds->episodes(), 5u);
  EXPECT_EQ(ds->features.steps_name, "steps");
  const FeatureLeaf* img = ds->features.find("steps/observation/image");
  ASSERT_NE(img, nullptr);
  EXPECT_EQ(img->kind, FeatureLeaf::Kind::kImage);
  EXPECT_EQ(img->image_format, "");  // omitted: sniffed
  EXPECT_EQ(img->shape, (std::vector<int64_t>{16, 24, 3}));
  const FeatureLeaf* id = ds->features.find("episode_id");
  ASSERT_NE(id, nullptr);
  EXPECT_FALSE(id->per_step);

  std::vector<RawEpisode> eps;
  Status st = read_all(*ds, &eps);
  ASSERT_TRUE(st.ok()) << st.to_string();
  ASSERT_EQ(eps.size(), 5u);
  for (int e = 0; e < 5; ++e) {
    const RawEpisode& ep = eps[e];
    ASSERT_EQ(ep.num_steps, 3 + e);
    const LeafValue* wv = ep.find("steps/action/world_vector");
    ASSERT_NE(wv, nullptr);
    ASSERT_EQ(wv->numbers.size(), static_cast<size_t>(3 * ep.num_steps));
    for (int t = 0; t < ep.num_steps; ++t)
      for (int d = 0; d < 3; ++d) EXPECT_FLOAT_EQ(wv->numbers[t * 3 + d], DictFamily::world(e, t, d));
    const LeafValue* gc = ep.find("steps/observation/gripper_closed");  // zlib tensor
    ASSERT_EQ(gc->numbers.size(), static_cast<size_t>(ep.num_steps));
    EXPECT_EQ(gc->numbers[2], 1.0);
    EXPECT_EQ(gc->numbers[0], 0.0);
    const LeafValue* term = ep.find("steps/action/terminate_episode");
    EXPECT_EQ(term->numbers[(ep.num_steps - 1) * 3], 1.0);
    const LeafValue* instr = ep.find("steps/observation/natural_language_instruction");
    ASSERT_EQ(instr->bytes.size(), static_cast<size_t>(ep.num_steps));
    EXPECT_EQ(instr->bytes[0], "pick block " + std::to_string(e % 2));
    const LeafValue* image = ep.find("steps/observation/image");
    EXPECT_EQ(normalize::sniff_image_format(image->bytes[1]), "jpeg");
    EXPECT_EQ(ep.find("episode_id")->bytes[0], "episode-" + std::to_string(e));
    EXPECT_EQ(ep.find("steps/observation/state")->numbers[1], 0.0);  // float64 leaf read back
  }
  fs::remove_all(root);
}

TEST(TfdsReader, FlatFamilyAndSniffing) {
  std::string root = testing::fresh_dir("flat");
  FlatFamily fam;
  std::string dir = testing::write_dataset(root, "toy_flat", fam, 3, [](int) { return 4; });
  auto ds = TfdsDataset::open(dir);
  ASSERT_TRUE(ds.ok()) << ds.status().to_string();
  ASSERT_EQ(ds->shards.size(), 1u);
  EXPECT_EQ(fs::path(ds->shards[0].path).filename(), "toy_flat-train.tfrecord-00000-of-00001");
  std::vector<RawEpisode> eps;
  ASSERT_TRUE(read_all(*ds, &eps).ok());
  ASSERT_EQ(eps.size(), 3u);
  EXPECT_EQ(eps[2].source_index, 2);
  EXPECT_EQ(normalize::sniff_image_format(eps[0].find("steps/observation/wrist_image")->bytes[0]), "png");
  EXPECT_EQ(eps[1].find("episode_metadata/file_path")->bytes[0], "/raw/episode_1.npy");
  EXPECT_EQ(eps[1].find("steps/language_embedding")->numbers[1], 1.0);
  fs::remove_all(root);
}

// ---- the bad-input corpus: each case with its exact error ---------------------------

struct SpecCase {
  const char* name;
  const char* text;
  const char* error;
};

TEST(FeaturesJson, BadInputs) {
  const SpecCase cases[] = {
      {"not json", "{", "f.json: features.json: not valid JSON"},
      {"root not dict", R"({"tensor": {"shape": {}, "dtype": "float32"}})",
       "f.json: features.json: the root feature must be a FeaturesDict"},
      {"no steps", R"({"featuresDict": {"features": {"a": {"text": {}}}}})",
       "f.json: features.json: no steps Dataset (an RLDS dataset has a 'steps' sequence)"},
      {"bad dim",
       R"({"featuresDict": {"features": {"steps": {"sequence": {"length": "-1", "feature": {"featuresDict": {"features": {"action": {"tensor": {"shape": {"dimensions": ["x7"]}, "dtype": "float32"}}}}}}}}}})",
       "f.json: key 'steps/action': features.json: dimension 'x7' is not an integer"},
      {"bad dtype",
       R"({"featuresDict": {"features": {"steps": {"sequence": {"length": "-1", "feature": {"featuresDict": {"features": {"action": {"tensor": {"shape": {}, "dtype": "complex64"}}}}}}}}}})",
       "f.json: key 'steps/action': features.json: unsupported dtype 'complex64'"},
      {"bad encoding",
       R"({"featuresDict": {"features": {"steps": {"sequence": {"length": "-1", "feature": {"featuresDict": {"features": {"action": {"tensor": {"shape": {}, "dtype": "float32", "encoding": "gzip"}}}}}}}}}})",
       "f.json: key 'steps/action': features.json: unknown tensor encoding 'gzip' (expected none, bytes or zlib)"},
      {"unknown content",
       R"({"featuresDict": {"features": {"steps": {"sequence": {"length": "-1", "feature": {"featuresDict": {"features": {"v": {"pythonClassName": "x.Video", "video": {}}}}}}}}}})",
       "f.json: key 'steps/v': features.json: no known content key (featuresDict, sequence, tensor, image, text, "
       "classLabel); found: pythonClassName, video"},
      {"image rank",
       R"({"featuresDict": {"features": {"steps": {"sequence": {"length": "-1", "feature": {"featuresDict": {"features": {"im": {"image": {"shape": {"dimensions": ["4", "4"]}, "dtype": "uint8"}}}}}}}}}})",
       "f.json: key 'steps/im': features.json: image shape must be [H, W, C]"},
      {"huge dim",  // the product would overflow int64
       R"({"featuresDict": {"features": {"steps": {"sequence": {"length": "-1", "feature": {"featuresDict": {"features": {"a": {"tensor": {"shape": {"dimensions": ["9223372036854775807", "2"]}, "dtype": "float32"}}}}}}}}}})",
       "f.json: key 'steps/a': features.json: dimension 9223372036854775807 is larger than 16777216"},
      {"huge shape",
       R"({"featuresDict": {"features": {"steps": {"sequence": {"length": "-1", "feature": {"featuresDict": {"features": {"a": {"tensor": {"shape": {"dimensions": ["65536", "65536"]}, "dtype": "uint8"}}}}}}}}}})",
       "f.json: key 'steps/a': features.json: shape has more than 16777216 values per step"},
  };
  for (const auto& c : cases) {
    auto r = parse_features_json(c.text, "f.json");
    ASSERT_FALSE(r.ok()) << c.name;
    EXPECT_EQ(r.status().to_string(), c.error) << c.name;
  }
}

TEST(FeaturesJson, DeepNestingIsAnErrorNotAStackOverflow) {
  std::string text =
      R"({"featuresDict": {"features": {"steps": {"sequence": {"feature": {"featuresDict": {"features": {)";
  std::string close;
  for (int i = 0; i < 10000; ++i) {
    text += R"("d": {"featuresDict": {"features": {)";
    close += "}}}";
  }
  text += close + "}}}}}}}}";
  auto r = parse_features_json(text, "f.json");
  ASSERT_FALSE(r.ok());
  EXPECT_NE(r.status().to_string().find("features nested deeper than 32"), std::string::npos) << r.status().to_string();
}

TEST(FeaturesJson, KeyOrderAndOmittedClassNames) {
  // pythonClassName after the content (as in some mirrors) or absent; numeric dims accepted.
  const char* text = R"({"featuresDict": {"features": {
      "steps": {"sequence": {"feature": {"featuresDict": {"features": {
          "action": {"tensor": {"dtype": "float64", "shape": {"dimensions": ["7"]}, "encoding": "none"},
                     "pythonClassName": "tensorflow_datasets.core.features.tensor_feature.Tensor"},
          "is_first": {"tensor": {"shape": {}, "dtype": "bool"}}}},
          "pythonClassName": "tensorflow_datasets.core.features.features_dict.FeaturesDict"},
          "length": "-1"}}}},
      "pythonClassName": "tensorflow_datasets.core.features.features_dict.FeaturesDict"})";
  auto r = parse_features_json(text, "f.json");
  ASSERT_TRUE(r.ok()) << r.status().to_string();
  ASSERT_EQ(r->leaves.size(), 2u);
  EXPECT_EQ(r->leaves[0].path, "steps/action");
  EXPECT_EQ(r->leaves[0].dtype, "float64");
  EXPECT_TRUE(r->leaves[1].per_step);
  EXPECT_EQ(r->leaves[1].elements_per_step(), 1);
}

TEST(TfdsReader, BadDatasets) {
  std::string root = testing::fresh_dir("bad");
  FlatFamily fam;
  std::string dir = testing::write_dataset(root, "toy", fam, 2, [](int) { return 3; });
  std::string shard = dir + "/toy-train.tfrecord-00000-of-00001";

  // A truncated record.
  auto bytes = *shards::read_file(shard);
  {
    std::ofstream(shard, std::ios::binary | std::ios::trunc).write(bytes.data(), bytes.size() - 5);
    auto ds = TfdsDataset::open(dir);
    ASSERT_TRUE(ds.ok());
    std::vector<RawEpisode> eps;
    Status st = read_all(*ds, &eps);
    EXPECT_EQ(st.code(), StatusCode::kDataLoss);
    EXPECT_NE(st.to_string().find("truncated record payload"), std::string::npos) << st.to_string();
    EXPECT_EQ(st.file(), shard);
  }
  // A missing shard.
  fs::remove(shard);
  auto ds = TfdsDataset::open(dir);
  EXPECT_EQ(ds.status().to_string(), shard + ": shard 0 of split 'train' listed in dataset_info.json is missing");
  // Fewer episodes than shardLengths says.
  std::string one;
  {
    std::string rec;
    shards::append_record(fam.episode(0, 3), &rec);
    std::ofstream(shard, std::ios::binary).write(rec.data(), rec.size());
  }
  ds = TfdsDataset::open(dir);
  ASSERT_TRUE(ds.ok());
  std::vector<RawEpisode> eps;
  Status st = read_all(*ds, &eps);
  EXPECT_EQ(st.to_string(), shard + ": shard holds 1 episodes, dataset_info.json shardLengths says 2");
  fs::remove_all(root);
}

TEST(TfdsReader, EpisodeDecodeErrors) {
  FlatFamily fam;
  auto spec = parse_features_json(R"({"featuresDict": {"features": {"steps": {"sequence": {"length": "-1",
      "feature": {"featuresDict": {"features": {
        "action": {"tensor": {"shape": {"dimensions": ["3"]}, "dtype": "float32"}},
        "is_first": {"tensor": {"shape": {}, "dtype": "bool"}}}}}}},
      "episode_metadata": {"featuresDict": {"features": {"file_path": {"text": {}}}}}}}})",
                                  "f.json");
  ASSERT_TRUE(spec.ok()) << spec.status().to_string();
  shards::ExampleView view;
  RawEpisode ep;
  auto run = [&](auto build) {
    shards::ExampleBuilder b;
    std::vector<std::string> path = {"p"};
    b.add_bytes("episode_metadata/file_path", path);
    build(b);
    std::string ex;
    b.serialize(&ex);
    return decode_tfds_episode(*spec, ex, "s.tfrecord", 100, &ep, &view).to_string();
  };
  std::vector<float> a7 = {1, 2, 3, 4, 5, 6, 7}, a6 = {1, 2, 3, 4, 5, 6};
  std::vector<int64_t> f2 = {1, 0}, f3 = {1, 0, 0}, bad_bool = {1, 2};
  std::vector<int64_t> ints = {1, 2, 3};
  EXPECT_EQ(run([&](auto& b) {
              b.add_floats("steps/action", a7);
              b.add_int64s("steps/is_first", f2);
            }),
            "s.tfrecord: offset 100: key 'steps/action': 7 values is not a multiple of the per-step size 3");
  EXPECT_EQ(run([&](auto& b) {
              b.add_floats("steps/action", a6);
              b.add_int64s("steps/is_first", f3);
            }),
            "s.tfrecord: offset 100: key 'steps/is_first': has 3 steps, but 'steps/action' has 2");
  EXPECT_EQ(run([&](auto& b) {
              b.add_int64s("steps/action", ints);
              b.add_int64s("steps/is_first", f2);
            }),
            "s.tfrecord: offset 100: key 'steps/action': wrong list type: dtype float32 expects a float_list, "
            "found a int64_list");
  EXPECT_EQ(run([&](auto& b) {
              b.add_floats("steps/action", a6);
              b.add_int64s("steps/is_first", bad_bool);
            }),
            "s.tfrecord: offset 100: key 'steps/is_first': bool value 2 at index 1 is neither 0 nor 1");
  EXPECT_EQ(run([&](auto& b) { b.add_floats("steps/action", a6); }),
            "s.tfrecord: offset 100: key 'steps/is_first': missing key (declared in features.json; "
            "'steps/action' has 2 steps)");
  EXPECT_EQ(run([&](auto& b) {
              b.add_floats("steps/action", a6);
              b.add_int64s("steps/is_first", f2);
            }),
            "ok");
  EXPECT_EQ(ep.num_steps, 2);
  std::string garbage = "\x0a\xff\xff";
  EXPECT_EQ(decode_tfds_episode(*spec, garbage, "s.tfrecord", 7, &ep, &view).code(), StatusCode::kDataLoss);
}

}  // namespace
}  // namespace rold::ingest
