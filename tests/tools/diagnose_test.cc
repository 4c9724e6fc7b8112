// rold diagnose (tools/eval/src/diagnose.cc): the chunk errors and the mean chunk by hand;
// on a tiny simulated lift set (written with demo seeds, ingested): the windows and the
// mean-chunk baseline equal what the window sampler gives, the raw demo actions replayed from
// the stored seeds succeed every time, a trained ATA reconstructs better than a random one and
// than the mean chunk, the LPG's wrong-observation control differs from its real-observation
// figure, and the errors say what is wrong.
#include <hdf5.h>
#include <unistd.h>

#include <cmath>
#include <cstdlib>
#include <filesystem>

#include <gtest/gtest.h>

#include "rold/eval/diagnose.h"
#include "rold/ingest/pipeline.h"
#include "rold/ingest/robomimic.h"
#include "rold/normalize/sections.h"
#include "rold/shards/reader.h"
#include "rold/sim/robomimic.h"
#include "rold/trainer/checkpoint.h"
#include "rold/trainer/data.h"
#include "rold/trainer/run.h"
#include "tools/tools_testing.h"
#include "trainer/model_testing.h"
#include "trainer/run_testing.h"

namespace rold::eval {
namespace {

namespace fs = std::filesystem;
using testing::tmp_root;

constexpr double kValFraction = 0.5;  // 4 demos: some held out, some trained on

// lift/ph with 4 demos (mh with 1), ingested as robomimic_lift_ph; built once per test
// binary build and shared between the tests' processes (as eval_test's fixture).
const std::string& fixture() {
  static const std::string dir = [] {
    std::error_code ec;
    const auto stamp = fs::last_write_time("/proc/self/exe", ec).time_since_epoch().count();
    const std::string final_dir =
        tmp_root() + "/rold_diagnose_fixture_" + std::to_string(::getuid()) + "_" + std::to_string(stamp);
    if (fs::exists(final_dir + "/shards/manifest.json")) return final_dir;
    const std::string work = final_dir + ".tmp" + std::to_string(::getpid());
    fs::remove_all(work);
    sim::DownstreamOptions d;
    d.output = work + "/hdf5";
    d.tasks = {"lift"};
    d.demos = 4;
    d.demos_mh = 1;
    d.seed = 3;
    auto w = sim::write_downstream(d);
    if (!w.ok()) ADD_FAILURE() << w.status().to_string();
    ingest::IngestOptions io;
    io.registry = std::string(std::getenv("ROLD_SOURCE_DIR") ? std::getenv("ROLD_SOURCE_DIR") : ROLD_TEST_SOURCE_DIR) +
                  "/configs/robomimic.yaml";
    io.input = work + "/hdf5";
    io.output = work + "/shards";
    io.subsets = {"robomimic_lift_ph"};
    io.workers = 1;
    auto r = ingest::run_ingest(io);
    if (!r.ok()) ADD_FAILURE() << r.status().to_string();
    fs::rename(work, final_dir, ec);
    if (ec) fs::remove_all(work);  // another test process was first
    const std::string prefix = "rold_diagnose_fixture_" + std::to_string(::getuid()) + "_";
    for (const auto& de : fs::directory_iterator(tmp_root(), ec)) {
      const std::string n = de.path().filename().string();
      if (n.rfind(prefix, 0) == 0 && n.find(".tmp") == std::string::npos && de.path() != fs::path(final_dir))
        fs::remove_all(de.path(), ec);
    }
    return final_dir;
  }();
  return dir;
}

std::string shards_dir() { return fixture() + "/shards"; }
std::string hdf5_file() { return fixture() + "/hdf5/lift/ph/image.hdf5"; }

const testing::FreshPaths temp{"rold_diagnose_test"};

std::string save_random_model(trainer::ModelKind kind, const std::string& name) {
  const trainer::ModelConfig c = trainer::testing_support::one_layer_config(
      kind, {.d = 32, .heads = 2, .dz = 8, .h = 8, .F = 512, .T = 768, .S = 9});
  auto m = trainer::Model<float>::create(c, 7);
  EXPECT_TRUE(m.ok()) << m.status().to_string();
  const std::string path = temp(name) + ".safetensors";
  Status st = trainer::save_model(path, **m);
  EXPECT_TRUE(st.ok()) << st.to_string();
  return path;
}

bool finite(const GroupMse& g) {
  return std::isfinite(g.position) && std::isfinite(g.rotation) && std::isfinite(g.gripper) && std::isfinite(g.all);
}

TEST(Diagnose, ChunkErrorsAndTheMeanChunkByHand) {
  // Two windows of h = 2; row 1's second step is padding (mask 0).
  std::vector<float> a(2 * 2 * 7), m(2 * 2 * 7, 1.f);
  for (int j = 0; j < 2; ++j)
    for (int d = 0; d < 7; ++d) {
      a[j * 7 + d] = 1.f + d;        // row 0
      a[14 + j * 7 + d] = 3.f + d;   // row 1
    }
  for (int d = 0; d < 7; ++d) {
    m[14 + 7 + d] = 0.f;
    a[14 + 7 + d] = 100.f;  // padding: must not count
  }
  const std::vector<float> mean = mean_chunk(a.data(), m.data(), 2, 2);
  ASSERT_EQ(mean.size(), 14u);
  for (int d = 0; d < 7; ++d) {
    EXPECT_FLOAT_EQ(mean[d], 2.f + d);      // step 0: (1 + d + 3 + d) / 2
    EXPECT_FLOAT_EQ(mean[7 + d], 1.f + d);  // step 1: row 0 only
  }
  // The mean chunk against both rows: row 0 is off by 1 at step 0, row 1 by 1 at step 0.
  std::vector<float> pred;
  for (int b = 0; b < 2; ++b) pred.insert(pred.end(), mean.begin(), mean.end());
  MseAccumulator acc;
  acc.add(pred.data(), a.data(), m.data(), 2, 2);
  const GroupMse g = acc.mean();
  EXPECT_DOUBLE_EQ(acc.count(), 21.0);  // 3 real steps x 7
  EXPECT_DOUBLE_EQ(g.position, 2.0 / 3.0);
  EXPECT_DOUBLE_EQ(g.rotation, 2.0 / 3.0);
  EXPECT_DOUBLE_EQ(g.gripper, 2.0 / 3.0);
  EXPECT_DOUBLE_EQ(g.all, 2.0 / 3.0);
  // Groups are the unified action's: an error on the gripper alone.
  std::vector<float> p2 = a;
  p2[6] += 3.f;
  MseAccumulator g2;
  g2.add(p2.data(), a.data(), m.data(), 2, 2);
  EXPECT_DOUBLE_EQ(g2.mean().position, 0.0);
  EXPECT_DOUBLE_EQ(g2.mean().rotation, 0.0);
  EXPECT_DOUBLE_EQ(g2.mean().gripper, 9.0 / 3.0);
  EXPECT_DOUBLE_EQ(g2.mean().all, 9.0 / 21.0);
}

// The mean-chunk figure is the train split's windows' mean chunk scored on the held-out
// windows, both as WindowSampler::episode_windows cuts them (actions and masks do not depend
// on the view).
TEST(Diagnose, MeanChunkBaselineIsTheSamplersTrainWindowsMean) {
  AtaDiagnoseOptions o;
  o.checkpoint = save_random_model(trainer::ModelKind::kAta, "ata");
  o.shards = shards_dir();
  o.subset = "lift_ph";
  o.val_fraction = kValFraction;
  auto r = diagnose_ata(o);
  ASSERT_TRUE(r.ok()) << r.status().to_string();
  trainer::WindowOptions wo;
  wo.shards = shards_dir();
  wo.subsets = {"robomimic_lift_ph"};
  wo.horizon = 8;
  wo.val_fraction = kValFraction;
  auto s = trainer::WindowSampler::open(wo);
  ASSERT_TRUE(s.ok()) << s.status().to_string();
  std::vector<float> ta, tm, va, vm;
  int nt = 0, nv = 0, val_episodes = 0;
  for (uint64_t k = 0; k < 4; ++k) {
    trainer::Batch b;
    ASSERT_TRUE((*s)->episode_windows(0, k, &b).ok());
    const bool val = trainer::is_validation_episode("robomimic_lift_ph", k, kValFraction);
    (val ? va : ta).insert((val ? va : ta).end(), b.actions.begin(), b.actions.end());
    (val ? vm : tm).insert((val ? vm : tm).end(), b.mask.begin(), b.mask.end());
    (val ? nv : nt) += b.B;
    val_episodes += val;
  }
  ASSERT_GT(nv, 0) << "the fixture's split holds out no episode";
  ASSERT_GT(nt, 0);
  EXPECT_EQ(r->episodes, val_episodes);
  EXPECT_EQ(r->windows, nv);
  EXPECT_EQ(r->baseline_windows, nt);
  EXPECT_EQ(r->baseline_from, "train split");
  const std::vector<float> mean = mean_chunk(ta.data(), tm.data(), nt, 8);
  std::vector<float> pred;
  for (int b = 0; b < nv; ++b) pred.insert(pred.end(), mean.begin(), mean.end());
  MseAccumulator acc;
  acc.add(pred.data(), va.data(), vm.data(), nv, 8);
  EXPECT_NEAR(r->mean_chunk.all, acc.mean().all, 1e-9);
  EXPECT_NEAR(r->mean_chunk.position, acc.mean().position, 1e-9);
  EXPECT_NEAR(r->mean_chunk.gripper, acc.mean().gripper, 1e-9);
  EXPECT_GT(r->mean_chunk.all, 0);
  EXPECT_TRUE(finite(r->reconstruction));
  EXPECT_EQ(r->val_fraction_from, "option");
  fs::remove(o.checkpoint);
}

// An ATA trained a few hundred steps on the fixture against a random one: its reconstruction
// of held-out chunks beats the random model's and the mean chunk's; the demos replayed from
// their stored seeds with the raw actions all succeed (the simulation is deterministic); the
// replay with reconstructed chunks runs, and the run's split is the checkpoint's.
TEST(Diagnose, TrainedAtaReconstructsAndTheRawReplayAlwaysSucceeds) {
  const std::string run = temp("ata_run");
  trainer::RunConfig c = trainer::testing_support::small_run(run, shards_dir(), "ata");
  c.data.subsets = {"robomimic_lift_ph"};
  c.data.val_fraction = kValFraction;
  c.steps = 300;
  c.validate_every = 100;
  c.checkpoint_every = 300;
  auto tr = trainer::run_training(c);
  ASSERT_TRUE(tr.ok()) << tr.status().to_string();

  AtaDiagnoseOptions o;
  o.checkpoint = run;
  o.shards = shards_dir();
  o.subset = "robomimic_lift_ph";
  o.hdf5 = hdf5_file();
  o.episodes = 4;
  o.execute = 4;
  o.closed_loop = true;
  auto r = diagnose_ata(o);
  ASSERT_TRUE(r.ok()) << r.status().to_string();
  EXPECT_EQ(r->val_fraction_from, "checkpoint");
  EXPECT_DOUBLE_EQ(r->val_fraction, kValFraction);
  EXPECT_EQ(r->model_kind, "ata");
  EXPECT_TRUE(finite(r->reconstruction) && finite(r->mean_chunk));
  EXPECT_LT(r->reconstruction.all, r->mean_chunk.all);
  ASSERT_EQ(r->replays.size(), 4u);
  int held = 0;
  for (const auto& rep : r->replays) {
    SCOPED_TRACE(rep.demo);
    EXPECT_TRUE(rep.raw_success);
    EXPECT_EQ(rep.raw_drift, 0.0);
    EXPECT_GT(rep.ata_steps, 0);
    EXPECT_LE(rep.ata_steps, rep.steps);
    EXPECT_TRUE(finite(rep.ata_mse));
    EXPECT_GT(rep.closed_steps, 0);
    held += rep.held_out;
  }
  EXPECT_EQ(held, r->episodes);
  const nlohmann::json j = r->to_json();
  EXPECT_EQ(j["replay"]["raw_successes"], 4);
  EXPECT_NE(r->to_text().find("raw demo actions, open loop:                 4/4"), std::string::npos) << r->to_text();

  // The same figures for a random ATA: worse than the trained one.
  o.checkpoint = save_random_model(trainer::ModelKind::kAta, "ata_random");
  o.hdf5.clear();
  o.val_fraction = kValFraction;
  auto rnd = diagnose_ata(o);
  ASSERT_TRUE(rnd.ok()) << rnd.status().to_string();
  EXPECT_GT(rnd->reconstruction.all, r->reconstruction.all);
  EXPECT_NEAR(rnd->mean_chunk.all, r->mean_chunk.all, 1e-12);  // the baseline does not depend on the model
  fs::remove(o.checkpoint);
  fs::remove_all(run);
}

// The replay loop itself: a demo's own actions, cut into chunks as the ATA replay cuts them
// (from the shards, normalized as the sampler normalizes them and inverted as the replay
// inverts the ATA's chunks), solve the task from the demo's seed with no drift; a chunk with
// the gripper held open does not.
TEST(Diagnose, ReplayOfTheDemosOwnChunksSucceedsWithoutDrift) {
  auto file = ingest::RobomimicFile::open(hdf5_file());
  ASSERT_TRUE(file.ok()) << file.status().to_string();
  auto set = shards::ShardSet::open(shards_dir());
  ASSERT_TRUE(set.ok());
  auto sec = normalize::SubsetSections::from_json((*set)->manifest().subsets.at("robomimic_lift_ph").sections);
  ASSERT_TRUE(sec.ok() && sec->normalization);
  const normalize::Normalization& norm = sec->normalization->normalization;
  auto cfg = sim::downstream_env_config("lift", false);
  ASSERT_TRUE(cfg.ok());
  auto env = sim::Env::create(*cfg);
  ASSERT_TRUE(env.ok());
  for (size_t i = 0; i < (*file)->demos().size(); ++i) {
    SCOPED_TRACE(i);
    ingest::RawEpisode raw;
    ASSERT_TRUE((*file)->read_demo(i, &raw).ok());
    shards::Episode e;
    ASSERT_TRUE((*set)->read_episode("robomimic_lift_ph", i, &e).ok());
    ASSERT_EQ(e.source_episode_index, raw.source_index);
    const uint64_t seed = std::stoull((*file)->demo_attribute(i, "seed").value());
    std::vector<float> a = e.action;
    std::vector<uint8_t> m = e.action_mask;
    norm.apply(a.data(), m.data(), e.num_steps);
    const std::vector<double>& eef = raw.find("steps/obs/robot0_eef_pos")->numbers;
    for (bool open_gripper : {false, true}) {
      ReplayChunk chunk = [&](sim::Env&, const sim::Observation&, int t) -> Result<std::vector<float>> {
        std::vector<float> c;
        for (int j = t; j < std::min<int>(t + 8, static_cast<int>(e.num_steps)); ++j)
          c.insert(c.end(), a.begin() + j * 7, a.begin() + j * 7 + 7);
        norm.invert(c.data(), static_cast<int64_t>(c.size() / 7));
        if (open_gripper)
          for (size_t j = 6; j < c.size(); j += 7) c[j] = -1.f;
        return c;
      };
      auto r = replay_chunks(**env, seed, static_cast<int>(e.num_steps), 4, eef, chunk);
      ASSERT_TRUE(r.ok()) << r.status().to_string();
      EXPECT_EQ(r->success, !open_gripper);
      if (!open_gripper) {
        EXPECT_EQ(r->drift, 0.0);
        EXPECT_EQ(r->steps, e.num_steps);
      }
    }
  }
}

TEST(Diagnose, LpgFiguresAndTheWrongObservationControl) {
  LpgDiagnoseOptions o;
  o.checkpoint = save_random_model(trainer::ModelKind::kLpg, "lpg");
  o.shards = shards_dir();
  o.subset = "lift_ph";
  o.val_fraction = kValFraction;
  o.samples = 2;
  o.sample.steps = 5;
  auto r = diagnose_lpg(o);
  ASSERT_TRUE(r.ok()) << r.status().to_string();
  for (const GroupMse* g : {&r->sampled, &r->best_of_samples, &r->reconstruction, &r->mean_chunk, &r->wrong_obs,
                            &r->prior})
    EXPECT_TRUE(finite(*g));
  EXPECT_GT(r->windows, 0);
  EXPECT_LE(r->best_of_samples.all, r->sampled.all + 1e-12);
  // The random LPG reads its observation: another episode's gives other chunks and latents.
  EXPECT_NE(r->wrong_obs.all, r->sampled.all);
  EXPECT_NE(r->z_wrong_obs, r->z_sampled);
  EXPECT_GT(r->z_sampled, 0);
  EXPECT_GT(r->z_prior, 0);
  EXPECT_GT(r->z_posterior_norm, 0);
  // Deterministic for a seed; another seed, other samples.
  auto again = diagnose_lpg(o);
  ASSERT_TRUE(again.ok());
  EXPECT_EQ(again->to_json(), r->to_json());
  o.sample.seed = 5;
  auto other = diagnose_lpg(o);
  ASSERT_TRUE(other.ok());
  EXPECT_NE(other->sampled.all, r->sampled.all);
  EXPECT_EQ(other->reconstruction.all, r->reconstruction.all);  // the posterior mean has no noise
  // --windows caps the windows.
  o.windows = 3;
  auto few = diagnose_lpg(o);
  ASSERT_TRUE(few.ok());
  EXPECT_EQ(few->windows, 3);
  fs::remove(o.checkpoint);
}

TEST(Diagnose, ErrorsSayWhatIsWrong) {
  const std::string dp = save_random_model(trainer::ModelKind::kDp, "dp");
  const std::string ata = save_random_model(trainer::ModelKind::kAta, "ata_err");
  AtaDiagnoseOptions a;
  a.checkpoint = dp;
  a.shards = shards_dir();
  a.subset = "lift_ph";
  a.val_fraction = kValFraction;
  auto r = diagnose_ata(a);
  ASSERT_FALSE(r.ok());
  EXPECT_NE(r.status().message().find("is a dp model, not a RoLD ATA"), std::string::npos) << r.status().to_string();
  LpgDiagnoseOptions l;
  l.checkpoint = ata;
  l.shards = shards_dir();
  l.subset = "lift_ph";
  auto rl = diagnose_lpg(l);
  ASSERT_FALSE(rl.ok());
  EXPECT_NE(rl.status().message().find("is a ata model, not a RoLD LPG"), std::string::npos) << rl.status().to_string();

  a.checkpoint = ata;
  a.subset = "can_ph";
  r = diagnose_ata(a);
  ASSERT_FALSE(r.ok());
  EXPECT_EQ(r.status().code(), StatusCode::kInvalidArgument);
  EXPECT_NE(r.status().message().find("subset 'can_ph' is not in the shard set"), std::string::npos);
  EXPECT_NE(r.status().message().find("robomimic_lift_ph"), std::string::npos) << r.status().to_string();

  // A file written before demo seeds were recorded: the same file without the attribute.
  a.subset = "lift_ph";
  const std::string old = temp("old") + ".hdf5";
  fs::copy_file(hdf5_file(), old);
  {
    hid_t f = H5Fopen(old.c_str(), H5F_ACC_RDWR, H5P_DEFAULT);
    ASSERT_GE(f, 0);
    for (int i = 0; i < 4; ++i) {
      hid_t g = H5Gopen2(f, ("data/demo_" + std::to_string(i)).c_str(), H5P_DEFAULT);
      ASSERT_GE(g, 0);
      EXPECT_GE(H5Adelete(g, "seed"), 0);
      H5Gclose(g);
    }
    H5Fclose(f);
  }
  a.hdf5 = old;
  a.episodes = 1;
  r = diagnose_ata(a);
  ASSERT_FALSE(r.ok());
  EXPECT_EQ(r.status().code(), StatusCode::kDataError);
  EXPECT_NE(r.status().message().find("written before rold recorded demo seeds"), std::string::npos)
      << r.status().to_string();
  EXPECT_NE(r.status().message().find("rold sim downstream"), std::string::npos);
  // No held-out episode at val_fraction 0.
  a.hdf5.clear();
  a.val_fraction = 0;
  r = diagnose_ata(a);
  ASSERT_FALSE(r.ok());
  EXPECT_NE(r.status().message().find("no episode in the val split"), std::string::npos) << r.status().to_string();
  fs::remove(old);
  fs::remove(dp);
  fs::remove(ata);
}

}  // namespace
}  // namespace rold::eval
