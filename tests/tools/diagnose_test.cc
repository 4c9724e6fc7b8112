// rold diagnose (tools/eval/src/diagnose.cc): the chunk errors and the mean chunk by hand;
// on a tiny simulated lift set (written with demo seeds, ingested): the windows and the
// mean-chunk baseline equal what the window sampler gives, the raw demo actions replayed from
// the stored seeds succeed every time, a trained ATA reconstructs better than a random one and
// than the mean chunk, the LPG's wrong-observation control differs from its real-observation
// figure, a policy that reads both cameras is fed both (stored and rendered) in the schema's
// order, and the errors say what is wrong.
#include <hdf5.h>
#include <unistd.h>

#include <cmath>
#include <cstdlib>
#include <filesystem>
#include <fstream>

#include <gtest/gtest.h>

#include "rold/eval/diagnose.h"

#include "diagnose_windows.h"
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

// A random tiny model fitting the fixture's inputs; n_img = 2: fine-tuned on both cameras.
trainer::ModelConfig tiny_config(trainer::ModelKind kind, int n_img = 1) {
  trainer::ModelConfig c = trainer::testing_support::one_layer_config(
      kind, {.d = 32, .heads = 2, .dz = 8, .h = 8, .F = 512, .T = 768, .S = 9});
  c.n_img = n_img;
  return c;
}

std::string save_random_model(trainer::ModelKind kind, const std::string& name, int n_img = 1) {
  const trainer::ModelConfig c = tiny_config(kind, n_img);
  auto m = trainer::Model<float>::create(c, 7);
  EXPECT_TRUE(m.ok()) << m.status().to_string();
  const std::string path = temp(name) + ".safetensors";
  Status st = trainer::save_model(path, **m);
  EXPECT_TRUE(st.ok()) << st.to_string();
  return path;
}

// The fixture's lift/ph demos ingested once more with a third view, "front", that reads the
// agentview camera again: a subset that stores 3 feature views.
std::string three_view_shards() {
  static const std::string dir = [] {
    const std::string root = temp("three_views");
    fs::create_directories(root);
    std::ofstream(root + "/registry.yaml") << R"(version: 1
defaults:
  image_size: 224
  jpeg_quality: 90
  image_encoder: builtin
  text_encoder: hashed
  checks: {min_steps: 1, max_gripper_violation_share: 0.0, max_bad_episode_share: 0.5, max_clipped_share: 1.0}
subsets:
  robomimic_lift_ph:
    dataset: lift/ph/image.hdf5
    format: robomimic
    embodiment: panda
    downstream: true
    action: {keys: [actions], index: [0, 1, 2, 3, 4, 5, 6], rotation: euler}
    gripper: {kind: binary, close_is_positive: true, range: [-1, 1]}
    views: {agentview: obs/agentview_image, eye_in_hand: obs/robot0_eye_in_hand_image, front: obs/agentview_image}
    instruction_text: lift the cube
    state: [obs/robot0_eef_pos, obs/robot0_eef_quat, obs/robot0_gripper_qpos]
)";
    ingest::IngestOptions io;
    io.registry = root + "/registry.yaml";
    io.input = fixture() + "/hdf5";
    io.output = root + "/shards";
    io.subsets = {"robomimic_lift_ph"};
    io.workers = 1;
    auto r = ingest::run_ingest(io);
    if (!r.ok()) ADD_FAILURE() << r.status().to_string();
    return root + "/shards";
  }();
  return dir;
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
  wo.shards = {shards_dir()};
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
                            &r->prior, &r->prior_mean})
    EXPECT_TRUE(finite(*g));
  EXPECT_NE(r->prior_mean.all, r->prior.all);  // z = 0 is not a draw
  EXPECT_NE(r->to_text().find("prior mean z = 0, decoded (ACT's inference)"), std::string::npos);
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
  EXPECT_EQ(other->prior_mean.all, r->prior_mean.all);  // nor has z = 0
  // --windows caps the windows.
  o.windows = 3;
  auto few = diagnose_lpg(o);
  ASSERT_TRUE(few.ok());
  EXPECT_EQ(few->windows, 3);
  fs::remove(o.checkpoint);
}

