// Declarative pipeline cases: small inputs made by code -> exact expected output and
// exact expected error text.
#include "rold/ingest/pipeline.h"

#include <signal.h>
#include <sys/wait.h>
#include <unistd.h>

#include <cmath>
#include <filesystem>
#include <fstream>
#include <map>

#include <gtest/gtest.h>

#include <opencv2/core.hpp>
#include <opencv2/imgcodecs.hpp>

#include "ingest/oxe_fixture.h"
#include "rold/normalize/encoder.h"
#include "rold/normalize/image.h"
#include "rold/shards/dir_lock.h"
#include "rold/shards/file_io.h"
#include "rold/shards/reader.h"
#include "rold/trainer/data.h"
#include "shards/testing.h"

namespace rold::ingest {
namespace {

namespace fs = std::filesystem;
using testing::DictFamily;
using testing::FlatFamily;

const char* kRegistry = testing::kToyRegistry;

struct Fixture {
  std::string root, input, registry;
  Fixture(const std::string& name, int flat_shard_bytes = 1) {
    root = testing::fresh_dir(name);
    input = root + "/in";
    DictFamily dict;
    dict.damage = [](int e, std::vector<float>* wv) {
      if (e == 3) (*wv)[3] = NAN;  // step 1, dx
    };
    testing::write_dataset(input, "toy_dict", dict, 5, [](int e) { return e == 4 ? 2 : 3 + e; });
    testing::write_dataset(input, "toy_flat", FlatFamily{}, 4, [](int e) { return 4 + e; }, flat_shard_bytes);
    registry = root + "/registry.yaml";
    std::ofstream(registry) << kRegistry;
  }
  ~Fixture() { fs::remove_all(root); }
  IngestOptions options(const std::string& out, int workers) const {
    return {.registry = registry, .input = input, .output = root + "/" + out, .workers = workers};
  }
};

std::map<std::string, std::string> shard_bytes(const std::string& dir) {
  std::map<std::string, std::string> out;
  for (const auto& e : fs::recursive_directory_iterator(dir)) {
    std::string p = e.path().string();
    if (e.is_regular_file() && (p.ends_with(".tfrecord") || p.ends_with(".index")))
      out[fs::relative(e.path(), dir).string()] = *shards::read_file(p);
  }
  return out;
}

TEST(Pipeline, MapsFiltersAndReports) {
  Fixture f("pipeline_main");
  auto report = run_ingest(f.options("out", 2));
  ASSERT_TRUE(report.ok()) << report.status().to_string();
  const auto& subs = (*report)["subsets"];

  // toy_dict: episode 3 has a NaN, episode 4 is too short.
  EXPECT_EQ(subs["toy_dict"]["episodes_in"], 5);
  EXPECT_EQ(subs["toy_dict"]["episodes_out"], 3);
  EXPECT_EQ(subs["toy_dict"]["drops"], nlohmann::json({{"non_finite_action", 1}, {"too_short", 1}}));
  const auto& ex = subs["toy_dict"]["examples"];
  ASSERT_EQ(ex.size(), 2u);
  EXPECT_EQ(ex[0]["reason"], "non_finite_action");
  EXPECT_EQ(ex[0]["message"], "value nan at step 1");
  EXPECT_EQ(ex[0]["key"], "steps/action/world_vector");
  EXPECT_EQ(ex[0]["file"], "toy_dict/0.1.0/toy_dict-train.tfrecord-00000-of-00001");
  EXPECT_EQ(ex[0]["episode_index"], 3);
  EXPECT_EQ(ex[1]["message"], "2 steps < min_steps 3");
  EXPECT_EQ(subs["toy_flat"]["episodes_out"], 4);
  EXPECT_EQ(subs["toy_nav"]["excluded"], true);
  EXPECT_EQ(subs["toy_nav"]["exclude_kind"], "navigation");
  EXPECT_EQ(subs["toy_nav"]["reason"], "wheeled base, no manipulation");
  EXPECT_EQ((*report)["complete"], true);
  // A NaN and a short episode are filtered, not lost source data.
  EXPECT_EQ(subs["toy_dict"]["lost_episodes"], 0);
  EXPECT_EQ((*report)["totals"]["lost_episodes"], 0);
  EXPECT_EQ(data_loss_warning(*report), "");
  EXPECT_EQ(subs["toy_dict"]["masked_dims"], nlohmann::json::array());  // every dimension varies
  EXPECT_EQ(subs["toy_dict"]["warnings"], nlohmann::json::array());
  // toy_flat's pose keeps z and turns about z only: dz, droll and dpitch are exactly 0.
  auto zero = [](int dim, const char* name) {
    return nlohmann::json{{"dim", dim}, {"name", name}, {"value", 0.0}, {"constant", true},
                          {"min", 0.0}, {"max", 0.0},   {"count", 22}};
  };
  EXPECT_EQ(subs["toy_flat"]["masked_dims"],
            nlohmann::json::array({zero(2, "dz"), zero(3, "droll"), zero(4, "dpitch")}));
  EXPECT_EQ(subs["toy_flat"]["warnings"], nlohmann::json::array());

  // The shard set: unified actions checked value by value.
  auto set = shards::ShardSet::open(f.root + "/out");
  ASSERT_TRUE(set.ok()) << set.status().to_string();
  const auto& m = (*set)->manifest();
  ASSERT_EQ(m.subsets.at("toy_dict").episodes, 3u);
  ASSERT_EQ(m.subsets.at("toy_flat").episodes, 4u);
  EXPECT_EQ(m.subsets.at("toy_flat").shards.size(), 4u);  // one per source shard
  EXPECT_EQ(m.subsets.at("toy_nav").sections["filter_report"]["excluded"], true);
  const auto& dict_fr = m.subsets.at("toy_dict").sections["filter_report"];
  EXPECT_EQ(dict_fr["drops"]["too_short"], 1);

  shards::Episode e;
  const int kept[3] = {0, 1, 2};
  for (int k = 0; k < 3; ++k) {
    ASSERT_TRUE((*set)->read_episode("toy_dict", k, &e).ok());
    int ep = kept[k];
    ASSERT_EQ(e.num_steps, 3 + ep);
    EXPECT_EQ(e.source_episode_index, ep);
    EXPECT_EQ(e.embodiment, "toy_arm");
    for (int t = 0; t < e.num_steps; ++t) {
      for (int d = 0; d < 3; ++d) EXPECT_FLOAT_EQ(e.action[t * 7 + d], DictFamily::world(ep, t, d));
      for (int d = 0; d < 3; ++d) EXPECT_FLOAT_EQ(e.action[t * 7 + 3 + d], DictFamily::rot(t, d));
      EXPECT_EQ(e.action[t * 7 + 6], DictFamily::grip(t));
      for (int d = 0; d < 7; ++d) EXPECT_EQ(e.action_mask[t * 7 + d], 1);
      EXPECT_EQ(e.state[t * 2 + 1], t);
    }
    EXPECT_EQ(e.language_instruction[0], "pick block " + std::to_string(ep % 2));
    ASSERT_EQ(e.views.size(), 1u);
    EXPECT_EQ(e.views[0].name, "image");
    EXPECT_EQ(e.views[0].feature_dim, 512);
    EXPECT_EQ(e.views[0].jpeg.size(), static_cast<size_t>(e.num_steps));
    EXPECT_EQ(e.language_embedding_dim, 768);  // the run's hashed encoder, not the source's
  }
  for (int ep = 0; ep < 4; ++ep) {
    ASSERT_TRUE((*set)->read_episode("toy_flat", ep, &e).ok());
    ASSERT_EQ(e.num_steps, 4 + ep);
    for (int t = 0; t < e.num_steps; ++t) {
      bool last = t + 1 == e.num_steps;
      EXPECT_NEAR(e.action[t * 7 + 0], last ? 0 : 0.01, 1e-6);
      EXPECT_NEAR(e.action[t * 7 + 1], last ? 0 : 0.002 * ep, 1e-6);
      EXPECT_NEAR(e.action[t * 7 + 2], 0, 1e-6);
      EXPECT_NEAR(e.action[t * 7 + 3], 0, 1e-6);
      EXPECT_NEAR(e.action[t * 7 + 4], 0, 1e-6);
      EXPECT_NEAR(e.action[t * 7 + 5], last ? 0 : 0.05, 1e-5);  // quaternion -> delta yaw
      EXPECT_EQ(e.action[t * 7 + 6], FlatFamily::grip(t) > 0.5 ? 1.f : -1.f);
    }
    EXPECT_EQ(e.views.size(), 2u);
    EXPECT_EQ(e.language_instruction[0], "open the drawer");
  }
  // The normalization section: per dimension, constant dims masked.
  auto norm = m.subsets.at("toy_flat").sections["normalization"];
  EXPECT_EQ(norm["mode"], "pretrain");
  EXPECT_EQ(norm["dims"][3]["real"], false);  // droll: always 0
  EXPECT_EQ(norm["dims"][5]["real"], true);   // dyaw
  EXPECT_EQ(norm["dims"][6]["real"], true);   // gripper
  EXPECT_EQ(norm["canonical_view"], "front");
  EXPECT_NEAR(norm["dims"][5]["high"].get<double>(), 0.05, 1e-6);
  EXPECT_NEAR(norm["dims"][5]["low"].get<double>(), 0.0, 1e-6);
  EXPECT_TRUE(fs::exists(f.root + "/out/report.json"));
}

// Camera images on both paths, at image_size 64: 128x192 JPEGs take the DCT-domain plane
// path (square at x = 32, 4 pixels per block), 20x30 ones the pixel path (square at x = 5). Either way the
// stored image is what the pixel path stores (decode, crop, INTER_AREA, re-encode) up to
// rounding, as close to the crop-resized source as that, and the feature is the built-in
// encoder's of the stored image. (These test pictures have sharp colour edges, which 4:2:0
// re-encoding blurs on either path: about 26 dB against the image before re-encoding.)
TEST(Pipeline, CameraImagesOnBothPaths) {
  const std::string root = testing::fresh_dir("pipeline_images");
  DictFamily dict;
  dict.image_h = 128, dict.image_w = 192;
  testing::write_dataset(root + "/in", "toy_dict", dict, 2, [](int) { return 3; });
  FlatFamily flat;
  testing::write_dataset(root + "/in", "toy_flat", flat, 2, [](int) { return 4; });
  std::string registry = kRegistry;
  registry.replace(registry.find("image_size: 32"), 14, "image_size: 64");
  std::ofstream(root + "/registry.yaml") << registry;
  const IngestOptions o{
      .registry = root + "/registry.yaml", .input = root + "/in", .output = root + "/out", .workers = 2};
  auto report = run_ingest(o);
  ASSERT_TRUE(report.ok()) << report.status().to_string();
  auto set = shards::ShardSet::open(o.output);
  ASSERT_TRUE(set.ok());
  auto encoder = normalize::make_builtin_image_encoder();
  struct Case {
    const char* subset;
    int h, w;
  };
  for (const Case& c : {Case{"toy_dict", 128, 192}, Case{"toy_flat", flat.image_h, flat.image_w}}) {
    shards::Episode e;
    ASSERT_TRUE((*set)->read_episode(c.subset, 0, &e).ok()) << c.subset;
    for (int t = 0; t < e.num_steps; ++t) {
      const std::string src = testing::make_image(0, t, c.h, c.w);
      auto decoded = normalize::decode_image(src, "jpeg");
      ASSERT_TRUE(decoded.ok());
      normalize::YCbCr420 planes;  // which path the image takes
      EXPECT_EQ(normalize::crop_resize_jpeg(src, c.h, c.w, 64, &planes), c.h == 128) << c.subset;
      const cv::Mat expected = normalize::center_crop_resize(*decoded, 64);
      auto pixel_jpg = normalize::encode_jpeg(expected, 90);
      ASSERT_TRUE(pixel_jpg.ok());
      const cv::Mat pixel_stored =
          cv::imdecode(std::vector<uint8_t>(pixel_jpg->begin(), pixel_jpg->end()), cv::IMREAD_COLOR);
      const std::string& jpg = e.views[0].jpeg[t];
      const cv::Mat stored = cv::imdecode(std::vector<uint8_t>(jpg.begin(), jpg.end()), cv::IMREAD_COLOR);
      ASSERT_EQ(stored.size(), cv::Size(64, 64)) << c.subset;
      EXPECT_GT(cv::PSNR(stored, pixel_stored), 33.0) << c.subset << " step " << t;
      EXPECT_GT(cv::PSNR(stored, expected), cv::PSNR(pixel_stored, expected) - 1.0) << c.subset << " step " << t;
      // The feature: as the pixel path computes it (from the image before re-encoding), within
      // a fraction of what re-encoding alone moves it (~6% on these pictures).
      std::vector<float> pixel_feature(512), of_stored(512);
      ASSERT_TRUE(encoder->encode(expected, pixel_feature.data()).ok());
      ASSERT_TRUE(encoder->encode(pixel_stored, of_stored.data()).ok());
      double diff = 0, reencode = 0, norm = 0;
      for (int i = 0; i < 512; ++i) {
        const double got = shards::half_to_float(e.views[0].feature[static_cast<size_t>(t) * 512 + i]);
        diff += (got - pixel_feature[i]) * (got - pixel_feature[i]);
        reencode += (of_stored[i] - pixel_feature[i]) * (of_stored[i] - pixel_feature[i]);
        norm += static_cast<double>(pixel_feature[i]) * pixel_feature[i];
      }
      EXPECT_LT(std::sqrt(diff / norm), std::max(0.04, 0.5 * std::sqrt(reencode / norm))) << c.subset << " step " << t;
    }
  }
  fs::remove_all(root);
}

TEST(Pipeline, SameBytesWhateverTheWorkerCount) {
  Fixture f("pipeline_workers");
  ASSERT_TRUE(run_ingest(f.options("one", 1)).ok());
  ASSERT_TRUE(run_ingest(f.options("three", 3)).ok());
  auto a = shard_bytes(f.root + "/one"), b = shard_bytes(f.root + "/three");
  EXPECT_EQ(a.size(), 2u * (1 + 4));
  EXPECT_TRUE(a == b);
}

TEST(Pipeline, ResumeAfterStopEqualsUninterrupted) {
  Fixture f("pipeline_resume");
  ASSERT_TRUE(run_ingest(f.options("whole", 2)).ok());
  auto opt = f.options("parts", 2);
  opt.stop_after_units = 2;
  auto first = run_ingest(opt);
  ASSERT_TRUE(first.ok()) << first.status().to_string();
  EXPECT_EQ((*first)["complete"], false);
  // A killed run leaves temporaries and maybe unlisted shards: they must not matter.
  std::ofstream(f.root + "/parts/toy_flat/shard-00099.tfrecord.tmp") << "junk";
  opt.stop_after_units = 0;
  auto second = run_ingest(opt);
  ASSERT_TRUE(second.ok()) << second.status().to_string();
  EXPECT_EQ((*second)["complete"], true);
  EXPECT_EQ((*second)["subsets"]["toy_dict"]["episodes_out"], 3);
  EXPECT_EQ((*second)["totals"]["episodes_this_run"], 3);  // only toy_flat's last 3 source shards were left
  auto a = shard_bytes(f.root + "/whole"), b = shard_bytes(f.root + "/parts");
  b.erase("toy_flat/shard-00099.tfrecord.tmp");
  EXPECT_TRUE(a == b);
  auto ma = shards::ShardSet::open(f.root + "/whole"), mb = shards::ShardSet::open(f.root + "/parts");
  ASSERT_TRUE(ma.ok() && mb.ok());
  EXPECT_EQ((*ma)->manifest().subsets.at("toy_flat").sections["normalization"],
            (*mb)->manifest().subsets.at("toy_flat").sections["normalization"]);
  // Running the finished command once more does nothing and writes nothing.
  auto third = run_ingest(opt);
  ASSERT_TRUE(third.ok());
  EXPECT_EQ((*third)["totals"]["episodes_this_run"], 0);
  EXPECT_TRUE(shard_bytes(f.root + "/parts") == a);
}

TEST(Pipeline, AnOutputAnotherWriterHoldsIsRefusedAndLeftAsItWas) {
  Fixture f("pipeline_locked");
  auto opt = f.options("out", 2);
  opt.stop_after_units = 2;
  ASSERT_TRUE(run_ingest(opt).ok());
  EXPECT_FALSE(fs::exists(opt.output + "/.rold.lock")) << "released at the end of the ingest";
  opt.stop_after_units = 0;
  {
    auto other = shards::DirLock::acquire(opt.output, "rold ingest");  // another open file: another writer
    ASSERT_TRUE(other.ok()) << other.status().to_string();
    const auto before = shards::testing::files_under(opt.output);
    auto r = run_ingest(opt);
    ASSERT_FALSE(r.ok());
    EXPECT_EQ(r.status().code(), StatusCode::kAlreadyExists);
    const std::string want = opt.output + " is in use: another rold ingest (pid " + std::to_string(::getpid()) + ",";
    EXPECT_EQ(r.status().message().rfind(want, 0), 0u) << r.status().message();
    EXPECT_TRUE(shards::testing::files_under(opt.output) == before) << "the refused ingest changed the holder's files";
  }
  auto r = run_ingest(opt);  // released: the ingest goes on from its last unit
  ASSERT_TRUE(r.ok()) << r.status().to_string();
  EXPECT_EQ((*r)["complete"], true);
}

TEST(Pipeline, KillNineAtRandomPointsThenResume) {
  Fixture f("pipeline_kill");
  ASSERT_TRUE(run_ingest(f.options("whole", 2)).ok());
  auto whole = shard_bytes(f.root + "/whole");
  // Kill a child mid-run at a few delays, then finish in this process; each result must
  // equal the uninterrupted one.
  for (int delay_ms : {15, 60, 150}) {
    std::string out = "killed_" + std::to_string(delay_ms);
    pid_t pid = ::fork();
    ASSERT_GE(pid, 0);
    if (pid == 0) {
      auto r = run_ingest(f.options(out, 2));
      ::_exit(r.ok() ? 0 : 1);
    }
    ::usleep(delay_ms * 1000);
    ::kill(pid, SIGKILL);
    int status = 0;
    ::waitpid(pid, &status, 0);
    auto resumed = run_ingest(f.options(out, 2));
    ASSERT_TRUE(resumed.ok()) << delay_ms << ": " << resumed.status().to_string();
    EXPECT_EQ((*resumed)["complete"], true);
    EXPECT_TRUE(shard_bytes(f.root + "/" + out) == whole) << "killed after " << delay_ms << " ms";
    EXPECT_EQ((*resumed)["subsets"]["toy_dict"]["episodes_out"], 3);
    EXPECT_EQ((*resumed)["subsets"]["toy_flat"]["episodes_out"], 4);
  }
}

struct ErrorCase {
  const char* name;
  std::string from, to;  // a replacement in the registry text
  std::string error;     // exact Status::to_string, with {R} = registry path, {I} = input
};

TEST(Pipeline, RegistryAndMappingErrors) {
  Fixture f("pipeline_errors");
  const ErrorCase cases[] = {
      {"typo in a field", "    canonical_view: front", "    canonical_veiw: front",
       "{R}: key 'canonical_veiw': registry: subset 'toy_flat': unknown field (expected one of: action, "
       "canonical_view, checks, dataset, downstream, embodiment, exclude_kind, format, gripper, include, "
       "instruction, instruction_text, language_embedding, reason, state, views)"},
      {"unknown key", "action/rotation_delta", "action/rotation_delat",
       "{I}/toy_dict/0.1.0/features.json: key 'steps/action/rotation_delat': subset 'toy_dict': action key is not in "
       "features.json"},
      {"mapping does not fit", "index: [0, 1, 2, null, null, null, 7]", "index: [0, 1, 2, null, null, null, 8]",
       "{I}/toy_flat/0.1.0/features.json: key 'steps/action': subset 'toy_flat': action mapping does not fit: slot "
       "gripper maps source dimension 8, but the source action has 8 dimensions"},
      {"view is not an image", "views: {image: observation/image}", "views: {image: observation/state}",
       "{I}/toy_dict/0.1.0/features.json: key 'steps/observation/state': subset 'toy_dict': view 'image' key is not "
       "a per-step Image"},
      {"exclusion without reason", "    reason: wheeled base, no manipulation\n", "",
       "{R}: key 'reason': registry: subset 'toy_nav': an excluded subset needs a reason"},
      {"gripper sign missing", "{kind: binary, close_is_positive: true, range: [0, 1]}", "{kind: binary, range: [0, 1]}",
       "{R}: key 'gripper.close_is_positive': registry: subset 'toy_flat': must be declared (true or false)"},
      {"bad rotation", "rotation: quaternion_xyzw", "rotation: quat",
       "{R}: key 'action.rotation': registry: subset 'toy_flat': unknown rotation representation 'quat' (expected "
       "none, euler, euler_degrees, quaternion_xyzw, quaternion_wxyz, axis_angle or matrix)"},
  };
  for (const auto& c : cases) {
    std::string text = kRegistry;
    auto pos = text.find(c.from);
    ASSERT_NE(pos, std::string::npos) << c.name;
    text.replace(pos, c.from.size(), c.to);
    std::string path = f.root + "/bad.yaml";
    std::ofstream(path, std::ios::trunc) << text;
    auto opt = f.options(std::string("out_") + std::to_string(&c - cases), 1);
    opt.registry = path;
    auto r = run_ingest(opt);
    ASSERT_FALSE(r.ok()) << c.name;
    std::string want = c.error;
    for (auto [k, v] : {std::pair<std::string, std::string>{"{R}", path}, {"{I}", f.input}})
      for (auto p = want.find(k); p != std::string::npos; p = want.find(k)) want.replace(p, k.size(), v);
    EXPECT_EQ(r.status().to_string(), want) << c.name;
  }
  // Asking for a subset that is not declared.
  auto opt = f.options("out_missing", 1);
  opt.subsets = {"toy_dcit"};
  EXPECT_EQ(run_ingest(opt).status().to_string(), f.registry + ": subset 'toy_dcit' is not in the registry");
  // An output that already holds another shard set.
  ASSERT_TRUE(run_ingest(f.options("taken", 1)).ok());
  auto other = f.options("taken", 1);
  other.image_size = 48;
  EXPECT_EQ(run_ingest(other).status().code(), StatusCode::kAlreadyExists);
}

TEST(Pipeline, CorruptInputsAreCountedNotFatal) {
  Fixture f("pipeline_corrupt");
  // Truncate the last toy_flat shard and put an undecodable JPEG into toy_dict.
  std::string shard = f.input + "/toy_flat/0.1.0/toy_flat-train.tfrecord-00003-of-00004";
  auto bytes = *shards::read_file(shard);
  std::ofstream(shard, std::ios::binary | std::ios::trunc).write(bytes.data(), bytes.size() - 7);
  DictFamily dict;
  std::string ep = dict.episode(0, 3);
  auto p = ep.find("\xff\xd8\xff");
  ASSERT_NE(p, std::string::npos);
  ep[p + 20] ^= 0x55;
  ep[p + 21] ^= 0x55;
  ep.replace(p + 3, 1, "\x00", 1);  // break the JPEG marker after SOI
  auto w = sim::TfdsWriter::create(f.input + "/toy_dict/0.1.0", "toy_dict", "0.1.0", dict.leaves());
  ASSERT_TRUE(w.ok());
  ASSERT_TRUE((*w)->write_episode("train", ep).ok());
  ASSERT_TRUE((*w)->write_episode("train", dict.episode(1, 4)).ok());
  ASSERT_TRUE((*w)->finish().ok());

  auto report = run_ingest(f.options("out", 2));
  ASSERT_TRUE(report.ok()) << report.status().to_string();
  const auto& subs = (*report)["subsets"];
  EXPECT_EQ(subs["toy_flat"]["drops"]["corrupt_record"], 1);
  EXPECT_EQ(subs["toy_flat"]["episodes_out"], 3);
  std::string msg = subs["toy_flat"]["examples"][0]["message"];
  EXPECT_EQ(msg.rfind("truncated record payload: length ", 0), 0u) << msg;
  EXPECT_EQ(subs["toy_flat"]["examples"][0]["offset"], 12);  // the payload of the first record
  EXPECT_EQ(subs["toy_flat"]["examples"][0]["file"], "toy_flat/0.1.0/toy_flat-train.tfrecord-00003-of-00004");
  EXPECT_EQ(subs["toy_dict"]["drops"]["image_error"], 1);
  EXPECT_EQ(subs["toy_dict"]["episodes_out"], 1);
  EXPECT_EQ(subs["toy_dict"]["examples"][0]["key"], "steps/observation/image");
  // Both are lost source data: counted apart from the filtered drops, and the warning names
  // the first (subsets in name order).
  EXPECT_EQ(subs["toy_flat"]["lost_episodes"], 1);
  EXPECT_EQ(subs["toy_dict"]["lost_episodes"], 1);
  EXPECT_EQ((*report)["totals"]["lost_episodes"], 2);
  EXPECT_EQ(
      data_loss_warning(*report),
      "2 source episodes lost in 2 subsets (first: toy_dict, toy_dict/0.1.0/toy_dict-train.tfrecord-00000-of-00001 "
      "offset 0 key 'steps/observation/image': view 'image' step 0: undecodable image (705 bytes, declared jpeg) "
      "[image_error]); the shard set omits them");
}

void truncate_file(const std::string& path, size_t bytes) {
  auto data = *shards::read_file(path);
  std::ofstream(path, std::ios::binary | std::ios::trunc).write(data.data(), data.size() - bytes);
}

// A script restarted after a crash must still hear of what the earlier units lost: the loss
// is counted from the drops the resume state keeps, and a finished output's report holds it.
TEST(Pipeline, LostDataIsReportedAfterAResume) {
  Fixture f("pipeline_lost_resume");
  truncate_file(f.input + "/toy_flat/0.1.0/toy_flat-train.tfrecord-00000-of-00004", 7);  // unit 1 of 5
  auto whole = run_ingest(f.options("whole", 2));
  ASSERT_TRUE(whole.ok()) << whole.status().to_string();
  const std::string want = data_loss_warning(*whole);
  EXPECT_EQ(want,
            "1 source episode lost (first: toy_flat, toy_flat/0.1.0/toy_flat-train.tfrecord-00000-of-00004 offset 12: "
            "truncated record payload: length 4741 plus 4 checksum bytes, but only 4738 bytes left [corrupt_record]); "
            "the shard set omits it");
  auto opt = f.options("parts", 2);
  opt.stop_after_units = 2;
  auto first = run_ingest(opt);
  ASSERT_TRUE(first.ok()) << first.status().to_string();
  EXPECT_EQ((*first)["complete"], false);
  opt.stop_after_units = 0;
  auto second = run_ingest(opt);  // units 2..4: the damaged one was committed by the first run
  ASSERT_TRUE(second.ok()) << second.status().to_string();
  EXPECT_EQ((*second)["totals"]["episodes_this_run"], 3);
  EXPECT_EQ((*second)["subsets"]["toy_flat"]["lost_episodes"], 1);
  EXPECT_EQ((*second)["totals"]["lost_episodes"], 1);
  EXPECT_EQ(data_loss_warning(*second), want);
  auto third = run_ingest(opt);  // finished: nothing to do, the stored report
  ASSERT_TRUE(third.ok());
  EXPECT_EQ((*third)["totals"]["episodes_this_run"], 0);
  EXPECT_EQ(data_loss_warning(*third), want);
  EXPECT_TRUE(shard_bytes(f.root + "/whole") == shard_bytes(f.root + "/parts"));
}

// Many filtered episodes do not crowd the example of a lost one out of the report.
TEST(Pipeline, LostDataKeepsItsExampleAmongManyDrops) {
  Fixture f("pipeline_lost_examples");
  fs::remove_all(f.input + "/toy_dict");
  testing::write_dataset(f.input, "toy_dict", DictFamily{}, 23, [](int e) { return e < 22 ? 2 : 4; });
  truncate_file(f.input + "/toy_dict/0.1.0/toy_dict-train.tfrecord-00000-of-00001", 7);  // the 4-step one
  auto opt = f.options("out", 2);
  opt.subsets = {"toy_dict"};
  auto report = run_ingest(opt);
  ASSERT_TRUE(report.ok()) << report.status().to_string();
  const auto& sub = (*report)["subsets"]["toy_dict"];
  EXPECT_EQ(sub["drops"], nlohmann::json({{"corrupt_record", 1}, {"too_short", 22}}));
  EXPECT_EQ(sub["lost_episodes"], 1);
  ASSERT_EQ(sub["examples"].size(), 21u);  // the first 20 filtered, and the lost one
  EXPECT_EQ(sub["examples"][19]["reason"], "too_short");
  EXPECT_EQ(sub["examples"][20]["reason"], "corrupt_record");
  const std::string warning = data_loss_warning(*report);
  EXPECT_NE(warning.find("[corrupt_record]"), std::string::npos) << warning;
}

// toy_dict's registry entry under another name (the dataset directory of that name).
std::string dict_entry(const std::string& name) {
  return "  " + name + R"(:
    action:
      keys: [action/world_vector, action/rotation_delta, action/gripper_closedness_action]
      index: [0, 1, 2, 3, 4, 5, 6]
      rotation: euler
    gripper: {kind: relative, close_is_positive: true, threshold: 0.1}
    views: {image: observation/image}
    instruction: observation/natural_language_instruction
)";
}

// Degenerate actions, known once the whole subset is in. 3 episodes of 4 steps each:
// rot_zero's droll is exactly 0 at every step (masked in the manifest, and so in training's
// view; listed in the report); grip_open's gripper commands are all "no change", so its
// gripper is -1 throughout (a warning, the gripper stays real); frozen's actions are the
// same at every step (every motion dimension masked, a warning); normal has neither.
TEST(Pipeline, ConstantDimensionsAreMaskedAndReported) {
  using Floats = std::vector<float>;
  const std::string root = testing::fresh_dir("pipeline_constant"), input = root + "/in";
  DictFamily normal, rot_zero, grip_open, frozen;
  rot_zero.edit_actions = [](int, Floats*, Floats* rot, Floats*) {
    for (size_t i = 0; i < rot->size(); i += 3) (*rot)[i] = 0.f;
  };
  grip_open.edit_actions = [](int, Floats*, Floats*, Floats* grip) { std::fill(grip->begin(), grip->end(), 0.f); };
  frozen.edit_actions = [](int, Floats* world, Floats* rot, Floats* grip) {
    std::fill(world->begin(), world->end(), 0.5f);
    std::fill(rot->begin(), rot->end(), 0.f);
    std::fill(grip->begin(), grip->end(), 0.f);
  };
  std::string registry = "version: 1\ndefaults:\n  image_size: 32\n  checks: {min_steps: 3}\nsubsets:\n";
  for (auto [name, fam] : {std::pair<const char*, const DictFamily*>{"normal", &normal},
                           {"rot_zero", &rot_zero},
                           {"grip_open", &grip_open},
                           {"frozen", &frozen}}) {
    ASSERT_FALSE(testing::write_dataset(input, name, *fam, 3, [](int) { return 4; }).empty());
    registry += dict_entry(name);
  }
  std::ofstream(root + "/registry.yaml") << registry;
  const IngestOptions o{.registry = root + "/registry.yaml", .input = input, .output = root + "/out", .workers = 2};
  auto report = run_ingest(o);
  ASSERT_TRUE(report.ok()) << report.status().to_string();
  const auto& subs = (*report)["subsets"];
  using nlohmann::json;
  auto masked = [](int dim, const char* name, double value) {
    return json{{"dim", dim},   {"name", name}, {"value", value}, {"constant", true},
                {"min", value}, {"max", value}, {"count", 12}};
  };
  EXPECT_EQ(subs["normal"]["masked_dims"], json::array());
  EXPECT_EQ(subs["normal"]["warnings"], json::array());
  EXPECT_EQ(subs["rot_zero"]["masked_dims"], json::array({masked(3, "droll", 0.0)}));
  EXPECT_EQ(subs["rot_zero"]["warnings"], json::array());
  EXPECT_EQ(subs["grip_open"]["masked_dims"], json::array());
  EXPECT_EQ(subs["grip_open"]["warnings"], json::array({"the gripper never changes: always -1 (open) over 12 steps"}));
  EXPECT_EQ(subs["frozen"]["masked_dims"],
            json::array({masked(0, "dx", 0.5), masked(1, "dy", 0.5), masked(2, "dz", 0.5), masked(3, "droll", 0.0),
                         masked(4, "dpitch", 0.0), masked(5, "dyaw", 0.0)}));
  EXPECT_EQ(subs["frozen"]["warnings"],
            json::array({"the action is the same at every step (dx 0.5, dy 0.5, dz 0.5, droll 0, dpitch 0, dyaw 0, "
                         "gripper -1; 12 steps)"}));
  for (const char* name : {"normal", "rot_zero", "grip_open", "frozen"}) EXPECT_EQ(subs[name]["lost_episodes"], 0);
  const std::string summary = summarize_report(*report);
  EXPECT_NE(summary.find("rot_zero                                      3 in,      3 out\n"
                         "  masked: droll is 0 at every step (12 values)\n"),
            std::string::npos)
      << summary;
  EXPECT_NE(summary.find("grip_open                                     3 in,      3 out\n"
                         "  warning: the gripper never changes: always -1 (open) over 12 steps\n"),
            std::string::npos)
      << summary;
  EXPECT_NE(summary.find("normal                                        3 in,      3 out\nrot_zero"), std::string::npos)
      << summary;

  // The manifest: droll is not real (the gripper of grip_open is); the stored per-step mask
  // is the mapping's, written before the subset's end was known.
  auto set = shards::ShardSet::open(o.output);
  ASSERT_TRUE(set.ok()) << set.status().to_string();
  const auto& m = (*set)->manifest();
  EXPECT_EQ(m.subsets.at("rot_zero").sections["normalization"]["dims"][3]["real"], false);
  EXPECT_EQ(m.subsets.at("rot_zero").sections["normalization"]["dims"][4]["real"], true);
  EXPECT_EQ(m.subsets.at("rot_zero").sections["filter_report"]["masked_dims"], subs["rot_zero"]["masked_dims"]);
  EXPECT_EQ(m.subsets.at("grip_open").sections["normalization"]["dims"][6]["real"], true);
  shards::Episode e;
  ASSERT_TRUE((*set)->read_episode("rot_zero", 0, &e).ok());
  for (int t = 0; t < e.num_steps; ++t) EXPECT_EQ(e.action_mask[t * 7 + 3], 1);

  // Training's view: the window sampler applies the manifest's normalization, so droll is
  // masked in every window of rot_zero, and real in normal's.
  for (const char* name : {"rot_zero", "normal"}) {
    trainer::WindowOptions wo;
    wo.shards = {o.output};
    wo.horizon = 2;
    wo.subsets = {name};
    auto sampler = trainer::WindowSampler::open(wo);
    ASSERT_TRUE(sampler.ok()) << sampler.status().to_string();
    for (uint64_t k = 0; k < 3; ++k) {
      trainer::Batch b;
      ASSERT_TRUE((*sampler)->episode_windows(0, k, &b).ok());
      ASSERT_EQ(b.B, 4);
      for (int row = 0; row < b.B; ++row)
        for (int j = 0; j < b.h; ++j) {
          const bool real_step = row + j < 4;
          const float* mask = b.mask.data() + (static_cast<size_t>(row) * b.h + j) * b.A;
          EXPECT_EQ(mask[3], name == std::string("normal") && real_step ? 1.f : 0.f) << name << " " << k << " " << row;
          EXPECT_EQ(mask[4], real_step ? 1.f : 0.f) << name;
        }
    }
  }
  fs::remove_all(root);
}

}  // namespace
}  // namespace rold::ingest
