// The downstream suite's robomimic HDF5 files: the layout of formats.md 6.1 (read back with
// the ingest reader), successful demos only, actions in [-1, 1], images uint8 HWC, masks,
// and byte-identical files for a seed.
#include <cmath>
#include <cstdlib>
#include <filesystem>
#include <set>
#include <string>

#include <gtest/gtest.h>

#include "rold/ingest/pipeline.h"
#include "rold/ingest/robomimic.h"
#include "rold/shards/reader.h"
#include "rold/sim/robomimic.h"
#include "rold/sim/rollout.h"
#include "tools/tools_testing.h"

namespace rold::sim {
namespace {

namespace fs = std::filesystem;

using testing::slurp;
const testing::FreshPaths temp_dir{"rold_sim_robomimic"};

TEST(SimRobomimic, WritesTheRobomimicLayout) {
  const std::string dir = temp_dir("a");
  DownstreamOptions o;
  o.output = dir;
  o.tasks = {"lift", "button"};
  o.demos = 3;
  o.seed = 2;
  auto r = write_downstream(o);
  ASSERT_TRUE(r.ok()) << r.status().to_string();
  ASSERT_EQ(r->size(), 4u);  // 2 tasks x {ph, mh}
  for (const auto& rep : *r) {
    SCOPED_TRACE(rep.path);
    EXPECT_EQ(rep.demos, 3);
    auto f = ingest::RobomimicFile::open(rep.path);
    ASSERT_TRUE(f.ok()) << f.status().to_string();
    ASSERT_EQ((*f)->demos().size(), 3u);
    EXPECT_EQ((*f)->demos()[0], "demo_0");
    EXPECT_TRUE((*f)->env_args().contains("env_name"));
    ASSERT_TRUE((*f)->masks().count("train"));
    ASSERT_TRUE((*f)->masks().count("valid"));
    EXPECT_EQ((*f)->masks().at("train").size() + (*f)->masks().at("valid").size(), 3u);
    for (const char* key : {"steps/actions", "steps/rewards", "steps/dones", "steps/obs/robot0_eef_pos",
                            "steps/obs/robot0_eef_quat", "steps/obs/robot0_gripper_qpos", "steps/obs/object",
                            "steps/obs/agentview_image", "steps/obs/robot0_eye_in_hand_image"})
      EXPECT_TRUE((*f)->features().find(key)) << key;
    const auto* img = (*f)->features().find("steps/obs/agentview_image");
    ASSERT_TRUE(img);
    EXPECT_EQ(img->shape, (std::vector<int64_t>{84, 84, 3}));
    ingest::RawEpisode ep;
    ASSERT_TRUE((*f)->read_demo(0, &ep).ok());
    const auto* a = ep.find("steps/actions");
    ASSERT_TRUE(a);
    EXPECT_EQ(static_cast<int64_t>(a->numbers.size()), ep.num_steps * 7);
    for (double v : a->numbers) {
      EXPECT_GE(v, -1.0);
      EXPECT_LE(v, 1.0);
    }
    const auto* rew = ep.find("steps/rewards");
    const auto* dones = ep.find("steps/dones");
    ASSERT_TRUE(rew && dones);
    EXPECT_EQ(rew->numbers.back(), 1.0);  // demos end in success
    EXPECT_EQ(dones->numbers.back(), 1.0);
  }
  fs::remove_all(dir);
}

// The suite's later tasks: their files are what configs/robomimic.yaml's subsets name, and
// `rold ingest` with that registry takes every demo of each.
TEST(SimRobomimic, LaterTasksIngestWithTheRobomimicRegistry) {
  const std::string dir = temp_dir("ingest");
  DownstreamOptions o;
  o.output = dir + "/hdf5";
  o.tasks = {"square", "assembly", "hammer", "bin"};
  o.demos = 2;
  o.seed = 3;
  auto w = write_downstream(o);
  ASSERT_TRUE(w.ok()) << w.status().to_string();
  ASSERT_EQ(w->size(), 2 * o.tasks.size());
  ingest::IngestOptions io;
  const char* src = std::getenv("ROLD_SOURCE_DIR");
  io.registry = std::string(src ? src : ROLD_TEST_SOURCE_DIR) + "/configs/robomimic.yaml";
  io.input = dir + "/hdf5";
  io.output = dir + "/shards";
  io.workers = 1;
  io.image_size = 64;
  const std::vector<std::string> subsets = {"robomimic_square_ph", "robomimic_square_mh", "sim_assembly_ph",
                                            "sim_assembly_mh",     "sim_hammer_ph",       "sim_hammer_mh",
                                            "sim_bin_ph",          "sim_bin_mh"};
  io.subsets = subsets;
  auto r = ingest::run_ingest(io);
  ASSERT_TRUE(r.ok()) << r.status().to_string();
  for (const auto& name : subsets) {
    SCOPED_TRACE(name);
    ASSERT_TRUE((*r)["subsets"].contains(name));
    const auto& s = (*r)["subsets"][name];
    EXPECT_EQ(s.value("episodes_in", 0), 2);
    EXPECT_EQ(s.value("episodes_out", 0), 2);
  }
  // The demos' skill attribute is the stored skill: the task family, not the task's name.
  auto set = shards::ShardSet::open(io.output);
  ASSERT_TRUE(set.ok()) << set.status().to_string();
  const std::map<std::string, std::string> family = {
      {"robomimic_square_ph", "nut_assembly_square"}, {"sim_assembly_ph", "assembly"},
      {"sim_hammer_ph", "hammer"}, {"sim_bin_ph", "bin_picking"}};
  for (const auto& [name, skill] : family) {
    shards::Episode e;
    ASSERT_TRUE((*set)->read_episode(name, 1, &e).ok()) << name;
    EXPECT_EQ(e.skill, skill) << name;
  }
  fs::remove_all(dir);
}

TEST(SimRobomimic, SameSeedGivesByteIdenticalFiles) {
  const std::string a = temp_dir("b"), b = temp_dir("c");
  DownstreamOptions o;
  o.tasks = {"drawer"};
  o.demos = 2;
  o.seed = 9;
  o.output = a;
  ASSERT_TRUE(write_downstream(o).ok());
  o.output = b;
  ASSERT_TRUE(write_downstream(o).ok());
  for (const char* q : {"ph", "mh"}) {
    const std::string rel = std::string("drawer/") + q + "/image.hdf5";
    const std::string x = slurp(fs::path(a) / rel), y = slurp(fs::path(b) / rel);
    EXPECT_GT(x.size(), 1000u);
    EXPECT_TRUE(x == y) << rel << " differs between two runs";
  }
  fs::remove_all(a);
  fs::remove_all(b);
}

// Each demo records the Env::reset seed it started from (rold's `seed` attribute): resetting a
// fresh Env of the task with it and applying the stored actions open loop gives back every
// stored observation exactly (low-dim and pixels) and the demo's success at its last step. So
// the simulation is deterministic and a demo can be replayed (rold diagnose ata).
TEST(SimRobomimic, StoredSeedAndActionsReplayTheDemo) {
  const std::string dir = temp_dir("replay");
  DownstreamOptions o;
  o.output = dir;
  o.tasks = {"lift"};
  o.demos = 2;
  o.demos_mh = 1;
  o.seed = 11;
  ASSERT_TRUE(write_downstream(o).ok());
  auto cfg = downstream_env_config("lift", true);
  ASSERT_TRUE(cfg.ok());
  for (const char* q : {"ph", "mh"}) {
    auto f = ingest::RobomimicFile::open(dir + "/lift/" + q + "/image.hdf5");
    ASSERT_TRUE(f.ok()) << f.status().to_string();
    std::set<std::string> seeds;
    for (size_t i = 0; i < (*f)->demos().size(); ++i) {
      SCOPED_TRACE(std::string(q) + " demo " + std::to_string(i));
      auto text = (*f)->demo_attribute(i, "seed");
      ASSERT_TRUE(text.ok()) << text.status().to_string();
      ASSERT_FALSE(text->empty());
      seeds.insert(*text);
      const uint64_t seed = std::stoull(*text);
      // The seed is one of the writer's attempt seeds.
      bool is_attempt = false;
      for (uint64_t a = 0; a < 16; ++a) is_attempt |= seed == derive_seed(o.seed, std::string("lift/") + q, a);
      EXPECT_TRUE(is_attempt) << seed;
      ingest::RawEpisode ep;
      ASSERT_TRUE((*f)->read_demo(i, &ep).ok());
      const auto* actions = ep.find("steps/actions");
      const auto* eef = ep.find("steps/obs/robot0_eef_pos");
      const auto* object = ep.find("steps/obs/object");
      const auto* pixels = ep.find("steps/obs/agentview_image");
      ASSERT_TRUE(actions && eef && object && pixels);
      const size_t odim = object->numbers.size() / static_cast<size_t>(ep.num_steps);
      auto env = Env::create(*cfg);  // a fresh Env: nothing carried over from the writer's
      ASSERT_TRUE(env.ok());
      auto obs = (*env)->reset(seed);
      ASSERT_TRUE(obs.ok());
      for (int64_t t = 0; t < ep.num_steps; ++t) {
        for (int d = 0; d < 3; ++d) ASSERT_EQ(obs->low_dim.at("ee_pos")[d], eef->numbers[t * 3 + d]) << "step " << t;
        for (size_t d = 0; d < odim; ++d)
          ASSERT_EQ(obs->low_dim.at("object")[d], object->numbers[t * odim + d]) << "step " << t;
        const Image& im = obs->images[0];
        ASSERT_TRUE(std::string(im.rgb.begin(), im.rgb.end()) == pixels->bytes[static_cast<size_t>(t)]) << "step " << t;
        EXPECT_FALSE((*env)->success()) << "step " << t;  // demos end at their first success
        std::vector<float> a(7);
        for (int d = 0; d < 7; ++d) a[d] = static_cast<float>(actions->numbers[t * 7 + d]);
        obs = (*env)->step(a);
        ASSERT_TRUE(obs.ok());
      }
      EXPECT_TRUE((*env)->success());
    }
    EXPECT_EQ(seeds.size(), (*f)->demos().size());  // one seed per demo
  }
  fs::remove_all(dir);
}

TEST(SimRobomimic, ClosedLoopApiSolvesEveryDownstreamTask) {
  // reset(seed) -> observation, step(action) -> observation, success(), step limit: the
  // expert drives the env through the same API a learned policy uses.
  for (const auto& task : downstream_tasks()) {
    auto cfg = downstream_env_config(task, true);
    ASSERT_TRUE(cfg.ok());
    auto env = Env::create(*cfg);
    ASSERT_TRUE(env.ok()) << env.status().to_string();
    auto o = (*env)->reset(4);
    ASSERT_TRUE(o.ok());
    EXPECT_EQ(o->images.size(), 2u);
    EXPECT_FALSE((*env)->success());
    Rng rng(1);
    ExpertNoise noise;
    while (!(*env)->done() && !(*env)->success()) {
      bool finished = false;
      auto a = (*env)->expert_action(noise, rng, &finished);
      for (float v : a) EXPECT_LE(std::fabs(v), 1.0f + 1e-3f) << task;  // normalized actions
      ASSERT_TRUE((*env)->step(a).ok());
    }
    EXPECT_TRUE((*env)->success()) << task;
    EXPECT_LE((*env)->steps(), (*env)->max_steps());
  }
  EXPECT_FALSE(downstream_env_config("peg_in_hole", false).ok());
}

}  // namespace
}  // namespace rold::sim