// With view "all" a window's image row is every view's stored feature of its first step, side
// by side in the schema's key order (agentview, then eye_in_hand), as the window sampler's
// all_views and rold eval give them; one view's row is that view's feature alone.
TEST(Diagnose, AllViewsRowsHoldEachViewsStoredFeatureInSchemaOrder) {
  auto set = shards::ShardSet::open(shards_dir());
  ASSERT_TRUE(set.ok()) << set.status().to_string();
  EXPECT_EQ(shards::feature_views((*set)->manifest().subsets.at("robomimic_lift_ph").schema),
            (std::vector<std::string>{"agentview", "eye_in_hand"}));
  shards::Episode e;
  ASSERT_TRUE((*set)->read_episode("robomimic_lift_ph", 1, &e).ok());
  const shards::EpisodeView *agent = nullptr, *wrist = nullptr;
  for (const auto& v : e.views) {
    if (v.name == "agentview") agent = &v;
    if (v.name == "eye_in_hand") wrist = &v;
  }
  ASSERT_TRUE(agent && wrist);
  constexpr int F = 512, t = 5;
  ASSERT_EQ(agent->feature_dim, F);
  ASSERT_GT(e.num_steps, t);
  int differ = 0;  // the views' features differ, so a swapped order shows
  for (int f = 0; f < F; ++f) differ += agent->feature[t * F + f] != wrist->feature[t * F + f];
  ASSERT_GT(differ, F / 4);

  auto all = load_subset(shards_dir(), "lift_ph", "all", kValFraction);
  ASSERT_TRUE(all.ok()) << all.status().to_string();
  EXPECT_EQ(all->views, (std::vector<std::string>{"agentview", "eye_in_hand"}));
  EXPECT_EQ(all->view, "agentview+eye_in_hand");
  EXPECT_EQ(all->V, 2);
  EXPECT_EQ(all->F, F);
  const Rows rows = make_rows(*all, tiny_config(trainer::ModelKind::kAta, 2), {{0, 0}, {1, t}});
  ASSERT_EQ(rows.img.size(), 2u * 2 * F);
  const float* row = rows.img.data() + 2 * F;  // the window (episode 1, step t)
  for (int f = 0; f < F; ++f) {
    ASSERT_EQ(row[f], shards::half_to_float(agent->feature[t * F + f])) << f;
    ASSERT_EQ(row[F + f], shards::half_to_float(wrist->feature[t * F + f])) << f;
  }
  ASSERT_EQ(rows.inputs(1, 2).img, row);

  auto one = load_subset(shards_dir(), "lift_ph", "eye_in_hand", kValFraction);
  ASSERT_TRUE(one.ok()) << one.status().to_string();
  EXPECT_EQ(one->view, "eye_in_hand");
  const Rows r1 = make_rows(*one, tiny_config(trainer::ModelKind::kAta), {{1, t}});
  ASSERT_EQ(r1.img.size(), size_t(F));
  for (int f = 0; f < F; ++f) ASSERT_EQ(r1.img[f], shards::half_to_float(wrist->feature[t * F + f])) << f;
}

// A policy fine-tuned on both cameras (n_img = 2) is fed both by default: its LPG and ATA
// figures are finite, the report names both views, and the closed-loop replay renders both
// cameras at the demo's reset into the features the shards store for them, in that order.
TEST(Diagnose, TwoViewPolicyFiguresAndClosedLoop) {
  LpgDiagnoseOptions l;
  l.checkpoint = save_random_model(trainer::ModelKind::kLpg, "lpg_2views", 2);
  l.shards = shards_dir();
  l.subset = "lift_ph";
  l.val_fraction = kValFraction;
  l.samples = 2;
  l.sample.steps = 5;
  auto rl = diagnose_lpg(l);
  ASSERT_TRUE(rl.ok()) << rl.status().to_string();
  EXPECT_EQ(rl->view, "agentview+eye_in_hand");
  EXPECT_EQ(rl->to_json()["view"], "agentview+eye_in_hand");
  EXPECT_NE(rl->to_text().find("(view agentview+eye_in_hand)"), std::string::npos) << rl->to_text();
  EXPECT_GT(rl->windows, 0);
  for (const GroupMse* g :
       {&rl->sampled, &rl->best_of_samples, &rl->reconstruction, &rl->mean_chunk, &rl->wrong_obs, &rl->prior})
    EXPECT_TRUE(finite(*g));
  EXPECT_TRUE(std::isfinite(rl->z_sampled) && std::isfinite(rl->z_sampled_norm) && rl->z_sampled > 0);
  EXPECT_NE(rl->wrong_obs.all, rl->sampled.all);  // it reads the (two-view) observation
  // The default, given: the same figures.
  l.view = "all";
  auto explicit_all = diagnose_lpg(l);
  ASSERT_TRUE(explicit_all.ok()) << explicit_all.status().to_string();
  EXPECT_EQ(explicit_all->to_json(), rl->to_json());

  AtaDiagnoseOptions a;
  a.checkpoint = save_random_model(trainer::ModelKind::kAta, "ata_2views", 2);
  a.shards = shards_dir();
  a.subset = "lift_ph";
  a.val_fraction = kValFraction;
  a.hdf5 = hdf5_file();
  a.episodes = 2;
  a.closed_loop = true;
  auto ra = diagnose_ata(a);
  ASSERT_TRUE(ra.ok()) << ra.status().to_string();
  EXPECT_EQ(ra->view, "agentview+eye_in_hand");
  EXPECT_EQ(ra->to_json()["view"], "agentview+eye_in_hand");
  EXPECT_TRUE(finite(ra->reconstruction) && finite(ra->mean_chunk));
  EXPECT_GT(ra->reconstruction.all, 0);
  ASSERT_EQ(ra->replays.size(), 2u);
  for (const auto& rep : ra->replays) {
    SCOPED_TRACE(rep.demo);
    EXPECT_TRUE(rep.raw_success);
    EXPECT_TRUE(finite(rep.ata_mse));
    EXPECT_GT(rep.ata_steps, 0);
    EXPECT_GT(rep.closed_steps, 0);
    EXPECT_EQ(rep.closed_feature_gap, 0.0);  // both cameras, in the stored order
  }
  EXPECT_EQ(ra->to_json()["replay"]["per_demo"][0]["closed_loop_feature_gap"], 0.0);
  fs::remove(l.checkpoint);
  fs::remove(a.checkpoint);
}

