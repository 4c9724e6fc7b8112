// The synthetic corpus: TFDS directories with the right files, records that decode with
// the declared features, conventions as declared, the registry that ingest accepts, byte-
// identical output for a seed (whatever the worker count), and `rold ingest` reporting the
// excluded subsets with their reasons.
#include <algorithm>
#include <cstdlib>
#include <filesystem>
#include <set>

#include <gtest/gtest.h>
#include <nlohmann/json.hpp>
#include <opencv2/imgcodecs.hpp>

#include "rold/ingest/registry.h"
#include "rold/ingest/tfds.h"
#include "rold/shards/reader.h"
#include "rold/sim/corpus.h"
#include "rold/sim/task.h"
#include "tools/tools_testing.h"

namespace rold::sim {
namespace {

namespace fs = std::filesystem;

using testing::slurp;
const testing::FreshPaths temp_dir{"rold_sim_corpus"};

const std::vector<std::string> kSome = {"sim_bridge_widowx", "sim_iamlab_pickup_insert_xarm", "sim_language_table",
                                        "sim_jaco_play", "sim_gnm_wheeled_base", "sim_aloha_bimanual",
                                        "sim_rpt_joint_jaco"};

Result<GenerateReport> generate(const std::string& out, int workers, uint64_t seed = 5) {
  GenerateOptions o;
  o.output = out;
  o.preset = *find_preset("tiny");
  o.seed = seed;
  o.workers = workers;
  o.only = kSome;
  o.progress = false;
  return generate_corpus(o);
}

const SubsetSpec& subset(const std::string& name) {
  for (const auto& s : corpus_subsets())
    if (s.name == name) return s;
  throw std::runtime_error("no subset " + name);
}

class SimCorpus : public ::testing::Test {
 protected:
  static void SetUpTestSuite() {
    dir_ = new std::string(temp_dir("a"));
    auto r = generate(*dir_, 2);
    ASSERT_TRUE(r.ok()) << r.status().to_string();
    report_ = new GenerateReport(*r);
  }
  static void TearDownTestSuite() {
    fs::remove_all(*dir_);
    delete dir_;
    delete report_;
  }
  static std::string* dir_;
  static GenerateReport* report_;
};
std::string* SimCorpus::dir_ = nullptr;
GenerateReport* SimCorpus::report_ = nullptr;

TEST(SimCorpusTable, TwentyFourKeptAndThreeExcluded) {
  int kept = 0;
  std::set<std::string> kinds, embodiments_used, names;
  std::set<ActionKind> actions;
  for (const auto& s : corpus_subsets()) {
    EXPECT_TRUE(names.insert(s.name).second) << s.name;
    if (s.include) {
      ++kept;
      embodiments_used.insert(s.embodiment);
      actions.insert(s.action.kind);
    } else {
      kinds.insert(s.exclude_kind);
    }
    EXPECT_GE(s.hz, 5.0);
    EXPECT_LE(s.hz, 30.0);
    EXPECT_FALSE(s.views.empty());
  }
  EXPECT_EQ(kept, 24);
  EXPECT_EQ(kinds, (std::set<std::string>{"navigation", "bimanual", "ambiguous_action"}));
  EXPECT_GE(embodiments_used.size(), 6u);
  EXPECT_GE(actions.size(), 6u);  // delta euler, delta quat, abs euler, abs quat, delta pos, joints, planar
}

TEST_F(SimCorpus, WritesTfdsDirectoriesWithTheRightFiles) {
  for (const auto& name : kSome) {
    const fs::path d = fs::path(*dir_) / name / "0.1.0";
    ASSERT_TRUE(fs::exists(d / "dataset_info.json")) << d;
    ASSERT_TRUE(fs::exists(d / "features.json")) << d;
    EXPECT_TRUE(fs::exists(d / (name + "-train.tfrecord-00000-of-00001"))) << d;
    auto info = ingest::parse_dataset_info(slurp(d / "dataset_info.json"), "dataset_info.json");
    ASSERT_TRUE(info.ok()) << info.status().to_string();
    EXPECT_EQ(info->name, name);
    EXPECT_EQ(info->version, "0.1.0");
    uint64_t n = 0;
    for (const auto& sp : info->splits) n += sp.episodes();
    EXPECT_EQ(n, subset(name).include ? 2u : 1u);
    // shardLengths and numBytes are JSON strings, as TFDS writes them
    auto j = nlohmann::json::parse(slurp(d / "dataset_info.json"));
    EXPECT_TRUE(j["splits"][0]["shardLengths"][0].is_string());
    EXPECT_TRUE(j["splits"][0]["numBytes"].is_string());
  }
  EXPECT_TRUE(fs::exists(fs::path(*dir_) / "sim_corpus.json"));
  EXPECT_EQ(slurp(fs::path(*dir_) / "registry.yaml"), corpus_registry_yaml());
}

TEST_F(SimCorpus, EpisodesDecodeWithTheDeclaredFeaturesAndConventions) {
  for (const auto& name : kSome) {
    SCOPED_TRACE(name);
    const SubsetSpec& s = subset(name);
    auto ds = ingest::TfdsDataset::open((fs::path(*dir_) / name / "0.1.0").string());
    ASSERT_TRUE(ds.ok()) << ds.status().to_string();
    int episodes = 0;
    for (const auto& shard : ds->shards) {
      auto reader = ingest::TfdsShardReader::open(shard);
      ASSERT_TRUE(reader.ok());
      std::string_view payload;
      shards::ExampleView scratch;
      while (true) {
        auto more = (*reader)->next(&payload);
        ASSERT_TRUE(more.ok()) << more.status().to_string();
        if (!*more) break;
        ingest::RawEpisode ep;
        ASSERT_TRUE(ingest::decode_tfds_episode(ds->features, payload, shard.path, 0, &ep, &scratch).ok());
        ++episodes;
        const int64_t T = ep.num_steps;
        ASSERT_GT(T, 5);
        const auto* first = ep.find("steps/is_first");
        const auto* last = ep.find("steps/is_last");
        ASSERT_TRUE(first && last);
        EXPECT_EQ(first->numbers.front(), 1.0);
        EXPECT_EQ(last->numbers.back(), 1.0);
        EXPECT_EQ(std::count(last->numbers.begin(), last->numbers.end(), 1.0), 1);
        // the action, as stored, has the declared width
        int width = 0;
        for (const auto& k : s.action_keys) {
          const auto* a = ep.find("steps/" + k.key);
          ASSERT_TRUE(a) << k.key;
          EXPECT_EQ(static_cast<int64_t>(a->numbers.size()), T * k.length);
          width += k.length;
          if (k.dtype == "bool") {
            for (double v : a->numbers) EXPECT_TRUE(v == 0.0 || v == 1.0);
          }
        }
        EXPECT_EQ(width, s.action.dim());
        // gripper values follow the declared convention (binary: one of the two values)
        if (s.action.gripper.kind == GripperConvention::Kind::kBinary && s.include) {
          const auto& k = s.action_keys.back();
          const auto* a = ep.find("steps/" + k.key);
          for (int64_t t = 0; t < T; ++t) {
            const double v = a->numbers[t * k.length + k.length - 1];
            EXPECT_TRUE(v == s.action.gripper.low || v == s.action.gripper.high) << v;
          }
        }
        // the images are JPEGs of the declared size
        for (const auto& v : s.views) {
          const auto* im = ep.find("steps/observation/" + v.key);
          ASSERT_TRUE(im);
          ASSERT_EQ(static_cast<int64_t>(im->bytes.size()), T);
          std::vector<uchar> buf(im->bytes[T / 2].begin(), im->bytes[T / 2].end());
          cv::Mat m = cv::imdecode(buf, cv::IMREAD_COLOR);
          ASSERT_FALSE(m.empty());
          EXPECT_EQ(m.rows, v.height);
          EXPECT_EQ(m.cols, v.width);
        }
        // instruction at the step or in the observation, never empty
        const auto* instr = ep.find(s.instruction_in_observation ? "steps/observation/natural_language_instruction"
                                                                 : "steps/language_instruction");
        ASSERT_TRUE(instr);
        EXPECT_FALSE(instr->bytes.front().empty());
        EXPECT_EQ(instr->bytes.front(), instr->bytes.back());
        // the task family, declared as an episode-level Text feature
        const auto* skill = ep.find("episode_metadata/skill");
        ASSERT_TRUE(skill);
        ASSERT_EQ(skill->bytes.size(), 1u);
        EXPECT_EQ(skill->bytes[0], task_family_name(s.tasks[size_t(episodes - 1) % s.tasks.size()]));
      }
    }
    EXPECT_EQ(episodes, s.include ? 2 : 1);
  }
}

TEST_F(SimCorpus, TheRegistryParsesAndResolvesAgainstTheWrittenFeatures) {
  auto reg = ingest::parse_registry(corpus_registry_yaml(), "sim-oxe24.yaml");
  ASSERT_TRUE(reg.ok()) << reg.status().to_string();
  EXPECT_EQ(reg->subsets.size(), corpus_subsets().size());
  int excluded = 0;
  for (const auto& s : reg->subsets) excluded += s.include ? 0 : 1;
  EXPECT_EQ(excluded, 3);
  for (const auto& name : kSome) {
    const ingest::SubsetConfig* cfg = reg->find(name);
    ASSERT_TRUE(cfg);
    if (!cfg->include) continue;
    auto ds = ingest::TfdsDataset::open((fs::path(*dir_) / name / "0.1.0").string());
    ASSERT_TRUE(ds.ok());
    auto r = ingest::resolve_subset(*cfg, ds->features);
    EXPECT_TRUE(r.ok()) << name << ": " << r.status().to_string();
  }
}

TEST_F(SimCorpus, SameSeedGivesByteIdenticalOutputWhateverTheWorkers) {
  const std::string other = temp_dir("b");
  auto r = generate(other, 1);
  ASSERT_TRUE(r.ok()) << r.status().to_string();
  size_t files = 0;
  for (const auto& e : fs::recursive_directory_iterator(*dir_)) {
    if (!e.is_regular_file()) continue;
    const fs::path rel = fs::relative(e.path(), *dir_);
    ASSERT_TRUE(fs::exists(fs::path(other) / rel)) << rel;
    EXPECT_EQ(slurp(e.path()), slurp(fs::path(other) / rel)) << rel << " differs";
    ++files;
  }
  EXPECT_GE(files, kSome.size() * 3);
  fs::remove_all(other);
  // and another seed gives other episodes
  const std::string third = temp_dir("c");
  ASSERT_TRUE(generate(third, 2, 6).ok());
  const std::string shard = "sim_bridge_widowx/0.1.0/sim_bridge_widowx-train.tfrecord-00000-of-00001";
  EXPECT_NE(slurp(fs::path(*dir_) / shard), slurp(fs::path(third) / shard));
  fs::remove_all(third);
}

TEST_F(SimCorpus, IngestKeepsTheKeptAndReportsTheExcludedWithTheirReasons) {
  const char* bin = std::getenv("ROLD_BINARY");
  if (!bin || !fs::exists(bin)) GTEST_SKIP() << "ROLD_BINARY not set (run through ctest)";
  const std::string out = temp_dir("shards");
  std::string cmd = std::string(bin) + " ingest --quiet --workers 2 --registry " + *dir_ + "/registry.yaml --input " +
                    *dir_ + " --output " + out + " --subsets";
  for (const auto& n : kSome) cmd += " " + n;
  cmd += " > " + out + ".log 2>&1";
  const int rc = std::system(cmd.c_str());
  ASSERT_EQ(rc, 0) << slurp(out + ".log");
  auto report = nlohmann::json::parse(slurp(fs::path(out) / "report.json"));
  for (const auto& name : kSome) {
    const SubsetSpec& s = subset(name);
    const auto& r = report["subsets"][name];
    ASSERT_FALSE(r.is_null()) << name;
    if (s.include) {
      EXPECT_EQ(r["episodes_out"], 2) << name;
      // Each stored episode's skill is the task family it was simulated with.
      auto set = shards::ShardSet::open(out);
      ASSERT_TRUE(set.ok()) << set.status().to_string();
      for (uint64_t k = 0; k < 2; ++k) {
        shards::Episode e;
        ASSERT_TRUE((*set)->read_episode(name, k, &e).ok()) << name;
        const size_t i = size_t(e.source_episode_index) % s.tasks.size();
        EXPECT_EQ(e.skill, task_family_name(s.tasks[i])) << name << " " << k;
      }
    } else {
      EXPECT_EQ(r["excluded"], true) << name;
      EXPECT_EQ(r["exclude_kind"], s.exclude_kind) << name;
      EXPECT_EQ(r["reason"], s.exclude_reason) << name;
    }
  }
  fs::remove_all(out);
  fs::remove(out + ".log");
}

TEST(SimCorpusPresets, KnownPresetsAndDefects) {
  for (const char* p : {"tiny", "default", "oxe24", "full"}) EXPECT_TRUE(find_preset(p).ok()) << p;
  EXPECT_FALSE(find_preset("huge").ok());
  EXPECT_FALSE(find_preset("tiny")->defects);
  EXPECT_TRUE(find_preset("default")->defects);
  int nan = 0, short_ = 0, glitch = 0;
  for (const auto& s : corpus_subsets()) {
    nan += s.defect == SubsetSpec::Defect::kNaN;
    short_ += s.defect == SubsetSpec::Defect::kTooShort;
    glitch += s.glitches;
  }
  EXPECT_GE(nan, 2);
  EXPECT_GE(short_, 2);
  EXPECT_GE(glitch, 3);
}

TEST(SimCorpusEmbedding, DeterministicUnitLength) {
  auto a = instruction_embedding("pick up the red block");
  auto b = instruction_embedding("pick up the red block");
  auto c = instruction_embedding("open the drawer");
  ASSERT_EQ(a.size(), 512u);
  EXPECT_EQ(a, b);
  EXPECT_NE(a, c);
  double n = 0;
  for (float x : a) n += x * x;
  EXPECT_NEAR(n, 1.0, 1e-5);
}

}  // namespace
}  // namespace rold::sim