// The image tokens a model reads and the views a subset gives must agree, and the error names
// the checkpoint, the subset and both counts: one view asked of a two-view policy, every view
// of a three-view subset for a two-view policy, every view for a one-view model.
TEST(Diagnose, ImageTokensAndViewsThatDoNotAgreeAreRefused) {
  const std::string two = save_random_model(trainer::ModelKind::kLpg, "lpg_2views_err", 2);
  LpgDiagnoseOptions l;
  l.checkpoint = two;
  l.shards = shards_dir();
  l.subset = "lift_ph";
  l.val_fraction = kValFraction;
  l.view = "agentview";
  auto r = diagnose_lpg(l);
  ASSERT_FALSE(r.ok());
  EXPECT_EQ(r.status().code(), StatusCode::kInvalidArgument);
  EXPECT_EQ(r.status().message(), "checkpoint " + two +
                                      " does not fit subset 'robomimic_lift_ph': n_img = 2, diagnose feeds 1 image "
                                      "feature(s) per step (view agentview; --view all: every view)");
  AtaDiagnoseOptions a;
  a.checkpoint = two;  // its ATA
  a.shards = shards_dir();
  a.subset = "lift_ph";
  a.val_fraction = kValFraction;
  a.view = "eye_in_hand";
  auto ra = diagnose_ata(a);
  ASSERT_FALSE(ra.ok());
  EXPECT_NE(ra.status().message().find("n_img = 2, diagnose feeds 1 image feature(s) per step (view eye_in_hand"),
            std::string::npos)
      << ra.status().to_string();

  l.shards = three_view_shards();
  l.view.clear();
  r = diagnose_lpg(l);
  ASSERT_FALSE(r.ok());
  EXPECT_EQ(r.status().message(), "checkpoint " + two +
                                      " does not fit subset 'robomimic_lift_ph': n_img = 2, diagnose feeds 3 image "
                                      "feature(s) per step (view agentview+eye_in_hand+front)");
  a.shards = three_view_shards();
  a.view.clear();
  ra = diagnose_ata(a);
  ASSERT_FALSE(ra.ok());
  EXPECT_NE(ra.status().message().find("n_img = 2, diagnose feeds 3 image feature(s)"), std::string::npos)
      << ra.status().to_string();

  const std::string one = save_random_model(trainer::ModelKind::kAta, "ata_1view_err");
  a.checkpoint = one;
  a.shards = shards_dir();
  a.view = "all";
  ra = diagnose_ata(a);
  ASSERT_FALSE(ra.ok());
  EXPECT_EQ(ra.status().message(), "checkpoint " + one +
                                       " does not fit subset 'robomimic_lift_ph': n_img = 1, diagnose feeds 2 image "
                                       "feature(s) per step (view agentview+eye_in_hand)");
  fs::remove(two);
  fs::remove(one);
  fs::remove_all(fs::path(three_view_shards()).parent_path());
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
